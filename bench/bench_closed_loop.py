"""Real-time factor of the closed loops on Experiment 2 (3 coupled joints, plant at 10 kHz).

Method: run the whole 1 s trajectory with each controller ``--repeat`` times in this process after one
warm-up run (imports excluded), ``time.perf_counter`` around the backend's run function, no plotting or
file output; report the median wall time and simulated seconds per wall second. Backends:

- ``float``: :func:`deltaservo.sim.loop.run_float` (float laws, no latency). Goal (issue 2): >= 3x.
- ``model``: :func:`deltaservo.sim.model_loop.run_model` (fixed-point laws, firmware model, bit-true FPGA
  model with every encoder edge, plant). Goal (issue 4): >= 1x. Also prints the DSP figures of the run.

    .venv/bin/python bench/bench_closed_loop.py [--backend float,model] [--repeat 5]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.loop import run_float
from deltaservo.sim.model_loop import run_model
from deltaservo.sim.params import RobotParams
from deltaservo.sim.results import BitTrueMeta

RUNNERS = {"float": run_float, "model": run_model}


def _dsp_figures(run) -> str:
    m = run.meta
    if not isinstance(m, BitTrueMeta):
        return ""
    return (
        f"; ISR {m.dsp_cycles_max} DSP cycles max ({m.target}), CPU load "
        f"{100 * m.cpu_load_max:.2f} %, missed deadlines {len(m.missed_deadlines)}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="float,model")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--controllers", default="mdds,pid-tuned")
    args = ap.parse_args()
    params = RobotParams()
    exp = EXPERIMENTS["trajectory"]
    print(
        f"python {platform.python_version()}, plant {params.timing.plant_rate_hz} Hz, control "
        f"{params.timing.control_rate_hz} Hz, {exp.duration_s:g} s simulated, load average "
        f"{os.getloadavg()[0]:.2f}"
    )
    for backend in args.backend.split(","):
        run = RUNNERS[backend]
        for ctrl in args.controllers.split(","):
            r = run(exp, ctrl, params)  # warm-up
            walls = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                run(exp, ctrl, params)
                walls.append(time.perf_counter() - t0)
            med = statistics.median(walls)
            print(
                f"{backend:<5} {ctrl:<10} median {med * 1e3:7.1f} ms wall (min {min(walls) * 1e3:.1f}, "
                f"max {max(walls) * 1e3:.1f}) -> {exp.duration_s / med:5.2f}x real time{_dsp_figures(r)}"
            )


if __name__ == "__main__":
    main()
