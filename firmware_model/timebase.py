"""The closed-loop time base: the ONE home of the timing rules shared by the bit-true model backend
(:mod:`deltaservo.sim.model_loop`) and the cocotb co-simulation of the generated Verilog.

Both loops must agree sample for sample on every latched count and every applied command, so
neither re-implements anything below; they import it.

Time is counted in FPGA clock cycles (ints), cycle 0 = first cycle after reset. A register value
"in cycle t" is the value after the clock edge that ends cycle t - 1 (the convention of
:mod:`deltaservo.hdl.top`).

Rules
-----
1. **Plant boundaries.** ``cycles_per_plant_step = clk_hz / plant_rate_hz`` (5000 at 50 MHz and
   10 kHz) and ``sample_period_cycles = clk_hz / control_rate_hz`` (50 000) must be integers, the
   second a multiple of the first. Plant boundary ``n`` is at cycle ``t0 + n·cycles_per_plant_step``.
2. **t0 = the cycle of the first strobe.** Configuration (SAMPLE_PERIOD_CYCLES, FILTER_CYCLES, ...,
   then CONTROL.enable) happens before plant time starts, with the plant frozen at rest, the
   encoder pins at the start count and 0 V out. The first strobe comes in the first cycle that
   CONTROL.enable reads 1; both loops observe it as the first cycle the ``irq`` pin is high, minus 1
   (:func:`first_strobe_from_irq`), and make that cycle boundary 0. Strobe ``k`` (k = 0, 1, ...;
   SEQ reads k + 1) is then at ``t0 + k·sample_period_cycles``, on boundary
   ``k·plant_steps_per_sample``.
3. **Plant voltage.** Over ``[t_n, t_n+1)`` the plant integrates with the voltage present at
   cycle ``t_n``: the DAC output after the last LDAC whose falling edge (first cycle ``ldac_n``
   reads 0) is at or before ``t_n`` (:meth:`TimeBase.first_boundary_at_or_after`). No DAC settling
   is modelled (AD5754R: about 10 µs, a tenth of a plant step). While ``drive_enable`` is low at
   ``t_n`` the amplifier output is **0 V** (the FPGA also sends the 0 V code; the motor is braked
   by its back-EMF and friction only: the plant has no open-circuit mode).
4. **Encoder pins.** Both closed loops now place each edge at its physical time inside the step
   (``deltaservo.sim.encoder``: cubic Hermite crossings rounded up to the clock, the same minimum
   spacing and pin levels as below, no guard: an edge in the last ``guard`` cycles before a strobe
   is latched by the next one). :func:`edge_schedule`, the even schedule below, stays as the
   reference of the decoder-latency contract tests. After the step, ``c_n+1 = plant.encoder_counts()``. During
   ``[t_n, t_n+1)`` the A/B pins walk from ``c_n`` to ``c_n+1`` by :func:`edge_schedule`:
   ``|Δ|`` single quadrature steps, ``spacing = (window - guard) // |Δ|``, edge ``i`` (0-based) at
   ``t_n + (i + 1)·spacing``. ``guard = 3 + max(filter_cycles, 1)`` is the decoder latency (2
   synchroniser stages, the filter, the decode stage): a pin level set in cycle ``t`` (first
   sampled by the edge ending ``t``) is in POSITION from cycle ``t + guard`` on, so the last edge
   (at most ``t_n+1 - guard``) is counted by cycle ``t_n+1`` and the snapshot of the strobe on
   boundary ``n`` is exactly ``c_n``. Spacing must be >= ``max(filter_cycles, 1)`` (the decoder's
   loss-free rate with reversals, see :class:`~deltaservo.hdl.quadrature.QuadratureDecoder`),
   else :class:`EncoderTooFastError`.
   Pin levels of a count ``c`` (x4, A leads B counting up): ``(a, b) = QUADRATURE_STATES[c % 4]``.
5. **DSP to FPGA time.** The interrupt starts with the ``irq`` pin, 1 clock after the strobe
   (``irq_cycle``). A bus access the firmware starts ``d`` DSP cycles after that is issued (its
   Wishbone request raised) in FPGA cycle ``irq_cycle + ceil(d · clk_hz / dsp_clock_hz)``
   (:meth:`TimeBase.dsp_to_fpga_cycle`, exact rational arithmetic): never earlier than the DSP
   asks. A Wishbone access takes :data:`BUS_ACCESS_CYCLES` = 3 clocks (request in ``n``, one
   wait state, ack and read data in ``n + 2``; the next request in ``n + 3`` at the earliest); when
   the DSP would start one sooner, it stalls until ``n + 3`` (an XREADY wait) and the stall is
   charged to the interrupt (:meth:`TimeBase.fpga_to_dsp_cycle` gives its DSP cycle). A read
   returns the register as it is in cycle ``n``; a write is in its register from cycle ``n + 2``
   (:data:`~deltaservo.hdl.regmap.WRITE_EFFECT_CYCLES`; a TRIGGER pulse is in cycle ``n + 2``).
6. **Commit and apply.** A TRIGGER.commit written in cycle ``n`` pulses in ``n + 2``. With
   APPLY_DELAY_CYCLES ``d >= 1`` it is late when the pulse's phase (cycles after the strobe) is
   ``>= d`` (:meth:`TimeBase.commit_is_late`); a late or missing commit is a missed deadline the
   firmware model reports. With ``d = 0`` the set is applied 2 cycles after the pulse.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction

from deltaservo.common.numbers import require_int, require_number
from deltaservo.hdl.regmap import (
    BUS_ACCESS_CYCLES,
    DEFAULT_CLK_HZ,
    DEFAULT_FILTER_CYCLES,
    WRITE_EFFECT_CYCLES,
)

__all__ = [
    "TimeBaseError",
    "EncoderTooFastError",
    "TimeBase",
    "QUADRATURE_STATES",
    "BUS_ACCESS_CYCLES",
    "IRQ_LATENCY_CYCLES",
    "COMMIT_PULSE_LATENCY_CYCLES",
    "decoder_latency_cycles",
    "min_edge_spacing_cycles",
    "pin_levels",
    "edge_schedule",
    "first_strobe_from_irq",
]

#: (a, b) pin levels of x4 count c: QUADRATURE_STATES[c % 4]; A leads B when counting up
QUADRATURE_STATES = ((0, 0), (1, 0), (1, 1), (0, 1))
#: strobe cycle -> first cycle the irq pin is high
IRQ_LATENCY_CYCLES = 1
#: TRIGGER write request cycle -> its one-clock pulse (the bank's write latency)
COMMIT_PULSE_LATENCY_CYCLES = WRITE_EFFECT_CYCLES


class TimeBaseError(ValueError):
    """A rate, cycle count or argument the time base cannot represent (one-line message)."""


class EncoderTooFastError(TimeBaseError):
    """More encoder edges in a plant window than the decoder can follow at its filter setting."""


def _check_int(name: str, value: object, least: int) -> int:
    return require_int(name, value, least, error=TimeBaseError)


def decoder_latency_cycles(filter_cycles: int = DEFAULT_FILTER_CYCLES) -> int:
    """Clocks from the cycle a pin level is set to the first cycle POSITION shows the edge:
    ``3 + max(filter_cycles, 1)`` (``filter_cycles`` 0..255)."""
    _check_int("filter_cycles", filter_cycles, 0)
    if filter_cycles > 255:
        raise TimeBaseError(f"filter_cycles must be <= 255, not {filter_cycles}")
    return 3 + max(filter_cycles, 1)


def min_edge_spacing_cycles(filter_cycles: int = DEFAULT_FILTER_CYCLES) -> int:
    """Smallest spacing (clocks) between scheduled edges: ``max(filter_cycles, 1)``, the decoder's
    loss-free spacing including reversals (pins synchronous to the clock, as both loops drive them)."""
    decoder_latency_cycles(filter_cycles)  # range check
    return max(filter_cycles, 1)


def pin_levels(count: int) -> tuple[int, int]:
    """``(a, b)`` pin levels that encode x4 count ``count`` (any int; only ``count % 4`` matters)."""
    require_int("count", count, error=TimeBaseError)
    return QUADRATURE_STATES[count % 4]


def edge_schedule(
    c_from: int, c_to: int, t_start: int, cycles: int, filter_cycles: int = DEFAULT_FILTER_CYCLES
) -> list[tuple[int, int, int]]:
    """Pin events ``(cycle, a, b)`` that walk the encoder from ``c_from`` to ``c_to`` in the window
    ``[t_start, t_start + cycles)`` (see rule 4 of the module docstring).

    Each event sets both pins from its cycle on (one pin changes per event); events are in
    increasing cycle order, the last at or before ``t_start + cycles - decoder_latency_cycles``.
    Empty when ``c_from == c_to``. Raises :class:`EncoderTooFastError` when ``|c_to - c_from|``
    edges do not fit at ``min_edge_spacing_cycles(filter_cycles)``, :class:`TimeBaseError` for
    a bad argument.
    """
    for name, v in (("c_from", c_from), ("c_to", c_to), ("t_start", t_start)):
        require_int(name, v, error=TimeBaseError)
    _check_int("cycles", cycles, 1)
    return _schedule(
        c_from,
        c_to,
        t_start,
        cycles,
        decoder_latency_cycles(filter_cycles),
        min_edge_spacing_cycles(filter_cycles),
        filter_cycles,
    )


def _schedule(c_from, c_to, t_start, cycles, guard, least, filter_cycles):
    """:func:`edge_schedule` without argument checks (the hot path of :meth:`TimeBase.window_edges`)."""
    delta = c_to - c_from
    n = delta if delta > 0 else -delta
    if n == 0:
        return []
    spacing = (cycles - guard) // n
    if spacing < least:
        most = max(0, (cycles - guard) // least)
        raise EncoderTooFastError(
            f"encoder moves {n} counts in a {cycles}-cycle window, more than the {most} the decoder "
            f"follows with filter_cycles={filter_cycles} (the robot is faster than the encoder interface)"
        )
    states = QUADRATURE_STATES
    if delta > 0:
        return [(t_start + i * spacing, *states[(c_from + i) % 4]) for i in range(1, n + 1)]
    return [(t_start + i * spacing, *states[(c_from - i) % 4]) for i in range(1, n + 1)]


def first_strobe_from_irq(first_irq_high_cycle: int) -> int:
    """t0 (rule 2): the first strobe's cycle from the first cycle the ``irq`` pin reads high."""
    _check_int("first_irq_high_cycle", first_irq_high_cycle, IRQ_LATENCY_CYCLES)
    return first_irq_high_cycle - IRQ_LATENCY_CYCLES


@dataclass(frozen=True)
class TimeBase:
    """The rates and origin of one closed loop.

    ``clk_hz`` FPGA clock (Hz, int); ``plant_rate_hz`` and ``control_rate_hz`` (Hz, ints) must
    divide it into whole cycles, the plant step dividing the strobe period; ``dsp_clock_hz`` the
    DSP clock (Hz, > 0, any ratio to ``clk_hz``); ``filter_cycles`` the FILTER_CYCLES value the
    firmware writes (0..255); ``t0_cycles`` the first strobe's cycle (>= 0, rule 2).
    """

    clk_hz: int = DEFAULT_CLK_HZ
    plant_rate_hz: int = 10_000
    control_rate_hz: int = 1_000
    dsp_clock_hz: float = 150e6
    filter_cycles: int = DEFAULT_FILTER_CYCLES
    t0_cycles: int = 0
    # Derived in __post_init__: clk_hz / dsp_clock_hz, exact and as the integers of the hot path.
    _ratio: Fraction = field(init=False, repr=False, compare=False)
    _num: int = field(init=False, repr=False, compare=False)
    _den: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_int("clk_hz", self.clk_hz, 1)
        _check_int("plant_rate_hz", self.plant_rate_hz, 1)
        _check_int("control_rate_hz", self.control_rate_hz, 1)
        _check_int("t0_cycles", self.t0_cycles, 0)
        decoder_latency_cycles(self.filter_cycles)
        require_number("dsp_clock_hz", self.dsp_clock_hz, 0, lo_open=True, error=TimeBaseError)
        if self.clk_hz % self.plant_rate_hz:
            raise TimeBaseError(
                f"plant_rate_hz must divide clk_hz = {self.clk_hz} into whole cycles, "
                f"not {self.plant_rate_hz}"
            )
        if self.clk_hz % self.control_rate_hz:
            raise TimeBaseError(
                f"control_rate_hz must divide clk_hz = {self.clk_hz} into whole cycles, "
                f"not {self.control_rate_hz}"
            )
        if (self.clk_hz // self.control_rate_hz) % (self.clk_hz // self.plant_rate_hz):
            raise TimeBaseError(
                f"plant_rate_hz = {self.plant_rate_hz} must be a multiple of "
                f"control_rate_hz, not of {self.control_rate_hz}"
            )
        if self.cycles_per_plant_step <= decoder_latency_cycles(self.filter_cycles):
            raise TimeBaseError(
                f"plant step of {self.cycles_per_plant_step} cycles leaves no time "
                f"for the decoder latency of {decoder_latency_cycles(self.filter_cycles)}"
            )
        ratio = Fraction(self.clk_hz) / Fraction(self.dsp_clock_hz)
        object.__setattr__(self, "_ratio", ratio)
        # integer form of the ratio for the hot path: ceil(d·num/den) = -(-d·num // den)
        object.__setattr__(self, "_num", ratio.numerator)
        object.__setattr__(self, "_den", ratio.denominator)

    # -- rates ------------------------------------------------------------------------------
    @property
    def cycles_per_plant_step(self) -> int:
        """FPGA cycles per plant step (5000 at 50 MHz / 10 kHz)."""
        return self.clk_hz // self.plant_rate_hz

    @property
    def sample_period_cycles(self) -> int:
        """Strobe period, the SAMPLE_PERIOD_CYCLES value (50 000 at 50 MHz / 1 kHz)."""
        return self.clk_hz // self.control_rate_hz

    @property
    def plant_steps_per_sample(self) -> int:
        return self.sample_period_cycles // self.cycles_per_plant_step

    @property
    def decoder_latency_cycles(self) -> int:
        return decoder_latency_cycles(self.filter_cycles)

    def with_t0(self, t0_cycles: int) -> TimeBase:
        """A copy whose boundary 0 is ``t0_cycles`` (the observed first strobe)."""
        return TimeBase(
            self.clk_hz,
            self.plant_rate_hz,
            self.control_rate_hz,
            self.dsp_clock_hz,
            self.filter_cycles,
            t0_cycles,
        )

    # -- boundaries and strobes -------------------------------------------------------------
    def boundary_cycle(self, n: int) -> int:
        """Cycle of plant boundary ``n`` (>= 0)."""
        if n < 0:
            raise TimeBaseError(f"n must be an integer >= 0, not {n!r}")
        return self.t0_cycles + n * (self.clk_hz // self.plant_rate_hz)

    def strobe_cycle(self, k: int) -> int:
        """Cycle of strobe ``k`` (>= 0; it latches SEQ = k + 1)."""
        return self.t0_cycles + _check_int("k", k, 0) * self.sample_period_cycles

    def irq_cycle(self, k: int) -> int:
        """First cycle the irq pin is high after strobe ``k``: the interrupt's time origin."""
        return self.strobe_cycle(k) + IRQ_LATENCY_CYCLES

    def first_boundary_at_or_after(self, cycle: int) -> int:
        """Index of the first plant boundary at or after ``cycle`` (rule 3: a voltage change at
        ``cycle`` is seen by the plant from that boundary on)."""
        require_int("cycle", cycle, error=TimeBaseError)
        return max(0, -(-(cycle - self.t0_cycles) // self.cycles_per_plant_step))

    def window_edges(self, n: int, c_from: int, c_to: int) -> list[tuple[int, int, int]]:
        """:func:`edge_schedule` for plant window ``n`` (``[t_n, t_n+1)``)."""
        step = self.clk_hz // self.plant_rate_hz
        f = self.filter_cycles
        return _schedule(c_from, c_to, self.t0_cycles + n * step, step, 3 + max(f, 1), max(f, 1), f)

    # -- DSP time ---------------------------------------------------------------------------
    def dsp_to_fpga_cycle(self, irq_cycle: int, dsp_cycles: int) -> int:
        """FPGA cycle at which an access the DSP starts ``dsp_cycles`` (>= 0) after the interrupt
        request at ``irq_cycle`` is issued: ``irq_cycle + ceil(dsp_cycles·clk_hz/dsp_clock_hz)``."""
        if dsp_cycles < 0:
            raise TimeBaseError(f"dsp_cycles must be an integer >= 0, not {dsp_cycles!r}")
        return irq_cycle - (-dsp_cycles * self._num // self._den)

    def fpga_to_dsp_cycle(self, irq_cycle: int, fpga_cycle: int) -> int:
        """Smallest DSP cycle (after the request at ``irq_cycle``) that maps to ``fpga_cycle`` or
        later under :meth:`dsp_to_fpga_cycle`: where the DSP stands after stalling until then."""
        if fpga_cycle < irq_cycle:
            raise TimeBaseError(f"fpga_cycle {fpga_cycle} is before the interrupt at {irq_cycle}")
        # smallest d with ceil(d·r) >= m  <=>  d·r > m - 1  <=>  d > (m - 1)/r
        m = fpga_cycle - irq_cycle
        if m == 0:
            return 0
        return (m - 1) * self._den // self._num + 1

    def dsp_cycles_per_sample(self) -> Fraction:
        """DSP cycles in one strobe period (exact)."""
        return self.sample_period_cycles / self._ratio

    # -- commit -----------------------------------------------------------------------------
    def commit_is_late(self, write_cycle: int, strobe_cycle: int, apply_delay_cycles: int) -> bool:
        """Rule 6: is a TRIGGER.commit written in ``write_cycle`` late for the period that began at
        ``strobe_cycle``? Never with ``apply_delay_cycles = 0`` (immediate mode) unless the write
        falls into the next period."""
        _check_int("apply_delay_cycles", apply_delay_cycles, 0)
        phase = write_cycle + COMMIT_PULSE_LATENCY_CYCLES - strobe_cycle
        if phase >= self.sample_period_cycles:
            return True
        return apply_delay_cycles >= 1 and phase >= apply_delay_cycles
