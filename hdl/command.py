"""Command path: per-axis shadow registers, one atomic commit, one apply edge per update."""

from amaranth import Cat, Module, Mux, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from deltaservo.hdl.kept import kept, kept_eq

__all__ = ["CommandPath", "CommandPathParameterError"]

_U16_MAX = (1 << 16) - 1


class CommandPathParameterError(ValueError):
    """A :class:`CommandPath` constructor argument is out of range."""


class CommandPath(wiring.Component):
    """Shadow -> staged -> active command registers for ``n_axes`` axes (SQ1.15 words).

    The bus writes shadows one axis at a time; ``commit`` copies every shadow into the staged
    set on one clock edge; the staged set is copied into ``active`` on one later clock edge,
    the apply edge. ``active`` is a single register set loaded as a whole, so no output ever
    sees a mix of two updates. All registers reset to 0 (``active`` = 0 = 0 V / 0 duty).

    Parameters
    ----------
    n_axes : int >= 1
        Number of axes (command words).
    lookahead : bool, default False
        True: the apply-point compares are made one clock early into flip-flops, from the
        inputs below, so no 32-bit compare sits in front of the ``active`` clock enable. The
        outputs are then the same, clock for clock, as with False, given that
        ``phase_zero``, ``phase_plus_one_cycles`` and the write inputs hold what their
        descriptions say and that ``apply_delay_cycles`` does not change in a cycle with
        ``commit`` or the cycle before (the register bank cannot do that: its accesses are
        3 clocks apart, so a commit pulse comes at least 3 clocks after a write took effect).
        Of ``phase_cycles`` only bit 0 is then used (bit 0 of ``phase_plus_one_cycles`` is its
        inverse).

    Lookahead inputs (only with ``lookahead=True``)
    ------------------------------------------------
    phase_zero : In(1)
        ``phase_cycles == 0``.
    phase_plus_one_cycles : In(32)
        ``phase_cycles + 1``.
    apply_delay_write_lanes : In(4), apply_delay_write_data : In(32)
        The value ``apply_delay_cycles`` holds in the next cycle, in parts: byte ``k`` is
        byte ``k`` of ``apply_delay_write_data`` where bit ``k`` of the lanes is 1, else of
        ``apply_delay_cycles`` (the register bank's ``*_write_lanes``/``*_write_data``). The
        compares are made on both candidate bytes and the lanes select after, so the bus
        decode and the compare run side by side (HX8K/UP5K Fmax).

    Inputs
    ------
    wr_en, wr_axis : In(1), In(range(n_axes))
        ``wr_en`` high for one clock writes ``wr_data`` into shadow ``wr_axis``; an
        ``wr_axis >= n_axes`` write is ignored.
    wr_data : In(signed(16))
        SQ1.15 command word.
    commit : In(1)
        Pulse: staged <= all shadows (the values before this cycle's write; a write in the
        same cycle as ``commit`` belongs to the next commit). A second commit before the
        apply point replaces the staged set (last commit wins).
    seq : In(32)
        Strobe sequence number from :class:`~deltaservo.hdl.timebase.SampleTimebase`.
    phase_cycles : In(32)
        Clocks since the last strobe, from the timebase. It must step through every value
        once per period (as the timebase does); the strobe itself is not needed here.
    apply_delay_cycles : In(32)
        0 = immediate mode: commit in cycle t -> ``active`` and ``applied`` in cycle t + 2
        (staged on the edge ending t, applied on the clock after). Never late.
        d >= 1 = strobe mode: a pending staged set is applied on the edge ending the cycle
        with ``phase_cycles == d``, i.e. ``active`` changes in phase d + 1 of the period.
        A commit in a cycle with ``phase_cycles >= d`` is late: counted, and applied at the
        next period's apply point. d must be < the strobe period, else nothing is applied.

    Outputs
    -------
    active : Out(data.ArrayLayout(signed(16), n_axes))
        Command words in force. Reset 0.
    applied : Out(1)
        High in the first cycle ``active`` holds a new set (registered with it).
    applied_seq : Out(32)
        ``seq`` on the apply edge: in strobe mode the number of the period in which the set
        took effect. (In immediate mode an apply edge that ends a strobe cycle reports the
        previous number, because ``seq`` increments on that same edge.)
    late_commit_count : Out(16)
        Late commits (strobe mode only), saturating at 65535. Reset-only.
    commit_pending : Out(1)
        1 from the cycle after a commit until the cycle ``applied`` is high.
    """

    def __init__(self, n_axes, *, lookahead=False):
        if not isinstance(n_axes, int) or isinstance(n_axes, bool) or n_axes < 1:
            self._MustUse__silence = True  # a rejected instance is not an unused design
            raise CommandPathParameterError(f"n_axes must be an integer >= 1, not {n_axes!r}")
        if not isinstance(lookahead, bool):
            self._MustUse__silence = True
            raise CommandPathParameterError(f"lookahead must be True or False, not {lookahead!r}")
        self.n_axes = n_axes
        self.lookahead = lookahead
        extra = {}
        if lookahead:
            extra = {"phase_zero": In(1), "phase_plus_one_cycles": In(32),
                     "apply_delay_write_lanes": In(4), "apply_delay_write_data": In(32)}
        super().__init__(extra | {
            "wr_en": In(1),
            "wr_axis": In(range(n_axes)),
            "wr_data": In(signed(16)),
            "commit": In(1),
            "seq": In(32),
            "phase_cycles": In(32),
            "apply_delay_cycles": In(32),
            "active": Out(data.ArrayLayout(signed(16), n_axes)),
            "applied": Out(1),
            "applied_seq": Out(32),
            "late_commit_count": Out(16),
            "commit_pending": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        n = self.n_axes

        shadow = Signal(data.ArrayLayout(signed(16), n))
        staged = Signal(data.ArrayLayout(signed(16), n))

        for axis in range(n):
            with m.If(self.wr_en & (self.wr_axis == axis)):
                m.d.sync += shadow[axis].eq(self.wr_data)

        if self.lookahead:
            # Registered one clock early. Next cycle's phase is phase + 1 unless it returns to 0,
            # which `phase_zero` then shows; at phase 0 neither compare can hold for d >= 1, and
            # for d = 0 both only matter behind `immediate`.
            delay_is_zero = Signal()
            match_next = Signal()
            reached_next = Signal()
            plus_one, stored = self.phase_plus_one_cycles, self.apply_delay_cycles
            # bit 0 of phase + 1 is ~phase[0]: the inverse of a flip-flop that resets to 0, which
            # the compare LUTs absorb (plus_one[0] resets to 1, so iCE40 stores it inverted behind
            # a LUT of its own); for the byte compares only, the >= below keeps plus_one
            eq_plus_one = Cat(~self.phase_cycles[0], plus_one[1:])
            written, lanes = self.apply_delay_write_data, self.apply_delay_write_lanes
            zero_lanes, match_lanes = [], []
            for k in range(4):  # compare both candidates per byte, select by the lane after
                b = slice(8 * k, 8 * k + 8)
                zero_lanes.append(kept(m, f"zero_lane{k}", Mux(lanes[k], kept_eq(m, f"zero_w{k}", written[b], 0),
                                                               kept_eq(m, f"zero_s{k}", stored[b], 0))))
                match_lanes.append(kept(m, f"match_lane{k}", Mux(lanes[k], kept_eq(m, f"match_w{k}", eq_plus_one[b], written[b]),
                                                                 kept_eq(m, f"match_s{k}", eq_plus_one[b], stored[b]))))
            # d is stable around a commit, the only user, so the current d is the next one. The
            # 32-bit >= as two 16-bit halves side by side (two short carry chains, not one long).
            hi, lo = slice(16, 32), slice(0, 16)
            hi_gt = kept(m, "reached_hi_gt", plus_one[hi] > stored[hi])
            hi_eq = kept_eq(m, "reached_hi_eq", plus_one[hi], stored[hi])
            lo_ge = kept(m, "reached_lo_ge", plus_one[lo] >= stored[lo])
            m.d.sync += [
                delay_is_zero.eq(Cat(*zero_lanes).all()),
                match_next.eq(Cat(*match_lanes).all()),
                reached_next.eq(hi_gt | (hi_eq & lo_ge)),
            ]
            immediate = delay_is_zero
            at_apply_point = ~self.phase_zero & match_next
            past_apply_point = ~self.phase_zero & reached_next
        else:
            immediate = self.apply_delay_cycles == 0
            at_apply_point = self.phase_cycles == self.apply_delay_cycles
            past_apply_point = self.phase_cycles >= self.apply_delay_cycles
        apply_now = self.commit_pending & (immediate | at_apply_point)

        m.d.sync += self.applied.eq(apply_now)
        with m.If(apply_now):
            m.d.sync += [
                self.active.eq(staged),
                self.applied_seq.eq(self.seq),
                self.commit_pending.eq(0),
            ]

        # A commit in the apply cycle still stages (the apply above used the old staged set).
        with m.If(self.commit):
            m.d.sync += [staged.eq(shadow), self.commit_pending.eq(1)]
            late = ~immediate & past_apply_point
            with m.If(late & (self.late_commit_count != _U16_MAX)):
                m.d.sync += self.late_commit_count.eq(self.late_commit_count + 1)

        return m
