"""Real-time factor of the float closed loop on Experiment 2 (3 coupled joints, default plant rate).

Method: run the whole 1 s trajectory with each controller ``--repeat`` times in this process
(``time.perf_counter`` around :func:`run_float`, no plotting or file output), report the median wall
time and simulated-seconds per wall-second. Goal (issue 2): >= 3x real time.

    .venv/bin/python bench/bench_float_loop.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.loop import run_float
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
        run_float(exp, ctrl, params)  # warm-up
        walls = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            run_float(exp, ctrl, params)
            walls.append(time.perf_counter() - t0)
        med = statistics.median(walls)
        print(f"{ctrl:<10} median {med * 1e3:7.1f} ms wall (min {min(walls) * 1e3:.1f}, max "
              f"{max(walls) * 1e3:.1f}) -> {exp.duration_s / med:5.2f}x real time")


if __name__ == "__main__":
    main()
