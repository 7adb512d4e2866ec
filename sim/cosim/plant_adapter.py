"""The plant's encoder counts turned into encoder-emulator windows, boundary by boundary.

At boundary ``n`` (cycle ``t_n``, :class:`~deltaservo.firmware_model.timebase.TimeBase`) the loop
(:meth:`~deltaservo.sim.bittrue.BitTrueLoop.boundary`) steps the plant with the voltage present
at ``t_n`` and gives the counts ``c_n`` and ``c_n+1``; :meth:`PlantAdapter.windows` returns the
windows that walk the emulators from ``c_n`` to ``c_n+1`` exactly as
:func:`~deltaservo.firmware_model.timebase.edge_schedule` places the edges (this module never
places an edge itself: it reads the schedule's first cycle and spacing and checks that the
emulator reproduces every event).

The FPGA's POSITION reads 0 after reset; the encoder counts the firmware adds (``home_counts``)
map plant counts to decoder counts: emulator count = plant count - home count.
"""

from __future__ import annotations

from deltaservo.firmware_model.timebase import QUADRATURE_STATES, TimeBase
from deltaservo.sim.cosim.tb import EncoderWindow

__all__ = ["PlantAdapter", "ScheduleMismatchError"]


class ScheduleMismatchError(RuntimeError):
    """edge_schedule produced events the encoder emulator cannot reproduce."""


class PlantAdapter:
    """``timebase`` (with its t0), ``home_counts`` per axis; ``edges`` counts the edges placed."""

    def __init__(self, timebase: TimeBase, home_counts):
        self.timebase = timebase
        self.home_counts = tuple(home_counts)
        self.edges = 0

    def windows(self, n: int, counts_from, counts_to) -> list[EncoderWindow | None]:
        """The emulator windows of window ``n`` from the plant counts ``counts_from`` (at t_n) to
        ``counts_to`` (at t_n+1), one per axis (``None`` for an axis that does not move)."""
        tb = self.timebase
        windows = []
        for axis, (c_from, c_to) in enumerate(zip(counts_from, counts_to)):
            if c_from == c_to:
                windows.append(None)
                continue
            events = tb.window_edges(n, c_from, c_to)
            first = events[0][0]
            spacing = events[1][0] - first if len(events) > 1 else 1
            last = events[-1]
            # the emulator steps by one count per edge at a fixed spacing: check the schedule agrees
            if last[0] != first + (len(events) - 1) * spacing \
                    or QUADRATURE_STATES[c_to % 4] != last[1:] \
                    or first <= tb.boundary_cycle(n):
                raise ScheduleMismatchError(
                    f"axis {axis} window {n}: events {events[:2]}...{last} are not one count per edge "
                    f"at a fixed spacing after cycle {tb.boundary_cycle(n)}")
            windows.append(EncoderWindow(c_to - self.home_counts[axis], first, spacing))
            self.edges += len(events)
        return windows
