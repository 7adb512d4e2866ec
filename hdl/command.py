"""Command path: per-axis shadow registers, one atomic commit, one apply edge per update."""

from amaranth import C, Cat, Module, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from deltaservo.common.numbers import is_int
from deltaservo.hdl.kept import kept, kept_eq

__all__ = ["CommandPath", "CommandPathParameterError", "APPLY_DELAY_LATENCY_CYCLES"]

#: Clocks from a new ``apply_delay_cycles`` input value to the apply-point logic using it.
APPLY_DELAY_LATENCY_CYCLES = 1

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
        outputs are the same, clock for clock, as with False, given that ``phase_zero`` and
        ``phase_plus_one_cycles`` hold what their descriptions say. Of ``phase_cycles`` only
        bit 0 is then used (bit 0 of ``phase_plus_one_cycles`` is its inverse).

    Lookahead inputs (only with ``lookahead=True``)
    ------------------------------------------------
    phase_zero : In(1)
        ``phase_cycles == 0``.
    phase_plus_one_cycles : In(32)
        ``phase_cycles + 1``.
    apply_delay_next : In(32)
        The value ``apply_delay_cycles`` holds in the next cycle (the register bank's
        ``*_next`` port): its inverse is kept in flip-flops for the ``>=`` compare. (A
        commit in cycle 1 of a simulation without reset is tested for lateness against an
        undefined delay; the register bank cannot commit before cycle 2.)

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
    zero : In(1)
        1 (the safe state): ``active`` is loaded with 0 on the edge ending the cycle, so it is 0
        from the next cycle on and stays 0 until a set is applied with ``zero`` = 0 (an apply
        while ``zero`` is 1 still pulses ``applied`` and records ``applied_seq``, but its set is
        dropped): nothing returns by itself after the safe state ends.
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
        The d in force in a cycle is the input of the cycle before
        (``APPLY_DELAY_LATENCY_CYCLES`` = 1), in both modes: the lookahead compares then take
        it straight from the bank's flip-flops (UP5K Fmax).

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
        if not is_int(n_axes) or n_axes < 1:
            self._MustUse__silence = True  # a rejected instance is not an unused design
            raise CommandPathParameterError(f"n_axes must be an integer >= 1, not {n_axes!r}")
        if not isinstance(lookahead, bool):
            self._MustUse__silence = True
            raise CommandPathParameterError(f"lookahead must be True or False, not {lookahead!r}")
        self.n_axes = n_axes
        self.lookahead = lookahead
        extra = {}
        if lookahead:
            extra = {"phase_zero": In(1), "phase_plus_one_cycles": In(32), "apply_delay_next": In(32)}
        super().__init__(
            extra
            | {
                "wr_en": In(1),
                "wr_axis": In(range(n_axes)),
                "wr_data": In(signed(16)),
                "commit": In(1),
                "zero": In(1),
                "seq": In(32),
                "phase_cycles": In(32),
                "apply_delay_cycles": In(32),
                "active": Out(data.ArrayLayout(signed(16), n_axes)),
                "applied": Out(1),
                "applied_seq": Out(32),
                "late_commit_count": Out(16),
                "commit_pending": Out(1),
            }
        )

    def elaborate(self, platform):
        m = Module()
        n = self.n_axes

        shadow = Signal(data.ArrayLayout(signed(16), n))
        staged = Signal(data.ArrayLayout(signed(16), n))

        for axis in range(n):
            with m.If(self.wr_en & (self.wr_axis == axis)):
                m.d.sync += shadow[axis].eq(self.wr_data)

        if self.lookahead:
            # Registered one clock early, from this cycle's input: the d in force next cycle.
            # Next cycle's phase is phase + 1 unless it returns to 0, which `phase_zero` then
            # shows; at phase 0 neither compare can hold for d >= 1, and for d = 0 both only
            # matter behind `immediate`.
            delay_is_zero = Signal()
            match_next = Signal()
            reached_next = Signal()
            plus_one, d = self.phase_plus_one_cycles, self.apply_delay_cycles
            # bit 0 of phase + 1 is ~phase[0]: the inverse of a flip-flop that resets to 0, which
            # the compare LUTs absorb (plus_one[0] resets to 1, so iCE40 stores it inverted behind
            # a LUT of its own); the >= below keeps plus_one
            eq_plus_one = Cat(~self.phase_cycles[0], plus_one[1:])
            # plus_one >= d from ~d in flip-flops of its own: the carry chains then start at
            # flip-flops (no inverter LUT in front), and yosys does not merge the == below into
            # the >='s adder (which would put two LUTs in front of the equality tree). The 32 bits
            # as two 16-bit halves side by side (two short carry chains, not one long):
            # hi > d_hi is the carry of hi + ~d_hi, lo >= d_lo that of lo + ~d_lo + 1.
            # No reset (a reset-1 flip-flop is stored inverted on iCE40, a LUT behind it): loaded
            # every clock, also during reset; only in cycle 0 of a simulation without reset does
            # it not yet hold ~d, which matters to a commit in cycle 1 alone.
            d_inv = Signal(32, reset_less=True)
            m.d.sync += d_inv.eq(~self.apply_delay_next)
            hi, lo = slice(16, 32), slice(0, 16)
            hi_gt = kept(m, "reached_hi_gt", (plus_one[hi] + d_inv[hi])[16])
            hi_eq = kept_eq(m, "reached_hi_eq", plus_one[hi], ~d_inv[hi])
            lo_ge = kept(m, "reached_lo_ge", (Cat(C(1, 1), plus_one[lo]) + Cat(C(1, 1), d_inv[lo]))[17])
            m.d.sync += [
                delay_is_zero.eq(kept_eq(m, "delay_zero", d, 0)),
                match_next.eq(kept_eq(m, "match", eq_plus_one, d)),
                reached_next.eq(hi_gt | (hi_eq & lo_ge)),
            ]
            immediate = delay_is_zero
            at_apply_point = ~self.phase_zero & match_next
            past_apply_point = ~self.phase_zero & reached_next
        else:
            d = Signal(32)  # the d in force: the input of the cycle before
            m.d.sync += d.eq(self.apply_delay_cycles)
            immediate = d == 0
            at_apply_point = self.phase_cycles == d
            past_apply_point = self.phase_cycles >= d
        apply_now = self.commit_pending & (immediate | at_apply_point)

        m.d.sync += self.applied.eq(apply_now)
        with m.If(apply_now):
            m.d.sync += [
                self.active.eq(staged),
                self.applied_seq.eq(self.seq),
                self.commit_pending.eq(0),
            ]
        with m.If(self.zero):
            m.d.sync += self.active.eq(0)

        # A commit in the apply cycle still stages (the apply above used the old staged set).
        with m.If(self.commit):
            m.d.sync += [staged.eq(shadow), self.commit_pending.eq(1)]
            late = ~immediate & past_apply_point
            with m.If(late & (self.late_commit_count != _U16_MAX)):
                m.d.sync += self.late_commit_count.eq(self.late_commit_count + 1)

        return m
