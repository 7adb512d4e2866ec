"""Formal proofs of the cores' safety and protocol properties (``deltaservo hdl prove``).

Each :class:`Proof` is a small harness of Amaranth ``Assert``/``Assume`` around the real core
(``hdl/prove/*.py``), proved by k-induction with SymbiYosys (``smtbmc z3``) for every reachable
state, and a named ``bug``: a mutation of the core that the proof must refute with a
counterexample trace (tests/test_prove.py). The table of properties is docs/proofs.md.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from amaranth.back import rtlil

from deltaservo.hdl.prove.bus import BusHarness
from deltaservo.hdl.prove.decoder import DecoderHarness
from deltaservo.hdl.prove.runner import ProofResult, ProofToolMissing, find_tools, run_sby
from deltaservo.hdl.prove.safety import SafetyHarness
from deltaservo.hdl.prove.timing import CommandHarness, PwmHarness, TimebaseHarness

__all__ = [
    "Proof",
    "PROOFS",
    "proof_names",
    "rtlil_of",
    "prove",
    "ProofResult",
    "ProofToolMissing",
    "find_tools",
]


@dataclass(frozen=True)
class Proof:
    """One property: ``claim`` is the sentence it guarantees; ``make(bug)`` builds its harness
    (``bug`` None = the real core); ``bug`` names the mutation that must fail; ``depth`` is the
    induction length k."""

    name: str
    claim: str
    make: Callable[[str | None], object]
    bug: str
    depth: int


def _safety(check, **kw):
    return lambda bug: SafetyHarness(check, bug, **kw)


PROOFS: tuple[Proof, ...] = (
    Proof(
        "drive_needs_arm_and_commit",
        "The drive enable is on only after an arm pulse and a later applied command set, with no "
        "safe cycle since the arm: off from reset, and nothing returns after a fault without "
        "arm + commit.",
        _safety("drive_needs_arm_and_commit"),
        "drive_without_arm",
        4,
    ),
    Proof(
        "drive_off_with_safe",
        "With the strobe watchdog off, drive_enable_n is high in every cycle safe is high "
        "(e-stop and clock watchdog turn the drive off in the same clock as safe).",
        _safety("drive_off_with_safe"),
        "drive_lags_estop",
        4,
    ),
    Proof(
        "drive_off_after_strobe_trip",
        "With every input free, drive_enable_n is high in every cycle safe is high and was high "
        "the cycle before (a strobe-watchdog trip reaches the pin one clock after safe).",
        _safety("drive_off_after_strobe_trip"),
        "drive_held_on_strobe_trip",
        8,
    ),
    Proof(
        "estop_to_safe",
        "The e-stop pin low in cycle e makes safe high from cycle e + 2 "
        "(ESTOP_RESPONSE_CYCLES) for as long as it stays low.",
        _safety("estop_to_safe"),
        "three_stage_sync",
        5,
    ),
    Proof(
        "estop_filtered_to_safe",
        "With estop_filter_cycles N = 3, the pin low for N clocks ending in cycle e makes safe "
        "high from e + 2.",
        _safety("estop_to_safe", estop_filter_cycles=3),
        "filter_one_long",
        7,
    ),
    Proof(
        "estop_short_pulse_ignored",
        "With estop_filter_cycles N = 3, low pulses shorter than N clocks never set the e-stop fault.",
        _safety("estop_short_pulse_ignored", estop_filter_cycles=3),
        "filter_one_short",
        7,
    ),
    Proof(
        "clock_watchdog_trips",
        "Whatever the other inputs do, safe is high from T clocks after reset or T + 1 after the "
        "last applied set until the next one (T = 6 in the proof build).",
        _safety("clock_watchdog_trips"),
        "strobe_feeds_clock_watchdog",
        3,
    ),
    Proof(
        "faults_stay_until_cleared",
        "A fault flag falls only in the clock after clear_faults, the e-stop fault only with the "
        "synchronised pin high, the watchdog fault only with no clock-watchdog timeout standing.",
        _safety("faults_stay_until_cleared"),
        "clear_ignores_cause",
        5,
    ),
    Proof(
        "pwm_off_after_safe",
        "Every PWM output is at its off level (0, or 1 for an active-low pair) from the clock after "
        "the PWM core's safe input is high, whatever the duty, mode and dead time.",
        PwmHarness,
        "channel2_safe_level_inverted",
        3,
    ),
    Proof(
        "decoder_moves_one_per_edge",
        "The position moves by exactly one count two clocks after the filter accepts a change of "
        "A or B alone, and never otherwise (an illegal transition, A and B together, never moves it).",
        lambda bug: DecoderHarness("moves_one_per_edge", bug),
        "illegal_moves",
        12,
    ),
    Proof(
        "decoder_illegal_counted",
        "Every accepted illegal transition adds one to illegal_count, saturating at 65535.",
        lambda bug: DecoderHarness("illegal_counted", bug),
        "illegal_not_counted",
        12,
    ),
    Proof(
        "decoder_filter_holds_short_pulses",
        "With filter_cycles N = 3, a synchronised change is accepted on its N-th consecutive clock "
        "and never earlier, so a pulse shorter than the filter never moves the position.",
        lambda bug: DecoderHarness("filter_holds_short_pulses", bug),
        "filter_one_short",
        12,
    ),
    Proof(
        "strobe_every_period",
        "The strobe comes in the first cycle enable is 1, then exactly every period_cycles clocks "
        "while it stays 1 (any constant period of 2..8), never while it is 0.",
        TimebaseHarness,
        "period_plus_one",
        10,
    ),
    Proof(
        "command_atomic",
        "Every axis's active command changes on the same clock edge: to the whole set of the last "
        "commit (in the cycle applied is high) or to 0 (the cycle after zero), never otherwise.",
        lambda bug: CommandHarness("atomic", bug),
        "axis0_early",
        10,
    ),
    Proof(
        "command_needs_commit",
        "No command set is applied without a commit since the last apply edge.",
        lambda bug: CommandHarness("needs_commit", bug),
        "apply_on_strobe",
        10,
    ),
    Proof(
        "bus_rw_only_by_own_write",
        "A RW register changes only by a write to its own address (the written bytes, 2 clocks after "
        "the request; a locked one never), and a write to a read-only or locked register sets "
        "BUS_ERROR.ro_write.",
        lambda bug: BusHarness("rw_only_by_own_write", bug),
        "status_write_hits_control",
        4,
    ),
    Proof(
        "bus_answers",
        "Every Wishbone request is acknowledged exactly 2 clocks later, and an unmapped read returns "
        "0xDEADBEEF and sets BUS_ERROR.unmapped_read.",
        lambda bug: BusHarness("answers", bug),
        "unmapped_reads_zero",
        4,
    ),
)


def proof_names() -> list[str]:
    return [p.name for p in PROOFS]


def rtlil_of(harness: Any) -> str:
    """RTLIL of a harness, its free inputs as top-level ports."""
    return rtlil.convert(harness, ports=harness.inputs, emit_src=False)


def prove(
    proof: Proof,
    work: Path,
    *,
    bug: str | None = None,
    tools: dict[str, str] | None = None,
    timeout_s: float = 300.0,
) -> ProofResult:
    """Run ``proof`` (on the real core, or with ``bug`` injected) in ``work``."""
    tools = tools or find_tools()
    name = proof.name if bug is None else f"{proof.name}__{bug}"
    return run_sby(name, rtlil_of(proof.make(bug)), proof.depth, work, tools, timeout_s)
