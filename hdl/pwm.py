"""Center-aligned PWM: one shared triangle counter, compares loaded at the period boundary."""

from amaranth import Cat, Module, Mux, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from deltaservo.common.numbers import is_int
from deltaservo.hdl.formats import COMMAND_BITS, COMMAND_FRAC_BITS
from deltaservo.hdl.kept import kept, kept_eq

__all__ = ["CenterAlignedPwm", "PwmConfigError", "MUL_CYCLES_PER_CHANNEL", "min_top_cycles"]

#: clocks the shared serial multiplier spends on one channel (1 load + 16 shift-add steps)
MUL_CYCLES_PER_CHANNEL = 1 + COMMAND_BITS

_MAX_CHANNELS = 16


class PwmConfigError(ValueError):
    """A constructor argument of :class:`CenterAlignedPwm` out of range."""


def min_top_cycles(n_channels: int) -> int:
    """Smallest ``top_cycles`` for which every period takes the duties sampled in the one before."""
    return MUL_CYCLES_PER_CHANNEL * n_channels + 1


class CenterAlignedPwm(wiring.Component):
    """Center-aligned PWM for ``n_channels`` outputs sharing one up/down counter.

    One clock domain, ``sync``. A period is ``2·top`` clocks (``f_pwm = f_clk / (2·top)``): the
    counter runs ``top .. 1`` then ``1 .. top`` (the 0..top..0 triangle, mirrored), and a channel
    with compare ``c`` is high while counter ``<= c``: ``2·c`` clocks per period, one pulse centred
    on the middle of the period, the same centre for every channel.

    Compare ``c = floor(|duty| · top / 2**15)``, 0..top, from a shared serial multiplier. The duty
    resolution is ``1/top`` (one compare step = 2 clocks of high time; 40 ns at 50 MHz).

    Parameters
    ----------
    n_channels : int, 1..16
    active_low : int, bit mask, default 0
        Bit i set: the pair ``pwm_h[i]``, ``pwm_l[i]`` is active low (gate drivers that switch on
        a low input): both pins read 1 when off, also through reset and in the safe state, and
        every level below is inverted on them. ``dir`` keeps its polarity.

    Inputs
    ------
    top_cycles : In(16)
        Half period in clocks, 1..65535. 0 stops the channels (all outputs low) and runs the
        counter with 2-clock periods until a non-zero value is taken.
    duty : In(ArrayLayout(signed(16), n_channels))
        SQ1.15 command per channel: duty fraction ``|duty| / 2**15`` (-32768 → 100 %), sign → DIR.
    mode : In(1)
        0 = sign-magnitude: ``pwm_h`` = PWM, ``pwm_l`` = 0, ``dir`` = sign.
        1 = complementary pair: ``pwm_h`` = PWM, ``pwm_l`` = its complement, each rising edge
        delayed by ``deadtime_cycles`` (both low for exactly that many clocks after each edge of
        the ideal PWM; never both high), ``dir`` = sign (selects the bridge leg). Live, not
        period-synchronised.
    deadtime_cycles : In(8)
        Dead time in clocks, 0..255 (mode 1 only). Live.
    safe : In(1)
        1 = every output low, all on the same clock edge, one clock after ``safe`` rises. After
        ``safe`` falls the outputs stay low until the next period starts.

    Outputs
    -------
    pwm_h, pwm_l, dir : Out(n_channels)
        Registered pins, reset off (0, or 1 for an ``active_low`` pair) until the first computed
        period.
    period_start : Out(1)
        High in the first clock of each period as seen on the pins (the clock the new compares
        first show), reset 0.

    Timing
    ------
    ``duty`` and ``top_cycles`` are sampled together, for every channel at once, in the clock the
    counter turns (the middle of the period); the compares computed from them reach the pins at
    the start of the next period, ``top + 2`` clocks later. So a new ``duty`` shows within
    ``top + 2`` .. ``3·top + 2`` clocks, a whole pulse at a time: a change mid-period never alters
    the running period. This holds for ``top >= min_top_cycles(n_channels)`` (``17·n + 1``, 52 for
    three channels); below it the multiplier is still busy at the boundary and the compares are
    refreshed every second period (still whole, coherent sets). After reset the first computed
    period starts within ``2·min_top_cycles`` clocks.

    Resources, and what round 4 changed for them: docs/performance.md (per-core synthesis).
    Round 4 made the turn, boundary and step operands flip-flops, the reload values
    registers, replaced the ``r - 1`` counter by the probe counter, ``top <= c`` by the
    duty == -32768 flag, and the equality compares by trees of kept nets, so yosys's area
    recovery cannot chain them. In the default ``ServoCore`` (yosys
    netlist, level count) the counters are one LUT, a carry chain and one LUT; the multiplier's
    accumulator is a carry chain from flip-flops and its sum LUT, its step counter and operand
    loads have 4 LUT levels.
    """

    def __init__(self, n_channels=3, *, active_low=0):
        if not is_int(n_channels) or not 1 <= n_channels <= _MAX_CHANNELS:
            self._MustUse__silence = True  # a rejected instance is not an unused design
            raise PwmConfigError(f"n_channels must be an integer in 1..{_MAX_CHANNELS}, not {n_channels!r}")
        if (
            isinstance(active_low, bool)
            or not isinstance(active_low, int)
            or not 0 <= active_low < (1 << n_channels)
        ):
            self._MustUse__silence = True
            raise PwmConfigError(
                f"active_low must be a bit mask in 0..{(1 << n_channels) - 1}, not {active_low!r}"
            )
        self.n_channels = n_channels
        self.active_low = active_low
        #: smallest top_cycles with a fresh compare set every period
        self.min_top_cycles = min_top_cycles(n_channels)
        super().__init__(
            {
                "top_cycles": In(16),
                "duty": In(data.ArrayLayout(signed(COMMAND_BITS), n_channels)),
                "mode": In(1),
                "deadtime_cycles": In(8),
                "safe": In(1),
                "pwm_h": Out(n_channels, init=active_low),
                "pwm_l": Out(n_channels, init=active_low),
                "dir": Out(n_channels),
                "period_start": Out(1),
            }
        )

    def elaborate(self, platform):
        m = Module()
        n = self.n_channels
        w = COMMAND_BITS
        assert w - 1 == COMMAND_FRAC_BITS  # the multiplier keeps bits [30:15] of the product

        # --- shared triangle counter: r = top..1 (up half), 1..top (down half) ---
        r = Signal(16, init=1)
        down = Signal()
        off = Signal(init=1)
        # the turn (~down & r == 1) and the boundary (down & r == top) as flip-flops, updated with
        # r (next-value rules below), so no 16-bit compare or gate sits in front of the
        # boundary's wide clock enable and the counters' carry chains (UP5K Fmax)
        turn = Signal(init=1)
        boundary = Signal()
        boundary_d = Signal(init=1)  # last clock was a boundary: the period's first clock
        top_one = Signal(init=1)  # top == 1
        top_minus_one = Signal(16)  # top - 1: the down half reaches top one clock after r == it
        # the PWM compares' probe, its own counter: r - 1 while r falls, r while it rises (below)
        probe = Signal(16)
        # what the boundary reloads, Mux(ready, snap_top, top) and its derivatives, as registers:
        # they change only when the multiplier finishes (snap_top holds while it runs or is ready)
        reload_r = Signal(16, init=1)
        reload_m1 = Signal(16)
        reload_one = Signal(init=1)

        # --- serial multiplier state ---
        snap_duty = Signal(data.ArrayLayout(signed(w), n))
        snap_top = Signal(16)
        snap_top_one = Signal()  # snap_top == 1
        snap_off = Signal()
        mul_busy = Signal()
        ready = Signal()
        ch = Signal(range(n))
        step = Signal(range(w + 1))
        a = Signal(w)
        acc = Signal(16)
        next_c = Signal(data.ArrayLayout(16, n))
        next_sign = Signal(n)
        next_neg = Signal()

        # --- per-period compare set ---
        cmp = Signal(data.ArrayLayout(16, n))
        sign = Signal(n)

        # One adder each for both directions: + 1 or + 0xFFFF; r holds at the turn (the probe
        # steps from r - 1 = 0 to r = 1 there), both reload at the boundary. The reload is
        # selected in front of the adder (step 0 then) and the step operands are flip-flops of
        # their own: bit 0 of r's (0 at a turn or boundary), bit 0 of the probe's (0 at a
        # boundary), the upper bits of both (1 for a step down). So each carry chain has one LUT
        # before it and one after. 1 <= r <= top always: a step down never lands on top, a step
        # up never on 1.
        r_step0 = Signal()
        probe_step0 = Signal(init=1)
        step_down = Signal()
        m.d.sync += [
            r.eq(kept(m, "r_base", Mux(boundary, reload_r, r)) + Cat(r_step0, step_down.replicate(15))),
            probe.eq(
                kept(m, "probe_base", Mux(boundary, reload_m1, probe))
                + Cat(probe_step0, step_down.replicate(15))
            ),
            boundary_d.eq(boundary),
        ]
        r_is_two = kept_eq(m, "r_is_two", r, 2)
        r_is_top = kept_eq(m, "r_is_top", r, top_minus_one)
        down_next, turn_next, boundary_next = Signal(), Signal(), Signal()
        m.d.comb += [down_next.eq(down), turn_next.eq(~down & r_is_two), boundary_next.eq(down & r_is_top)]
        with m.If(boundary):
            # r is reloaded with the new top: a turn next iff that top is 1
            m.d.comb += [down_next.eq(0), turn_next.eq(reload_one), boundary_next.eq(0)]
            with m.If(ready):
                m.d.sync += [
                    top_minus_one.eq(reload_m1),
                    top_one.eq(reload_one),
                    off.eq(snap_off),
                    cmp.eq(next_c),
                    sign.eq(next_sign),
                    ready.eq(0),
                ]
        with m.Elif(turn):
            m.d.comb += [down_next.eq(1), turn_next.eq(0), boundary_next.eq(top_one)]  # r holds 1
        # the step operands' next values (~turn_next & ~boundary_next, ...) written out per case
        moving_next = Mux(down, ~r_is_top, ~r_is_two)
        m.d.sync += [
            down.eq(down_next),
            turn.eq(turn_next),
            boundary.eq(boundary_next),
            r_step0.eq(Mux(boundary | turn, Mux(boundary, ~reload_one, ~top_one), moving_next)),
            probe_step0.eq(Mux(boundary | turn, Mux(boundary, 1, ~top_one), ~down | ~r_is_top)),
            step_down.eq(Mux(boundary, ~reload_one, ~turn & ~down & ~r_is_two)),
        ]

        # c = floor(|d|·top / 2**15), LSB-first shift-add. A negative d is fed as ~d = |d| - 1
        # with the accumulator preset to top, so no negation adder is needed. The addend (top or
        # 0, by the multiplier bit shifted out next) and the step flags are registered one step
        # ahead, so the accumulator's carry chain starts at flip-flops and only one LUT follows
        # it (UP5K Fmax).
        top_zero = self.top_cycles == 0
        addend = Signal(16)
        at_load = Signal()  # step == 0: load the next channel's operands
        last_step = Signal()  # step == w: the product is complete
        with m.If(turn & ~mul_busy & ~ready):
            m.d.sync += [
                snap_duty.eq(self.duty),
                snap_top.eq(self.top_cycles | top_zero),
                snap_top_one.eq(self.top_cycles[1:] == 0),
                snap_off.eq(top_zero),
                mul_busy.eq(1),
                ch.eq(0),
                step.eq(0),
                at_load.eq(1),
            ]
        with m.Elif(mul_busy):
            with m.If(at_load):
                d = snap_duty.as_value().word_select(ch, w)
                neg = d[w - 1]
                a_first = d ^ Mux(neg, (1 << w) - 1, 0)
                m.d.sync += [
                    a.eq(a_first),
                    acc.eq(Mux(neg, snap_top, 0)),
                    addend.eq(Mux(a_first[0], snap_top, 0)),
                    step.eq(1),
                    at_load.eq(0),
                    last_step.eq(w == 1),
                    next_neg.eq(neg),
                ]
            with m.Else():
                total = Signal(17)
                m.d.comb += total.eq(acc + addend)
                m.d.sync += [acc.eq(total[1:]), a.eq(a >> 1), addend.eq(Mux(a[1], snap_top, 0))]
                with m.If(last_step):
                    # results enter at the top and shift down: channel 0 ends at index 0, no demux
                    m.d.sync += [
                        next_c.as_value().eq(Cat(next_c.as_value()[16:], total[:16])),
                        next_sign.eq(Cat(next_sign[1:], next_neg)),
                    ]
                    with m.If(ch == n - 1):
                        m.d.sync += [
                            mul_busy.eq(0),
                            ready.eq(1),
                            reload_r.eq(snap_top),
                            reload_m1.eq(snap_top - 1),
                            reload_one.eq(snap_top_one),
                        ]
                    with m.Else():
                        m.d.sync += [ch.eq(ch + 1), step.eq(0), at_load.eq(1)]
                with m.Else():
                    m.d.sync += [step.eq(step + 1), last_step.eq(kept_eq(m, "step_before_last", step, w - 1))]

        # --- outputs ---
        blocked = Signal(init=1)
        with m.If(self.safe):
            m.d.sync += blocked.eq(1)
        with m.Elif(boundary):
            m.d.sync += blocked.eq(0)
        gate = ~(self.safe | blocked | off)

        m.d.sync += self.period_start.eq(boundary_d)

        reload_cmp = kept(m, "reload_cmp", boundary & ready)
        stepping = kept(m, "stepping", ~boundary & ~turn)  # r moves by one (the turn holds 1)

        # shared by every channel: probe == c on the last clock before h flips (r falling:
        # r - 1 == c, h rises; r rising: r == c, h falls)
        for i in range(n):
            # h = (r <= cmp[i]) from a flip-flop, updated with r and cmp (no 16-bit magnitude
            # compare in front of the pins): r moves by one, so h only flips where r meets cmp
            h = Signal(name=f"ideal{i}")
            hq = Signal(name=f"ideal_q{i}")
            dt = Signal(8, name=f"deadtime{i}")
            dt_next = Signal(8, name=f"deadtime_next{i}")
            # c = floor(|d|·top / 2**15) <= top, so top <= c only for d = -32768: a flag of the
            # snapshot (settled long before the multiplier is done) instead of a 16-bit compare
            full = Signal(name=f"full{i}")
            m.d.sync += full.eq(snap_duty[i] == -(1 << (w - 1)))
            meets_i = kept_eq(m, f"meets{i}", probe, cmp[i])
            with m.If(reload_cmp):  # r = top and cmp are both reloaded; else both hold
                m.d.sync += h.eq(full)
            with m.Elif(stepping & meets_i):
                # r rising: r + 1 <= c <=> r <= c and r != c; falling: r - 1 <= c <=> r <= c or
                # r - 1 == c. So h flips to ~down where the probe meets c (a clock enable, no mux)
                m.d.sync += h.eq(~down)
            m.d.comb += dt_next.eq(Mux(h != hq, self.deadtime_cycles, Mux(dt == 0, 0, dt - 1)))
            m.d.sync += [hq.eq(h), dt.eq(dt_next)]
            # dt_next == 0 without the decrementer's carry chain
            quiet = Mux(h != hq, self.deadtime_cycles == 0, dt[1:] == 0)
            inv = self.active_low >> i & 1  # the pair's off level
            with m.If(self.mode):
                m.d.sync += [
                    self.pwm_h[i].eq((gate & h & quiet) ^ inv),
                    self.pwm_l[i].eq((gate & ~h & quiet) ^ inv),
                ]
            with m.Else():
                m.d.sync += [self.pwm_h[i].eq((gate & h) ^ inv), self.pwm_l[i].eq(inv)]
            m.d.sync += self.dir[i].eq(gate & sign[i])

        return m
