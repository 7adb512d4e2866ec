"""The plain (uninstrumented) bit-true steps of ``mt`` and ``mtdiff`` as generated source.

:class:`~.mt.QMT` and :class:`~.mtdiff.QMTDiff` run this source when no instrument or cycle
counter is attached, and :mod:`deltaservo.dsp.cgen` translates the same text to the firmware's
C (:mod:`deltaservo.firmware_model.firmware_c`): one description of the arithmetic. The build's
constants (Ts, the minimum edge spacing, the direction bit, the clamps) are written in as
literals, so the source is built from ints only and uses the translator's grammar (no calls,
``//`` only on a non-negative numerator and a positive divisor, which the ranges prove). One
statement is there for the translator alone: after the M/T division, ``q`` is clamped to
``2**30 // min_edge``, a bound the branch above already implies (``|ΔX|·min_edge < ΔT``) but
interval arithmetic cannot see; never taken, so the words are unchanged (one compare more in
the C than in :meth:`~.mt.QMT.step_ops`' census).

The rules are :mod:`.mt`'s module docstring; the instrumented steps (``QMT.step`` with an
instrument or counter) compute the same words, which ``tests/test_mt.py`` checks.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from deltaservo.dsp import formats as F

__all__ = ["step_source", "compile_plain_step"]

_AGE_SAT = (1 << 32) - 1
_ONE = 1 << F.MT_RATE.frac_bits
_VSHIFT = F.MT_RATE.frac_bits - F.MT_VELOCITY.frac_bits
_OSHIFT = F.MT_RATE.frac_bits - F.MT_POSITION.frac_bits
_OFRAC = F.MT_POSITION.frac_bits
_OMAX = (1 << _OFRAC) - 1
_HALF = 1 << (_OFRAC - 1)


def _wrap(x: str, bits: int) -> str:
    """Python source of ``x`` wrapped to a signed ``bits``-bit word (the translator's mask rule)."""
    return f"(({x} + {1 << (bits - 1)}) & {(1 << bits) - 1}) - {1 << (bits - 1)}"


def step_source(
    sample_period_cycles: int,
    min_edge_cycles: int,
    direction_lsb: int,
    velocity: bool,
    diff_limit_raw: int | None = None,
) -> str:
    """The step's source. ``diff_limit_raw`` None: ``mt`` (state: count, age, up, rate, seen;
    velocity = rate·Ts when ``velocity``); an int: ``mtdiff`` (state + the previous position;
    velocity = the wrapped position difference clamped to ±diff_limit_raw when ``velocity``)."""
    ts, dmin, lsb = sample_period_cycles, min_edge_cycles, direction_lsb
    vmin, vmax = F.MT_VELOCITY.min_raw, F.MT_VELOCITY.max_raw
    diff = diff_limit_raw is not None
    state = "n_prev, a_prev, up_prev, r, seen" + (", p_prev" if diff else "")
    lines = [
        "def mt_step(state, counts, age, status, _S=None, _M=None):",
        f"    {state} = state",
        f"    n = {_wrap('counts', 32)}",
        f"    a = age & {_AGE_SAT}",
        f"    up = (status >> {lsb}) & 1",
        f"    dn = {_wrap('n - n_prev', 32)}",
        f"    if a < {ts}:",
        "        if seen or dn:",
        "            if seen:",
        f"                dx = {_wrap('dn + up_prev - up', 32)}",
        "            else:",
        "                dx = dn",
        f"            dt = {ts} - a + a_prev",
        f"            if dt > {F.MT_INTERVAL.max_raw}:",
        f"                dt = {F.MT_INTERVAL.max_raw}",
        "            mag = -dx if dx < 0 else dx",
        f"            if mag * {dmin} >= dt:",
        f"                q = {_ONE // dmin}",
        "            else:",
        f"                q = (mag << {F.MT_RATE.frac_bits}) // dt",
        f"                if q > {_ONE // dmin}:",  # never taken (mag·dmin < dt): bounds q for cgen
        f"                    q = {_ONE // dmin}",
        "            r = -q if dx < 0 else q",
        "        else:",
        "            r = 0",
        f"    elif a == {_AGE_SAT}:",
        "        r = 0",
        "    else:",
        "        mag = -r if r < 0 else r",
        f"        if mag * a > {_ONE}:",
        f"            q = {_ONE} // a",
        "            r = -q if r < 0 else q",
        "    if dn and not seen:",
        "        seen = 1",
        "    if seen:",
        f"        off = ((1 - up) << {_OFRAC}) + ((r * a) >> {_OSHIFT})",
        f"        off = 0 if off < 0 else ({_OMAX} if off > {_OMAX} else off)",
        "    else:",
        f"        off = {_HALF}",
        f"    pos = (n << {_OFRAC}) + off",
    ]
    if velocity and not diff:
        lines += [
            f"    v = (r * {ts}) >> {_VSHIFT}",
            f"    if v > {vmax}:",
            f"        v = {vmax}",
            f"    elif v < {vmin}:",
            f"        v = {vmin}",
        ]
    elif velocity:
        lim = diff_limit_raw
        lines += [
            f"    dw = {_wrap('pos - p_prev', F.MT_POSITION.word_bits)}",
            f"    v = {lim} if dw > {lim} else (-{lim} if dw < -{lim} else dw)",
        ]
    else:
        lines.append("    v = 0")
    lines.append("    return _S(n, a, up, r, seen" + (", pos" if diff else "") + "), _M(pos, v)")
    return "\n".join(lines) + "\n"


def compile_plain_step(src: str, state_cls: type, meas_cls: type) -> Callable[..., Any]:
    """The step of ``src`` (from :func:`step_source`) as a function; ``fn.source`` keeps the text
    for the C generator."""
    env: dict[str, object] = {"__builtins__": {}}
    exec(compile(src, "<mt step>", "exec"), env)  # noqa: S102 (source built from ints only)
    fn = env["mt_step"]
    fn.__defaults__ = (state_cls, meas_cls)  # type: ignore[attr-defined]
    fn.source = src  # type: ignore[attr-defined]
    return fn  # type: ignore[return-value]
