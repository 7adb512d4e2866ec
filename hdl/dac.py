"""AD5754R SPI master: init after reset (range, power-up, the power-up wait, 0 V on every channel),
then one shift of every channel and one LDAC per ``start``; timing from the data-sheet minimums."""

from collections.abc import Iterable

from amaranth import Cat, Module, Mux, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from deltaservo.hdl.formats import DAC_CODE_BITS
from deltaservo.hdl.regmap import DEFAULT_CLK_HZ

__all__ = [
    "Ad5754Master",
    "DacConfigError",
    "DacTimingError",
    "TABLE4_MIN_NS",
    "POWER_UP_NS",
    "DacTiming",
    "dac_timing",
    "check_timing",
    "FRAME_BITS",
    "HALF_PERIODS_PER_FRAME",
    "REG_DAC",
    "REG_RANGE",
    "REG_POWER",
    "ADDR_ALL",
    "RANGE_BIPOLAR_10V",
    "PU_REF_BIT",
    "frame_word",
    "start_to_ldac_cycles",
    "init_cycles",
    "init_ldac_cycle",
]

#: AD5754R data sheet Rev. G, Table 4: the serial-interface minimums this master must meet, in ns
#: (key: the data sheet's symbol; value: (minimum ns, what it times)). The SDO/readback, CLR and
#: output-response rows (t12 and up) do not apply to a write-only master.
TABLE4_MIN_NS = {
    "t1": (33, "SCLK cycle time"),
    "t2": (13, "SCLK high time"),
    "t3": (13, "SCLK low time"),
    "t4": (13, "SYNC falling edge to SCLK falling edge setup time"),
    "t5": (13, "SCLK falling edge to SYNC rising edge"),
    "t6": (100, "minimum SYNC high time"),
    "t7": (5, "data setup time"),
    "t8": (0, "data hold time"),
    "t9": (13, "SYNC rising edge to LDAC falling edge (all DACs updated)"),
    "t10": (130, "SYNC rising edge to LDAC falling edge (single DAC updated)"),
    "t11": (20, "LDAC pulse width low"),
}
#: power-up time of a DAC channel (data sheet): the first LDAC after the power-up frame waits this
POWER_UP_NS = 10_000

#: bits per AD5754R input shift register frame
FRAME_BITS = 24
#: half SCLK periods per frame: 48 for the 24 bits, 2 more with SYNC high (the gap between frames)
HALF_PERIODS_PER_FRAME = 2 * FRAME_BITS + 2

# AD5754R register select (REG2..REG0) and address (A2..A0) fields, datasheet facts.
REG_DAC = 0b000
REG_RANGE = 0b001
REG_POWER = 0b010
ADDR_ALL = 0b100
#: output range select code for ±10 V
RANGE_BIPOLAR_10V = 0b100
#: power control register: PUa..PUd are D0..D3, PUref (internal reference) is D4
PU_REF_BIT = 4

_MAX_CHANNELS = 4


# Maximal-length Fibonacci LFSR taps (1-based bit numbers, XAPP052) for the power-up wait: a
# count that costs one XOR instead of an adder; its end is one compare with a build-time state.
_LFSR_TAPS = {
    3: (3, 2),
    4: (4, 3),
    5: (5, 3),
    6: (6, 5),
    7: (7, 6),
    8: (8, 6, 5, 4),
    9: (9, 5),
    10: (10, 7),
    11: (11, 9),
    12: (12, 6, 4, 1),
    13: (13, 4, 3, 1),
    14: (14, 5, 3, 1),
    15: (15, 14),
    16: (16, 15, 13, 4),
    17: (17, 14),
    18: (18, 11),
    19: (19, 6, 2, 1),
    20: (20, 17),
    21: (21, 19),
    22: (22, 21),
    23: (23, 18),
    24: (24, 23, 22, 17),
}


def _lfsr_bits(count):
    """Width of an LFSR whose period (2^n - 1) exceeds ``count`` steps."""
    n = max(3, count.bit_length() + 1)
    if n not in _LFSR_TAPS:
        raise DacConfigError(f"power-up wait of {count} clocks needs a wider LFSR than 24 bits")
    return n


def _lfsr_step(state, n):
    fb = 0
    for tap in _LFSR_TAPS[n]:
        fb ^= state >> (tap - 1) & 1
    return (state << 1 | fb) & ((1 << n) - 1)


class DacConfigError(ValueError):
    """A constructor argument of :class:`Ad5754Master` that the AD5754R cannot take."""


class DacTimingError(DacConfigError):
    """A Table 4 minimum the master would violate at some DAC_SCLK_DIV (names the parameter)."""


def _cycles(ns, clk_hz):
    """Clocks covering ``ns`` at ``clk_hz`` (exact integer arithmetic)."""
    return -(-ns * clk_hz // 1_000_000_000)


class DacTiming:
    """The master's pin timing at one clock, as built (all counts in clocks).

    ``div_min``: the smallest SCLK half period ``H - 1`` that meets t1..t5, t7, t8 and t11, so a
    DAC_SCLK_DIV below it runs at ``div_min`` (every register value is allowed);
    ``gap_extra_halves`` (G): SCLK half periods added to the 2 that SYNC is high after each
    frame (SCLK high, no edge), so SYNC stays high ``(2 + G)·H`` >= t6 between frames and >= t9,
    t10 before LDAC falls; a frame is ``(50 + G)·H`` clocks;
    ``power_up_cycles`` (W): the wait after the power-up frame before the first update.
    """

    def __init__(self, clk_hz, gap_extra_halves=None):
        t = {k: v for k, (v, _) in TABLE4_MIN_NS.items()}
        self.clk_hz = clk_hz
        h_min = max(
            1,
            -(-_cycles(t["t1"], clk_hz) // 2),
            *(_cycles(t[k], clk_hz) for k in ("t2", "t3", "t4", "t5", "t7", "t8", "t11")),
        )
        self.div_min = h_min - 1
        if gap_extra_halves is None:  # enough at the shortest H, so at every H
            gap = max(_cycles(t[k], clk_hz) for k in ("t6", "t9", "t10"))
            gap_extra_halves = max(0, -(-gap // h_min) - 2)
        self.gap_extra_halves = gap_extra_halves
        self.power_up_cycles = max(1, _cycles(POWER_UP_NS, clk_hz))

    def half_cycles(self, sclk_div):
        """H, clocks per SCLK level, for a DAC_SCLK_DIV value."""
        return max(sclk_div, self.div_min) + 1

    def frame_cycles(self, sclk_div):
        """Clocks from one frame's SYNC fall to the next frame's (or to LDAC falling)."""
        return (HALF_PERIODS_PER_FRAME + self.gap_extra_halves) * self.half_cycles(sclk_div)

    def pin_times_ns(self, sclk_div):
        """Each Table 4 quantity as the pins show it at ``sclk_div``, in ns."""
        h = self.half_cycles(sclk_div)
        ns = 1e9 / self.clk_hz
        gap = (2 + self.gap_extra_halves) * h * ns
        return {
            "t1": 2 * h * ns,
            "t2": h * ns,
            "t3": h * ns,
            "t4": h * ns,
            "t5": h * ns,
            "t6": gap,
            "t7": h * ns,
            "t8": h * ns,
            "t9": gap,
            "t10": gap,
            "t11": h * ns,
        }


def dac_timing(clk_hz: int = DEFAULT_CLK_HZ, gap_extra_halves: int | None = None) -> DacTiming:
    """The master's timing at ``clk_hz`` (see :class:`DacTiming`)."""
    return DacTiming(clk_hz, gap_extra_halves)


def check_timing(timing: DacTiming, sclk_divs: Iterable[int] = range(256)) -> None:
    """Raise :class:`DacTimingError` naming the first Table 4 minimum the pins would violate at
    any of ``sclk_divs`` (every DAC_SCLK_DIV the 8-bit register allows)."""
    for div in sclk_divs:
        for key, got in timing.pin_times_ns(div).items():
            need, what = TABLE4_MIN_NS[key]
            if got < need:
                raise DacTimingError(
                    f"AD5754R {key} ({what}) needs >= {need} ns, the master gives {got:g} ns at "
                    f"clk_hz={timing.clk_hz}, DAC_SCLK_DIV={div}"
                )


def frame_word(reg: int, addr: int, value: int) -> int:
    """24-bit write frame ``{R/W̄=0, 0, REG[2:0], A[2:0], D[15:0]}`` as an integer."""
    return ((reg & 0b111) << 19) | ((addr & 0b111) << 16) | (value & 0xFFFF)


def start_to_ldac_cycles(n_channels: int, sclk_div: int, timing: DacTiming | None = None) -> int:
    """Clocks from a served ``start`` (cycle 0) to the first cycle ``ldac_n`` reads 0."""
    timing = timing or dac_timing()
    return 1 + n_channels * timing.frame_cycles(sclk_div)


def init_ldac_cycle(n_channels: int, sclk_div: int, timing: DacTiming | None = None) -> int:
    """First cycle ``ldac_n`` is low in the init sequence begun in cycle 0 (after reset, or the
    cycle a ``reinit`` is served): two init frames, the power-up wait, then 0 V on every
    channel."""
    timing = timing or dac_timing()
    return (
        2 * timing.frame_cycles(sclk_div)
        + timing.power_up_cycles
        + start_to_ldac_cycles(n_channels, sclk_div, timing)
    )


def init_cycles(n_channels: int, sclk_div: int, timing: DacTiming | None = None) -> int:
    """Clocks from the start of an init sequence (cycle 0) to the first cycle a ``start`` can be
    served (``busy`` 0)."""
    timing = timing or dac_timing()
    return init_ldac_cycle(n_channels, sclk_div, timing) + timing.half_cycles(sclk_div)


class Ad5754Master(wiring.Component):
    """Write master for one AD5754R (quad 16-bit ±10 V DAC), all channels updated together.

    One clock domain, ``sync``. Half an SCLK period is ``H = max(sclk_div, div_min) + 1`` clocks,
    so ``f_SCLK = f_clk / (2·H)``: at 50 MHz, ``sclk_div = 0`` gives 25 MHz (AD5754R limit 30 MHz).
    Every pin time is derived from the data-sheet minimums (:data:`TABLE4_MIN_NS`,
    :class:`DacTiming`) and checked for every ``sclk_div`` 0..255 at construction.

    Board requirements: BIN/2sCOMP tied high (two's complement coding: code 0 = 0 V; with offset
    binary the 0 code is -10 V); with ``internal_reference=False`` an external 2.5 V reference on
    REFIN and the internal one left powered down.

    Parameters
    ----------
    n_channels : int, 1..4
        Channels driven, DAC A.. in order; ``codes[i]`` goes to address ``i``.
    clk_hz : int
        ``sync`` clock frequency; sets ``div_min``, the SYNC gap and the power-up wait.
    internal_reference : bool
        Also power up the internal reference (power control bit PUref, D4). False when an
        external reference drives REFIN (PUref stays 0).
    gap_extra_halves : int or None
        Override of G (tests only: a too-small value raises :class:`DacTimingError`).

    Inputs
    ------
    codes : In(ArrayLayout(signed(16), n_channels))
        DAC codes, two's complement (SQ1.15 command word, ±1.0 = ±10 V). Sampled in the cycle
        ``start`` is served; later changes do not affect the running update.
    start : In(1)
        Pulse: shift every channel's code, then pulse LDAC. Served when ``busy`` is 0, ignored
        otherwise (the caller keeps it owed until ``busy`` is 0).
    reinit : In(1)
        Pulse: run the init sequence again (range, power-up, power-up wait, 0 V on every
        channel). Served when ``busy`` is 0 (before a ``start`` of the same cycle), else ignored.
    sclk_div : In(8)
        SCLK divider, 0..255 (values below ``div_min`` run at it). Sampled when a sequence
        (init, the init's 0 V update, or an update) begins.

    Outputs
    -------
    sclk : Out(1), reset 1
        Idles high. SDIN changes with the rising edge, the DAC samples it on the falling edge
        (each level lasts H clocks).
    sdin : Out(1)
        Serial data, MSB first.
    sync_n : Out(1), reset 1
        Low for each 24-bit frame: H clocks before the first falling SCLK edge to H clocks after
        the 24th; then high for at least ``(2 + G)·H`` clocks.
    ldac_n : Out(1), reset 1
        Low for H clocks, ``(2 + G)·H`` clocks after SYNC rose at the end of an update's last
        frame, so every channel's output changes at once. Init frames end without LDAC.
    busy : Out(1), reset 1
        1 while the init sequence (with its 0 V update) or an update runs.
    done : Out(1)
        One-clock pulse in the cycle ``ldac_n`` returns high (``busy`` is 0 from that cycle on).

    Sequences
    ---------
    Init (after reset, and for each served ``reinit``), begun in cycle 0: two frames, output range
    ``±10 V`` on all channels (``frame_word(REG_RANGE, ADDR_ALL, RANGE_BIPOLAR_10V)``), then
    power-up of the driven channels (and the reference) (``frame_word(REG_POWER, 0, PU bits)``);
    W = ``power_up_cycles`` clocks of wait (>= 10 µs); then an update with code 0 (0 V) on every
    channel, LDAC low from ``init_ldac_cycle`` and ``busy`` 0 from ``init_cycles``.

    An update: one ``frame_word(REG_DAC, i, codes[i])`` per channel, i = 0, 1, ...

    Latency
    -------
    With ``start`` in cycle 0, ``sync_n`` falls in cycle 1, ``ldac_n`` is low from cycle
    ``1 + n_channels·(50 + G)·H`` (= ``start_to_ldac_cycles``) for H clocks; ``done`` and the
    next possible start come H clocks later.

    Resources: docs/performance.md (per-core synthesis).
    Every clock enable is a function of flip-flops only (UP5K Fmax): the divider tick, the state
    bits and the frame position flags are registered one clock early from next-value rules.
    """

    def __init__(
        self, n_channels=4, *, clk_hz=DEFAULT_CLK_HZ, internal_reference=True, gap_extra_halves=None
    ):
        if (
            isinstance(n_channels, bool)
            or not isinstance(n_channels, int)
            or not 1 <= n_channels <= _MAX_CHANNELS
        ):
            self._MustUse__silence = True  # a rejected instance is not an unused design
            raise DacConfigError(f"n_channels must be an integer in 1..{_MAX_CHANNELS}, not {n_channels!r}")
        if not isinstance(internal_reference, bool):
            self._MustUse__silence = True
            raise DacConfigError(f"internal_reference must be True or False, not {internal_reference!r}")
        if isinstance(clk_hz, bool) or not isinstance(clk_hz, int) or clk_hz < 1:
            self._MustUse__silence = True
            raise DacConfigError(f"clk_hz must be a positive integer, not {clk_hz!r}")
        self.timing = DacTiming(clk_hz, gap_extra_halves)
        try:
            check_timing(self.timing)
        except DacTimingError:
            self._MustUse__silence = True
            raise
        self.n_channels = n_channels
        self.internal_reference = internal_reference
        power_bits = (1 << n_channels) - 1
        if internal_reference:
            power_bits |= 1 << PU_REF_BIT
        #: the two frames the init sequence sends, in order
        self.init_words = (
            frame_word(REG_RANGE, ADDR_ALL, RANGE_BIPOLAR_10V),
            frame_word(REG_POWER, 0, power_bits),
        )
        super().__init__(
            {
                "codes": In(data.ArrayLayout(signed(DAC_CODE_BITS), n_channels)),
                "start": In(1),
                "reinit": In(1),
                "sclk_div": In(8),
                "sclk": Out(1, init=1),
                "sdin": Out(1),
                "sync_n": Out(1, init=1),
                "ldac_n": Out(1, init=1),
                "busy": Out(1, init=1),
                "done": Out(1),
            }
        )

    def elaborate(self, platform):
        m = Module()
        n = self.n_channels
        tm = self.timing
        # the last half period index: 49 + G, the G more with SYNC high (t6, t9, t10)
        last_half = HALF_PERIODS_PER_FRAME - 1 + tm.gap_extra_halves

        # One-hot state. Reset enters IDLE with an init sequence pending: the first clock begins it.
        s_idle = Signal(init=1)
        s_frame = Signal()
        s_ldac = Signal()
        s_pu = Signal()  # the power-up wait after the init frames

        hold = Signal(data.ArrayLayout(signed(DAC_CODE_BITS), n))
        pending = Signal(init=1)  # the reset-time init
        frame = Signal(range(max(n, 2)))
        init_seq = Signal()
        last_frame = Signal()  # frame == Mux(init_seq, 1, n - 1)

        # divider: rem counts H - 1 .. 0, tick = (rem == 0)
        div_lim = Signal(8)
        lim_zero = Signal(init=1)  # div_lim == 0
        rem = Signal(8)
        tick = Signal(init=1)

        # half period in the frame, 0..last_half, and its decoded flags
        half = Signal(range(last_half + 1))
        h_odd = Signal()  # half[0]
        h_data = Signal(init=1)  # half < 47: SCLK edges that carry data
        h_sclk = Signal(init=1)  # half < 48: SCLK changes or holds high (47: SYNC rises too)
        h_last_rise = Signal()  # half == 47: the 24th rising edge, SYNC rises with it
        h_next = Signal()  # half == last_half and another frame follows
        h_seq_end = Signal()  # half == last_half of the sequence's last frame
        f_sdin = Signal()  # h_next | (h_data & h_odd)
        f_sclk = Signal(init=1)  # h_next | h_sclk
        f_sync = Signal()  # h_next | h_last_rise

        # power-up wait: an LFSR from state 1 in the first wait cycle, pu_end in the W-th
        w = tm.power_up_cycles
        n_pu = _lfsr_bits(w)
        pu_lfsr = Signal(n_pu, init=1)
        pu_last = 1
        for _ in range(max(w - 2, 0)):
            pu_last = _lfsr_step(pu_last, n_pu)
        pu_end = Signal()

        # the frame's word shifted out MSB first; DB23 (R/W̄) is 0 in every frame, so SDIN needs
        # only bits 22..0, loaded the clock after the frame begins
        sreg = Signal(FRAME_BITS - 1)
        fresh = Signal()

        sclk, sync_n = self.sclk, self.sync_n
        m.d.comb += self.busy.eq(~s_idle | pending)

        init_req = s_idle & (pending | self.reinit)
        upd_req = s_idle & self.start & ~(pending | self.reinit)
        pu_go = s_pu & pu_end  # the init's 0 V update begins
        go = init_req | upd_req | pu_go  # a sequence begins: sample sclk_div
        step = s_frame & tick
        seq_end = step & h_seq_end
        begin = go | (step & h_next)

        # --- state ---
        m.d.sync += [
            s_frame.eq((s_frame & ~seq_end) | go),
            s_idle.eq((s_idle & ~go) | (s_ldac & tick)),
            s_pu.eq((s_pu & ~pu_go) | (seq_end & init_seq)),
            s_ldac.eq((s_ldac & ~tick) | (seq_end & ~init_seq)),
            self.done.eq(s_ldac & tick),
            fresh.eq(begin),
        ]
        fb = pu_lfsr[_LFSR_TAPS[n_pu][0] - 1]
        for tap in _LFSR_TAPS[n_pu][1:]:
            fb = fb ^ pu_lfsr[tap - 1]
        with m.If(seq_end & init_seq):
            m.d.sync += [pu_lfsr.eq(1), pu_end.eq(w == 1)]
        with m.Elif(s_pu):
            m.d.sync += [pu_lfsr.eq(Cat(fb, pu_lfsr[:-1])), pu_end.eq((pu_lfsr == pu_last) & (w >= 2))]

        # codes: 0 for the init's update, a served start's otherwise
        with m.If(init_req):
            m.d.sync += hold.eq(0)
        with m.Elif(upd_req):
            m.d.sync += hold.eq(self.codes)
        with m.If(go):
            m.d.sync += pending.eq(0)

        # --- frame index and kind ---
        with m.If(go):
            m.d.sync += [frame.eq(0), init_seq.eq(init_req), last_frame.eq(~init_req & (n == 1))]
        with m.Elif(step & h_next):
            m.d.sync += [
                frame.eq(frame + 1),
                last_frame.eq((frame + 1)[: len(frame)] == Mux(init_seq, 1, n - 1)),
            ]

        # --- divider: free-running outside FRAME and LDAC too (unread there, reloaded by go) ---
        div_in = self.sclk_div
        if tm.div_min > 0:  # slower clocks only: never faster than the data sheet allows
            div_in = Mux(self.sclk_div < tm.div_min, tm.div_min, self.sclk_div)
        new_lim_zero = div_in == 0
        with m.If(go):
            m.d.sync += [div_lim.eq(div_in), lim_zero.eq(new_lim_zero)]
        m.d.sync += [
            rem.eq(Mux(go | tick, Mux(go, div_in, div_lim), rem - 1)),
            tick.eq(Mux(go | tick, Mux(go, new_lim_zero, lim_zero), rem == 1)),
        ]

        # --- position in the frame ---
        with m.If(begin):
            m.d.sync += [
                half.eq(0),
                h_odd.eq(0),
                h_data.eq(1),
                h_sclk.eq(1),
                h_last_rise.eq(0),
                h_next.eq(0),
                h_seq_end.eq(0),
                f_sdin.eq(0),
                f_sclk.eq(1),
                f_sync.eq(0),
            ]
        with m.Elif(step):
            ending = half == last_half - 1
            next_next = ending & ~last_frame
            data_next = half < 2 * FRAME_BITS - 2
            sclk_next = half < 2 * FRAME_BITS - 1
            last_rise_next = half == 2 * FRAME_BITS - 2
            m.d.sync += [
                half.eq(half + 1),
                h_odd.eq(~h_odd),
                h_data.eq(data_next),
                h_sclk.eq(sclk_next),
                h_last_rise.eq(last_rise_next),
                h_next.eq(next_next),
                h_seq_end.eq(ending & last_frame),
                f_sdin.eq(next_next | (data_next & ~h_odd)),
                f_sclk.eq(next_next | sclk_next),
                f_sync.eq(next_next | last_rise_next),
            ]

        # --- the frame's word ---
        held_code = hold.as_value().word_select(frame, DAC_CODE_BITS)
        code_word = (frame << 16) | held_code
        init_word = Mux(frame[0], self.init_words[1], self.init_words[0])
        shift = step & h_data & h_odd  # a rising SCLK edge that carries a bit
        with m.If(fresh):
            m.d.sync += sreg.eq(Mux(init_seq, init_word, code_word)[: FRAME_BITS - 1])
        with m.Elif(shift):
            m.d.sync += sreg.eq(sreg << 1)

        # --- pins --- (a frame start is go, or a step with h_next)
        restart = go | h_next
        with m.If(go | (step & f_sclk)):
            # even half: falling edge (the DAC samples); odd: rising edge (the next bit); 47: SYNC
            m.d.sync += sclk.eq(restart | h_odd)
        with m.If(go | (step & f_sync)):
            m.d.sync += sync_n.eq(~restart)
        with m.If(go | (step & f_sdin)):
            m.d.sync += self.sdin.eq(~restart & sreg[-1])
        with m.If(seq_end & ~init_seq):
            m.d.sync += self.ldac_n.eq(0)
        with m.Elif(s_ldac & tick):
            m.d.sync += self.ldac_n.eq(1)

        return m
