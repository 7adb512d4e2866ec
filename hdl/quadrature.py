"""One-axis incremental encoder input: synchroniser, glitch filter, x4 decoder, index latch, edge timer."""

from amaranth import C, Cat, Module, Mux, Signal, signed
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out

from deltaservo.common.numbers import require_int
from deltaservo.hdl.formats import POSITION_BITS
from deltaservo.hdl.kept import kept_eq

__all__ = ["QuadratureDecoder", "FILTER_WIDTH", "SETTLE_CYCLES", "FILTER_COPY_CYCLES", "INDEX_LATCH_CYCLES"]

#: Width of the ``filter_cycles`` input (filter length 0..255 clocks).
FILTER_WIDTH = 8
#: Clocks from a new ``filter_cycles`` input value to the filter using it.
FILTER_COPY_CYCLES = 2
#: Clocks from ``index_armed`` falling (the accepted index edge) to ``index_latched`` rising.
INDEX_LATCH_CYCLES = 1
#: Clocks after reset during which the filtered levels follow the synchronised pins without counting.
SETTLE_CYCLES = 3


def _check_width(name, value, minimum):
    require_int(name, value, minimum)


class QuadratureDecoder(wiring.Component):
    """x4 quadrature decoder for one encoder axis, with glitch filter, error counters, index latch and
    edge timing for low-speed (T method) velocity.

    Parameters
    ----------
    position_width : int >= 2, default ``formats.POSITION_BITS`` (32)
        Width of ``position`` and ``index_position``. The servo core uses the default; smaller widths
        exist so that the wrap-around can be exercised in simulation with the very same logic.
    timer_width : int >= 2, default 32
        Width of ``edge_period_cycles`` and ``edge_age_cycles``.
    error_count_width : int >= 2, default 16
        Width of ``illegal_count`` and ``glitch_count``.

    Inputs
    ------
    a, b, index : 1 bit
        Raw asynchronous encoder pins, each resynchronised by 2 flip-flops.
    filter_cycles : unsigned 8 bit, clocks
        A synchronised input level that differs from the accepted level must be seen on
        ``max(filter_cycles, 1)`` consecutive clocks to be accepted; 0 and 1 both mean "filter off"
        (every synchronised change is accepted on the next clock). A change that reverts before it
        is accepted is a glitch: rejected and counted. May be changed at any time; a new value
        is used from the second clock after it is presented (``FILTER_COPY_CYCLES``).
    index_arm : 1 bit, pulse
        Arm the index latch: sets ``index_armed``, clears ``index_latched``. An index edge in the
        same clock is not latched.
    clear : 1 bit, pulse
        Zero ``illegal_count``/``glitch_count`` and the sticky flags. Events in the same clock are
        counted after the clear (none is lost).

    Outputs (all registered)
    ------------------------
    position : signed(position_width), counts, reset 0
        x4 count; A leading B counts up; wraps modulo 2**position_width.
    illegal_count : unsigned(error_count_width), reset 0
        Clocks in which both filtered phases changed together (not counted as motion; the decoder
        resynchronises to the new state); counted on the edge ``position``
        would have changed. Saturates at all ones.
    glitch_count : unsigned(error_count_width), reset 0
        Rejected changes, summed over A, B and index (up to 3 per clock), counted one clock after
        the rejection. Saturates at all ones.
    illegal_flag, glitch_flag : 1 bit, sticky, reset 0
        Set together with the first increment of the matching counter, cleared by ``clear``.
    index_armed : 1 bit, reset 0
        Set by ``index_arm``, cleared by the next accepted rising index edge.
    index_latched : 1 bit, sticky, reset 0
        Set when that edge was latched, one clock after ``index_armed`` falls
        (``INDEX_LATCH_CYCLES``); cleared by ``index_arm`` (an arm in the clock before it would
        rise keeps it 0).
    index_position : signed(position_width), counts, reset 0
        ``position`` as it reads on the clock ``index_armed`` falls (a count edge accepted in
        the same clock as the index edge is included); it loads in the same clock as
        ``index_latched`` rises.
    edge_period_cycles : unsigned(timer_width), clocks, reset 0
        Clocks between the last two counted edges, 1 .. all ones (saturated). 0 = fewer than two
        edges since reset. Illegal transitions do not touch either timer.
    edge_age_cycles : unsigned(timer_width), clocks, reset 0
        Clocks since the last counted edge (or since reset, before the first one): 0 on the clock
        ``position`` shows the edge, then +1 per clock, saturating at all ones. For a T-method
        speed estimate use ``max(edge_period_cycles, edge_age_cycles)`` so that a stopped axis
        decays towards 0.
    direction : 1 bit, reset 0
        1 = the last counted edge counted up.

    Timing
    ------
    Latency: a pin change sampled by rising clock edge 1 is in ``position`` (and in every output
    above) after edge ``3 + max(filter_cycles, 1)``: 2 synchroniser stages, the filter, and one
    decode stage.
    After reset the filtered levels load the pin levels for ``SETTLE_CYCLES`` clocks without
    counting, so an encoder resting at any state does not produce a count or an illegal transition.

    Maximum count rate: one edge per clock. Let ``n = max(filter_cycles, 1)``. With pins synchronous
    to the clock, any motion, reversals included, is counted without loss when successive edges
    are at least ``n`` clocks apart: ``f_clk / n`` edges/s (50 M edges/s at 50 MHz, filter off).
    The limit comes from a reversal, where the phase that moved last moves back after one edge
    spacing; in a constant direction every level lasts two spacings, so edges may come every
    ``max(1, ceil(filter_cycles / 2))`` clocks. Truly asynchronous pins carry one clock of
    sampling uncertainty: keep edges at least ``n + 1`` clocks apart, ``f_clk / (n + 1)``
    edges/s (25 M edges/s at 50 MHz with the filter off or 1).

    Resources: docs/performance.md (per-core synthesis).
    Deepest register-to-register paths: the filter comparison (an 8-bit carry chain
    fed by two flip-flops into the ``ripe`` flip-flop, then 1-2 LUT levels); the position adder
    and the edge timer are 16-bit halves with a carry flip-flop (no 32-bit carry chain).
    """

    def __init__(self, position_width=POSITION_BITS, *, timer_width=32, error_count_width=16):
        try:
            _check_width("position_width", position_width, 2)
            _check_width("timer_width", timer_width, 2)
            _check_width("error_count_width", error_count_width, 2)
        except ValueError:
            self._MustUse__silence = True  # a rejected instance is not an unused design
            raise
        self._position_width = position_width
        self._timer_width = timer_width
        self._error_count_width = error_count_width
        super().__init__(
            {
                "a": In(1),
                "b": In(1),
                "index": In(1),
                "filter_cycles": In(FILTER_WIDTH),
                "index_arm": In(1),
                "clear": In(1),
                "position": Out(signed(position_width)),
                "illegal_count": Out(error_count_width),
                "glitch_count": Out(error_count_width),
                "illegal_flag": Out(1),
                "glitch_flag": Out(1),
                "index_armed": Out(1),
                "index_latched": Out(1),
                "index_position": Out(signed(position_width)),
                "edge_period_cycles": Out(timer_width),
                "edge_age_cycles": Out(timer_width),
                "direction": Out(1),
            }
        )

    @property
    def position_width(self):
        return self._position_width

    @property
    def timer_width(self):
        return self._timer_width

    @property
    def error_count_width(self):
        return self._error_count_width

    def elaborate(self, platform):
        m = Module()

        pins = Signal(3)
        m.submodules.sync_pins = FFSynchronizer(Cat(self.a, self.b, self.index), pins, stages=2)

        # Until the synchronisers hold real pin levels, load them into the filter without counting.
        # `settling` (settle != SETTLE_CYCLES) is a flip-flop of its own, one LUT input less everywhere.
        settle = Signal(range(SETTLE_CYCLES + 1))
        settling = Signal(init=1)
        with m.If(settling):
            m.d.sync += [settle.eq(settle + 1), settling.eq(settle != SETTLE_CYCLES - 1)]

        # The filter state ignores the domain reset (one LUT input less on its paths): reset
        # restarts `settling`, which reloads it before any output depends on it again.
        level = Signal(3, reset_less=True)  # accepted (filtered) levels of A, B, index
        # `ripe` (the pending change is accepted in this clock) is a flip-flop per phase, decided
        # one clock ahead, so that only one LUT sits between it and the filter state it resets.
        # That needs next clock's filter length at hand: the filter uses `filter_cycles` as
        # presented FILTER_COPY_CYCLES = 2 clocks earlier, through two flip-flops of the
        # derived values (no reset value, so not inverted iCE40 flip-flops with a LUT behind;
        # settling loads them before the filter uses them):
        n_minus_one = Signal(FILTER_WIDTH, reset_less=True)  # max(n, 1) - 1 of the next clock's n
        n_le_one = Signal(reset_less=True)  # the next clock's n <= 1
        m.d.sync += [
            n_minus_one.eq(Mux(self.filter_cycles == 0, 0, self.filter_cycles - 1)),
            n_le_one.eq(self.filter_cycles <= 1),
        ]
        accept = Signal(3)  # the accepted level flips at this clock edge
        glitch = Signal(3)  # a pending change reverted before acceptance
        for k in range(3):
            # The filter counts clocks of a pending change (0 .. 254, as `count` below), held as
            # `count_inv = 254 - count` (= ~(count + 1) in 8 bits). The next clock's count is
            # count + 1 or 0, so the next `ripe` (count + 1 >= max(n, 1)) is either
            # count + 1 >= max(n, 1) - 1, the absent carry out of `n_minus_one + count_inv` (a
            # carry chain straight from flip-flops), or n <= 1. `pending` mirrors count != 0.
            count_inv = Signal(
                FILTER_WIDTH, init=(1 << FILTER_WIDTH) - 2, reset_less=True, name=f"filter_count_inv_{k}"
            )
            pending = Signal(reset_less=True, name=f"filter_pending_{k}")
            ripe = Signal(reset_less=True, name=f"filter_ripe_{k}")
            ripe_sum = Signal(FILTER_WIDTH + 1)
            m.d.comb += ripe_sum.eq(n_minus_one + count_inv)
            differs = pins[k] != level[k]
            m.d.comb += [
                accept[k].eq(~settling & differs & ripe),
                glitch[k].eq(~settling & ~differs & pending),
            ]
            # settling | accept | ~differs, simplified: a ripe count is cleared whether or not it
            # differs.
            with m.If(settling | ~differs | ripe):
                m.d.sync += [count_inv.eq((1 << FILTER_WIDTH) - 2), pending.eq(0), ripe.eq(n_le_one)]
            with m.Else():
                m.d.sync += [count_inv.eq(count_inv - 1), pending.eq(1), ripe.eq(~ripe_sum[-1])]
            # Loading the pin is a no-op when it equals the level, and is the flip when accepted.
            with m.If(settling | ripe):
                m.d.sync += level[k].eq(pins[k])

        # Decode the filter's flips and register the results: the filter comparator and the wide
        # carry chains below then sit in separate clock cycles, and the position adder takes its
        # operand straight from flip-flops (iCE40 UP5K Fmax).
        acc_a, acc_b = accept[0], accept[1]
        step = Signal()  # one counted edge, registered
        down = Signal()  # ... and it counts down
        illegal = Signal()
        index_rise = Signal()
        m.d.sync += [
            step.eq(acc_a ^ acc_b),
            # A changing to differ from B, or B changing to equal A, is a step up (A leads B).
            down.eq((acc_a ^ acc_b) & ~(acc_a ^ level[0] ^ level[1])),
            illegal.eq(acc_a & acc_b),
            index_rise.eq(accept[2] & ~level[2]),
        ]

        # The position adder in two halves (iCE40 UP5K Fmax: no 32-bit carry chain): the lower
        # half adds the step, the upper one its carry or borrow, decided by two flip-flops that
        # mirror "lower half all ones" and "lower half not zero" (kept by next-value rules). The
        # upper half adds `down` in every bit (-1; `down` implies `step`) plus a carry-in that
        # undoes it unless the lower half borrows, or that carries up: the wide operand comes
        # straight from a flip-flop, and the one LUT in front of the chain has a fan-out of 1.
        pw = self._position_width
        h = pw // 2
        lo = self.position[:h]
        lo_ones = Signal()  # lo == all ones
        lo_nonzero = Signal()  # lo != 0 (reset 0: position resets to 0)
        hi_cin = Mux(down, lo_nonzero, step & lo_ones)
        position_next = Signal(signed(pw))
        m.d.comb += position_next.eq(
            Cat(
                (lo + Cat(step, down.replicate(h - 1)))[:h] if h > 1 else lo ^ step,
                (Cat(hi_cin, self.position[h:]) + Cat(C(1, 1), down.replicate(pw - h)))[1 : pw - h + 1],
            )
        )
        m.d.sync += self.position.eq(position_next)
        with m.If(step):
            lo_at_top_minus_one = kept_eq(m, "lo_top_minus_one", lo, (1 << h) - 2)  # +1 -> all ones
            lo_at_one = kept_eq(m, "lo_one", lo, 1)  # -1 -> zero
            with m.If(down):
                m.d.sync += [lo_ones.eq(~lo_nonzero), lo_nonzero.eq(~lo_at_one)]
            with m.Else():
                m.d.sync += [lo_ones.eq(lo_at_top_minus_one), lo_nonzero.eq(~lo_ones)]
        with m.If(step):
            m.d.sync += self.direction.eq(~down)

        # Edge timer: one saturating incrementer feeds both the age and the period capture. The age
        # resets to 0 like the step does (one flip-flop reset input, no per-bit multiplexer); the
        # first edge only marks the timer as started, so the period never holds time since reset.
        timer_started = Signal()
        # `age_full` (age at all ones) is registered one clock ahead (age == all ones - 1 and
        # counting), and enters the incrementer straight from its flip-flop (init 0, so not an
        # inverted iCE40 flip-flop with a LUT behind it) as the all-ones addend:
        # lo + 1 + (-age_full) = the saturating lo + 1, with no LUT in front of the carry chain.
        # The incrementer is two halves: the upper one adds `lo_wraps`, a flip-flop kept by the
        # same next-value rules (lo at all ones and the age not full), so no carry chain is
        # longer than half the timer (iCE40 UP5K Fmax).
        w = self._timer_width
        h = w // 2
        age = self.edge_age_cycles
        age_full = Signal()
        lo_wraps = Signal()
        lo_plus_one = (Cat(C(1, 1), age[:h]) + Cat(C(1, 1), age_full.replicate(h)))[1 : h + 1]
        age_plus_one = Signal(w)
        m.d.comb += age_plus_one.eq(Cat(lo_plus_one, age[h:] + lo_wraps))
        lo_max_next = age[:h] == (1 << h) - 2  # lo + 1 is all ones (only used while not full)
        full_next = age_full | (age == (1 << w) - 2)
        with m.If(step):
            m.d.sync += [timer_started.eq(1), age.eq(0), age_full.eq(0), lo_wraps.eq(0)]
            with m.If(timer_started):
                m.d.sync += self.edge_period_cycles.eq(age_plus_one)
        with m.Else():
            m.d.sync += [
                age.eq(age_plus_one),
                age_full.eq(full_next),
                lo_wraps.eq(~full_next & lo_max_next),
            ]

        # Index latch on the accepted rising index edge, in two clocks: the edge disarms and
        # marks a capture, the next clock copies `position` (which then holds the count edge
        # of the index clock) and raises `index_latched`; an arm in that clock still wins over
        # the flag. So `index_position` loads from flip-flops, not from the position adder
        # (iCE40 UP5K Fmax).
        capture = Signal()
        m.d.sync += capture.eq(0)
        with m.If(self.index_arm):
            m.d.sync += [self.index_armed.eq(1), self.index_latched.eq(0)]
        with m.Elif(self.index_armed & index_rise):
            m.d.sync += [self.index_armed.eq(0), capture.eq(1)]
        with m.If(capture):
            m.d.sync += self.index_position.eq(self.position)
            with m.If(~self.index_arm):
                m.d.sync += self.index_latched.eq(1)

        # Saturating error counters; clear first, then add this clock's events.
        # Glitches are counted one clock after their rejection (the same clock as the decoded
        # steps), again to keep the filter logic and a carry chain in separate clock cycles.
        glitch_events = Signal(2)
        m.d.sync += glitch_events.eq(glitch[0] + glitch[1] + glitch[2])
        # `illegal_full` mirrors illegal_count at all ones (kept by the same rules), so no 16-bit
        # AND sits in front of the counter's enable; a clear loads this clock's events (at most
        # 3 < all ones), so the glitch adder takes the count straight from its flip-flops.
        count_max = (1 << self._error_count_width) - 1
        illegal_full = Signal()
        with m.If(self.clear):
            m.d.sync += [self.illegal_count.eq(illegal), illegal_full.eq(0)]
        with m.Elif(illegal & ~illegal_full):
            m.d.sync += [
                self.illegal_count.eq(self.illegal_count + 1),
                illegal_full.eq(kept_eq(m, "illegal_almost_full", self.illegal_count, count_max - 1)),
            ]
        total = Signal(self._error_count_width + 1)
        m.d.comb += total.eq(self.glitch_count + glitch_events)
        with m.If(self.clear):
            m.d.sync += self.glitch_count.eq(glitch_events)
        with m.Else():
            m.d.sync += self.glitch_count.eq(Mux(total[-1], count_max, total[:-1]))
        for flag, events in ((self.illegal_flag, illegal), (self.glitch_flag, glitch_events)):
            m.d.sync += flag.eq((flag & ~self.clear) | (events != 0))

        return m
