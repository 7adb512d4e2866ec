"""The DSP target as data: clock and cycle cost per operation variant, and a cheap cycle counter.

Cost keys used by :mod:`deltaservo.dsp.fixed`'s compiled sites
    ``mul`` (floor, wrap), ``mul_round``, ``mul_sat``, ``mul_round_sat``; ``add``, ``sub``,
    ``shift`` (a cast that drops bits by floor), ``round`` (a cast that rounds), ``sat``.
Other keys
    ``abs``, ``load``, ``store``, ``branch``, ``div``, ``xbus_read``, ``xbus_write`` (external
    bus, wait states included), ``spi_frame`` (CPU work of one SPI frame to the FPGA bridge: chip
    select, FIFO set-up and the end-of-frame poll; the frame's wire time is the DSP waiting, see
    :mod:`deltaservo.firmware_model.bus`), ``spi_word`` (CPU work per 32-bit SPI word),
    ``isr_entry`` (request to first ISR instruction, hardware context save included), ``isr_exit``;
    C28x also lists IQmath's ``mpy_i32``, ``sqrt``, ``sin``, ``cos``, ``atan2``, ``iq_to_f``,
    ``f_to_iq``.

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
    "synchronised_access_cycles",
    "c28x_target",
    "cortex_m4_target",
    "C28X_150MHZ",
    "C28X_150MHZ_XINTF_BANK",
    "CORTEX_M4_168MHZ",
    "BANK_READ_FPGA_CYCLES",
    "BANK_WRITE_FPGA_CYCLES",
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
                f"unknown operation {op!r} for target {self.name} (known: {', '.join(sorted(self.costs))})"
            ) from None

    def cycles(self, ops: dict[str, int]) -> int:
        """Cycles of an operation census ``{op: count}`` (each op's :meth:`cost` times its count)."""
        return sum(self.cost(op) * n for op, n in ops.items())

    def seconds(self, cycles: int) -> float:
        """Duration of ``cycles`` at ``clock_hz`` (s)."""
        return cycles / self.clock_hz

    def with_costs(self, name: str | None = None, **costs: int) -> Target:
        """A copy with some costs replaced or added (sources of those become "override")."""
        merged = dict(self.costs)
        merged.update(costs)
        src = dict(self.sources)
        src.update(dict.fromkeys(costs, "override"))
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
            c = self.target.cost(op)  # raises the one-line UnknownOperationError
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


def synchronised_access_cycles(
    cpu_clock_hz: float, fpga_clk_hz: float, fpga_cycles: int, lead: int = 1, trail: int = 1
) -> tuple[int, int, int]:
    """(lead, active, trail) CPU cycles of an asynchronous external-bus access that an FPGA
    answers in ``fpga_cycles`` of its clock (strobe synchroniser, bus access and output register
    included): the active phase, stretched by a ready/wait pin, covers them rounded up."""
    if not fpga_clk_hz > 0 or not cpu_clock_hz > 0:
        raise ValueError(f"clock rates must be > 0, not {cpu_clock_hz!r} / {fpga_clk_hz!r}")
    active = -(-int(fpga_cycles * cpu_clock_hz) // int(fpga_clk_hz))
    bus_access_cycles(lead, active, trail)  # range checks
    return lead, active, trail


_NOTES = "notes (IQmath C library read-me, call+return included)"


def c28x_target(
    clock_hz: float = 150e6,
    xintf_read: tuple[int, int, int] = (1, 3, 1),
    xintf_write: tuple[int, int, int] = (1, 2, 1),
    name: str | None = None,
) -> Target:
    """TI C28x (F2833x class) with the IQmath C library.

    ``xintf_read`` / ``xintf_write`` are (lead, active, trail) in CPU cycles (XTIMCLK =
    SYSCLKOUT, X2TIMING = 0 assumed; the XTIMINGx fields XRDLEAD/XRDACTIVE/XRDTRAIL set them).
    The defaults (5 and 4 cycles, 33 ns / 27 ns at 150 MHz) are an assumption for an FPGA that
    answers without XREADY wait states; the reset values of XTIMING are far slower, and no FPGA
    behind this project's bank achieves them: it must synchronise the asynchronous strobes (2
    flops), then runs a 3-clock bank access and an output register, about 7 FPGA clocks for a
    read and 5 for a write (140 / 100 ns at 50 MHz), so :data:`C28X_150MHZ_XINTF_BANK` holds
    XINTF with XREADY for :func:`synchronised_access_cycles` of those (23 and 17 cycles). SPI
    costs are per frame and word (module docstring); the C28x SPI sends at most 16-bit
    characters, so a 32-bit word is two FIFO writes and two reads.
    """
    costs = {
        "mul": 5,
        "mul_round": 22,
        "mul_round_sat": 30,
        "mul_sat": 12,
        "add": 1,
        "sub": 1,
        "shift": 1,
        "round": 2,
        "sat": 7,
        "abs": 2,
        "load": 1,
        "store": 1,
        "branch": 4,
        "div": 73,
        "mpy_i32": 3,
        "sqrt": 70,
        "sin": 49,
        "cos": 47,
        "atan2": 118,
        "iq_to_f": 23,
        "f_to_iq": 250,
        "xbus_read": bus_access_cycles(*xintf_read),
        "xbus_write": bus_access_cycles(*xintf_write),
        "spi_frame": 24,
        "spi_word": 10,
        "isr_entry": 14,
        "isr_exit": 8,
    }
    sources = {
        "mul": _NOTES + ": _IQmpy",
        "mul_round": _NOTES + ": _IQrmpy",
        "mul_round_sat": _NOTES + ": _IQrsmpy",
        "mul_sat": "assumption: _IQmpy + _IQsat (5 + 7)",
        "add": "assumption: ADDL ACC, 1 cycle",
        "sub": "assumption: SUBL ACC, 1 cycle",
        "shift": "assumption: ASR/LSL ACC, 1 cycle",
        "round": "assumption: ADD half + shift",
        "sat": _NOTES + ": _IQsat",
        "abs": _NOTES + ": _IQabs",
        "load": "assumption: MOVL from zero-wait internal RAM",
        "store": "assumption: MOVL to RAM",
        "branch": "assumption: taken branch flushes the 8-stage pipeline, 4 cycles",
        "div": _NOTES + ": _IQdiv",
        "mpy_i32": _NOTES + ": _IQmpyI32",
        "sqrt": _NOTES + ": _IQsqrt",
        "sin": _NOTES + ": _IQsin",
        "cos": _NOTES + ": _IQcos",
        "atan2": _NOTES + ": _IQatan2",
        "iq_to_f": _NOTES + ": _IQtoF",
        "f_to_iq": "notes: float to IQ at run time, approximate",
        "xbus_read": f"assumption: XINTF lead+active+trail = {'+'.join(map(str, xintf_read))}",
        "xbus_write": f"assumption: XINTF lead+active+trail = {'+'.join(map(str, xintf_write))}",
        "spi_frame": "assumption: CS by GPxCLEAR/GPxSET (2 peripheral writes), FIFO level poll loop "
        "exit (branch), call/return: 24 cycles",
        "spi_word": "assumption: 2 x (SPITXBUF write + SPIRXBUF read) of 16-bit characters, "
        "peripheral-frame accesses of 2-3 cycles: 10 cycles",
        "isr_entry": "TI (SPRU430 ch. 3 via TI E2E): 14 cycles minimum, hardware auto context save",
        "isr_exit": "assumption: IRET, 8 cycles",
    }
    return Target(name or f"C28x-{clock_hz / 1e6:g}MHz", clock_hz, costs, sources)


_TRM = "ARM Cortex-M4 TRM (DDI 0439) 3.3.1"

#: Cortex-M4 arithmetic per word width on its 32-bit core: ``<op><bits>`` is the op on a
#: two's complement value of that many bits (32: one register; 64: a pair; 128: four words, the
#: generated C's ds_i128). Cycles from the TRM instruction timings: ADD/ADC/SUB/SBC/ORR/LSR/ASR/
#: CMP/MOV 1, SMULL/UMULL/SMLAL/UMLAL 1, SSAT 1, LDR/STR 2, B 1 + pipeline refill 1-3, SDIV 2-12.
_M4_WIDE_COSTS: dict[str, tuple[int, str]] = {
    "add32": (1, "ADD"),
    "add64": (2, "ADDS + ADC"),
    "add128": (4, "ADDS + ADCS + ADCS + ADC"),
    "sub32": (1, "SUB"),
    "sub64": (2, "SUBS + SBC"),
    "sub128": (4, "SUBS + SBCS + SBCS + SBC"),
    "shift32": (1, "ASR"),
    "shift64": (3, "floor shift of a pair: LSR lo, ORR lo with hi LSL (32 - n), ASR hi"),
    "shift128": (4, "floor shift of a ds_i128 to a 64-bit result: 2 x (LSR + ORR shifted)"),
    "mul32": (1, "SMULL, 32 x 32 -> 64"),
    "mul32x64": (4, "exact 32 x 64 -> 96: UMULL (low word) + SMULL (high word) + ADDS + ADC"),
    "sat32": (1, "SSAT (power-of-two bounds)"),
    "sat64": (10, "per bound CMP + SBCS + branch (1 + 1 refill) + 2 MOV, two bounds"),
    "sat128": (14, "per bound CMP + 3 SBCS + branch (1 + 1 refill) + 2 MOV, two bounds"),
    "round64": (5, "add half (ADDS + ADC) + 64-bit floor shift (3)"),
}

#: the census keys at the width the bit-true model runs them (the formats of dsp/formats.py):
#: products are a 32-bit coefficient times a 64-bit accumulator (COUNTS_ACC, PU_ACC), kept
#: exact, so the adds of a multiply-accumulate and its closing shift are on the exact product
#: (> 64 bits: ds_i128 in the generated C); differences and roundings on 64-bit accumulators.
_M4_WIDTH_OF = {
    "mul": "mul32x64",
    "add": "add128",
    "sub": "sub64",
    "shift": "shift128",
    "sat": "sat64",
    "round": "round64",
}


def _m4_op_costs() -> tuple[dict[str, int], dict[str, str]]:
    costs = {k: c for k, (c, _) in _M4_WIDE_COSTS.items()}
    sources = {k: f"{_TRM}: {how}" for k, (_, how) in _M4_WIDE_COSTS.items()}
    for op, wide in _M4_WIDTH_OF.items():
        costs[op] = costs[wide]
        sources[op] = f"= {wide} (the model's width for this op); {sources[wide]}"
    # the rounding add of mul_round is at product width; a saturating product's sat closes a mac
    # on the exact product (sat128)
    costs["mul_round"] = costs["mul"] + costs["add128"]
    costs["mul_sat"] = costs["mul"] + costs["sat128"]
    costs["mul_round_sat"] = costs["mul"] + costs["add128"] + costs["sat128"]
    sources["mul_round"] = "= mul32x64 + add128 (rounding add on the product)"
    sources["mul_sat"] = "= mul32x64 + sat128"
    sources["mul_round_sat"] = "= mul32x64 + add128 + sat128"
    costs.update({"abs": 2, "load": 2, "store": 2, "branch": 4, "div": 12})
    sources.update(
        {
            "abs": "assumption: CMP + conditional RSB (32-bit)",
            "load": f"{_TRM}: LDR 2 (a neighbouring load pipelines to 1; not counted)",
            "store": f"{_TRM}: STR 2",
            "branch": f"{_TRM}: B 1 + refill 1-3, worst case",
            "div": f"{_TRM}: SDIV 2-12, worst case",
        }
    )
    return costs, sources


_M4_OP_COSTS, _M4_OP_SOURCES = _m4_op_costs()


def cortex_m4_target(
    clock_hz: float = 168e6,
    bus_read: tuple[int, int, int] = (2, 4, 1),
    bus_write: tuple[int, int, int] = (2, 3, 1),
    name: str | None = None,
) -> Target:
    """ARM Cortex-M4 (STM32F4 class) with inline integer code (CMSIS style).

    The op costs are those of a 32-bit core doing the model's 64-bit and wider arithmetic
    (``_M4_WIDE_COSTS``: ``add64``, ``mul32x64``, ``sat128`` ...; the census keys ``add``, ``mul``
    ... at the width the model runs them). PIL measured the first, one-op-per-word model 4-5x
    low (docs/dsp.md).

    ``bus_read`` / ``bus_write``: FSMC asynchronous access (address setup, data phase, bus
    turnaround) in HCLK cycles, an assumption.
    """
    costs = {
        **_M4_OP_COSTS,  # the word-width ops, TRM timings (_M4_WIDE_COSTS)
        "xbus_read": bus_access_cycles(*bus_read),
        "xbus_write": bus_access_cycles(*bus_write),
        "spi_frame": 20,
        "spi_word": 8,
        "isr_entry": 12,
        "isr_exit": 10,
    }
    sources = {
        **_M4_OP_SOURCES,
        "xbus_read": f"assumption: FSMC {'+'.join(map(str, bus_read))}",
        "xbus_write": f"assumption: FSMC {'+'.join(map(str, bus_write))}",
        "spi_frame": "assumption: CS by GPIO BSRR writes, TXE/BSY status polls, call/return: 20 cycles",
        "spi_word": "assumption: 2 x (DR write + DR read) of 16-bit frames on the APB: 8 cycles",
        "isr_entry": "assumption: 12 cycles with zero-wait memory (commonly cited)",
        "isr_exit": "assumption: 10 cycles (commonly cited)",
    }
    return Target(name or f"Cortex-M4-{clock_hz / 1e6:g}MHz", clock_hz, costs, sources)


#: TI C28x at 150 MHz (F28335 class), IQmath C library costs
C28X_150MHZ = c28x_target()
#: ARM Cortex-M4 at 168 MHz (STM32F407 class)
CORTEX_M4_168MHZ = cortex_m4_target()
#: FPGA clocks a read / write through a strobe-synchronising parallel bridge and the bank holds
#: the external bus: 2 synchroniser flops + the 3-clock bank access (+ 1 output register, reads)
#: + 1 clock of sampling uncertainty (see :func:`c28x_target`)
BANK_READ_FPGA_CYCLES = 7
BANK_WRITE_FPGA_CYCLES = 5
#: the C28x at 150 MHz on XINTF with XREADY against the bank at 50 MHz (realistic external-bus costs)
C28X_150MHZ_XINTF_BANK = c28x_target(
    xintf_read=synchronised_access_cycles(150e6, 50e6, BANK_READ_FPGA_CYCLES),
    xintf_write=synchronised_access_cycles(150e6, 50e6, BANK_WRITE_FPGA_CYCLES),
    name="C28x-150MHz-XINTF-bank",
)
