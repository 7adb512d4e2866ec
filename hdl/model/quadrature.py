"""Model of one :class:`~deltaservo.hdl.quadrature.QuadratureDecoder`, resolved lazily.

The decoder keeps the raw pin changes it is given and works out its filter stage only when its
outputs are latched (strobe) or touched (clear, index arm): clean quadrature (one of A/B
changing, the same pin again no sooner than the filter length) is summed in bulk from prefix
sums; glitches, illegal steps, index changes and filter changes take an exact per-event path.
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Sequence

from deltaservo.hdl.model.records import NEVER, SYNC_STAGES, U16_MAX, U32_MASK
from deltaservo.hdl.quadrature import INDEX_LATCH_CYCLES, SETTLE_CYCLES

__all__ = ["QuadratureDecoderModel"]

#: a cycle long before any other (the "last change" of a pin that never changed)
_LONG_AGO = -(1 << 40)
# Gray-code phase of the (A, B) levels (bit 0 = A, bit 1 = B)
_PHASE = {0b00: 0, 0b01: 1, 0b11: 2, 0b10: 3}
#: _GRAY_STEP[before][after]: +1 when A leads B, -1 when B leads, 0 when both changed
_GRAY_STEP = [[{1: 1, 3: -1}.get((_PHASE[b] - _PHASE[a]) % 4, 0) for b in range(4)] for a in range(4)]


class QuadratureDecoderModel:
    """One decoder's state from the raw pin change list, resolved up to a cycle on demand.

    Pin levels are packed ``a | b << 1 | index << 2``. Filter-stage events (an accepted level
    flip, a rejected glitch) are found per pin from run durations: a synchronised level that
    differs from the accepted one from cycle ``s`` on is accepted in cycle ``s + n - 1``
    (``n = max(FILTER_CYCLES, 1)``) unless the pin changes back first, which is a glitch in the
    cycle it changes back. Their effect on the outputs shows 2 cycles later (decode register,
    then the output registers).
    """

    __slots__ = (
        "event_cycles",
        "event_levels",
        "step_sums",
        "initial_levels",
        "unclean",
        "longest_filter",
        "pin_change_cycle",
        "pin_change_event",
        "raw_levels",
        "next_event",
        "sync_levels",
        "accepted_levels",
        "accept_cycle",
        "run_start",
        "filter_length",
        "filter_since",
        "filter_queue",
        "resolved_until",
        "last_raw_cycle",
        "position",
        "direction",
        "illegal_count",
        "glitch_count",
        "illegal_flag",
        "glitch_flag",
        "index_armed",
        "index_latched",
        "index_position",
        "latch_shows_cycle",
        "latch_value",
        "edge_seen",
        "last_edge_cycle",
        "edge_period",
        "arm_cycle",
    )

    def __init__(self, filter_cycles: int):
        # the raw change list, as the second synchroniser stage shows it
        self.event_cycles: list[int] = []  # synchronised cycle of each change (raw cycle + SYNC_STAGES)
        self.event_levels: list[int] = []  # pin levels from that cycle on
        self.initial_levels = 0  # levels after reset (loaded while the decoder settles)
        self.raw_levels = 0  # levels of the last raw change
        self.last_raw_cycle = -1  # raw cycle of the last change given
        # Fast path for clean quadrature: every clean change is accepted n - 1 clocks after it
        # arrives, so the position is a prefix sum of the raw Gray-code steps.
        self.step_sums = [0]  # prefix sums of the raw steps
        self.unclean: list[int] = []  # ascending indices of the events the fast path cannot take
        self.longest_filter = max(filter_cycles, 1)  # longest filter length in force or queued
        self.pin_change_cycle = [_LONG_AGO] * 3  # synchronised cycle of each pin's last change
        self.pin_change_event = [-1] * 3  # ... and its event index
        # the filter stage, resolved up to resolved_until
        self.next_event = 0  # index of the first event not yet resolved
        self.resolved_until = SETTLE_CYCLES  # filter-stage cycles before this one are resolved
        self.sync_levels = 0  # synchronised levels of the resolved events
        self.accepted_levels = 0  # filter outputs
        self.accept_cycle = [NEVER, NEVER, NEVER]  # per pin: accept cycle of its open run
        self.run_start: list[float] = [0, 0, 0]  # per pin: start cycle of its open run
        self.filter_length = max(filter_cycles, 1)  # in force from filter_since
        self.filter_since = 0
        self.filter_queue: list[tuple[int, int]] = []  # (cycle, filter length) not yet in force
        # the decoder's outputs
        self.position = 0
        self.direction = 0
        self.illegal_count = self.glitch_count = 0
        self.illegal_flag = self.glitch_flag = 0
        self.index_armed = self.index_latched = 0
        self.index_position = 0
        self.latch_shows_cycle, self.latch_value = NEVER, 0  # a pending index latch
        self.edge_seen = False  # an edge was counted since reset
        self.last_edge_cycle = 0  # first cycle the last counted edge shows
        self.edge_period = 0
        self.arm_cycle = -1  # cycle of the last index arm

    # ------------------------------------------------------------------------------ raw inputs

    def add_levels(self, cycle: int, levels: int) -> None:
        """Pin ``levels`` from raw ``cycle`` on (>= the last one given; the same cycle again
        replaces its levels)."""
        if cycle == 0 and self.last_raw_cycle <= 0:
            self.sync_levels = self.accepted_levels = self.raw_levels = self.initial_levels = levels
            self.last_raw_cycle = 0
            return
        c = cycle + SYNC_STAGES
        cycles = self.event_cycles
        if cycle == self.last_raw_cycle and cycles and cycles[-1] == c:
            self._drop_last_event()
        self.last_raw_cycle = cycle
        before = self.raw_levels
        changed = levels ^ before
        if not changed:
            return
        self._classify(c, changed, len(cycles))
        cycles.append(c)
        self.event_levels.append(levels)
        sums = self.step_sums
        sums.append(sums[-1] + _GRAY_STEP[before & 3][levels & 3])
        self.raw_levels = levels

    def add_level_arrays(
        self,
        cycles: Sequence[int],
        a: Sequence[int],
        b: Sequence[int],
        index: Sequence[int] | None,
        first: int,
    ) -> int | None:
        """:meth:`add_levels` for many changes, inlined (the hot path): ``cycles`` must increase
        from ``first`` (>= 1); ``index`` None holds the index level. Returns the first cycle out
        of order (the changes before it are taken), or None."""
        event_cycles, event_levels, sums = self.event_cycles, self.event_levels, self.step_sums
        last_cycle, last_event, longest = self.pin_change_cycle, self.pin_change_event, self.longest_filter
        before = self.raw_levels
        total = sums[-1]
        step = _GRAY_STEP
        idx = len(event_cycles)
        last = first - 1
        bad = None
        if index is None:
            hold = before & 4
            levels = [(va & 1) | (vb & 1) << 1 | hold for va, vb in zip(a, b)]
        else:
            levels = [(va & 1) | (vb & 1) << 1 | (vi & 1) << 2 for va, vb, vi in zip(a, b, index)]
        for cycle, lv in zip(cycles, levels):
            if cycle <= last:
                bad = cycle
                break
            last = cycle
            changed = lv ^ before
            if not changed:
                continue
            c = cycle + SYNC_STAGES
            if changed == 1 or changed == 2:  # _classify's first case, inlined
                k = changed >> 1
                if c - last_cycle[k] < longest:
                    self._mark_unclean(last_event[k])
                    self.unclean.append(idx)
                last_cycle[k] = c
                last_event[k] = idx
            else:
                self._classify(c, changed, idx)
            event_cycles.append(c)
            event_levels.append(lv)
            total += step[before & 3][lv & 3]
            sums.append(total)
            before = lv
            idx += 1
        self.raw_levels = before
        if last >= first:
            self.last_raw_cycle = last
        return bad

    def _classify(self, c, changed, idx):
        """Record event ``idx`` (synchronised cycle ``c``, pins ``changed``) as each pin's last
        change; mark it, and any run it cuts short of the longest filter, unclean."""
        last_cycle, last_event, longest = self.pin_change_cycle, self.pin_change_event, self.longest_filter
        if changed == 1 or changed == 2:  # one of A/B: clean unless it cuts its pin's run short
            k = changed >> 1
            if c - last_cycle[k] < longest:
                self._mark_unclean(last_event[k])
                self.unclean.append(idx)
            last_cycle[k], last_event[k] = c, idx
            return
        for k in (0, 1, 2):  # A and B at once, or the index pin: always the exact path
            if changed >> k & 1:
                if c - last_cycle[k] < longest:
                    self._mark_unclean(last_event[k])
                last_cycle[k], last_event[k] = c, idx
        self.unclean.append(idx)

    def _mark_unclean(self, k):
        unclean = self.unclean
        if k < self.next_event or (unclean and unclean[-1] == k):
            return
        if not unclean or unclean[-1] < k:
            unclean.append(k)
        else:
            i = bisect_left(unclean, k)
            if i == len(unclean) or unclean[i] != k:
                unclean.insert(i, k)

    def _drop_last_event(self):
        """Drop the last event (same-cycle replacement). Marks it left on earlier events stay:
        a spare mark only sends a clean event down the exact slow path."""
        idx = len(self.event_cycles) - 1
        changed = self.event_levels[idx] ^ (self.event_levels[idx - 1] if idx else self.initial_levels)
        self.event_cycles.pop()
        self.event_levels.pop()
        self.step_sums.pop()
        if self.unclean and self.unclean[-1] == idx:
            self.unclean.pop()
        self.raw_levels = self.event_levels[-1] if self.event_levels else self.initial_levels
        for k in (0, 1, 2):
            if changed >> k & 1:
                self.pin_change_event[k], self.pin_change_cycle[k] = self._last_change_before(idx, k)

    def _levels_of(self, idx):
        return self.event_levels[idx] if idx >= 0 else self.initial_levels

    def _last_change_before(self, idx, k):
        """(index, cycle) of the last event before idx that changed pin k."""
        j = idx - 1
        while j >= 0 and not ((self.event_levels[j] ^ self._levels_of(j - 1)) >> k & 1):
            j -= 1
        return (j, self.event_cycles[j]) if j >= 0 else (-1, _LONG_AGO)

    def _reclassify(self, longest_filter):
        """Rebuild the unclean list of the unresolved events for a new longest filter."""
        self.longest_filter = longest_filter
        cycles, levels, first = self.event_cycles, self.event_levels, self.next_event
        last_cycle, last_event = [0] * 3, [0] * 3
        for k in (0, 1, 2):
            last_event[k], last_cycle[k] = self._last_change_before(first, k)
        unclean = set()
        before = self._levels_of(first - 1)
        for idx in range(first, len(cycles)):
            c, lv = cycles[idx], levels[idx]
            changed = lv ^ before
            before = lv
            if not (changed == 1 or changed == 2):
                unclean.add(idx)
            for k in (0, 1, 2):
                if changed >> k & 1:
                    if c - last_cycle[k] < longest_filter:
                        unclean.add(idx)
                        unclean.add(last_event[k])
                    last_cycle[k], last_event[k] = c, idx
        self.unclean = sorted(d for d in unclean if d >= first)

    def set_filter(self, cycle: int, filter_cycles: int) -> None:
        """A new FILTER_CYCLES in force in the filter stage from ``cycle`` on."""
        n = max(filter_cycles, 1)
        self.filter_queue.append((cycle, n))
        if n > self.longest_filter:
            self._reclassify(max([n] + [q[1] for q in self.filter_queue] + [self.filter_length]))

    # --------------------------------------------------------------------------- filter stage

    def resolve(self, until: int) -> None:
        """Apply every filter-stage event in cycles < ``until``."""
        if until <= self.resolved_until:
            return
        cycles, levels = self.event_cycles, self.event_levels
        n_events = len(cycles)
        i = self.next_event
        accept = self.accept_cycle
        queue = self.filter_queue
        while True:
            if accept[0] == NEVER and accept[1] == NEVER and accept[2] == NEVER and i < n_events:
                # fast path over clean events accepted before `until` (and before a filter change)
                n = self.filter_length
                limit = until if not queue or queue[0][0] >= until else queue[0][0]
                j = bisect_left(cycles, limit - n + 1, i)
                unclean = self.unclean
                d = bisect_left(unclean, i)
                if d < len(unclean) and unclean[d] < j:
                    j = unclean[d]
                if j > i:
                    sums = self.step_sums
                    self.position = (self.position + sums[j] - sums[i]) & U32_MASK
                    last = j - 1
                    self.direction = int(sums[j] > sums[last])
                    shows = cycles[last] + n + 1
                    if j - i >= 2:
                        self.edge_period = min(cycles[last] - cycles[last - 1], U32_MASK)
                    elif self.edge_seen:
                        self.edge_period = min(shows - self.last_edge_cycle, U32_MASK)
                    self.edge_seen = True
                    self.last_edge_cycle = shows
                    self.sync_levels = self.accepted_levels = levels[last]
                    i = j
            c = cycles[i] if i < n_events else NEVER
            a0, a1, a2 = accept
            first_accept = a0 if a0 < a1 else a1
            if a2 < first_accept:
                first_accept = a2
            x = c if c < first_accept else first_accept  # the next filter-stage cycle to resolve
            if queue and queue[0][0] <= x and queue[0][0] < until:
                since, n = queue.pop(0)
                self.filter_length, self.filter_since = n, since
                for k in range(3):
                    if accept[k] != NEVER:
                        accept[k] = max(since, self.run_start[k] + n - 1)
                self.next_event = i
                self._reclassify(max([q[1] for q in queue] + [n]))
                continue
            if x >= until:
                break
            accepted = glitches = 0
            before = self.accepted_levels
            if c == x:
                lv = levels[i]
                i += 1
                changed = lv ^ self.sync_levels
                self.sync_levels = lv
                if changed:
                    for k in (0, 1, 2):
                        if changed >> k & 1:
                            if accept[k] != NEVER:  # back before accepted: a glitch
                                glitches += 1
                                accept[k] = NEVER
                            else:
                                s = x + self.filter_length - 1
                                accept[k] = s if s > self.filter_since else self.filter_since
                                self.run_start[k] = x
            if accept[0] == x:
                accepted |= 1
                accept[0] = NEVER
            if accept[1] == x:
                accepted |= 2
                accept[1] = NEVER
            if accept[2] == x:
                accepted |= 4
                accept[2] = NEVER
            if accepted:
                self.accepted_levels = before ^ accepted
            if accepted or glitches:
                self._decode(x, accepted, glitches, before)
        self.next_event = i
        self.resolved_until = until

    def _decode(self, x, accepted, glitches, before):
        """The decode stage for filter-stage cycle ``x``: pins ``accepted`` flipped from levels
        ``before``, ``glitches`` runs rejected."""
        if glitches:
            self.glitch_count = min(self.glitch_count + glitches, U16_MAX)
            self.glitch_flag = 1
        ab = accepted & 3
        if ab == 3:
            if self.illegal_count != U16_MAX:
                self.illegal_count += 1
            self.illegal_flag = 1
        elif ab:
            la, lb = before & 1, before >> 1 & 1
            up = (la == lb) if ab == 1 else (la != lb)  # A leading B counts up
            self.position = (self.position + (1 if up else -1)) & U32_MASK
            self.direction = int(up)
            shows = x + 2
            if self.edge_seen:
                self.edge_period = min(shows - self.last_edge_cycle, U32_MASK)
            self.edge_seen = True
            self.last_edge_cycle = shows
        if accepted & 4 and not before & 4 and x + 1 != self.arm_cycle and self.index_armed:
            # disarmed from x + 2; the copy edge ends x + 2, so the latch shows from x + 3
            self.index_armed = 0
            self.latch_shows_cycle, self.latch_value = x + 2 + INDEX_LATCH_CYCLES, self.position

    def _complete_latch(self, cycle, flag=True):
        """Complete a pending index latch whose copy edge ended before ``cycle``."""
        if self.latch_shows_cycle <= cycle:
            self.index_position = self.latch_value
            self.index_latched |= flag
            self.latch_shows_cycle = NEVER

    # ------------------------------------------------------------------------ control, outputs

    def arm(self, cycle: int) -> None:
        """``index_arm`` pulse in ``cycle``."""
        self.resolve(cycle - 1)
        self._complete_latch(cycle)
        self._complete_latch(cycle + 1, flag=False)  # its copy edge is the arm's: the arm wins over the flag
        self.index_armed, self.index_latched = 1, 0
        self.arm_cycle = cycle

    def clear(self, cycle: int) -> None:
        """``clear`` pulse in ``cycle``: error counts and flags to 0."""
        self.resolve(cycle - 1)
        self.illegal_count = self.glitch_count = 0
        self.illegal_flag = self.glitch_flag = 0

    def outputs(self, cycle: int) -> tuple[int, ...]:
        """``(position, edge_period_cycles, edge_age_cycles, illegal_count, glitch_count,
        illegal_flag, glitch_flag, index_armed, index_latched, index_position, direction)`` as
        the decoder drives them in ``cycle``."""
        self.resolve(cycle - 1)
        self._complete_latch(cycle)
        age = min(cycle - self.last_edge_cycle if self.edge_seen else cycle, U32_MASK)
        return (
            self.position,
            self.edge_period,
            age,
            self.illegal_count,
            self.glitch_count,
            self.illegal_flag,
            self.glitch_flag,
            self.index_armed,
            self.index_latched,
            self.index_position,
            self.direction,
        )
