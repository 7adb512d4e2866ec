"""The plain (uninstrumented) bit-true steps of ``mt`` (:func:`step_source`) and ``mtdiff``
(:func:`diff_source`, with its line calibration) as generated source.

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

__all__ = [
    "step_source",
    "diff_source",
    "compile_plain_step",
    "CAL_SHIFT",
    "CAL_BOUND",
    "CAL_GATE",
    "CAL_REL_SHIFT",
]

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


def step_source(sample_period_cycles: int, min_edge_cycles: int, direction_lsb: int, velocity: bool) -> str:
    """The ``mt`` step's source (state: count, age, up, rate, seen; velocity = rate·Ts when
    ``velocity``, else 0). ``mtdiff``'s is :func:`diff_source`."""
    ts, dmin, lsb = sample_period_cycles, min_edge_cycles, direction_lsb
    vmin, vmax = F.MT_VELOCITY.min_raw, F.MT_VELOCITY.max_raw
    state = "n_prev, a_prev, up_prev, r, seen"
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
    if velocity:
        lines += [
            f"    v = (r * {ts}) >> {_VSHIFT}",
            f"    if v > {vmax}:",
            f"        v = {vmax}",
            f"    elif v < {vmin}:",
            f"        v = {vmin}",
        ]
    else:
        lines.append("    v = 0")
    lines.append("    return _S(n, a, up, r, seen), _M(pos, v)")
    return "\n".join(lines) + "\n"


#: mtdiff's line calibration: the learning step 2**-CAL_SHIFT of a residual, the bound of each
#: learned offset (MT_LINE_OFFSET raw, 3/8 count), the largest residual learned from (1/4 count)
CAL_SHIFT = 3
#: ... and learned only from a residual under |ΔX|/2**CAL_REL_SHIFT (the motion's own kicks at a crawl
#: are larger than the line errors they would teach)
CAL_REL_SHIFT = 3
CAL_BOUND = 3 << (_OFRAC - 3)
CAL_GATE = 1 << (_OFRAC - 2)


def _pick(c: str) -> str:
    """The line offset of class ``c`` (0..3) as an expression of the four state words."""
    return f"o0 if {c} == 0 else (o1 if {c} == 1 else (o2 if {c} == 2 else o3))"


def _nudge(c: str, sign: str) -> list[str]:
    """Lines moving the offset of class ``c`` by ``sign``·de, clamped to ±CAL_BOUND."""
    b = CAL_BOUND
    out = []
    for i in range(4):
        kw = "if" if i == 0 else ("elif" if i < 3 else "else")
        out.append(f"        {kw} {c} == {i}:" if i < 3 else "        else:")
        out.append(f"            o{i} = o{i} {sign} de")
        out.append(f"            o{i} = {b} if o{i} > {b} else (-{b} if o{i} < -{b} else o{i})")
    return out


def diff_source(
    sample_period_cycles: int, min_edge_cycles: int, direction_lsb: int, velocity: bool, limit_raw: int
) -> str:
    """The ``mtdiff`` step (state: count, age, up, rate, seen, previous position, four line
    offsets): mt's rules with each last edge's line moved by its class's learned offset, and the
    velocity the wrapped position difference clamped to ±limit_raw (0 when not ``velocity``).
    The rules are :mod:`.mtdiff`'s module docstring."""
    ts, dmin, lsb = sample_period_cycles, min_edge_cycles, direction_lsb
    one, rf, sh = _ONE, F.MT_RATE.frac_bits, _OSHIFT
    lines = [
        "def mt_step(state, counts, age, status, _S=None, _M=None):",
        "    n_prev, a_prev, up_prev, r, seen, p_prev, o0, o1, o2, o3 = state",
        f"    n = {_wrap('counts', 32)}",
        f"    a = age & {_AGE_SAT}",
        f"    up = (status >> {lsb}) & 1",
        f"    dn = {_wrap('n - n_prev', 32)}",
        "    c = (n + 1 - up) & 3",
        f"    ok = {_pick('c')}",
        f"    if a < {ts}:",
        "        if seen or dn:",
        "            dx = dn",
        "            cp = c",
        "            if seen:",
        f"                dx = {_wrap('dn + up_prev - up', 32)}",
        "                cp = (n_prev + 1 - up_prev) & 3",
        f"            d16 = (dx << {_OFRAC}) + ok - ({_pick('cp')})",
        f"            dt = {ts} - a + a_prev",
        f"            if dt > {F.MT_INTERVAL.max_raw}:",
        f"                dt = {F.MT_INTERVAL.max_raw}",
        "            mag = -d16 if d16 < 0 else d16",
        f"            if mag * {dmin} >= (dt << {_OFRAC}):",
        f"                q = {one // dmin}",
        "            else:",
        f"                q = (mag << {rf - _OFRAC}) // dt",
        f"                if q > {one // dmin}:",  # never taken: bounds q for cgen
        f"                    q = {one // dmin}",
        "            rn = -q if d16 < 0 else q",
        f"            if c != cp and a_prev < {ts} and up == up_prev:",
        f"                e = d16 - ((r * dt) >> {sh})",
        "                me = -e if e < 0 else e",
        "                mx = -dx if dx < 0 else dx",
        f"                if me < {CAL_GATE} and (me << {CAL_REL_SHIFT}) < (mx << {_OFRAC}):",
        f"                    de = e >> {CAL_SHIFT}",
    ]
    lines += ["            " + x for x in _nudge("c", "-") + _nudge("cp", "+")]
    lines += [
        "            r = rn",
        "        else:",
        "            r = 0",
        f"    elif a == {_AGE_SAT}:",
        "        r = 0",
        "    else:",
        "        mag = -r if r < 0 else r",
        f"        if mag * a > {one}:",
        f"            q = {one} // a",
        "            r = -q if r < 0 else q",
        "    if dn and not seen:",
        "        seen = 1",
        f"    ok = {_pick('c')}",
        "    if seen:",
        "        c2 = (n + up) & 3",
        f"        lo = ok if up else ({_pick('c2')})",
        f"        hi = ({_pick('c2')}) if up else ok",
        f"        off = ((1 - up) << {_OFRAC}) + ok + ((r * a) >> {sh})",
        f"        off = lo if off < lo else ({_OMAX} + hi if off > {_OMAX} + hi else off)",
        "    else:",
        f"        off = {_HALF}",
        # a line offset may cross the wrap
        f"    pos = {_wrap(f'(n << {_OFRAC}) + off', F.MT_POSITION.word_bits)}",
    ]
    if velocity:
        lim = limit_raw
        lines += [
            f"    dw = {_wrap('pos - p_prev', F.MT_POSITION.word_bits)}",
            f"    v = {lim} if dw > {lim} else (-{lim} if dw < -{lim} else dw)",
        ]
    else:
        lines.append("    v = 0")
    lines.append("    return _S(n, a, up, r, seen, pos, o0, o1, o2, o3), _M(pos, v)")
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
