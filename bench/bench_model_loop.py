"""Real-time factor of the bit-true closed loop (``--backend model``) on Experiment 2.

Method: run the whole 1 s trajectory (fixed-point controllers, firmware model, bit-true FPGA model
``hdl.model``, plant at 10 kHz, encoder edges from the time base) with each controller
``--repeat`` times in this process after one warm-up run (imports excluded); ``time.perf_counter``
around :func:`run_model`, no plotting or files. Reports the median wall time, simulated seconds
per wall second and the DSP figures of the run. Goal (issue 4): >= 1x real time.

    .venv/bin/python bench/bench_model_loop.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import run_model
from deltaservo.sim.params import RobotParams


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--controllers", default="mdds,pid-tuned")
    args = ap.parse_args()
    params = RobotParams()
    exp = EXPERIMENTS["trajectory"]
    print(f"python {platform.python_version()}, plant {params.timing.plant_rate_hz} Hz, "
          f"control {params.timing.control_rate_hz} Hz, {exp.duration_s:g} s simulated")
    for ctrl in args.controllers.split(","):
        r = run_model(exp, ctrl, params)  # warm-up
        walls = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            run_model(exp, ctrl, params)
            walls.append(time.perf_counter() - t0)
        med = statistics.median(walls)
        m = r.meta
        print(f"{ctrl:<10} median {med * 1e3:7.1f} ms wall (min {min(walls) * 1e3:.1f}, max "
              f"{max(walls) * 1e3:.1f}) -> {exp.duration_s / med:5.2f}x real time; "
              f"ISR {m['dsp_cycles_max']} DSP cycles max ({m['target']}), CPU load "
              f"{100 * m['cpu_load_max']:.2f} %, missed deadlines {len(m['missed_deadlines'])}")


if __name__ == "__main__":
    main()
