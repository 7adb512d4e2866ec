"""Edges at arbitrary cycles on the testbench's encoder emulators.

The emulator of :mod:`deltaservo.sim.cosim.tb_top` walks one axis to a target count, one x4 edge
every ``spacing`` cycles from a first cycle (an :class:`~deltaservo.sim.cosim.tb.EncoderWindow`),
and takes a new window in the clock it is written. The edges of :mod:`deltaservo.sim.encoder` are
at any cycles, so :class:`EdgeLoader` cuts each axis's edges into runs (one direction, one
spacing) and loads a run once the axis's previous run is done: a run whose first edge is at cycle
``X`` is written in the middle of a cycle in ``[L, X - 1]``, ``L`` the last edge of the previous
run (edge ``X`` is taken on the clock edge that ends ``X - 1``). Python wakes only when a run
cannot be loaded at a wake it already has: with at most one edge per axis per plant step, never
between boundaries.

Counts: the emulator counts from 0 at the home count, emulator count = plant count - home count.
"""

from __future__ import annotations

from collections import deque

from deltaservo.sim.cosim.tb import EncoderWindow

__all__ = ["EdgeLoader", "split_runs"]


def split_runs(edges: list[tuple[int, int]], count_before: int) -> list[tuple[int, int, int, int]]:
    """Cut edges ``(cycle, count)`` (increasing cycles, each one count from the one before, the
    first from ``count_before``) into runs ``(first_cycle, spacing_cycles, last_cycle,
    last_count)`` of one direction and one spacing."""
    runs: list[tuple[int, int, int, int]] = []
    i, n, prev = 0, len(edges), count_before
    while i < n:
        first, count = edges[i]
        step, j, spacing = count - prev, i, 1
        if i + 1 < n and edges[i + 1][1] - count == step:
            spacing = edges[i + 1][0] - first
            j = i + 1
            while (
                j + 1 < n
                and edges[j + 1][0] - edges[j][0] == spacing
                and edges[j + 1][1] - edges[j][1] == step
            ):
                j += 1
        runs.append((first, spacing, edges[j][0], edges[j][1]))
        prev = edges[j][1]
        i = j + 1
    return runs


class EdgeLoader:
    """Loads the runs of every axis into ``tb`` (a :class:`~deltaservo.sim.cosim.tb.Testbench`)
    at the latest cycles that still catch them; ``home_counts`` per axis."""

    def __init__(self, tb, home_counts) -> None:
        self.tb = tb
        self.home = tuple(home_counts)
        self.pending: list[deque] = [deque() for _ in self.home]
        self.busy_until = [-1] * len(self.home)  # last edge cycle of the run loaded last
        self.queued_count = list(self.home)  # plant count after the last edge queued
        self.wakes = 0

    def add(self, axis: int, edges: list[tuple[int, int]]) -> None:
        """Queue ``edges`` ``(cycle, plant count)`` of ``axis`` (after those queued before)."""
        if not edges:
            return
        h = self.home[axis]
        self.pending[axis].extend(
            (first, sp, last, count - h)
            for first, sp, last, count in split_runs(edges, self.queued_count[axis])
        )
        self.queued_count[axis] = edges[-1][1]

    def _load(self, now: int) -> int | None:
        """Load every free axis's next run (in the middle of cycle ``now``); the cycle by which the
        next load is due, or None when nothing is pending."""
        windows: list[EncoderWindow | None] = [None] * len(self.home)
        due = None
        for axis, queue in enumerate(self.pending):
            if not queue:
                continue
            if self.busy_until[axis] <= now:
                first, sp, last, target = queue.popleft()
                if first <= now:
                    raise RuntimeError(f"axis {axis}: an edge at cycle {first} was loaded in cycle {now}")
                windows[axis] = EncoderWindow(target, first, sp)
                self.busy_until[axis] = last
            if queue:
                d = max(queue[0][0] - 1, self.busy_until[axis])
                due = d if due is None else min(due, d)
        if any(w is not None for w in windows):
            self.tb.load_encoders(windows)
        return due

    async def run_until(self, now: int, end: int) -> None:
        """Load what can be loaded in cycle ``now`` (Python is there), then wake for every load
        due before cycle ``end``."""
        due = self._load(now)
        while due is not None and due < end:
            await self.tb.wait_cycle(due)
            self.wakes += 1
            due = self._load(due)
