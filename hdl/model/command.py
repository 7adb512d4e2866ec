"""Model of :class:`~deltaservo.hdl.command.CommandPath`: shadows, one commit, one apply edge."""

from __future__ import annotations

from collections.abc import Callable

from deltaservo.common.bits import sign_extend
from deltaservo.hdl.formats import COMMAND_BITS
from deltaservo.hdl.model.records import NEVER, U16_MAX
from deltaservo.hdl.model.timebase import TimebaseModel

__all__ = ["CommandPathModel", "COMMAND_MASK"]

#: the bits of one COMMAND word
COMMAND_MASK = (1 << COMMAND_BITS) - 1


def _signed_command(word: int) -> int:
    return sign_extend(word, COMMAND_BITS)


class CommandPathModel:
    """Shadow -> staged -> active command sets (signed SQ1.15 per axis), in lookahead mode.

    ``apply_delay_cycles`` is the APPLY_DELAY_CYCLES value in force (the core changes it
    ``APPLY_DELAY_LATENCY_CYCLES`` after the bank does). ``before_apply(cycle)`` is called just
    before ``active`` takes a new set in ``cycle``, so a lazy user of ``active`` (the PWM) can
    catch up on the outgoing one. ``active_changes`` logs ``(cycle, active set from it)``.
    """

    __slots__ = (
        "n_axes",
        "apply_delay_cycles",
        "before_apply",
        "shadow_writes",
        "staged",
        "active",
        "commit_pending",
        "applied",
        "applied_seq",
        "late_commit_count",
        "active_changes",
    )

    def __init__(self, n_axes: int, apply_delay_cycles: int, before_apply: Callable[[int], None] | None):
        self.n_axes = n_axes
        self.apply_delay_cycles = apply_delay_cycles
        self.before_apply = before_apply
        # per axis [shadow before the last write, shadow after it, cycle the bank took that write]
        self.shadow_writes = [[0, 0, 0] for _ in range(n_axes)]
        self.staged: tuple[int, ...] = (0,) * n_axes
        self.active: tuple[int, ...] = (0,) * n_axes
        self.commit_pending = 0
        self.applied = 0  # the applied pulse, high in the cycle after an apply edge
        self.applied_seq = 0
        self.late_commit_count = 0
        self.active_changes: list[tuple[int, tuple[int, ...]]] = []

    def write_shadow(self, axis: int, word: int, cycle: int) -> None:
        """The bank holds COMMAND ``word`` of ``axis`` from ``cycle`` (the shadow from ``cycle + 1``)."""
        w = self.shadow_writes[axis]
        w[0] = w[1] if cycle - 1 >= w[2] else w[0]  # the shadow in `cycle`, before this write
        w[1], w[2] = word, cycle

    def _shadow(self, axis, cycle):
        w = self.shadow_writes[axis]
        return w[1] if cycle - 1 >= w[2] else w[0]

    def next_event(self, now: int, timebase: TimebaseModel) -> float:
        """The first cycle >= ``now`` with an apply edge or ``applied`` pulse (NEVER: none)."""
        if self.applied:
            return now
        if not self.commit_pending:
            return NEVER
        delay, phase = self.apply_delay_cycles, timebase.phase_cycles
        if delay == 0 or phase == delay:
            return now
        if timebase.enable and phase < delay <= timebase.last_phase:
            return now + delay - phase
        return NEVER

    def zero(self, now: int) -> None:
        """``zero`` (the safe state) in cycle ``now``: ``active`` is 0 from ``now + 1`` (a set
        applied in ``now`` is dropped)."""
        if not any(self.active):
            return
        if self.before_apply is not None:
            self.before_apply(now + 1)
        zeros = self.active = (0,) * self.n_axes
        log = self.active_changes
        if log and log[-1][0] == now + 1:
            log.pop()
        if not log or log[-1][1] != zeros:
            log.append((now + 1, zeros))

    def step(self, now: int, phase_cycles: int, seq: int, commit: int) -> None:
        """The registers of cycle ``now + 1`` from the timebase's ``phase_cycles`` and ``seq``
        and the ``commit`` pulse of cycle ``now``."""
        delay = self.apply_delay_cycles
        apply_now = self.commit_pending and (delay == 0 or phase_cycles == delay)
        if apply_now:
            if self.before_apply is not None:
                self.before_apply(now + 1)
            self.active = self.staged
            self.applied_seq = seq
            self.commit_pending = 0
            self.active_changes.append((now + 1, self.active))
        self.applied = int(bool(apply_now))
        if commit:
            self.staged = tuple(_signed_command(self._shadow(i, now)) for i in range(self.n_axes))
            self.commit_pending = 1
            if delay != 0 and phase_cycles >= delay and self.late_commit_count != U16_MAX:
                self.late_commit_count += 1
