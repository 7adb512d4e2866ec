"""Speed of the bit-true three-axis controller step (MDDS and PID), and its DSP cycle cost.

What is timed: the generated three-joint step ``axes_step(laws)(states, meass, refs)``
(:func:`deltaservo.dsp.qmdds.axes_step` / :func:`deltaservo.dsp.qpid.axes_step`), and for
comparison three calls of the one-joint ``law_j.step(state_j, meas_j, ref_j)``,
on inputs recorded beforehand from the float closed loop of the paper's step experiment (backdiff
measurements of its counts and the host-quantised reference), so the loop body is the law alone
(the estimator is not timed).
Also timed: the instrumented variant (compiled sites with probes). Every run's commands are
checked equal to the first run's; the instrumented commands equal the fast ones.

Measurement: ``time.perf_counter`` around the N = 1000-sample experiment replayed ``--repeat``
times (default 20 000 steps per run), ``--runs`` runs (default 7), variants interleaved
round-robin; steps/s = steps / median wall-clock run time (best run also printed), and
steps per CPU-second (``time.process_time``, median), which other processes' load disturbs less.
Law cycles per 3-axis step from the laws' ``step_cycles`` on the C28x and Cortex-M4 models
(the estimator's are not included).

Run: ``.venv/bin/python bench/bench_qcontrol.py [--runs 7] [--repeat 20]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from deltaservo.dsp import qmdds, qpid
from deltaservo.dsp.fixed import SQ
from deltaservo.dsp.target import C28X_150MHZ, CORTEX_M4_168MHZ

CMD = SQ(1, 15)
FS_V = 10.0


def record(name: str):
    """(per-joint laws, initial states, per-sample (measurements, refs)) of the step experiment.

    The measurements are backdiff's (:class:`deltaservo.dsp.measure.QBackDiff`) of the float
    run's counts: the laws alone are timed."""
    from deltaservo.dsp.measure import QBackDiff
    from deltaservo.sim import controllers, loop
    from deltaservo.sim.experiments import EXPERIMENTS, reference_track
    from deltaservo.sim.params import RobotParams

    p = RobotParams()
    exp = EXPERIMENTS["step"]
    ref = reference_track(exp, p)
    run = loop.run_float(exp, name, p)
    laws = controllers.build(name, exp, p, ref.theta0_rad)
    mod = qmdds if name.startswith("mdds") else qpid
    co = [mod.coefficients(law.params, p.counts_per_rad, CMD, FS_V) for law in laws]
    est = QBackDiff()
    est_states = [est.initial_state(int(c)) for c in run.counts[0]]
    samples = []
    for k in range(run.counts.shape[0]):
        meass = []
        for j in range(3):
            est_states[j], m = est.step(est_states[j], int(run.counts[k, j]))
            meass.append(m)
        refs = tuple(
            co[j].reference(ref.theta_rad[k, j], ref.omega_rad_s[k, j], ref.alpha_rad_s2[k, j])
            for j in range(3)
        )
        samples.append((tuple(meass), refs))
    states = [c.initial_state() for c in co]
    return mod, co, states, samples


def timed_fast(mod, co, states, samples, repeat):
    c0, c1, c2 = co
    s0_, s1_, s2_ = c0.step, c1.step, c2.step
    out = []
    t0 = time.perf_counter()
    for _ in range(repeat):
        s0, s1, s2 = states
        for (n0, n1, n2), (r0, r1, r2) in samples:
            s0, u0 = s0_(s0, n0, r0)
            s1, u1 = s1_(s1, n1, r1)
            s2, u2 = s2_(s2, n2, r2)
        out.append((u0, u1, u2))
    return time.perf_counter() - t0, out


def timed_axes(mod, co, states, samples, repeat):
    f = mod.axes_step(co)
    out = []
    t0 = time.perf_counter()
    for _ in range(repeat):
        s = tuple(states)
        for meass, refs in samples:
            s, u = f(s, meass, refs)
        out.append(u)
    return time.perf_counter() - t0, out


def timed_instrumented(mod, co, states, samples, repeat):
    f = [c.instrumented().step for c in co]
    out = []
    t0 = time.perf_counter()
    for _ in range(repeat):
        s = list(states)
        for meass, refs in samples:
            u = [0, 0, 0]
            for j in range(3):
                s[j], u[j] = f[j](s[j], meass[j], refs[j])
        out.append(tuple(u))
    return time.perf_counter() - t0, out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--repeat", type=int, default=20, help="replays of the 1000-sample record per run")
    args = ap.parse_args(argv)
    cases = {name: record(name) for name in ("mdds", "pid-tuned")}
    steps = args.repeat * len(next(iter(cases.values()))[3])
    times: dict[str, list[float]] = {}
    ref_out: dict[str, list] = {}
    cpu: dict[str, list[float]] = {}
    for _ in range(args.runs):
        for name, (mod, co, st, smp) in cases.items():
            for kind, fn in (
                ("axes_step", timed_axes),
                ("3 x step", timed_fast),
                ("instrumented", timed_instrumented),
            ):
                c0 = time.process_time()
                dt, out = fn(mod, co, st, smp, args.repeat)
                key = f"{name} {kind}"
                times.setdefault(key, []).append(dt)
                cpu.setdefault(key, []).append(time.process_time() - c0)
                base = ref_out.setdefault(name, out)
                assert out == base, f"{key}: commands differ between runs or variants"
    load = os.getloadavg()[0]
    print(
        f"3-axis step, {steps} steps per run, {args.runs} runs interleaved, "
        f"time.perf_counter; load average {load:.2f} on {os.cpu_count()} CPUs"
    )
    print(f"{'variant':<26} {'median steps/s':>15} {'best steps/s':>13} {'per CPU-second':>15}")
    for key, ts in times.items():
        print(
            f"{key:<26} {steps / statistics.median(ts):>15,.0f} {steps / min(ts):>13,.0f} "
            f"{steps / statistics.median(cpu[key]):>15,.0f}"
        )
    print()
    print(f"{'law cycles per 3-axis step':<26} {'C28x 150 MHz':>15} {'Cortex-M4 168 MHz':>18}")
    for name, (_, co, _, _) in cases.items():
        row = []
        for t in (C28X_150MHZ, CORTEX_M4_168MHZ):
            c = 3 * co[0].step_cycles(t)
            row.append(f"{c} = {t.seconds(c) * 1e6:.2f} us")
        print(f"{name:<26} {row[0]:>15} {row[1]:>18}")


if __name__ == "__main__":
    main()
