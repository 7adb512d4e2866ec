"""Proof harnesses around :class:`~deltaservo.hdl.timebase.SampleTimebase`,
:class:`~deltaservo.hdl.command.CommandPath` (built as in ServoCore: ``lookahead=True``, fed by
the real timebase) and :class:`~deltaservo.hdl.pwm.CenterAlignedPwm`.

The strobe period is a free constant of 2..8 clocks (induction then closes within a period; the
logic does not depend on the width of the value). Every other input is free, except as noted.
"""

from __future__ import annotations

from typing import ClassVar

from amaranth import Const, Module, Mux, Signal, signed
from amaranth.hdl import Assert, Assume
from amaranth.lib import data

from deltaservo.hdl.command import CommandPath
from deltaservo.hdl.prove.harness import ProofHarness, inner, past
from deltaservo.hdl.pwm import CenterAlignedPwm
from deltaservo.hdl.timebase import SampleTimebase

__all__ = ["TimebaseHarness", "CommandHarness", "PwmHarness", "MAX_PROOF_PERIOD_CYCLES", "PROOF_AXES"]

#: largest strobe period the proofs range over
MAX_PROOF_PERIOD_CYCLES = 8
#: axes of the command-path proofs (the default build)
PROOF_AXES = 3


def _period(m: Module, harness: list) -> Signal:
    """A free strobe period, constant over the run, in 2..MAX_PROOF_PERIOD_CYCLES."""
    period = Signal(32, name="period_cycles")
    harness.append(period)
    started = past(m, Const(1, 1))
    m.d.comb += [
        Assume((period >= 2) & (period <= MAX_PROOF_PERIOD_CYCLES)),
        Assume(~started | (period == past(m, period))),
    ]
    return period


class TimebaseHarness(ProofHarness):
    """The strobe comes in the first enabled cycle, then exactly every ``period_cycles`` clocks
    while ``enable`` stays 1, and never while it is 0."""

    BUGS: ClassVar[dict[str, str]] = {
        "period_plus_one": "the period's last phase latched as period_cycles instead of period - 1",
    }

    def __init__(self, bug: str | None = None):
        super().__init__(bug)
        self.inputs: list = []

    def build(self, m: Module, bug: str | None) -> None:
        tb = SampleTimebase()
        cm = self.core(m, "timebase", tb)
        period = _period(m, self.inputs)
        enable, irq_ack = Signal(name="enable"), Signal(name="irq_ack")
        self.inputs += [enable, irq_ack]
        m.d.comb += [tb.period_cycles.eq(period), tb.enable.eq(enable), tb.irq_ack.eq(irq_ack)]
        if bug == "period_plus_one":
            with cm.If(tb.strobe):
                cm.d.sync += inner(cm, "last_phase").eq(period)

        en_q = past(m, enable)
        seen = Signal(name="strobe_seen")
        with m.If(tb.strobe):
            m.d.sync += seen.eq(1)
        since = Signal(range(MAX_PROOF_PERIOD_CYCLES + 1), name="since_strobe")
        m.d.sync += since.eq(Mux(tb.strobe, 0, Mux(since == MAX_PROOF_PERIOD_CYCLES, since, since + 1)))
        m.d.comb += [
            Assert(~(enable & ~en_q) | tb.strobe),
            Assert(~(enable & en_q) | (tb.strobe == (since == period - 1))),
            Assert(enable | ~tb.strobe),
            # invariants: the latched last phase, the incrementer's carry mirror
            Assert(~seen | (inner(cm, "last_phase") == period - 1)),
            Assert(inner(cm, "lo_wraps") == (tb.phase_plus_one_cycles[:16] == 0xFFFF)),
            Assert(tb.phase_cycles < period),
            # the lookahead outputs hold what they promise
            Assert(tb.phase_zero == (tb.phase_cycles == 0)),
            Assert(tb.phase_plus_one_cycles == tb.phase_cycles + 1),
        ]


class CommandHarness(ProofHarness):
    """``check``: ``atomic`` (every axis's active command changes on one clock edge, to the set of
    the last commit or to 0) or ``needs_commit`` (no apply without a commit)."""

    BUGS: ClassVar[dict[str, str]] = {
        "axis0_early": "axis 0's active command is loaded at the commit, before the apply edge",
        "apply_on_strobe": "every strobe applies, commit or not",
    }
    CHECKS = ("atomic", "needs_commit")

    def __init__(self, check: str, bug: str | None = None):
        super().__init__(bug)
        if check not in self.CHECKS:
            raise ValueError(f"unknown command check {check!r}")
        self.check = check
        self.inputs: list = []

    def build(self, m: Module, bug: str | None) -> None:
        n = PROOF_AXES
        m.submodules.timebase = tb = SampleTimebase()
        cmd = CommandPath(n, lookahead=True)
        cm = self.core(m, "command", cmd)
        period = _period(m, self.inputs)
        free = {"wr_en": 1, "wr_axis": 2, "wr_data": signed(16), "commit": 1, "zero": 1, "delay_next": 32}
        ins = {k: Signal(w, name=k) for k, w in free.items()}
        self.inputs += list(ins.values())
        delay = Signal(32, name="apply_delay_cycles")  # the bank's register behind its lookahead
        m.d.sync += delay.eq(ins["delay_next"])
        # the bank cannot commit before cycle 2 (CommandPath's lookahead note)
        cycle = Signal(2, name="cycle")
        m.d.sync += cycle.eq(Mux(cycle == 3, 3, cycle + 1))
        m.d.comb += Assume((cycle >= 2) | ~ins["commit"])
        m.d.comb += [
            tb.period_cycles.eq(period),
            tb.enable.eq(1),
            cmd.wr_en.eq(ins["wr_en"]),
            cmd.wr_axis.eq(ins["wr_axis"]),
            cmd.wr_data.eq(ins["wr_data"]),
            cmd.commit.eq(ins["commit"]),
            cmd.zero.eq(ins["zero"]),
            cmd.seq.eq(tb.seq),
            cmd.phase_cycles.eq(tb.phase_cycles),
            cmd.apply_delay_cycles.eq(delay),
            cmd.phase_zero.eq(tb.phase_zero),
            cmd.phase_plus_one_cycles.eq(tb.phase_plus_one_cycles),
            cmd.apply_delay_next.eq(ins["delay_next"]),
        ]
        lay = data.ArrayLayout(signed(16), n)
        shadow, staged = lay(inner(cm, "shadow")), lay(inner(cm, "staged"))
        if bug == "axis0_early":
            with cm.If(ins["commit"]):
                cm.d.sync += cmd.active[0].eq(shadow[0])
        elif bug == "apply_on_strobe":
            with cm.If(tb.strobe):
                cm.d.sync += [cmd.applied.eq(1), cmd.active.eq(staged)]

        # reference: the shadows as written, the set of the last commit, and whether a commit
        # is waiting for an apply edge (pend; an apply edge at the end of t shows as applied(t+1)
        # and takes the commits up to t - 1)
        ref_shadow = Signal(lay, name="ref_shadow")
        ref_staged = Signal(lay, name="ref_staged")
        for i in range(n):
            with m.If(ins["wr_en"] & (ins["wr_axis"] == i)):
                m.d.sync += ref_shadow[i].eq(ins["wr_data"])
        with m.If(ins["commit"]):
            m.d.sync += ref_staged.eq(ref_shadow)
        pend_q = Signal(name="pend_q")
        pend = Signal(name="pend")
        m.d.comb += pend.eq(past(m, ins["commit"]) | (pend_q & ~cmd.applied))
        m.d.sync += pend_q.eq(pend)
        m.d.comb += [
            Assert(shadow.as_value() == ref_shadow.as_value()),
            Assert(staged.as_value() == ref_staged.as_value()),
            Assert(cmd.commit_pending == pend),
        ]

        act = cmd.active.as_value()
        was_zero = past(m, ins["zero"])
        if self.check == "atomic":
            m.d.comb += [
                Assert((act == past(m, act)) | cmd.applied | was_zero),
                Assert(~was_zero | (act == 0)),
                Assert(~(cmd.applied & ~was_zero) | (act == past(m, ref_staged.as_value()))),
            ]
        else:
            m.d.comb += Assert(~cmd.applied | pend_q)


class PwmHarness(ProofHarness):
    """Every PWM output is at its off level (0, or 1 for an active-low pair) from the clock after
    ``safe`` is high; all inputs free, pair 1 active low."""

    BUGS: ClassVar[dict[str, str]] = {
        "channel2_safe_level_inverted": "safe drives channel 2's high side to 1 (the active-low off level)",
    }

    ACTIVE_LOW = 0b010

    def __init__(self, bug: str | None = None):
        super().__init__(bug)
        self.inputs: list = []

    def build(self, m: Module, bug: str | None) -> None:
        pwm = CenterAlignedPwm(PROOF_AXES, active_low=self.ACTIVE_LOW)
        cm = self.core(m, "pwm", pwm)
        free = {"top_cycles": 16, "duty": 16 * PROOF_AXES, "mode": 1, "deadtime_cycles": 8, "safe": 1}
        ins = {k: Signal(w, name=k) for k, w in free.items()}
        self.inputs += list(ins.values())
        m.d.comb += [getattr(pwm, k).eq(v) for k, v in ins.items()]
        if bug == "channel2_safe_level_inverted":
            with cm.If(pwm.safe):
                cm.d.sync += pwm.pwm_h[2].eq(1)
        was_safe = past(m, ins["safe"])
        m.d.comb += Assert(~was_safe | ((pwm.pwm_h == self.ACTIVE_LOW) & (pwm.pwm_l == self.ACTIVE_LOW)))
