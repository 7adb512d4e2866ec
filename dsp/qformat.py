"""Q formats: the format type (``SQ(i, f)`` / ``UQ(i, f)``), its rounding and overflow modes,
and the error every fixed-point check raises. The naming convention is documented in
:mod:`deltaservo.dsp.fixed`, which re-exports everything here."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from deltaservo.common.numbers import is_int

if TYPE_CHECKING:  # pragma: no cover
    from deltaservo.dsp.instrument import Probe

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
]


class FixedPointError(ValueError):
    """A bad format, mode, operand or coefficient; the message is one line naming the value."""


class Rounding(enum.Enum):
    """How bits below the result's LSB are dropped."""

    #: toward -inf: arithmetic shift right (C28x ``_IQmpy``, CMSIS ``>> 15``, MATLAB Floor)
    FLOOR = "floor"
    #: toward zero: C integer division / float-to-int cast (``_IQ()`` macro, MATLAB Fix)
    TOWARD_ZERO = "toward_zero"
    #: to nearest, ties toward +inf: add half an LSB then floor (``_IQrmpy``, MATLAB Nearest)
    HALF_UP = "half_up"
    #: to nearest, ties to even (MATLAB Convergent, IEEE default)
    CONVERGENT = "convergent"


class Overflow(enum.Enum):
    """What happens to a value outside the result format's range."""

    #: keep the low word bits (two's complement modulo 2**word_bits): C integer behaviour
    WRAP = "wrap"
    #: clamp to the nearest of min_raw / max_raw (C28x OVM, ``_IQsat``, ``__SSAT``)
    SATURATE = "saturate"


FLOOR = Rounding.FLOOR
TOWARD_ZERO = Rounding.TOWARD_ZERO
HALF_UP = Rounding.HALF_UP
CONVERGENT = Rounding.CONVERGENT
WRAP = Overflow.WRAP
SATURATE = Overflow.SATURATE


_is_int = is_int


@dataclass(frozen=True, slots=True)
class QFormat:
    """A fixed-point format: sign, integer bits (including the sign bit when signed), fraction bits.

    Derived (read-only) attributes: ``word_bits`` (= int_bits + frac_bits, >= 1), ``min_raw``,
    ``max_raw`` (inclusive raw range), ``lsb`` (real value of one raw step, 2**-frac_bits, float),
    ``name`` ("SQ1.15", "UQ0.16", "SQ-2.18").
    """

    signed: bool
    int_bits: int
    frac_bits: int
    word_bits: int = field(init=False, compare=False, repr=False)
    min_raw: int = field(init=False, compare=False, repr=False)
    max_raw: int = field(init=False, compare=False, repr=False)
    lsb: float = field(init=False, compare=False, repr=False)
    name: str = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.signed, bool):
            raise FixedPointError(f"signed must be a bool, not {self.signed!r}")
        for label, v in (("int_bits", self.int_bits), ("frac_bits", self.frac_bits)):
            if not _is_int(v):
                raise FixedPointError(f"{label} must be an int, not {v!r}")
        w = self.int_bits + self.frac_bits
        if w < 1:
            raise FixedPointError(
                f"word_bits = int_bits + frac_bits must be >= 1, not {w} "
                f"(int_bits={self.int_bits}, frac_bits={self.frac_bits})"
            )
        setattr_ = object.__setattr__
        setattr_(self, "word_bits", w)
        if self.signed:
            setattr_(self, "min_raw", -(1 << (w - 1)))
            setattr_(self, "max_raw", (1 << (w - 1)) - 1)
        else:
            setattr_(self, "min_raw", 0)
            setattr_(self, "max_raw", (1 << w) - 1)
        setattr_(self, "lsb", math.ldexp(1.0, -self.frac_bits))
        setattr_(self, "name", f"{'SQ' if self.signed else 'UQ'}{self.int_bits}.{self.frac_bits}")

    def __repr__(self) -> str:
        return f"{'SQ' if self.signed else 'UQ'}({self.int_bits}, {self.frac_bits})"

    def __str__(self) -> str:
        return self.name

    @property
    def min_value(self) -> float:
        """Most negative representable real value."""
        return math.ldexp(self.min_raw, -self.frac_bits)

    @property
    def max_value(self) -> float:
        """Most positive representable real value."""
        return math.ldexp(self.max_raw, -self.frac_bits)

    def contains(self, raw: int) -> bool:
        """True when ``raw`` is within ``min_raw .. max_raw``."""
        return self.min_raw <= raw <= self.max_raw

    def quantize(self, x: float, rounding: Rounding = FLOOR, overflow: Overflow = WRAP) -> int:
        """Raw int nearest ``x`` (a real value) under ``rounding``, then ``overflow``.

        Exact: ``x`` is taken as the exact binary rational a float is, so no double rounding.
        C's ``_IQ(x)`` macro is ``(long)(x * 2**q)``: pass ``TOWARD_ZERO`` to mimic it.
        Raises :class:`FixedPointError` for NaN or infinity.
        """
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise FixedPointError(f"cannot quantize {x!r} to {self.name}: not a real number")
        if isinstance(x, float) and not math.isfinite(x):
            raise FixedPointError(f"cannot quantize {x!r} to {self.name}")
        num, den = x.as_integer_ratio()  # den is a power of two for floats and ints
        k = den.bit_length() - 1 - self.frac_bits
        if k <= 0:
            return _narrow(num << -k, 0, self, rounding, overflow, None)
        return _narrow(num, k, self, rounding, overflow, None)

    def to_float(self, raw: int) -> float:
        """Real value of ``raw`` (exact up to float's 53-bit precision)."""
        return math.ldexp(raw, -self.frac_bits)


def SQ(int_bits: int, frac_bits: int) -> QFormat:  # noqa: N802 (the format's conventional name)
    """Signed format, ``int_bits`` INCLUDING the sign bit: ``SQ(1, 15)`` is Q15 in 16 bits."""
    return QFormat(True, int_bits, frac_bits)


def UQ(int_bits: int, frac_bits: int) -> QFormat:  # noqa: N802
    """Unsigned format: ``UQ(0, 16)`` is 16 fraction bits in a 16-bit word, range [0, 1)."""
    return QFormat(False, int_bits, frac_bits)


# --- the one narrowing step -----------------------------------------------------------------------


def _round_shift(x: int, s: int, rounding: Rounding) -> int:
    """x / 2**s rounded to an int (s > 0)."""
    if rounding is FLOOR:
        return x >> s
    if rounding is HALF_UP:
        return (x + (1 << (s - 1))) >> s
    if rounding is TOWARD_ZERO:
        return x >> s if x >= 0 else -((-x) >> s)
    if rounding is CONVERGENT:
        q = x >> s
        r = x & ((1 << s) - 1)
        half = 1 << (s - 1)
        if r > half or (r == half and q & 1):
            q += 1
        return q
    raise FixedPointError(f"rounding must be a Rounding member, not {rounding!r}")


def _narrow(x: int, s: int, out: QFormat, rounding: Rounding, overflow: Overflow, probe: Probe | None) -> int:
    """Cast the exact value ``x * 2**-(out.frac_bits + s)`` to ``out``."""
    if s > 0:
        x = _round_shift(x, s, rounding)
    elif s < 0:
        x = x << -s
    lo = out.min_raw
    hi = out.max_raw
    if lo <= x <= hi:
        if probe is not None:
            probe._bind(out)
            probe._seen(x)
        return x
    if probe is not None:
        probe._bind(out)
        probe._seen_over(x)
    if overflow is WRAP:
        if probe is not None:
            probe.wraps += 1
        w = out.word_bits
        return ((x - lo) & ((1 << w) - 1)) + lo
    if overflow is SATURATE:
        if probe is not None:
            probe.saturations += 1
        return hi if x > hi else lo
    raise FixedPointError(f"overflow must be an Overflow member, not {overflow!r}")
