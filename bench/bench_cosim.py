"""Co-simulation speed: closed loop vs the same build free-running, per simulator.

Usage: ``.venv/bin/python bench/bench_cosim.py [--sim verilator] [--duration 0.1]``. Prints
simulated FPGA cycles per wall second of the closed-loop Experiment 2 window (loop part only,
after configuration) and of the same build free-running for as many cycles with one Python wake,
and their ratio (goal >= 70 %).
"""

import argparse
import tempfile

from deltaservo.sim.cosim.build import BuildConfig, build
from deltaservo.sim.cosim.closed_loop import run_cosim


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim", default="verilator", choices=["icarus", "verilator"])
    ap.add_argument("--duration", type=float, default=0.1)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        r = run_cosim("trajectory", "mdds", simulator=a.sim, duration_s=a.duration, out_dir=f"{tmp}/cl")
        m = r.meta
        closed = m["loop_cycles"] / m["loop_wall_s"]
        b = build(BuildConfig(output="dac", simulator=a.sim, sample_rate_hz=1000.0))
        free = b.run("deltaservo.sim.cosim.closed_loop", f"{tmp}/free",
                     {"kind": "free_run", "cycles": m["loop_cycles"]})["cycles_per_s"]
    print(f"{a.sim}: closed loop {closed / 1e3:.0f} k cycles/s ({m['loop_cycles']} cycles, "
          f"{m['python_wakes']} wakes, {m['bus_accesses']} bus accesses, {m['encoder_edges']} encoder edges), "
          f"free-running {free / 1e3:.0f} k cycles/s, ratio {closed / free:.0%}; "
          f"1 s would take about {50e6 / closed:.0f} s")


if __name__ == "__main__":
    main()
