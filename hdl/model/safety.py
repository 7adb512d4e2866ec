"""Model of :class:`~deltaservo.hdl.safety.SafetyMonitor`: watchdogs (strobes and clocks), e-stop
(and its filter), sticky faults, the armed drive enable."""

from __future__ import annotations

from deltaservo.hdl.model.records import NEVER, SYNC_STAGES, U16_MAX

__all__ = ["SafetyMonitorModel"]


class SafetyMonitorModel:
    """The monitor's registers, its e-stop synchroniser and the drive enable log.

    ``watchdog_strobes`` is the WATCHDOG_STROBES value in force (the core changes it
    ``WATCHDOG_STROBES_LATENCY_CYCLES`` after the bank does). ``safe_before`` is ServoCore's
    ``safe_d`` register (``safe`` one cycle earlier), whose rise owes the DACs a 0 V update.
    The clock watchdog's cause holds from ``timeout_at`` (T after reset, T + 1 after the last
    applied set). ``armed`` and ``drive_on`` are 0 whenever ``safe`` is 1 (kept so by
    :meth:`log_drive_enable`). ``drive_enable_changes`` logs ``(cycle, drive on from it)``
    (the ``drive_enable_n`` pin is its inverse).
    """

    __slots__ = (
        "watchdog_strobes",
        "missed_strobes",
        "fed",
        "fault_watchdog",
        "fault_estop",
        "fault_seq",
        "safe_before",
        "estop_events",
        "next_estop",
        "next_estop_cycle",
        "estop_sync",
        "last_raw_estop_cycle",
        "drive_enable_changes",
        "logged_on",
        "timeout_cycles",
        "timeout_at",
        "armed",
        "drive_on",
        "raw_estop",
        "estop_filter_cycles",
    )

    def __init__(self, watchdog_strobes: int, timeout_cycles: int, estop_filter_cycles: int = 0):
        self.watchdog_strobes = watchdog_strobes
        self.missed_strobes = 0  # consecutive periods ended without an applied commit
        self.fed = 1  # an applied commit (or reset) in the running period
        self.fault_watchdog = self.fault_estop = 0
        self.fault_seq = 0
        self.safe_before = 0
        self.estop_events: list[tuple[int, int]] = []  # (synchronised cycle, estop_n level from it)
        self.next_estop = 0  # index of the first event not yet in estop_sync
        self.next_estop_cycle: float = NEVER  # ... and its cycle
        self.estop_sync = 1  # estop_n at the synchroniser's output
        self.last_raw_estop_cycle = -1
        self.raw_estop: list[tuple[int, int]] = []  # before the filter
        self.estop_filter_cycles = estop_filter_cycles
        self.timeout_cycles = timeout_cycles
        self.timeout_at = timeout_cycles
        self.armed = self.drive_on = 0
        self.drive_enable_changes: list[tuple[int, int]] = [(0, 0)]
        self.logged_on = 0

    def add_estop(self, cycle: int, estop_n: int) -> None:
        """Raw ``estop_n`` level from ``cycle`` on (the same cycle again replaces it)."""
        raw = self.raw_estop
        c = cycle + SYNC_STAGES
        if raw and raw[-1][0] == c:
            raw.pop()
        raw.append((c, estop_n & 1))
        self.last_raw_estop_cycle = cycle
        n_f = self.estop_filter_cycles
        if n_f < 2:
            events = raw
        else:  # a low run counts from its N-th clock; shorter runs vanish (the consumed prefix stays)
            events, level, since = [], 1, 0
            for at, v in raw:
                if v == level:
                    continue
                if v == 0:
                    since = at
                elif at - since >= n_f:
                    events += [(since + n_f - 1, 0), (at, 1)]
                level = v
            if level == 0:
                events.append((since + n_f - 1, 0))
        self.estop_events = events
        i = self.next_estop
        self.next_estop_cycle = events[i][0] if i < len(events) else NEVER

    def safe(self, now: int) -> int:
        """The ``safe`` output in cycle ``now`` (the current cycle)."""
        wd_n = self.watchdog_strobes
        wd_cause = wd_n != 0 and self.missed_strobes >= wd_n
        return int(
            bool(
                self.fault_watchdog
                or self.fault_estop
                or wd_cause
                or now >= self.timeout_at
                or not self.estop_sync
            )
        )

    def next_event(self, now: int) -> float:
        """The first cycle >= ``now`` in which a step changes something (NEVER: none), given
        no strobe, apply or clear before it (those are the other cores' events)."""
        wd_n = self.watchdog_strobes
        if wd_n == 0:
            if self.missed_strobes or not self.fed:
                return now  # a disabled watchdog resets its count and feeds itself
            wd_cause = False
        else:
            wd_cause = self.missed_strobes >= wd_n
        estop = not self.estop_sync
        timeout = now >= self.timeout_at
        if ((wd_cause or timeout) and not self.fault_watchdog) or (estop and not self.fault_estop):
            return now
        safe = self.fault_watchdog or self.fault_estop or wd_cause or timeout or estop
        if bool(safe) != bool(self.safe_before):
            return now
        return self.next_estop_cycle if timeout else min(self.next_estop_cycle, self.timeout_at)

    def step(self, now: int, strobe: int, applied: int, seq: int, clear: int) -> tuple[bool, bool]:
        """The registers of cycle ``now + 1`` from the ``strobe``, ``applied`` and ``clear``
        pulses and ``seq`` of cycle ``now``; returns ``(safe, safe rises)`` of cycle ``now``.
        (``armed`` and the drive follow in :meth:`step_drive` once cycle ``now + 1`` is known.)"""
        wd_n = self.watchdog_strobes
        wd_on = wd_n != 0
        missed, fed = self.missed_strobes, self.fed
        wd_cause = (wd_on and missed >= wd_n) or now >= self.timeout_at
        if applied:  # the clock watchdog restarts
            self.timeout_at = now + 1 + self.timeout_cycles
        estop = not self.estop_sync
        any_fault = self.fault_watchdog or self.fault_estop
        safe = bool(any_fault or wd_cause or estop)
        if not any_fault and (wd_cause or estop):
            self.fault_seq = seq
        if wd_cause:
            self.fault_watchdog = 1
        elif clear:
            self.fault_watchdog = 0
        if estop:
            self.fault_estop = 1
        elif clear:
            self.fault_estop = 0
        if not wd_on or applied:  # wd_cause above includes the clock watchdog's
            self.missed_strobes = 0
        elif strobe and not fed and missed != U16_MAX:
            self.missed_strobes = missed + 1
        if not wd_on:
            self.fed = 1
        elif strobe:
            self.fed = 0
        elif applied:
            self.fed = 1
        safe_rise = safe and not self.safe_before
        self.safe_before = int(safe)
        return safe, safe_rise

    def sync_estop(self, now: int) -> None:
        """Bring the synchroniser's output to cycle ``now`` (the core calls this from the
        ``next_estop_cycle`` on)."""
        events, i = self.estop_events, self.next_estop
        while i < len(events) and events[i][0] <= now:
            self.estop_sync = events[i][1]
            i += 1
        self.next_estop = i
        self.next_estop_cycle = events[i][0] if i < len(events) else NEVER

    def step_drive(self, now: int, arm: int, applied: int) -> None:
        """``armed`` and the drive in cycle ``now`` from the ``arm`` and ``applied`` pulses of
        cycle ``now - 1`` (an applied set that found the monitor armed turns the drive on); then
        :meth:`log_drive_enable`."""
        armed_before = self.armed
        self.armed = int(armed_before or bool(arm))
        self.drive_on = int(self.drive_on or bool(armed_before and applied))
        self.log_drive_enable(now)

    def log_drive_enable(self, now: int) -> None:
        """Disarm on the safe state and log the drive level if it changed (the core calls this
        whenever it may have)."""
        if self.fault_watchdog or self.fault_estop or now >= self.timeout_at or not self.estop_sync:
            self.armed = self.drive_on = 0  # the strobe watchdog through its fault flag only
        if self.drive_on != self.logged_on:
            self.logged_on = self.drive_on
            self.drive_enable_changes.append((now, self.drive_on))
