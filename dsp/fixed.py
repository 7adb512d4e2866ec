"""Q-format fixed point on plain Python ints: formats, exact arithmetic with one explicit cast,
IQmath-named helpers, per-site range instrumentation and coefficient quantization. The format
type and the narrowing step live in :mod:`deltaservo.dsp.qformat`, the instrumentation in
:mod:`deltaservo.dsp.instrument`; both are re-exported here, the one import the rest of the
project uses.

Naming convention (the project's, the same as ``hdl/formats.py`` and apytypes' ``int_bits``)
    ``SQ(i, f)``: signed two's complement, ``i`` integer bits **including the sign bit**, ``f``
    fraction bits, word ``i + f`` bits, range ``-2**(i-1) .. 2**(i-1) - 2**-f``.
    ``UQ(i, f)``: unsigned, word ``i + f`` bits, range ``0 .. 2**i - 2**-f``.
    So TI/ARM "Q15" (``q15_t``) is ``SQ1.15``, "Q31" is ``SQ1.31``, TI ``_iq24`` is ``SQ8.24``.
    ``i`` or ``f`` may be negative (``SQ-2.18`` for small coefficients), the word must be >= 1 bit.

Values are raw ints; the format is known at the operation site. Every narrowing is ONE explicit
cast of the exact result (products and sums are exact Python ints, never floats), with a named
rounding and overflow mode. The default everywhere is the C28x native behaviour (``_IQmpy``):
:data:`FLOOR` (arithmetic shift right) then :data:`WRAP` (keep the low word bits).

Two ways to compute (speeds in docs/fixed-point.md, measured by bench/bench_fixed.py):
    * generic functions :func:`mul`, :func:`add`, :func:`sub`, :func:`shift`, :func:`cast`
      (formats and modes passed at each call; the slowest way);
    * compiled operation sites :func:`mul_op`, :func:`add_op`, :func:`sub_op`, :func:`cast_op`,
      :func:`shift_op`, :func:`mac_op` (exact sum of products, one cast): formats, modes, an
      optional :class:`Probe` and an optional :class:`~deltaservo.dsp.target.CycleCounter` are
      fixed once and a specialised ``f(a, b) -> int`` (or ``f(a)``) is generated for the site;
      the uninstrumented one is a single expression. Its source is in ``f.source``.
"""

from __future__ import annotations

import math
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from deltaservo.common.numbers import is_int

if TYPE_CHECKING:  # pragma: no cover
    from deltaservo.dsp.target import CycleCounter

__all__ = [
    "FixedPointError",
    "Rounding",
    "Overflow",
    "FLOOR",
    "TOWARD_ZERO",
    "HALF_UP",
    "CONVERGENT",
    "WRAP",
    "SATURATE",
    "QFormat",
    "SQ",
    "UQ",
    "cast",
    "mul",
    "add",
    "sub",
    "shift",
    "saturate",
    "wrap",
    "to_float",
    "mul_op",
    "add_op",
    "sub_op",
    "cast_op",
    "shift_op",
    "mac_op",
    "iq_mpy",
    "iq_rmpy",
    "iq_rsmpy",
    "iq_sat",
    "Probe",
    "Instrument",
    "RangeRow",
    "range_rows",
    "range_report",
    "Coefficient",
    "quantize_coefficient",
]

from deltaservo.dsp.instrument import Instrument, Probe, RangeRow, range_report, range_rows
from deltaservo.dsp.qformat import (
    CONVERGENT,
    FLOOR,
    HALF_UP,
    SATURATE,
    SQ,
    TOWARD_ZERO,
    UQ,
    WRAP,
    FixedPointError,
    Overflow,
    QFormat,
    Rounding,
    _narrow,
    _round_shift,
)

_is_int = is_int


# --- generic raw-int operations -------------------------------------------------------------------


def cast(
    raw: int,
    from_fmt: QFormat,
    to_fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
) -> int:
    """``raw`` (in ``from_fmt``) re-expressed in ``to_fmt``: rounding first, then overflow."""
    return _narrow(raw, from_fmt.frac_bits - to_fmt.frac_bits, to_fmt, rounding, overflow, probe)


def mul(
    a: int,
    fa: QFormat,
    b: int,
    fb: QFormat,
    out_fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
) -> int:
    """Exact product ``a*b`` (fraction bits fa.frac_bits + fb.frac_bits), then ONE cast to out_fmt."""
    return _narrow(a * b, fa.frac_bits + fb.frac_bits - out_fmt.frac_bits, out_fmt, rounding, overflow, probe)


def _align(a: int, fa: QFormat, b: int, fb: QFormat) -> tuple[int, int, int]:
    d = fa.frac_bits - fb.frac_bits
    if d >= 0:
        return a, b << d, fa.frac_bits
    return a << -d, b, fb.frac_bits


def add(
    a: int,
    fa: QFormat,
    b: int,
    fb: QFormat,
    out_fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
) -> int:
    """Exact sum (aligned to the finer operand), then ONE cast to ``out_fmt``."""
    a, b, f = _align(a, fa, b, fb)
    return _narrow(a + b, f - out_fmt.frac_bits, out_fmt, rounding, overflow, probe)


def sub(
    a: int,
    fa: QFormat,
    b: int,
    fb: QFormat,
    out_fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
) -> int:
    """Exact difference ``a - b``, then ONE cast to ``out_fmt``."""
    a, b, f = _align(a, fa, b, fb)
    return _narrow(a - b, f - out_fmt.frac_bits, out_fmt, rounding, overflow, probe)


def shift(
    raw: int,
    n: int,
    fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
) -> int:
    """``raw * 2**n`` kept in ``fmt`` (n > 0: left, overflow applies; n < 0: right, rounding applies)."""
    return _narrow(raw, -n, fmt, rounding, overflow, probe)


def saturate(raw: int, fmt: QFormat) -> int:
    """``raw`` clamped to ``fmt.min_raw .. fmt.max_raw``."""
    hi = fmt.max_raw
    if raw > hi:
        return hi
    lo = fmt.min_raw
    return lo if raw < lo else raw


def wrap(raw: int, fmt: QFormat) -> int:
    """``raw`` reduced modulo ``2**fmt.word_bits`` into ``fmt``'s range (two's complement when signed)."""
    lo = fmt.min_raw
    return ((raw - lo) & ((1 << fmt.word_bits) - 1)) + lo


def to_float(raw: int, fmt: QFormat) -> float:
    """Real value of ``raw`` in ``fmt``."""
    return fmt.to_float(raw)


# --- compiled operation sites ---------------------------------------------------------------------


def _check_modes(rounding: object, overflow: object) -> None:
    if not isinstance(rounding, Rounding):
        raise FixedPointError(f"rounding must be a Rounding member, not {rounding!r}")
    if not isinstance(overflow, Overflow):
        raise FixedPointError(f"overflow must be an Overflow member, not {overflow!r}")


def _compile(
    args: str,
    expr: str,
    s: int,
    out: QFormat,
    rounding: Rounding,
    overflow: Overflow,
    probe: Probe | None,
    counter: CycleCounter | None,
    charge: Iterable[str],
    site: str,
) -> Callable[..., int]:
    """Generate ``def op(args): <exact expr>; <round shift s>; <probe>; <overflow>; return``."""
    _check_modes(rounding, overflow)
    body: list[str] = []
    if s > 0:
        if rounding is FLOOR:
            body.append(f"x = ({expr}) >> {s}")
        elif rounding is HALF_UP:
            body.append(f"x = ({expr} + {1 << (s - 1)}) >> {s}")
        elif rounding is TOWARD_ZERO:
            body.append(f"x = {expr}")
            body.append(f"x = x >> {s} if x >= 0 else -((-x) >> {s})")
        else:  # CONVERGENT
            body.append(f"x = {expr}")
            body.append(f"q = x >> {s}")
            body.append(f"r = x & {(1 << s) - 1}")
            body.append(f"if r > {1 << (s - 1)} or (r == {1 << (s - 1)} and q & 1): q += 1")
            body.append("x = q")
    elif s < 0:
        body.append(f"x = ({expr}) << {-s}")
    else:
        body.append(f"x = {expr}")
    if counter is not None:
        cycles = sum(counter.target.cost(k) for k in charge)
        body.append(f"C.cycles += {cycles}")
    lo, hi, w = out.min_raw, out.max_raw, out.word_bits
    if overflow is WRAP:
        on_hi = on_lo = f"((x + {-lo}) & {(1 << w) - 1}) - {-lo}" if out.signed else f"x & {(1 << w) - 1}"
    else:
        on_hi, on_lo = str(hi), str(lo)
    if probe is not None:
        # lo_in/hi_in: extremes seen within range, initialised inverted to the range ends (see
        # Probe.reset), so x > hi_in implies x > lo and x < lo_in implies x < hi: a sample costs
        # two compares in steady state, and only a new extreme is tested against the range.
        probe._bind(out)
        event = "wraps" if overflow is WRAP else "saturations"
        over = [
            f"    P.{event} += 1",
            "    if x > P.hi_over: P.hi_over = x",
            "    if x < P.lo_over: P.lo_over = x",
        ]
        body += [
            "if x > P.hi_in:",
            f"    if x > {hi}:",
            *("    " + o for o in over),
            f"        return {on_hi}",
            "    P.hi_in = x",
            "    if x < P.lo_in: P.lo_in = x",
            "    return x",
            "if x < P.lo_in:",
            f"    if x < {lo}:",
            *("    " + o for o in over),
            f"        return {on_lo}",
            "    P.lo_in = x",
            "return x",
        ]
    elif overflow is WRAP:
        body.append(f"return x if {lo} <= x <= {hi} else {on_hi}")
    else:
        body.append(f"return {hi} if x > {hi} else ({lo} if x < {lo} else x)")
    # P and C become closure cells of the generated function (fast to load, not globals).
    src = (
        f"def make(P, C):\n    def {site}({args}):\n"
        + "".join(f"        {line}\n" for line in body)
        + f"    return {site}\n"
    )
    env: dict[str, object] = {"__builtins__": {}}
    exec(compile(src, f"<fixed {site}>", "exec"), env)  # noqa: S102 (source built from ints only)
    make = typing.cast("Callable[[Probe | None, CycleCounter | None], Callable[..., int]]", env["make"])
    fn = make(probe, counter)
    fn.source = src  # type: ignore[attr-defined]
    return fn


def _mul_variant(rounding: Rounding, overflow: Overflow, s: int) -> str:
    rounds = s > 0 and rounding is not FLOOR
    if overflow is SATURATE:
        return "mul_round_sat" if rounds else "mul_sat"
    return "mul_round" if rounds else "mul"


def _extra_charges(s: int, rounding: Rounding, overflow: Overflow) -> list[str]:
    keys = []
    if s != 0:
        keys.append("round" if (s > 0 and rounding is not FLOOR) else "shift")
    if overflow is SATURATE:
        keys.append("sat")
    return keys


def mul_op(
    fa: QFormat,
    fb: QFormat,
    out_fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
    counter: CycleCounter | None = None,
    charge: Iterable[str] | None = None,
) -> Callable[[int, int], int]:
    """Compiled ``f(a, b)`` = :func:`mul` with these formats and modes.

    ``counter`` is charged per call with the target's cost of the variant: ``"mul"`` (floor,
    wrap), ``"mul_round"``, ``"mul_sat"`` or ``"mul_round_sat"``; ``charge`` names other cost keys.
    """
    _check_modes(rounding, overflow)
    s = fa.frac_bits + fb.frac_bits - out_fmt.frac_bits
    keys = list(charge) if charge is not None else [_mul_variant(rounding, overflow, s)]
    return _compile("a, b", "a * b", s, out_fmt, rounding, overflow, probe, counter, keys, "mul_site")


def _addsub_op(
    sign: str,
    fa: QFormat,
    fb: QFormat,
    out_fmt: QFormat,
    rounding: Rounding,
    overflow: Overflow,
    probe: Probe | None,
    counter: CycleCounter | None,
    charge: Iterable[str] | None,
    base: str,
) -> Callable[[int, int], int]:
    _check_modes(rounding, overflow)
    d = fa.frac_bits - fb.frac_bits
    a_expr = "a" if d >= 0 else f"(a << {-d})"
    b_expr = "b" if d <= 0 else f"(b << {d})"
    f = max(fa.frac_bits, fb.frac_bits)
    s = f - out_fmt.frac_bits
    keys = list(charge) if charge is not None else [base, *_extra_charges(s, rounding, overflow)]
    return _compile(
        "a, b",
        f"{a_expr} {sign} {b_expr}",
        s,
        out_fmt,
        rounding,
        overflow,
        probe,
        counter,
        keys,
        f"{base}_site",
    )


def add_op(
    fa: QFormat,
    fb: QFormat,
    out_fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
    counter: CycleCounter | None = None,
    charge: Iterable[str] | None = None,
) -> Callable[[int, int], int]:
    """Compiled ``f(a, b)`` = :func:`add`; charges ``"add"`` (+ ``"shift"``/``"round"``, ``"sat"``)."""
    return _addsub_op("+", fa, fb, out_fmt, rounding, overflow, probe, counter, charge, "add")


def sub_op(
    fa: QFormat,
    fb: QFormat,
    out_fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
    counter: CycleCounter | None = None,
    charge: Iterable[str] | None = None,
) -> Callable[[int, int], int]:
    """Compiled ``f(a, b)`` = :func:`sub` (``a - b``); charges ``"sub"`` (+ as :func:`add_op`)."""
    return _addsub_op("-", fa, fb, out_fmt, rounding, overflow, probe, counter, charge, "sub")


def cast_op(
    from_fmt: QFormat,
    to_fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
    counter: CycleCounter | None = None,
    charge: Iterable[str] | None = None,
) -> Callable[[int], int]:
    """Compiled ``f(raw)`` = :func:`cast`; charges ``"shift"``/``"round"`` and ``"sat"`` as needed.

    ``cast_op(F, F, overflow=SATURATE)`` is a compiled saturation of a wider intermediate to F.
    """
    _check_modes(rounding, overflow)
    s = from_fmt.frac_bits - to_fmt.frac_bits
    keys = list(charge) if charge is not None else _extra_charges(s, rounding, overflow)
    return _compile("a", "a", s, to_fmt, rounding, overflow, probe, counter, keys, "cast_site")


def shift_op(
    n: int,
    fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    probe: Probe | None = None,
    counter: CycleCounter | None = None,
    charge: Iterable[str] | None = None,
) -> Callable[[int], int]:
    """Compiled ``f(raw)`` = :func:`shift` by ``n`` bits (``raw * 2**n`` in ``fmt``)."""
    if not _is_int(n):
        raise FixedPointError(f"shift count must be an int, not {n!r}")
    _check_modes(rounding, overflow)
    keys = list(charge) if charge is not None else _extra_charges(-n, rounding, overflow)
    return _compile("a", "a", -n, fmt, rounding, overflow, probe, counter, keys, "shift_site")


def mac_op(
    products: Iterable[tuple[QFormat, QFormat]],
    out_fmt: QFormat,
    rounding: Rounding = FLOOR,
    overflow: Overflow = WRAP,
    addends: Iterable[QFormat] = (),
    probe: Probe | None = None,
    counter: CycleCounter | None = None,
    charge: Iterable[str] | None = None,
) -> Callable[..., int]:
    """Compiled ``f(a0, b0, a1, b1, ..., c0, c1, ...)`` = ONE cast of the exact
    ``sum(a_i * b_i) + sum(c_j)`` (a wide accumulator, like CMSIS ``arm_pid_q15``'s 64-bit one).

    Not the same as chaining :func:`mul_op` and :func:`add_op`: no product is narrowed before the
    sum. Charges ``"mul"`` per product, ``"add"`` per further term, then ``"shift"``/``"round"``
    and ``"sat"`` for the final cast.
    """
    _check_modes(rounding, overflow)
    prods = list(products)
    adds = list(addends)
    if not prods and not adds:
        raise FixedPointError("mac_op needs at least one product or addend, not none")
    fracs = [fa.frac_bits + fb.frac_bits for fa, fb in prods] + [c.frac_bits for c in adds]
    f = max(fracs)
    args, terms = [], []
    for k, (fr, _) in enumerate(zip(fracs[: len(prods)], prods)):
        args += [f"a{k}", f"b{k}"]
        terms.append(f"a{k} * b{k}" if fr == f else f"((a{k} * b{k}) << {f - fr})")
    for k, fr in enumerate(fracs[len(prods) :]):
        args.append(f"c{k}")
        terms.append(f"c{k}" if fr == f else f"(c{k} << {f - fr})")
    s = f - out_fmt.frac_bits
    keys = (
        list(charge)
        if charge is not None
        else ["mul"] * len(prods) + ["add"] * (len(terms) - 1) + _extra_charges(s, rounding, overflow)
    )
    return _compile(
        ", ".join(args), " + ".join(terms), s, out_fmt, rounding, overflow, probe, counter, keys, "mac_site"
    )


# --- TI IQmath semantics (32-bit _iq) -------------------------------------------------------------

_I32_MIN = -(1 << 31)
_I32_MAX = (1 << 31) - 1


def _check_iq(a: int, b: int, q: int, fn: str) -> None:
    if not (1 <= q <= 30):
        raise FixedPointError(f"{fn}: q must be in 1..30 (IQmath GLOBAL_Q), not {q!r}")
    if not (_I32_MIN <= a <= _I32_MAX and _I32_MIN <= b <= _I32_MAX):
        bad = a if not _I32_MIN <= a <= _I32_MAX else b
        raise FixedPointError(f"{fn}: operand {bad} is not a 32-bit _iq value")


def iq_mpy(a: int, b: int, q: int) -> int:
    """``_IQNmpy(a, b)``: 64-bit product, arithmetic shift right by q (floor), low 32 bits (wrap)."""
    _check_iq(a, b, q, "iq_mpy")
    return (((a * b) >> q) + (1 << 31) & 0xFFFFFFFF) - (1 << 31)


def iq_rmpy(a: int, b: int, q: int) -> int:
    """``_IQNrmpy(a, b)``: like :func:`iq_mpy` with ``1 << (q-1)`` added first (round half up), wraps."""
    _check_iq(a, b, q, "iq_rmpy")
    return ((((a * b) + (1 << (q - 1))) >> q) + (1 << 31) & 0xFFFFFFFF) - (1 << 31)


def iq_rsmpy(a: int, b: int, q: int) -> int:
    """``_IQNrsmpy(a, b)``: rounded (half up) like :func:`iq_rmpy`, saturated to the int32 range."""
    _check_iq(a, b, q, "iq_rsmpy")
    x = ((a * b) + (1 << (q - 1))) >> q
    return _I32_MAX if x > _I32_MAX else (_I32_MIN if x < _I32_MIN else x)


def iq_sat(x: int, pos: int, neg: int) -> int:
    """``_IQsat(x, pos, neg)``: ``x`` clamped to ``neg .. pos`` (requires ``neg <= pos``)."""
    if neg > pos:
        raise FixedPointError(f"iq_sat: neg limit {neg} is above pos limit {pos}")
    return pos if x > pos else (neg if x < neg else x)


# --- coefficients ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Coefficient:
    """A design value and its fixed-point representation.

    ``error_abs = represented - value``; ``error_rel = error_abs / value`` (0.0 when value is 0).
    """

    name: str
    value: float
    fmt: QFormat
    raw: int
    represented: float
    error_abs: float
    error_rel: float


def quantize_coefficient(name: str, value: float, fmt: QFormat, rounding: Rounding = HALF_UP) -> Coefficient:
    """Quantize a design coefficient to ``fmt`` (rounded to nearest by default, never wrapped).

    Raises :class:`FixedPointError` naming the coefficient, the value and the range when the
    rounded value does not fit.
    """
    if isinstance(value, float) and not math.isfinite(value):
        raise FixedPointError(f"coefficient {name} = {value!r} is not finite")
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise FixedPointError(f"coefficient {name} must be a real number, not {value!r}")
    num, den = value.as_integer_ratio()
    k = den.bit_length() - 1 - fmt.frac_bits
    raw = num << -k if k <= 0 else _round_shift(num, k, rounding)
    if not fmt.min_raw <= raw <= fmt.max_raw:
        raise FixedPointError(
            f"coefficient {name} = {value!r} does not fit {fmt.name} "
            f"(range {fmt.min_value!r} .. {fmt.max_value!r})"
        )
    rep = fmt.to_float(raw)
    err = rep - value
    return Coefficient(name, float(value), fmt, raw, rep, err, err / value if value else 0.0)
