"""Per-site range instrumentation of fixed-point operations: probes, the range table and the
instrument that owns a run's probes. Re-exported by :mod:`deltaservo.dsp.fixed`."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import IO

from deltaservo.common.numbers import is_int as _is_int
from deltaservo.dsp.qformat import SQ, FixedPointError, QFormat

__all__ = ["Probe", "Instrument", "RangeRow", "range_rows", "range_report"]


class Probe:
    """Per-operation-site log: min/max of the ideal (rounded, pre-overflow) raw result, wrap and
    saturation events. Bound to the site's output format on first use; several sites with the
    same output format may share one probe.

    ``min_raw``/``max_raw`` are +inf/-inf until a value is seen. Reset with :meth:`reset`.
    Sites do not count calls (that would cost a third of the instrumentation).
    """

    __slots__ = ("name", "fmt", "lo_in", "hi_in", "lo_over", "hi_over", "wraps", "saturations")

    def __init__(self, name: str) -> None:
        if not isinstance(name, str) or not name:
            raise FixedPointError(f"probe name must be a non-empty str, not {name!r}")
        self.name = name
        self.fmt: QFormat | None = None
        self.reset()

    def reset(self) -> None:
        """Forget all samples (keeps the bound format)."""
        # In-range extremes start inverted at the format's ends (lo_in = max_raw, hi_in =
        # min_raw): then lo_in <= hi_in exactly when an in-range value was seen, and a compiled
        # site can test only new extremes against the range (see _compile).
        fmt = self.fmt
        self.lo_in: int = fmt.max_raw if fmt else 1
        self.hi_in: int = fmt.min_raw if fmt else 0
        self.lo_over: int | float = math.inf
        self.hi_over: int | float = -math.inf
        self.wraps = 0
        self.saturations = 0

    @property
    def min_raw(self) -> int | float:
        """Most negative ideal raw result seen (+inf when none)."""
        return min(self.lo_in if self.lo_in <= self.hi_in else math.inf, self.lo_over)

    @property
    def max_raw(self) -> int | float:
        """Most positive ideal raw result seen (-inf when none)."""
        return max(self.hi_in if self.lo_in <= self.hi_in else -math.inf, self.hi_over)

    @property
    def seen(self) -> bool:
        """True once any value was logged."""
        return self.min_raw <= self.max_raw

    def _bind(self, fmt: QFormat) -> None:
        if self.fmt is None:
            self.fmt = fmt
            self.reset()
        elif self.fmt != fmt:
            raise FixedPointError(
                f"probe {self.name!r} is bound to {self.fmt.name}, cannot log a {fmt.name} result"
            )

    def _seen(self, x: int) -> None:
        if x < self.lo_in:
            self.lo_in = x
        if x > self.hi_in:
            self.hi_in = x

    def _seen_over(self, x: int) -> None:
        if x < self.lo_over:
            self.lo_over = x
        if x > self.hi_over:
            self.hi_over = x

    def record(self, raw: int, fmt: QFormat) -> None:
        """Log a value computed outside the compiled sites (e.g. a state variable): min, max."""
        self._bind(fmt)
        if fmt.min_raw <= raw <= fmt.max_raw:
            self._seen(raw)
        else:
            self._seen_over(raw)

    def __repr__(self) -> str:
        f = self.fmt.name if self.fmt else "unbound"
        return (
            f"Probe({self.name!r}, {f}, min_raw={self.min_raw}, max_raw={self.max_raw}, "
            f"wraps={self.wraps}, saturations={self.saturations})"
        )


@dataclass(frozen=True)
class RangeRow:
    """One line of a range report. ``needed_int_bits`` covers [min, max] seen (including the sign
    bit when signed); ``proposed`` keeps the word length with ``needed + margin`` integer bits."""

    name: str
    fmt: QFormat
    min_value: float
    max_value: float
    wraps: int
    saturations: int
    needed_int_bits: int
    proposed: QFormat | None


def _needed_int_bits(lo: int, hi: int, fmt: QFormat) -> int:
    """Fewest integer bits holding raw lo..hi at fmt.frac_bits (sign bit counted when signed)."""
    if fmt.signed:
        w = max(hi.bit_length(), (-lo - 1).bit_length() if lo < 0 else 0) + 1
    else:
        w = max(hi.bit_length(), 1)
    return w - fmt.frac_bits


def range_rows(probes: Iterable[Probe], margin_bits: int = 2) -> list[RangeRow]:
    """Structured range report, one :class:`RangeRow` per probe that has seen a value."""
    if not _is_int(margin_bits) or margin_bits < 0:
        raise FixedPointError(f"margin_bits must be an int >= 0, not {margin_bits!r}")
    rows = []
    for p in probes:
        if p.fmt is None or not p.seen:
            continue
        fmt = p.fmt
        lo, hi = int(p.min_raw), int(p.max_raw)
        need = _needed_int_bits(lo, hi, fmt)
        if not fmt.signed and lo < 0:
            need = _needed_int_bits(lo, hi, SQ(fmt.int_bits, fmt.frac_bits))
        prop_int = need + margin_bits
        signed = fmt.signed or lo < 0
        try:
            proposed: QFormat | None = QFormat(signed, prop_int, fmt.word_bits - prop_int)
        except FixedPointError:
            proposed = None
        rows.append(
            RangeRow(p.name, fmt, fmt.to_float(lo), fmt.to_float(hi), p.wraps, p.saturations, need, proposed)
        )
    return rows


def range_report(probes: Iterable[Probe], margin_bits: int = 2, file: IO[str] | None = None) -> str:
    """Table of per-site min/max in real units, overflow counts and a proposed format.

    The proposal keeps each site's word length and gives it ``needed + margin_bits`` integer bits
    (the Fixed-Point Tool's "safety margin"), so the remaining bits go to the fraction. Returns the
    text; also writes it to ``file`` when given.
    """
    rows = range_rows(probes, margin_bits)
    head = (
        f"{'site':<24} {'format':>9} {'min':>13} {'max':>13} {'wraps':>7} "
        f"{'sats':>7} {'int_bits':>8} {'proposed':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        flag = "" if r.needed_int_bits <= r.fmt.int_bits else "  OVERFLOWS"
        lines.append(
            f"{r.name:<24} {r.fmt.name:>9} {r.min_value:>13.6g} {r.max_value:>13.6g} "
            f"{r.wraps:>7} {r.saturations:>7} {r.needed_int_bits:>8} "
            f"{r.proposed.name if r.proposed else '-':>9}{flag}"
        )
    lines.append(
        f"(int_bits: needed for the range seen, sign included; proposed: +{margin_bits} "
        f"margin bits, same word length)"
    )
    text = "\n".join(lines)
    if file is not None:
        print(text, file=file)
    return text


class Instrument:
    """Registry of probes by name: ``inst.probe("pid.x.p")`` gets or creates one."""

    def __init__(self) -> None:
        self._probes: dict[str, Probe] = {}

    def probe(self, name: str) -> Probe:
        p = self._probes.get(name)
        if p is None:
            p = self._probes[name] = Probe(name)
        return p

    @property
    def probes(self) -> list[Probe]:
        return list(self._probes.values())

    def reset(self) -> None:
        for p in self._probes.values():
            p.reset()

    def total_overflows(self) -> int:
        """Wraps plus saturations over all sites."""
        return sum(p.wraps + p.saturations for p in self._probes.values())

    def range_rows(self, margin_bits: int = 2) -> list[RangeRow]:
        return range_rows(self._probes.values(), margin_bits)

    def range_report(self, margin_bits: int = 2, file: IO[str] | None = None) -> str:
        return range_report(self._probes.values(), margin_bits, file)
