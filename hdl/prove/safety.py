"""Proof harnesses around :class:`~deltaservo.hdl.safety.SafetyMonitor` (built as in ServoCore:
``lookahead=True``), with a short clock-watchdog timeout so induction closes in a few steps.

Every input is free (any firmware, any pin), except that ``watchdog_strobes_next`` is what
``watchdog_strobes`` holds in the next cycle (the register bank's promise, modelled by a register).
"""

from __future__ import annotations

from typing import ClassVar

from amaranth import Module, Mux, Signal
from amaranth.hdl import Assert, Assume

from deltaservo.hdl.prove.harness import ProofHarness, inner, past
from deltaservo.hdl.regmap import DEFAULT_WATCHDOG_STROBES
from deltaservo.hdl.safety import _LFSR_SEED, ESTOP_RESPONSE_CYCLES, SafetyMonitor, _lfsr_jump

__all__ = ["SafetyHarness", "PROOF_TIMEOUT_CYCLES"]

#: clock-watchdog timeout T of the proof build (the logic is the same for every T; its expiry is
#: one compare against a build-time LFSR state)
PROOF_TIMEOUT_CYCLES = 6


class SafetyHarness(ProofHarness):
    """One of the safety properties (``check``) on the real monitor; ``bug`` injects a mutation.

    ``check``:
      ``drive_needs_arm_and_commit``, ``drive_off_with_safe``, ``drive_off_after_strobe_trip``,
      ``estop_to_safe``, ``estop_short_pulse_ignored``, ``clock_watchdog_trips``,
      ``faults_stay_until_cleared``.
    """

    BUGS: ClassVar[dict[str, str]] = {
        "drive_without_arm": "an applied set turns the drive on whether armed or not",
        "drive_lags_estop": "the drive pin waits for the e-stop fault flag (one clock late)",
        "drive_held_on_strobe_trip": "the drive pin holds while the strobe watchdog's cause is high",
        "three_stage_sync": "a third e-stop synchroniser stage (one clock more than documented)",
        "filter_one_short": "the e-stop filter accepts a run one clock shorter than N",
        "filter_one_long": "the e-stop filter needs a run one clock longer than N",
        "strobe_feeds_clock_watchdog": "the sample strobe restarts the clock watchdog",
        "clear_ignores_cause": "clear_faults clears the e-stop fault while the pin is still low",
    }

    CHECKS = (
        "drive_needs_arm_and_commit",
        "drive_off_with_safe",
        "drive_off_after_strobe_trip",
        "estop_to_safe",
        "estop_short_pulse_ignored",
        "clock_watchdog_trips",
        "faults_stay_until_cleared",
    )

    def __init__(self, check: str, bug: str | None = None, *, estop_filter_cycles: int = 0):
        super().__init__(bug)
        if check not in self.CHECKS:
            raise ValueError(f"unknown safety check {check!r}")
        self.check = check
        self.estop_filter_cycles = estop_filter_cycles
        self.inputs: list = []

    def build(self, m: Module, bug: str | None) -> None:
        t_cycles = PROOF_TIMEOUT_CYCLES
        n_filter = self.estop_filter_cycles
        saf = SafetyMonitor(
            lookahead=True,
            watchdog_strobes_init=DEFAULT_WATCHDOG_STROBES,
            watchdog_timeout_cycles=t_cycles,
            estop_filter_cycles=n_filter,
        )
        cm = self.core(m, "safety", saf)

        # free inputs; the strobe-count register and its lookahead as the bank keeps them
        wd_next = Signal(16, name="wd_next")
        wd = Signal(16, init=DEFAULT_WATCHDOG_STROBES, name="wd")
        m.d.sync += wd.eq(wd_next)
        free = {"strobe": 1, "applied": 1, "seq": 32, "estop_n": 1, "clear": 1, "arm": 1}
        ins = {k: Signal(w, name=k) for k, w in free.items()}
        self.inputs += [*ins.values(), wd_next]
        m.d.comb += [getattr(saf, k).eq(v) for k, v in ins.items()]
        m.d.comb += [saf.watchdog_strobes.eq(wd), saf.watchdog_strobes_next.eq(wd_next)]
        applied, clear = ins["applied"], ins["clear"]
        den = saf.drive_enable_n

        # clocks since reset or the last applied set, saturating at T: the clock watchdog's
        # reference, with the invariants that tie the LFSR to it (proved like the rest)
        since = Signal(range(t_cycles + 1), name="since_applied")
        m.d.sync += since.eq(Mux(applied, 0, Mux(since == t_cycles, t_cycles, since + 1)))
        lfsr, tmo_cause = inner(cm, "lfsr"), inner(cm, "tmo_cause")
        with m.Switch(since):
            for k in range(t_cycles):
                with m.Case(k):
                    m.d.comb += Assert(lfsr == _lfsr_jump(_LFSR_SEED, k))
        m.d.comb += Assert(tmo_cause == (since == t_cycles))

        # --- mutations: statements appended to the core's own module override its logic ---
        if bug == "drive_without_arm":
            with cm.If(applied & ~saf.safe):
                cm.d.sync += den.eq(0)
        elif bug == "drive_lags_estop":
            with cm.If(~inner(cm, "estop_s1") & ~saf.fault_estop):
                cm.d.sync += den.eq(den)
        elif bug == "drive_held_on_strobe_trip":
            with cm.If(inner(cm, "wd_cause")):
                cm.d.sync += den.eq(den)
        elif bug == "three_stage_sync":
            s2 = Signal(init=1, name="extra_stage")
            cm.d.sync += [s2.eq(inner(cm, "estop_s1")), inner(cm, "estop_n_sync").eq(s2)]
        elif bug == "filter_one_short":
            cm.d.sync += inner(cm, "estop_cause").eq(
                ~inner(cm, "estop_s1") & (inner(cm, "run") >= n_filter - 2)
            )
        elif bug == "filter_one_long":
            cm.d.sync += inner(cm, "estop_cause").eq(~inner(cm, "estop_s1") & (inner(cm, "run") >= n_filter))
        elif bug == "strobe_feeds_clock_watchdog":
            with cm.If(ins["strobe"]):
                cm.d.sync += [lfsr.eq(_LFSR_SEED), tmo_cause.eq(0)]
        elif bug == "clear_ignores_cause":
            with cm.If(clear):
                cm.d.sync += saf.fault_estop.eq(0)

        getattr(self, "_" + self.check)(m, saf, ins, wd_next, since)

    # -- the properties ---------------------------------------------------------------------

    @staticmethod
    def _drive_needs_arm_and_commit(m, saf, ins, wd_next, since):
        # armed_ref: an arm pulse with no safe cycle after it; applied_ref: then an applied set in
        # a later cycle, again with no safe cycle after it
        armed_ref = Signal(name="armed_ref")
        applied_ref = Signal(name="applied_ref")
        m.d.sync += [
            armed_ref.eq(ins["arm"] | (armed_ref & ~saf.safe)),
            applied_ref.eq((ins["applied"] & armed_ref) | (applied_ref & ~saf.safe)),
        ]
        m.d.comb += [Assert(~saf.armed | armed_ref), Assert(saf.drive_enable_n | applied_ref)]

    @staticmethod
    def _drive_off_with_safe(m, saf, ins, wd_next, since):
        m.d.comb += [Assume(wd_next == 0), Assert(~saf.safe | saf.drive_enable_n)]

    @staticmethod
    def _drive_off_after_strobe_trip(m, saf, ins, wd_next, since):
        m.d.comb += Assert(~(saf.safe & past(m, saf.safe)) | saf.drive_enable_n)

    def _estop_to_safe(self, m, saf, ins, wd_next, since):
        # pin low for max(N, 1) consecutive clocks ending in cycle e => safe from e + 2 on
        need = max(self.estop_filter_cycles, 1)
        run = Signal(range(need + 1), name="low_run")
        m.d.sync += run.eq(Mux(ins["estop_n"], 0, Mux(run == need, need, run + 1)))
        m.d.comb += Assert(~past(m, run == need, ESTOP_RESPONSE_CYCLES - 1) | saf.safe)

    def _estop_short_pulse_ignored(self, m, saf, ins, wd_next, since):
        need = self.estop_filter_cycles
        run = Signal(range(need + 1), name="low_run")
        m.d.sync += run.eq(Mux(ins["estop_n"], 0, run + 1))
        m.d.comb += [Assume(~((run == need - 1) & ~ins["estop_n"])), Assert(~saf.fault_estop)]

    @staticmethod
    def _clock_watchdog_trips(m, saf, ins, wd_next, since):
        m.d.comb += Assert((since != PROOF_TIMEOUT_CYCLES) | saf.safe)

    @staticmethod
    def _faults_stay_until_cleared(m, saf, ins, wd_next, since):
        # e-stop fault falls at c + 1 only if clear at c and the pin was high in c - 2 (its
        # synchronised value in c); the watchdog fault only if clear at c and no timeout stood
        fell_es = past(m, saf.fault_estop) & ~saf.fault_estop
        fell_wd = past(m, saf.fault_watchdog) & ~saf.fault_watchdog
        m.d.comb += [
            Assert(~fell_es | (past(m, ins["clear"]) & past(m, ins["estop_n"], 3, init=1))),
            Assert(~fell_wd | (past(m, ins["clear"]) & past(m, since != PROOF_TIMEOUT_CYCLES))),
        ]
