"""Model of :class:`~deltaservo.hdl.timebase.SampleTimebase`: strobe, sequence number, irq."""

from __future__ import annotations

from deltaservo.hdl.model.records import NEVER, U16_MAX, U32_MASK

__all__ = ["TimebaseModel"]


class TimebaseModel:
    """The timebase's registers; the core steps them (:meth:`step`) or jumps over quiet cycles.

    ``enable`` and ``period_cycles`` are the CONTROL.enable and SAMPLE_PERIOD_CYCLES words the
    bank drives into it. ``last_phase`` is the phase of the running period's last cycle
    (``period_cycles - 1`` as sampled on its strobe, at least 1).
    """

    __slots__ = (
        "enable",
        "period_cycles",
        "phase_cycles",
        "last_phase",
        "seq",
        "irq",
        "irq_overrun_count",
        "irq_changes",
    )

    def __init__(self, enable: int, period_cycles: int):
        self.enable = enable
        self.period_cycles = period_cycles
        self.phase_cycles = 0
        self.last_phase = 1
        self.seq = 0
        self.irq = 0
        self.irq_overrun_count = 0
        self.irq_changes: list[tuple[int, int]] = [(0, 0)]  # (cycle, irq level from it)

    def strobe(self) -> bool:
        """The strobe output in the current cycle."""
        return bool(self.enable) and self.phase_cycles == 0

    def next_strobe_cycle(self, now: int) -> int:
        """The cycle of the next strobe (>= ``now``) while ``enable`` holds."""
        phase = self.phase_cycles
        return now if phase == 0 else now + self.last_phase - phase + 1

    def next_event(self, now: int) -> float:
        """The first cycle >= ``now`` in which a step changes more than the phase (NEVER: none)."""
        phase = self.phase_cycles
        if self.enable:
            return now if phase == 0 else now + self.last_phase - phase + 1
        return now if phase != 0 else NEVER  # disabled: the phase returns to 0

    def jump(self, cycles: int) -> None:
        """``cycles`` quiet cycles (no strobe among them, nothing but the phase changes)."""
        if self.enable:
            phase = self.phase_cycles + cycles
            self.phase_cycles = 0 if phase == self.last_phase + 1 else phase

    def step(self, now: int, strobe: int, irq_ack: int) -> None:
        """The registers of cycle ``now + 1`` (``strobe`` from :meth:`strobe` in ``now``)."""
        phase = self.phase_cycles
        self.phase_cycles = 0 if not self.enable or phase == self.last_phase else phase + 1
        if strobe:
            p = self.period_cycles
            self.last_phase = 1 if p < 2 else p - 1
            self.seq = (self.seq + 1) & U32_MASK
            if self.irq and not irq_ack and self.irq_overrun_count != U16_MAX:
                self.irq_overrun_count += 1
            if not self.irq:
                self.irq = 1
                self.irq_changes.append((now + 1, 1))
        elif irq_ack and self.irq:
            self.irq = 0
            self.irq_changes.append((now + 1, 0))
