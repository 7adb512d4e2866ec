"""The DSP target as data: clock and cycle cost per operation variant, and a cheap cycle counter.

Cost keys used by :mod:`deltaservo.dsp.fixed`'s compiled sites
    ``mul`` (floor, wrap), ``mul_round``, ``mul_sat``, ``mul_round_sat``; ``add``, ``sub``,
    ``shift`` (a cast that drops bits by floor), ``round`` (a cast that rounds), ``sat``.
Other keys
    ``abs``, ``load``, ``store``, ``branch``, ``div``, ``xbus_read``, ``xbus_write`` (external
    bus, wait states included), ``isr_entry`` (request to first ISR instruction, hardware context
    save included), ``isr_exit``; C28x also lists IQmath's ``mpy_i32``, ``sqrt``, ``sin``,
    ``cos``, ``atan2``, ``iq_to_f``, ``f_to_iq``.

Every number carries its source in :attr:`Target.sources`: "notes" is
``/work/shared/notes/fixed-point.md`` (which quotes the IQmath C library read-me, call and return
included), "assumption" marks a figure chosen here and to be replaced by a measurement.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from deltaservo.common.numbers import is_int

__all__ = [
    "UnknownOperationError",
    "Target",
    "CycleCounter",
    "bus_access_cycles",
    "c28x_target",
    "cortex_m4_target",
    "C28X_150MHZ",
    "CORTEX_M4_168MHZ",
]


class UnknownOperationError(ValueError):
    """An operation name the target has no cost for."""


_is_int = is_int


@dataclass(frozen=True)
class Target:
    """A processor: ``name``, ``clock_hz`` (> 0), ``costs`` (op name -> cycles, ints >= 0) and
    optional ``sources`` (op name -> where the figure comes from)."""

    name: str
    clock_hz: float
    costs: Mapping[str, int]
    sources: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"target name must be a non-empty str, not {self.name!r}")
        if not isinstance(self.clock_hz, (int, float)) or not self.clock_hz > 0:
            raise ValueError(f"clock_hz must be > 0, not {self.clock_hz!r}")
        for op, c in self.costs.items():
            if not isinstance(op, str) or not op:
                raise ValueError(f"operation name must be a non-empty str, not {op!r}")
            if not _is_int(c) or c < 0:
                raise ValueError(f"cost of {op!r} must be an int >= 0 cycles, not {c!r}")
        for op in self.sources:
            if op not in self.costs:
                raise UnknownOperationError(f"source given for unknown operation {op!r}")
        object.__setattr__(self, "costs", MappingProxyType(dict(self.costs)))
        object.__setattr__(self, "sources", MappingProxyType(dict(self.sources)))

    def cost(self, op: str) -> int:
        """Cycles of ``op``; :class:`UnknownOperationError` naming it when the target lacks it."""
        try:
            return self.costs[op]
        except KeyError:
            raise UnknownOperationError(
                f"unknown operation {op!r} for target {self.name} "
                f"(known: {', '.join(sorted(self.costs))})") from None

    def seconds(self, cycles: int) -> float:
        """Duration of ``cycles`` at ``clock_hz`` (s)."""
        return cycles / self.clock_hz

    def with_costs(self, name: str | None = None, **costs: int) -> Target:
        """A copy with some costs replaced or added (sources of those become "override")."""
        merged = dict(self.costs)
        merged.update(costs)
        src = dict(self.sources)
        src.update({k: "override" for k in costs})
        return Target(name or self.name, self.clock_hz, merged, src)


class CycleCounter:
    """Accumulates cycles charged by name against a :class:`Target`.

    ``cycles`` (int, reset 0) is a plain attribute: compiled fixed-point sites add their
    precomputed cost to it directly. :meth:`charge` also counts calls per op in ``counts``.
    """

    __slots__ = ("target", "cycles", "counts", "_costs")

    def __init__(self, target: Target) -> None:
        if not isinstance(target, Target):
            raise ValueError(f"target must be a Target, not {target!r}")
        self.target = target
        self._costs = target.costs
        self.cycles = 0
        self.counts: dict[str, int] = {}

    def charge(self, op: str, n: int = 1) -> None:
        """Add ``n`` times the cost of ``op``."""
        c = self._costs.get(op)
        if c is None:
            self.target.cost(op)  # raises the one-line UnknownOperationError
        self.cycles += c * n
        counts = self.counts
        counts[op] = counts.get(op, 0) + n

    @property
    def seconds(self) -> float:
        """Charged time at the target clock (s)."""
        return self.cycles / self.target.clock_hz

    def reset(self) -> None:
        self.cycles = 0
        self.counts.clear()


def bus_access_cycles(lead: int, active: int, trail: int) -> int:
    """CPU cycles of one asynchronous external-bus access: lead + active (wait states included)
    + trail, each in CPU cycles (>= 0, active >= 1)."""
    for label, v, least in (("lead", lead, 0), ("active", active, 1), ("trail", trail, 0)):
        if not _is_int(v) or v < least:
            raise ValueError(f"bus {label} must be an int >= {least} cycles, not {v!r}")
    return lead + active + trail


_NOTES = "notes (IQmath C library read-me, call+return included)"


def c28x_target(clock_hz: float = 150e6, xintf_read: tuple[int, int, int] = (1, 3, 1),
                xintf_write: tuple[int, int, int] = (1, 2, 1), name: str | None = None) -> Target:
    """TI C28x (F2833x class) with the IQmath C library.

    ``xintf_read`` / ``xintf_write`` are (lead, active, trail) in CPU cycles (XTIMCLK =
    SYSCLKOUT, X2TIMING = 0 assumed; the XTIMINGx fields XRDLEAD/XRDACTIVE/XRDTRAIL set them).
    The defaults (5 and 4 cycles, 33 ns / 27 ns at 150 MHz) are an assumption for an FPGA that
    answers without XREADY wait states; the reset values of XTIMING are far slower.
    """
    costs = {
        "mul": 5, "mul_round": 22, "mul_round_sat": 30, "mul_sat": 12,
        "add": 1, "sub": 1, "shift": 1, "round": 2, "sat": 7, "abs": 2,
        "load": 1, "store": 1, "branch": 4, "div": 73,
        "mpy_i32": 3, "sqrt": 70, "sin": 49, "cos": 47, "atan2": 118, "iq_to_f": 23,
        "f_to_iq": 250,
        "xbus_read": bus_access_cycles(*xintf_read), "xbus_write": bus_access_cycles(*xintf_write),
        "isr_entry": 14, "isr_exit": 8,
    }
    sources = {
        "mul": _NOTES + ": _IQmpy", "mul_round": _NOTES + ": _IQrmpy",
        "mul_round_sat": _NOTES + ": _IQrsmpy", "mul_sat": "assumption: _IQmpy + _IQsat (5 + 7)",
        "add": "assumption: ADDL ACC, 1 cycle", "sub": "assumption: SUBL ACC, 1 cycle",
        "shift": "assumption: ASR/LSL ACC, 1 cycle", "round": "assumption: ADD half + shift",
        "sat": _NOTES + ": _IQsat", "abs": _NOTES + ": _IQabs",
        "load": "assumption: MOVL from zero-wait internal RAM", "store": "assumption: MOVL to RAM",
        "branch": "assumption: taken branch flushes the 8-stage pipeline, 4 cycles",
        "div": _NOTES + ": _IQdiv", "mpy_i32": _NOTES + ": _IQmpyI32",
        "sqrt": _NOTES + ": _IQsqrt", "sin": _NOTES + ": _IQsin", "cos": _NOTES + ": _IQcos",
        "atan2": _NOTES + ": _IQatan2", "iq_to_f": _NOTES + ": _IQtoF",
        "f_to_iq": "notes: float to IQ at run time, approximate",
        "xbus_read": f"assumption: XINTF lead+active+trail = {'+'.join(map(str, xintf_read))}",
        "xbus_write": f"assumption: XINTF lead+active+trail = {'+'.join(map(str, xintf_write))}",
        "isr_entry": "TI (SPRU430 ch. 3 via TI E2E): 14 cycles minimum, hardware auto context save",
        "isr_exit": "assumption: IRET, 8 cycles",
    }
    return Target(name or f"C28x-{clock_hz / 1e6:g}MHz", clock_hz, costs, sources)


def cortex_m4_target(clock_hz: float = 168e6, bus_read: tuple[int, int, int] = (2, 4, 1),
                     bus_write: tuple[int, int, int] = (2, 3, 1),
                     name: str | None = None) -> Target:
    """ARM Cortex-M4 (STM32F4 class) with inline integer code (CMSIS style).

    ``bus_read`` / ``bus_write``: FSMC asynchronous access (address setup, data phase, bus
    turnaround) in HCLK cycles, an assumption.
    """
    costs = {
        "mul": 2, "mul_round": 3, "mul_sat": 3, "mul_round_sat": 4,
        "add": 1, "sub": 1, "shift": 1, "round": 2, "sat": 1, "abs": 2,
        "load": 2, "store": 2, "branch": 4, "div": 12,
        "xbus_read": bus_access_cycles(*bus_read), "xbus_write": bus_access_cycles(*bus_write),
        "isr_entry": 12, "isr_exit": 10,
    }
    sources = {
        "mul": "notes: SMULL 1 cycle; + 1 assumed to realign the product",
        "mul_round": "assumption: mul + rounding add", "mul_sat": "notes: mul + SSAT 1 cycle",
        "mul_round_sat": "assumption: mul_round + SSAT", "add": "assumption: ADD 1 cycle",
        "sub": "assumption: SUB 1 cycle", "shift": "assumption: ASR 1 cycle",
        "round": "assumption: ADD half + ASR", "sat": "notes: SSAT 1 cycle",
        "abs": "assumption: CMP + conditional RSB", "load": "assumption: LDR 2 cycles unpipelined",
        "store": "assumption: STR 2 cycles unpipelined",
        "branch": "assumption: 1 + pipeline refill (1-3), worst case",
        "div": "notes: SDIV 2-12 cycles, worst case",
        "xbus_read": f"assumption: FSMC {'+'.join(map(str, bus_read))}",
        "xbus_write": f"assumption: FSMC {'+'.join(map(str, bus_write))}",
        "isr_entry": "assumption: 12 cycles with zero-wait memory (commonly cited)",
        "isr_exit": "assumption: 10 cycles (commonly cited)",
    }
    return Target(name or f"Cortex-M4-{clock_hz / 1e6:g}MHz", clock_hz, costs, sources)


#: TI C28x at 150 MHz (F28335 class), IQmath C library costs
C28X_150MHZ = c28x_target()
#: ARM Cortex-M4 at 168 MHz (STM32F407 class)
CORTEX_M4_168MHZ = cortex_m4_target()
