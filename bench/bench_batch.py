"""Throughput of the batch float backend against single float runs, on Experiment 2.

Method: B payload variants (0 .. 0.5 kg) of the default robot, one controller; ``--seconds`` of
Experiment 2 (default 0.2 s, the figure scales linearly with the duration); each configuration
run ``--repeat`` times, the MINIMUM wall time kept (the machine is shared: the minimum is the
least disturbed run), imports and one warm-up excluded.
Reports variant-seconds of Experiment 2 per wall minute in one process (issue 13's goal: 5000 per
minute on this 2-core machine, i.e. 2500 per process with 2 processes), the batch's speed-up
over single runs, and the load average at the start (state it with the figure).

    .venv/bin/python bench/bench_batch.py [--batch 1,64,512] [--controller pid-tuned] [--repeat 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

import numpy as np

from deltaservo.sim.batch import run_batch
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.loop import run_float
from deltaservo.sim.params import RobotParams


def _variants(n: int) -> list[RobotParams]:
    return [
        RobotParams().with_overrides({"masses": {"payload_kg": float(x)}}) for x in np.linspace(0, 0.5, n)
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", default="1,64,512", help="batch sizes, comma-separated")
    ap.add_argument("--controller", default="pid-tuned")
    ap.add_argument("--seconds", type=float, default=0.2, help="simulated seconds per variant")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=args.seconds)
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores); controller {args.controller}")
    run_float(exp, args.controller, RobotParams())  # warm-up
    single_s = min(_timed(lambda: run_float(exp, args.controller, RobotParams())) for _ in range(args.repeat))
    single_rate = args.seconds / single_s * 60
    print(
        f"single float run: {single_s:.3f} s wall for {args.seconds:g} s -> {single_rate:.0f} variant-s/min"
    )
    for b in (int(x) for x in args.batch.split(",")):
        ps = _variants(b)
        wall = min(_timed(lambda ps=ps: run_batch(exp, args.controller, ps)) for _ in range(args.repeat))
        rate = b * args.seconds / wall * 60
        print(
            f"batch of {b:5d}: {wall:7.2f} s wall -> {rate:7.0f} variant-s/min "
            f"({rate / single_rate:.1f}x single runs)"
        )


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
