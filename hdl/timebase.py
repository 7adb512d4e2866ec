"""Sample timebase: the one strobe that paces sampling, control and output updates."""

from amaranth import Cat, Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from deltaservo.hdl.kept import kept_eq

__all__ = ["SampleTimebase"]

_U16_MAX = (1 << 16) - 1


class SampleTimebase(wiring.Component):
    """Periodic sample strobe with a sequence number and an interrupt request.

    One clock domain, ``sync``. Every register below resets to 0 unless stated.

    Inputs
    ------
    period_cycles : In(32)
        Strobe period in clocks, 2 .. 2**32 - 1; 0 and 1 act as 2. Sampled on each strobe
        cycle: a new value takes effect from the next strobe on, the running period is
        never cut short or stretched.
    enable : In(1)
        1 = run. The first strobe comes in the first cycle ``enable`` reads 1 (so in cycle 0
        after reset when it is tied high); while 0, no strobe and ``phase_cycles`` is held at 0.
    irq_ack : In(1)
        Pulse: clear ``irq``. An ack in a strobe cycle acknowledges the previous request;
        the strobe then sets ``irq`` again and no overrun is counted.

    Outputs
    -------
    strobe : Out(1)
        One-clock pulse every ``period_cycles`` clocks, high exactly when
        ``phase_cycles == 0`` and ``enable`` is 1 (combinational from ``enable``, no latency).
    seq : Out(32)
        Number of strobes since reset, mod 2**32. Increments on each strobe and reads the new
        value from the cycle after it: during strobe number k (k = 1, 2, ...) it still reads
        k - 1. So outside strobe cycles it is the number of the running sample period.
    phase_cycles : Out(32)
        Clocks since the last strobe: 0 on the strobe cycle, period - 1 on the last cycle.
    irq : Out(1)
        Set by a strobe (high from the cycle after it), cleared by ``irq_ack`` (low from the
        cycle after the ack).
    irq_overrun_count : Out(16)
        Strobes that found ``irq`` still set and not being acknowledged, saturating at 65535.
        Reset-only (no clear input in the contract).
    phase_zero : Out(1), reset 1
        ``phase_cycles == 0``, from a flip-flop (no 32-bit NOR in front of its users).
    phase_plus_one_cycles : Out(32), reset 1
        ``phase_cycles + 1``, from flip-flops: the value ``phase_cycles`` takes in the next cycle
        unless it returns to 0, so a user can compare against it one clock early.

    Resources: docs/performance.md (per-core synthesis).
    The end-of-period compare is registered one clock ahead, so no compare drives the phase
    counter's reset; deepest paths are the 32-bit incrementers and ``period_cycles - 1``.
    """

    period_cycles: In(32)
    enable: In(1)
    irq_ack: In(1)

    strobe: Out(1)
    seq: Out(32)
    phase_cycles: Out(32)
    irq: Out(1)
    irq_overrun_count: Out(16)
    phase_zero: Out(1, init=1)
    phase_plus_one_cycles: Out(32, init=1)

    def elaborate(self, platform):
        m = Module()

        # Last phase of the running period, latched on its strobe as ``period_cycles - 1`` mod 2**32.
        # For periods 0..2 it is never compared (`wrap` is decided on the strobe itself, below).
        last_phase = Signal(32, init=1)
        at_zero = self.phase_zero  # register mirror of phase_cycles == 0, avoids a 32-bit NOR
        plus_one = self.phase_plus_one_cycles  # the one incrementer; phase_cycles copies it
        # phase_cycles == last phase, registered one clock ahead (iCE40 UP5K Fmax: the 32-bit compare
        # then feeds two flip-flops instead of the reset of 96), in two parts: `wrap_short` decided on
        # the strobe (phase 1 is the last one for periods 0, 1 and 2), `wrap_long` for the others
        # (`last_phase` then holds the new period - 1 and is >= 2).
        wrap_short = Signal()
        # No domain reset: the clear below is then its flip-flop's only (synchronous) reset, one
        # LUT of flip-flops on the reset pin, instead of being merged into the compare's LUTs
        # (UP5K Fmax). Reset forces at_zero to 1, which clears it, so it leaves reset at 0.
        wrap_long = Signal(reset_less=True)
        wrap = wrap_short | wrap_long
        short = (self.period_cycles[2:] == 0) & ~self.period_cycles[:2].all()  # 0, 1 or 2

        m.d.comb += self.strobe.eq(self.enable & at_zero)

        # The incrementer in two 16-bit halves: the upper one adds `lo_wraps`, a flip-flop that is
        # 1 exactly when the lower half is at all ones, so no carry chain is longer than 16 bits.
        lo_wraps = Signal()
        with m.If(~self.enable | wrap):
            m.d.sync += [self.phase_cycles.eq(0), at_zero.eq(1), plus_one.eq(1), lo_wraps.eq(0)]
        with m.Else():
            m.d.sync += [
                self.phase_cycles.eq(plus_one),
                at_zero.eq(0),
                plus_one.eq(Cat((plus_one[:16] + 1)[:16], plus_one[16:] + lo_wraps)),
                lo_wraps.eq(kept_eq(m, "lo_almost_full", plus_one[:16], 0xFFFE)),
            ]
        m.d.sync += wrap_short.eq(self.strobe & short)
        # Cleared (a flip-flop reset input, off the compare's path) on phase 0 and on the wrap.
        with m.If(~self.enable | wrap | at_zero):
            m.d.sync += wrap_long.eq(0)
        with m.Else():
            # bit 0 of plus_one is ~phase_cycles[0] (a flip-flop that resets to 0, absorbed by the
            # compare; plus_one[0] resets to 1 and is stored inverted behind a LUT on iCE40)
            m.d.sync += wrap_long.eq(
                kept_eq(m, "at_last_phase", Cat(~self.phase_cycles[0], plus_one[1:]), last_phase)
            )

        with m.If(self.strobe):
            m.d.sync += [
                last_phase.eq(self.period_cycles - 1),
                self.seq.eq(self.seq + 1),
                self.irq.eq(1),
            ]
            with m.If(self.irq & ~self.irq_ack & (self.irq_overrun_count != _U16_MAX)):
                m.d.sync += self.irq_overrun_count.eq(self.irq_overrun_count + 1)
        with m.Elif(self.irq_ack):
            m.d.sync += self.irq.eq(0)

        return m
