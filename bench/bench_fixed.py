"""Speed of a 3-axis PID-like step on raw ints with deltaservo.dsp.fixed.

Per axis and step: e = sat(ref - meas); p = kp*e; integ = sat(integ + ki*e); d = kd*(e - e_prev);
u = sat(p + integ + d) cast to the SQ1.15 command; 3 multiplies, 5 adds/subs, 1 cast. Formats:
signals and gains in SQ8.24 (IQmath _iq24), the command in SQ1.15; floor rounding (C28x native),
saturating adds.

A fused form (``fused``, per axis 3 compiled sites: e, integ = sat(integ + ki*e) and
u = sat(kp*e + kd*e - kd*e_prev + integ) with one exact accumulation, CMSIS arm_pid style) has other
rounding points, so it is checked against its own hand-written ``inline_fused``.

Variants, all checked bit for bit against their inline reference on the same seeded inputs:
    inline    hand-written Python int expressions (the ceiling)
    generic   fx.mul / fx.add / fx.sub / fx.cast with formats at each call
    compiled  fx.mul_op / add_op / sub_op / cast_op sites, no probe
    probed    the same sites, each with a Probe (min/max, saturation counts)
    counted   probes + a CycleCounter on the C28x target
    fused / fused_probed   fx.mac_op sites, without / with probes

Measurement: time.perf_counter around N steps (N = --steps), repeated --runs times, median taken;
steps/s = N / median. Run: ``.venv/bin/python bench/bench_fixed.py [--steps 20000] [--runs 7]``.
"""

from __future__ import annotations

import argparse
import random
import statistics
import time
from collections.abc import Callable

from deltaservo.dsp import fixed as fx
from deltaservo.dsp.target import C28X_150MHZ, CycleCounter

__all__ = ["main", "make_inputs", "VARIANTS", "REFERENCE"]

F = fx.SQ(8, 24)
CMD = fx.SQ(1, 15)
KP, KI, KD = (F.quantize(g, fx.HALF_UP) for g in (2.5, 0.01, 0.8))
N_AXES = 3

Step = Callable[[list[int], list[int]], list[int]]


def make_inputs(n: int, seed: int = 1) -> list[tuple[list[int], list[int]]]:
    rng = random.Random(seed)
    return [
        (
            [F.quantize(rng.uniform(-0.5, 0.5)) for _ in range(N_AXES)],
            [F.quantize(rng.uniform(-0.5, 0.5)) for _ in range(N_AXES)],
        )
        for _ in range(n)
    ]


def inline() -> Step:
    lo, hi = F.min_raw, F.max_raw
    integ = [0] * N_AXES
    eprev = [0] * N_AXES

    def step(ref: list[int], meas: list[int]) -> list[int]:
        out = []
        for k in range(N_AXES):
            e = ref[k] - meas[k]
            e = hi if e > hi else (lo if e < lo else e)
            p = (KP * e) >> 24
            p = ((p + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)
            i = integ[k] + (((((KI * e) >> 24) + (1 << 31)) & 0xFFFFFFFF) - (1 << 31))
            i = integ[k] = hi if i > hi else (lo if i < lo else i)
            d = e - eprev[k]
            d = hi if d > hi else (lo if d < lo else d)
            d = ((((KD * d) >> 24) + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)
            eprev[k] = e
            u = p + i
            u = hi if u > hi else (lo if u < lo else u)
            u = u + d
            u = hi if u > hi else (lo if u < lo else u)
            u >>= 9
            out.append(32767 if u > 32767 else (-32768 if u < -32768 else u))
        return out

    return step


def generic() -> Step:
    mul, add, sub, cast, SAT = fx.mul, fx.add, fx.sub, fx.cast, fx.SATURATE
    FLOOR = fx.FLOOR
    integ = [0] * N_AXES
    eprev = [0] * N_AXES

    def step(ref: list[int], meas: list[int]) -> list[int]:
        out = []
        for k in range(N_AXES):
            e = sub(ref[k], F, meas[k], F, F, FLOOR, SAT)
            p = mul(KP, F, e, F, F)
            i = integ[k] = add(integ[k], F, mul(KI, F, e, F, F), F, F, FLOOR, SAT)
            d = mul(KD, F, sub(e, F, eprev[k], F, F, FLOOR, SAT), F, F)
            eprev[k] = e
            u = add(add(p, F, i, F, F, FLOOR, SAT), F, d, F, F, FLOOR, SAT)
            out.append(cast(u, F, CMD, FLOOR, SAT))
        return out

    return step


def compiled(
    probes: bool = False, counter: CycleCounter | None = None, inst: fx.Instrument | None = None
) -> Step:
    inst = inst if inst is not None else fx.Instrument()
    axes = []
    for k in range(N_AXES):

        def pr(name: str, k: int = k) -> fx.Probe | None:
            return inst.probe(f"axis{k}.{name}") if probes else None

        SAT = fx.SATURATE
        axes.append(
            (
                fx.sub_op(F, F, F, overflow=SAT, probe=pr("e"), counter=counter),
                fx.mul_op(F, F, F, probe=pr("p"), counter=counter),
                fx.mul_op(F, F, F, probe=pr("ki_e"), counter=counter),
                fx.add_op(F, F, F, overflow=SAT, probe=pr("integ"), counter=counter),
                fx.sub_op(F, F, F, overflow=SAT, probe=pr("de"), counter=counter),
                fx.mul_op(F, F, F, probe=pr("d"), counter=counter),
                fx.add_op(F, F, F, overflow=SAT, probe=pr("p_i"), counter=counter),
                fx.add_op(F, F, F, overflow=SAT, probe=pr("u"), counter=counter),
                fx.cast_op(F, CMD, overflow=SAT, probe=pr("cmd"), counter=counter),
            )
        )
    integ = [0] * N_AXES
    eprev = [0] * N_AXES

    def step(ref: list[int], meas: list[int]) -> list[int]:
        out = []
        for k in range(N_AXES):
            sub_e, mul_p, mul_i, add_i, sub_d, mul_d, add_pi, add_u, to_cmd = axes[k]
            e = sub_e(ref[k], meas[k])
            i = integ[k] = add_i(integ[k], mul_i(KI, e))
            d = mul_d(KD, sub_d(e, eprev[k]))
            eprev[k] = e
            out.append(to_cmd(add_u(add_pi(mul_p(KP, e), i), d)))
        return out

    return step


def inline_fused() -> Step:
    lo, hi = F.min_raw, F.max_raw
    integ = [0] * N_AXES
    eprev = [0] * N_AXES

    def step(ref: list[int], meas: list[int]) -> list[int]:
        out = []
        for k in range(N_AXES):
            e = ref[k] - meas[k]
            e = hi if e > hi else (lo if e < lo else e)
            i = (KI * e + (integ[k] << 24)) >> 24
            i = integ[k] = hi if i > hi else (lo if i < lo else i)
            u = (KP * e + KD * e - KD * eprev[k] + (i << 24)) >> 33
            eprev[k] = e
            out.append(32767 if u > 32767 else (-32768 if u < -32768 else u))
        return out

    return step


def fused(probes: bool = False, inst: fx.Instrument | None = None) -> Step:
    inst = inst if inst is not None else fx.Instrument()
    SAT = fx.SATURATE
    axes = []
    for k in range(N_AXES):

        def pr(name: str, k: int = k) -> fx.Probe | None:
            return inst.probe(f"axis{k}.{name}") if probes else None

        axes.append(
            (
                fx.sub_op(F, F, F, overflow=SAT, probe=pr("e")),
                fx.mac_op([(F, F)], F, overflow=SAT, addends=[F], probe=pr("integ")),
                fx.mac_op([(F, F)] * 3, CMD, overflow=SAT, addends=[F], probe=pr("cmd")),
            )
        )
    integ = [0] * N_AXES
    eprev = [0] * N_AXES
    nkd = -KD

    def step(ref: list[int], meas: list[int]) -> list[int]:
        out = []
        for k in range(N_AXES):
            sub_e, mac_i, mac_u = axes[k]
            e = sub_e(ref[k], meas[k])
            i = integ[k] = mac_i(KI, e, integ[k])
            out.append(mac_u(KP, e, KD, e, nkd, eprev[k], i))
            eprev[k] = e
        return out

    return step


VARIANTS: dict[str, Callable[[], Step]] = {
    "inline": inline,
    "generic": generic,
    "compiled": compiled,
    "probed": lambda: compiled(probes=True),
    "counted": lambda: compiled(probes=True, counter=CycleCounter(C28X_150MHZ)),
    "inline_fused": inline_fused,
    "fused": fused,
    "fused_probed": lambda: fused(probes=True),
}
#: the inline function each variant must reproduce bit for bit
REFERENCE = {"fused": "inline_fused", "fused_probed": "inline_fused", "inline_fused": "inline_fused"}


def run(make: Callable[[], Step], inputs: list[tuple[list[int], list[int]]]) -> tuple[float, list]:
    step = make()
    outs = []
    append = outs.append
    t0 = time.perf_counter()
    for ref, meas in inputs:
        append(step(ref, meas))
    return time.perf_counter() - t0, outs


def main(argv: list[str] | None = None) -> dict[str, float]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    inputs = make_inputs(args.steps, args.seed)
    references = {"inline": run(inline, inputs)[1], "inline_fused": run(inline_fused, inputs)[1]}
    times: dict[str, list[float]] = {name: [] for name in VARIANTS}
    print(
        f"3-axis PID step, {args.steps} steps x {args.runs} runs (variants interleaved), "
        f"median, seed {args.seed}"
    )
    for _ in range(args.runs):  # round-robin so load drift on a shared machine hits all alike
        for name, make in VARIANTS.items():
            dt, outs = run(make, inputs)
            ref_name = REFERENCE.get(name, "inline")
            if outs != references[ref_name]:
                raise SystemExit(f"{name}: outputs differ from {ref_name}")
            times[name].append(dt)
    rates = {name: args.steps / statistics.median(ts) for name, ts in times.items()}
    best = {name: args.steps / min(ts) for name, ts in times.items()}
    print(f"  {'variant':<13} {'median':>10} {'best':>10}  steps/s   vs its inline (median)")
    for name, r in rates.items():
        base = rates[REFERENCE.get(name, "inline")]
        print(f"  {name:<13} {r:>10.0f} {best[name]:>10.0f}            {r / base:5.2f}")
    c = CycleCounter(C28X_150MHZ)
    step = compiled(probes=True, counter=c)
    for ref, meas in inputs[:100]:
        step(ref, meas)
    print(
        f"  C28x cost of one step (cycle model): {c.cycles // 100} cycles = "
        f"{C28X_150MHZ.seconds(c.cycles // 100) * 1e6:.2f} us at 150 MHz"
    )
    return rates


if __name__ == "__main__":
    main()
