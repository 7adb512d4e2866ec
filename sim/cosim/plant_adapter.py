"""The plant in lockstep with the simulated FPGA: one :class:`~deltaservo.sim.plant.DeltaPlant` step
per plant boundary, its encoder counts turned into encoder-emulator windows.

At boundary ``n`` (cycle ``t_n``, :class:`~deltaservo.firmware_model.timebase.TimeBase`) the
caller passes the voltage present at ``t_n`` (the DAC output; 0 V while ``drive_enable`` is low:
time-base rule 3). :meth:`PlantAdapter.boundary` advances the plant one step with it, takes
``c_n+1 = plant.encoder_counts()`` and returns the windows that walk the emulators from ``c_n`` to
``c_n+1`` exactly as :func:`~deltaservo.firmware_model.timebase.edge_schedule` places the edges
(this module never places an edge itself: it reads the schedule's first cycle and spacing and
checks that the emulator reproduces every event).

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
    """``plant`` (a DeltaPlant or anything with ``advance(u_v, n)`` and ``encoder_counts()``),
    ``timebase`` (with its t0), ``home_counts`` per axis."""

    def __init__(self, plant, timebase: TimeBase, home_counts):
        self.plant = plant
        self.timebase = timebase
        self.home_counts = tuple(home_counts)
        self.counts = tuple(plant.encoder_counts())  # c_n at the next boundary
        self.steps = 0
        self.edges = 0

    def decoder_counts(self, counts=None) -> tuple[int, ...]:
        """Plant counts (default: the present ones) as the decoder counts them."""
        counts = self.counts if counts is None else counts
        return tuple(c - h for c, h in zip(counts, self.home_counts))

    def boundary(self, n: int, volts) -> list[EncoderWindow | None]:
        """Step the plant over window ``n`` with ``volts`` (one per axis); return the emulator
        windows (``None`` for an axis that does not move)."""
        tb = self.timebase
        self.plant.advance(volts, 1)
        new = tuple(self.plant.encoder_counts())
        windows = []
        for axis, (c_from, c_to) in enumerate(zip(self.counts, new)):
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
        self.counts = new
        self.steps += 1
        return windows
