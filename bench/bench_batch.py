"""Throughput of the batch float backend against single float runs, on Experiment 2.

Method: B payload variants (0 .. 0.5 kg) of the default robot, one controller designed on the
nominal robot (as ``deltaservo study`` does); ``--seconds`` of Experiment 2 (default 1 s, the
whole experiment; shorter runs weigh the set-up more); each configuration run ``--repeat``
times, the MINIMUM kept (the machine is shared: the minimum is the least disturbed run), imports
and one warm-up excluded. Both the wall time and this process's CPU time are measured: the CPU
time is less sensitive to other jobs (it still grows somewhat under load, which shares caches).
Reports variant-seconds of Experiment 2 per minute in one process (issue 13's goal: 5000 per
minute on this 2-core machine, i.e. 2500 per process with 2 processes), the CPU seconds per
variant-second, the batch's speed-up over single runs, and the load average before each
configuration (state it with the figure).

    .venv/bin/python bench/bench_batch.py [--batch 64,512,1024] [--controller pid-tuned] [--repeat 3]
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
    ap.add_argument("--batch", default="64,512,1024", help="batch sizes, comma-separated")
    ap.add_argument("--controller", default="pid-tuned")
    ap.add_argument("--seconds", type=float, default=1.0, help="simulated seconds per variant")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=args.seconds)
    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores); controller {args.controller}")
    run_float(exp, args.controller, RobotParams())  # warm-up
    times = [_timed(lambda: run_float(exp, args.controller, RobotParams())) for _ in range(args.repeat)]
    single_wall, single_cpu = min(t[0] for t in times), min(t[1] for t in times)
    _report("single float run", 1, args.seconds, single_wall, single_cpu, None)
    for b in (int(x) for x in args.batch.split(",")):
        ps = _variants(b)
        nominal = [RobotParams()] * b
        times = [
            _timed(lambda ps=ps, d=nominal: run_batch(exp, args.controller, ps, d))
            for _ in range(args.repeat)
        ]
        wall, cpu = min(t[0] for t in times), min(t[1] for t in times)
        _report(f"batch of {b:5d}", b, args.seconds, wall, cpu, single_cpu / args.seconds)


def _report(what: str, b: int, seconds: float, wall: float, cpu: float, single_cpu_per_s) -> None:
    vs = b * seconds
    ratio = "" if single_cpu_per_s is None else f", {single_cpu_per_s / (cpu / vs):.1f}x single runs (CPU)"
    print(
        f"{what}: load {os.getloadavg()[0]:.1f}; wall {wall:.2f} s -> {vs / wall * 60:.0f} variant-s/min; "
        f"CPU {cpu:.2f} s -> {vs / cpu * 60:.0f} variant-s/min, {cpu / vs:.3f} CPU-s per variant-s{ratio}"
    )


def _timed(fn) -> tuple[float, float]:
    """(wall s, process CPU s) of one call."""
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


if __name__ == "__main__":
    main()
