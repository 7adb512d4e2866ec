"""Co-simulation speed figures (issue 5, section 3), each printed with its method and the load.

Usage: ``.venv/bin/python bench/bench_cosim.py [--sim verilator] [--duration 0.1]
[--naive-window 0.005] [--naive-sims verilator,icarus]``.

1. **Closed loop vs free-running** (goal >= 70 %): simulated FPGA cycles per wall second of the
   closed-loop Experiment 2 window (``--duration`` s, MDDS; loop part only, after configuration)
   and of the same build free-running for as many cycles with one Python wake (on Verilator
   also a build without profile-guided optimisation, ``BuildConfig(pgo=False)``).
2. **Full experiment** (goal: 1 s at 50 MHz in <= 60 s on Verilator): ``--duration 1.0`` measures
   it; the loop part's wall time and the whole process's (build check, configuration, result
   transfer) are printed, with the 1-minute load average before and after.
3. **Against a naive cocotb set-up** (goal >= 20x): the same closed loop over ``--naive-window``
   s on each of ``--naive-sims``, once on the usual build and once on the naive one
   (:mod:`deltaservo.sim.cosim.naive`: ``Clock(impl="py")`` and one Python wake per encoder edge,
   same core, plant, firmware model and time base). The two runs must agree on every latched
   count, ISR command and plant voltage (asserted, so both did the same work); the ratio is of
   loop cycles per wall second. Both builds use the same Verilator flags; the fast one also has
   PGO (the naive one cannot be trained without its Python clock; its cost is Python's anyway).
"""

import argparse
import os
import tempfile
import time

import numpy as np

from deltaservo.sim.controllers import DEFAULT_ESTIMATOR
from deltaservo.sim.cosim.build import SIMULATORS, BuildConfig, build
from deltaservo.sim.cosim.closed_loop import run_cosim
from deltaservo.sim.results import BitTrueMeta


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def closed_vs_free(sim: str, duration_s: float, tmp: str) -> None:
    load0 = _load()
    t = time.perf_counter()
    r = run_cosim("trajectory", "mdds", simulator=sim, duration_s=duration_s, out_dir=f"{tmp}/cl-{sim}")
    process_s = time.perf_counter() - t
    m = r.meta.cosim
    closed = m.loop_cycles / m.loop_wall_s
    b = build(BuildConfig(output="dac", simulator=sim, sample_rate_hz=1000.0))
    free = b.run(
        "deltaservo.sim.cosim.closed_loop", f"{tmp}/free-{sim}", {"kind": "free_run", "cycles": m.loop_cycles}
    )["cycles_per_s"]
    pgo_note = ""
    if sim == "verilator":  # the same free run on a build without profile-guided optimisation
        nb = build(BuildConfig(output="dac", simulator=sim, sample_rate_hz=1000.0, pgo=False))
        nopgo = nb.run(
            "deltaservo.sim.cosim.closed_loop",
            f"{tmp}/free-nopgo",
            {"kind": "free_run", "cycles": m.loop_cycles},
        )["cycles_per_s"]
        pgo_note = f" (without PGO {nopgo / 1e3:.0f} k cycles/s)"
    print(
        f"[1,2] {sim}, trajectory/mdds {duration_s:g} s: closed loop {closed / 1e3:.0f} k cycles/s "
        f"({m.loop_cycles} loop cycles in {m.loop_wall_s:.1f} s; {m.python_wakes} wakes, "
        f"{m.bus_accesses} bus accesses, {m.encoder_edges} encoder edges; whole process "
        f"{process_s:.1f} s), free-running {free / 1e3:.0f} k cycles/s{pgo_note}, ratio {closed / free:.0%}; "
        f"1 s (50 M cycles) would take about {50e6 / closed:.0f} s of loop; {load0} before, {_load()} after"
    )


def fast_vs_naive(sim: str, window_s: float, tmp: str) -> None:
    from deltaservo.sim.params import RobotParams

    load0 = _load()
    fast = run_cosim("trajectory", "mdds", simulator=sim, duration_s=window_s, out_dir=f"{tmp}/fast-{sim}")
    rate = float(RobotParams().timing.control_rate_hz)
    nb = build(BuildConfig(output="dac", simulator=sim, sample_rate_hz=rate, naive=True))
    job = {
        "experiment": "trajectory",
        "controller": "mdds",
        "duration_s": window_s,
        "config": None,
        "fault": None,
        "velocity": DEFAULT_ESTIMATOR,  # the estimator run_cosim ran
    }
    t = time.perf_counter()
    naive = nb.run("deltaservo.sim.cosim.naive", f"{tmp}/naive-{sim}", job)
    naive_process_s = time.perf_counter() - t
    fm, nm = fast.meta, BitTrueMeta.from_json(naive["meta"])
    fc, nc = fm.cosim, nm.cosim
    # equal work: the same loop, count for count and volt for volt
    assert nm.t0_cycles == fm.t0_cycles, (nm.t0_cycles, fm.t0_cycles)
    np.testing.assert_array_equal(np.asarray(naive["counts"]), fast.counts)
    np.testing.assert_array_equal(np.asarray(nm.isr_commands), np.asarray(fm.isr_commands))
    np.testing.assert_array_equal(nm.plant_voltage_v, fm.plant_voltage_v)
    assert nc.encoder_edges == fc.encoder_edges and nc.loop_cycles == fc.loop_cycles
    f_rate = fc.loop_cycles / fc.loop_wall_s
    n_rate = nc.loop_cycles / nc.loop_wall_s
    print(
        f"[3] {sim}, trajectory/mdds {window_s:g} s ({fc.loop_cycles} loop cycles, "
        f"{fc.encoder_edges} encoder edges; counts, ISR commands and plant voltages identical): "
        f"fast {f_rate / 1e3:.1f} k cycles/s ({fc.python_wakes} wakes), "
        f"naive {n_rate / 1e3:.2f} k cycles/s "
        f"({nc.python_wakes} wakes + 2 per clock cycle), ratio {f_rate / n_rate:.1f}x "
        f"(whole processes {fc.process_wall_s:.1f} s vs {naive_process_s:.1f} s); "
        f"{load0} before, {_load()} after"
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim", default="verilator", choices=SIMULATORS)
    ap.add_argument(
        "--duration", type=float, default=0.1, help="closed-loop window for figures 1-2 (s; 0 skips)"
    )
    ap.add_argument("--naive-window", type=float, default=0.005, help="window of figure 3 (s; 0 skips)")
    ap.add_argument("--naive-sims", default="verilator", help="comma-separated simulators for figure 3")
    a = ap.parse_args()
    sims = [s for s in a.naive_sims.split(",") if s]
    for s in sims:
        if s not in SIMULATORS:
            ap.error(f"--naive-sims: unknown simulator {s!r}")
    with tempfile.TemporaryDirectory() as tmp:
        if a.duration > 0:
            closed_vs_free(a.sim, a.duration, tmp)
        if a.naive_window > 0:
            for s in sims:
                fast_vs_naive(s, a.naive_window, tmp)


if __name__ == "__main__":
    main()
