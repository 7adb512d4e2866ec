"""SIL against model backend speed: CPU seconds of one ``experiment`` run on ``--backend sil``
(the generated C, compiled for the host and loaded with ctypes) and on ``--backend model`` (the
Python laws), same experiment, controller and window.

Method: the machine is shared, so CPU time of this process (``time.process_time``) rather than
wall time; runs alternate model / sil (A/B) in one process; the figure is the minimum over
``--runs`` per backend (the least disturbed). The SIL library is compiled once before timing
(cached by its sources' hash), so compile time is not in the figure. Command words are checked
identical between backends on every run.

Second table: the steps alone, per interrupt (estimator + law of the three axes, the Python
steps of ``--backend model`` against the ctypes calls into the C of ``--backend sil``), on the
run's own host reference samples with the position words following the reference; CPU time,
A/B alternating, minimum of ``--runs``; commands checked identical.

    .venv/bin/python bench/bench_sil.py [--experiment trajectory] [--controller mdds,pid-tuned]
                                         [--duration-s 0.5] [--runs 3]
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import time

from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import build_loop, run_model
from deltaservo.sim.params import RobotParams
from deltaservo.sim.sil import install, run_sil


def _steps(axes, samples, counts0):
    """Run estimator + law of every axis over ``samples``; the commands (axis states kept
    locally, the axes untouched)."""
    est = [a.estimator_state for a in axes]
    law = [a.state for a in axes]
    out = []
    for k, refs in enumerate(samples):
        for i, ax in enumerate(axes):
            word = counts0[i] + (refs[i][0] >> 24) + (k % 3)  # follows the reference, some noise
            est[i], meas = ax.estimator.step(est[i], word)
            law[i], cmd = ax.law.step(law[i], meas, refs[i])
            out.append(cmd)
    return out


def step_share(exp, ctrl, params, runs):
    model, sil = build_loop(exp, ctrl, params), build_loop(exp, ctrl, params)
    fw = install(sil)
    home = (ctypes.c_int32 * len(sil.counts0))(*sil.counts0)
    samples = [tuple(r) for r in model.source.samples]
    best = {"model": float("inf"), "sil": float("inf")}
    for _ in range(runs):
        got = {}
        fw.lib.ds_init(fw.fw, home)  # the C keeps its states: back to rest, as _steps' Python ones
        for name, loop in (("model", model), ("sil", sil)):
            t = time.process_time()
            got[name] = _steps(loop.axes, samples, list(loop.counts0))
            best[name] = min(best[name], time.process_time() - t)
        if got["model"] != got["sil"]:
            raise SystemExit(f"{ctrl}: sil step commands differ from the model's")
    n = len(samples)
    return 1e6 * best["model"] / n, 1e6 * best["sil"] / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiment", default="trajectory")
    ap.add_argument("--controller", default="mdds,pid-tuned")
    ap.add_argument("--duration-s", type=float, default=0.5)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    exp = dataclasses.replace(EXPERIMENTS[args.experiment], duration_s=args.duration_s)
    params = RobotParams()
    print("| controller | model CPU s (min) | sil CPU s (min) | sil / model speed | runs |")
    print("|---|---:|---:|---:|---:|")
    for ctrl in args.controller.split(","):
        run_sil(exp, ctrl, params)  # compile (cached) outside the timing
        best = {"model": float("inf"), "sil": float("inf")}
        for _ in range(args.runs):
            words = {}
            for name, fn in (("model", run_model), ("sil", run_sil)):
                t = time.process_time()
                run = fn(exp, ctrl, params)
                best[name] = min(best[name], time.process_time() - t)
                words[name] = run.meta.isr_commands
            if words["model"] != words["sil"]:
                raise SystemExit(f"{ctrl}: sil command words differ from the model backend's")
        m, s = best["model"], best["sil"]
        print(f"| {ctrl} | {m:.2f} | {s:.2f} | {m / s:.2f} | {args.runs} |")
    print()
    print("| controller | model steps, µs CPU / interrupt (min) | sil steps | sil / model speed |")
    print("|---|---:|---:|---:|")
    for ctrl in args.controller.split(","):
        m, s = step_share(exp, ctrl, params, args.runs)
        print(f"| {ctrl} | {m:.1f} | {s:.1f} | {m / s:.2f} |")


if __name__ == "__main__":
    main()
