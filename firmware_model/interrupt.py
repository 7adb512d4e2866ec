"""The servo firmware as the DSP runs it: configuration after reset and the control interrupt.

Interrupt of strobe ``k`` (origin: the irq pin, ``TimeBase.irq_cycle(k)``; if the previous
interrupt is still running the new one starts when it returns)::

    isr_entry
    read SEQ, STATUS                          (faults, safe state)
    read R_i for each register R the axes' estimators declare, i = 0..n-1
                                              (snapshot of strobe k; backdiff: POSITION only)
    read ENC_ERRORS_i              every ``encoder_check_period`` strobes (k % period == 0)
    take the reference sample k               (firmware_model.reference)
    per axis: estimator step, law step        (their step_cycles(target) each)
    write COMMAND_i                i = 0..n-1
    write TRIGGER = irq_ack | commit          (the applied commit also feeds the watchdog:
                                               hdl/safety.py counts periods without one)
    isr_exit

Every cost comes from :mod:`deltaservo.dsp.target`; every address from :mod:`deltaservo.hdl.regmap`
(through :class:`~deltaservo.firmware_model.bus.Bus`).

Missed deadlines are **recorded, never absorbed**: each :class:`IsrResult` lists its
:class:`DeadlineMiss` events ("overrun": the interrupt still busy at the next strobe; "late_commit":
the commit pulse at or after the apply point, which the FPGA then applies one period late;
"seq": the snapshot is not the expected strobe's, a strobe was missed). The model backend reports
them in ``Run.meta.missed_deadlines``. With ``strict=True`` the first one raises
:class:`DeadlineMissedError` instead.

Each axis is an :class:`AxisController`: a bit-true estimator
(:class:`~deltaservo.dsp.measure.FixedPointEstimator`) that turns the register words it declares
into a measurement, and a law (:class:`~deltaservo.dsp.qlaw.FixedPointLaw`, e.g.
:class:`~deltaservo.dsp.qmdds.QMdds`) that turns the measurement and the reference into a command.
POSITION reaches the estimator as the homed count (sign-extended, plus ``home_counts``), every
other register as its raw word.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from deltaservo.common import require_int, sign_extend
from deltaservo.dsp.measure import FixedPointEstimator
from deltaservo.dsp.qlaw import FixedPointLaw
from deltaservo.dsp.target import CycleCounter, Target
from deltaservo.firmware_model.bus import Bus, FirmwareProgram, SpiLink, Transaction
from deltaservo.firmware_model.reference import ReferenceSource
from deltaservo.firmware_model.timebase import COMMIT_PULSE_LATENCY_CYCLES, TimeBase
from deltaservo.hdl.formats import COMMAND_MAX, COMMAND_MIN, POSITION_BITS
from deltaservo.hdl.regmap import RegisterMap

__all__ = [
    "FirmwareError",
    "DeadlineMissedError",
    "DeadlineMiss",
    "IsrResult",
    "AxisController",
    "ServoFirmware",
]

LS = TypeVar("LS")  # a law's state
ES = TypeVar("ES")  # an estimator's state
# (a firmware's axes may run different laws and estimators: their states are Any there)


class FirmwareError(ValueError):
    """A bad firmware parameter (one-line message)."""


@dataclass(frozen=True)
class DeadlineMiss:
    """A missed deadline of the interrupt of strobe ``strobe``: ``kind`` "overrun", "late_commit"
    or "seq"; ``detail`` one line with the cycles."""

    strobe: int
    kind: str
    detail: str


class DeadlineMissedError(RuntimeError):
    """Raised in ``strict`` mode on the first missed deadline."""

    def __init__(self, miss: DeadlineMiss):
        super().__init__(f"strobe {miss.strobe}: {miss.kind}: {miss.detail}")
        self.miss = miss


@dataclass
class IsrResult:
    """One interrupt: ``strobe`` index, ``transactions`` (with DSP- and FPGA-cycle stamps),
    ``dsp_cycles`` from the irq request to the end of ``isr_exit`` (stalls included),
    ``start_cycle``/``end_cycle`` FPGA cycles, ``cpu_load`` = dsp_cycles / DSP cycles per strobe
    period, ``counts`` and ``commands`` per axis, ``seq``/``status`` read, ``enc_errors`` the last
    ENC_ERRORS words read (this interrupt or an earlier one), ``misses``."""

    strobe: int
    transactions: list[Transaction]
    dsp_cycles: int
    start_cycle: int
    end_cycle: int
    cpu_load: float
    counts: tuple[int, ...]
    commands: tuple[int, ...]
    seq: int
    status: int
    enc_errors: tuple[int, ...]
    misses: list[DeadlineMiss] = field(default_factory=list)


@dataclass
class AxisController(Generic[LS, ES]):
    """One axis: its ``law`` and the law's ``state``, its ``estimator`` and ``estimator_state``;
    ``step_cycles``: DSP cycles of the axis's estimator and law steps together (None:
    ``estimator.step_cycles(target) + law.step_cycles(target)``)."""

    law: FixedPointLaw[LS]
    state: LS
    estimator: FixedPointEstimator[ES]
    estimator_state: ES
    step_cycles: int | None = None

    @classmethod
    def at_rest(
        cls,
        law: FixedPointLaw[LS],
        estimator: FixedPointEstimator[ES],
        counts0: int,
        step_cycles: int | None = None,
    ) -> AxisController[LS, ES]:
        """Both in their reset state, the joint at rest at the homed count ``counts0``."""
        return cls(law, law.initial_state(), estimator, estimator.initial_state(counts0), step_cycles)


def _data(word: int | None) -> int:
    """A read's data word (the bus always answers a read with one)."""
    if word is None:
        raise FirmwareError("a register read returned no data")
    return word


_signed = sign_extend  # the signed value of the low ``bits`` bits of ``word``


class ServoFirmware:
    """The firmware of one servo board.

    ``regmap`` and ``timebase`` describe the FPGA build and the loop's rates; ``target`` the DSP
    (costs); ``controllers`` one :class:`AxisController` per axis; ``reference`` a source from
    :mod:`deltaservo.firmware_model.reference`; ``home_counts`` per axis the count the encoder
    shows when the FPGA's POSITION reads 0 (homing offset, added to every read position);
    ``apply_delay_cycles`` (APPLY_DELAY_CYCLES written at configuration; 0 = immediate),
    ``watchdog_strobes`` (WATCHDOG_STROBES); ``encoder_check_period`` (>= 1 strobes): how often
    the interrupt reads the ENC_ERRORS counters (housekeeping; the counters saturate, nothing is
    lost between reads). ``strict``: raise on a missed deadline. ``isr_extra_dsp_cycles``
    (fault injection): strobe -> extra DSP cycles (>= 0) the interrupt of that strobe spends after
    its controller steps, before the command writes (a DSP that misses its deadline).
    """

    def __init__(
        self,
        regmap: RegisterMap,
        timebase: TimeBase,
        target: Target,
        controllers: list[AxisController[Any, Any]],
        reference: ReferenceSource,
        home_counts: Sequence[int] | None = None,
        *,
        apply_delay_cycles: int = 2500,
        watchdog_strobes: int = 10,
        encoder_check_period: int = 10,
        strict: bool = False,
        isr_extra_dsp_cycles: Mapping[int, int] | None = None,
        link: SpiLink | None = None,
    ) -> None:
        n = regmap.n_axes
        if len(controllers) != n:
            raise FirmwareError(f"controllers must be one per axis ({n}), not {len(controllers)}")
        if timebase.clk_hz != regmap.clk_hz:
            raise FirmwareError(
                f"timebase clk_hz must equal the map's {regmap.clk_hz}, not {timebase.clk_hz}"
            )
        for name, v, hi in (
            ("apply_delay_cycles", apply_delay_cycles, timebase.sample_period_cycles - 1),
            ("watchdog_strobes", watchdog_strobes, (1 << 16) - 1),
            ("encoder_check_period", encoder_check_period, 1 << 30),
        ):
            lo = 1 if name == "encoder_check_period" else 0
            require_int(name, v, lo, hi, error=FirmwareError)
        extra = dict(isr_extra_dsp_cycles or {})
        for k, v in extra.items():
            if isinstance(k, bool) or not isinstance(k, int) or k < 0:
                raise FirmwareError(f"isr_extra_dsp_cycles strobe must be an integer >= 0, not {k!r}")
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise FirmwareError(f"isr_extra_dsp_cycles[{k}] must be an integer >= 0, not {v!r}")
        self.isr_extra_dsp_cycles = extra
        self.link = link  # None: parallel bus; an SpiLink for an SPI build (firmware_model.bus)
        self.regmap = regmap
        self.timebase = timebase
        self.target = target
        self.controllers = controllers
        self.reference = reference
        self.home_counts = tuple(home_counts) if home_counts is not None else (0,) * n
        self.apply_delay_cycles = apply_delay_cycles
        self.watchdog_strobes = watchdog_strobes
        self.encoder_check_period = encoder_check_period
        self.enc_errors = (0,) * n  # last ENC_ERRORS words read
        self.strict = strict
        self._reads, self._position_slot = self._plan_reads(controllers)
        self.step_cycles = [
            c.step_cycles
            if c.step_cycles is not None
            else c.estimator.step_cycles(target) + c.law.step_cycles(target)
            for c in controllers
        ]
        self._busy_until = 0  # FPGA cycle the previous routine returned
        self._bus_free = 0  # first FPGA cycle a new Wishbone request may start
        self._period_dsp = float(timebase.dsp_cycles_per_sample())

    def _plan_reads(
        self, controllers: list[AxisController[Any, Any]]
    ) -> tuple[list[tuple[str, int, int]], list[int]]:
        """(register, axis, slot) reads in bus order: register by register in the order the
        estimators declare them, each for every axis that needs it; and each axis's POSITION slot."""
        order: list[str] = []
        for c in controllers:
            order += [r for r in c.estimator.registers if r not in order]
        position_slot = []
        for i, c in enumerate(controllers):
            regs = tuple(c.estimator.registers)
            if "POSITION" not in regs:
                raise FirmwareError(
                    f"axis {i} estimator {c.estimator.name!r} must read POSITION, "
                    f"not only {', '.join(regs) or 'nothing'}"
                )
            for r in regs:
                try:
                    self.regmap.get(r, i)
                except KeyError:
                    raise FirmwareError(
                        f"axis {i} estimator {c.estimator.name!r} reads {r!r}, "
                        f"not a per-axis register of the map"
                    ) from None
            position_slot.append(regs.index("POSITION"))
        reads = [
            (r, i, c.estimator.registers.index(r))
            for r in order
            for i, c in enumerate(controllers)
            if r in c.estimator.registers
        ]
        return reads, position_slot

    @property
    def busy_until(self) -> int:
        """FPGA cycle the last routine returned."""
        return self._busy_until

    def _new_bus(self, origin: int) -> Bus:
        return Bus(self.regmap, self.timebase, CycleCounter(self.target), origin, self._bus_free, self.link)

    def configure(self, start_cycle: int = 0) -> FirmwareProgram:
        """Program run once after reset from ``start_cycle``: rates, apply point, watchdog,
        glitch filters, then CONTROL.enable (the first strobe follows; t0 is observed from the
        irq pin, timebase rule 2). Returns the FPGA cycle of the CONTROL write request (the
        enable is in force from the next cycle; the routine itself returns later, see
        ``busy_until``)."""
        bus = self._new_bus(start_cycle)
        tb = self.timebase
        yield bus.write("SAMPLE_PERIOD_CYCLES", tb.sample_period_cycles)
        yield bus.write("APPLY_DELAY_CYCLES", self.apply_delay_cycles)
        yield bus.write("WATCHDOG_STROBES", self.watchdog_strobes)
        for i in range(self.regmap.n_axes):
            yield bus.write("FILTER_CYCLES", tb.filter_cycles, axis=i)
        # arm the drives: they turn on with the first command set applied after this (hdl/safety.py)
        yield bus.write("TRIGGER", bus.pack("TRIGGER", arm=1))
        enable = bus.write("CONTROL", bus.pack("CONTROL", enable=1))
        yield enable
        self._bus_free = bus.bus_free_cycle
        self._busy_until = bus.fpga_cycle
        return enable.fpga_cycle

    def interrupt(self, k: int) -> FirmwareProgram:
        """The control interrupt of strobe ``k`` (0-based; see the module docstring). Returns an
        :class:`IsrResult`."""
        tb, n = self.timebase, self.regmap.n_axes
        irq = tb.irq_cycle(k)
        origin = max(irq, self._busy_until)
        bus = self._new_bus(origin)
        bus.compute("isr_entry")
        seq = _data((yield bus.read("SEQ")))
        status = _data((yield bus.read("STATUS")))
        words: list[list[int]] = [[0] * len(c.estimator.registers) for c in self.controllers]
        for name, i, slot in self._reads:
            words[i][slot] = _data((yield bus.read(name, axis=i)))
        counts, errors = [], []
        for i, slot in enumerate(self._position_slot):
            c = self.home_counts[i] + _signed(words[i][slot], POSITION_BITS)
            words[i][slot] = c
            counts.append(c)
        if k % self.encoder_check_period == 0:
            for i in range(n):
                errors.append(_data((yield bus.read("ENC_ERRORS", axis=i))))
            self.enc_errors = tuple(errors)
        strobe_time_s = k / tb.control_rate_hz
        refs = self.reference.take(k, bus, strobe_time_s)
        commands = []
        for i, ctl in enumerate(self.controllers):
            ctl.estimator_state, meas = ctl.estimator.step(ctl.estimator_state, *words[i])
            ctl.state, cmd = ctl.law.step(ctl.state, meas, refs[i])
            bus.compute_cycles(self.step_cycles[i])
            if not COMMAND_MIN <= cmd <= COMMAND_MAX:
                raise FirmwareError(f"axis {i} controller returned command {cmd}, outside the SQ1.15 word")
            commands.append(cmd)
        extra = self.isr_extra_dsp_cycles.get(k)
        if extra:
            bus.compute_cycles(extra)
        for i, cmd in enumerate(commands):
            yield bus.write("COMMAND", cmd, axis=i)
        commit = bus.write("TRIGGER", bus.pack("TRIGGER", irq_ack=1, commit=1))
        yield commit
        bus.compute("isr_exit")
        end = bus.fpga_cycle
        self._busy_until = end
        self._bus_free = bus.bus_free_cycle

        misses = []
        if seq != ((k + 1) & 0xFFFFFFFF):
            misses.append(DeadlineMiss(k, "seq", f"SEQ read {seq}, expected {k + 1}"))
        next_strobe = tb.strobe_cycle(k + 1)
        if end > next_strobe:
            misses.append(
                DeadlineMiss(
                    k, "overrun", f"interrupt returned in cycle {end}, after the next strobe at {next_strobe}"
                )
            )
        if tb.commit_is_late(commit.fpga_cycle, tb.strobe_cycle(k), self.apply_delay_cycles):
            misses.append(
                DeadlineMiss(
                    k,
                    "late_commit",
                    f"commit written in cycle {commit.fpga_cycle}, phase "
                    f"{commit.fpga_cycle + COMMIT_PULSE_LATENCY_CYCLES - tb.strobe_cycle(k)} >= apply point "
                    f"{self.apply_delay_cycles}",
                )
            )
        if misses and self.strict:
            raise DeadlineMissedError(misses[0])
        dsp = bus.dsp_cycle
        return IsrResult(
            k,
            bus.log,
            dsp,
            origin,
            end,
            dsp / self._period_dsp,
            tuple(counts),
            tuple(commands),
            seq,
            status,
            self.enc_errors,
            misses,
        )
