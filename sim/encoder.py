"""Encoder edges at their physical times: where, inside a plant step, the joint crosses each count.

The plant (:class:`~deltaservo.sim.plant.DeltaPlant`) gives θ and ω only at its step boundaries.
Between two boundaries the joint angle is taken as the cubic Hermite curve through θ and ω at
both ends (exact for motion with constant jerk; its error against a finer integration is
measured in ``tests/test_encoder.py`` and docs/experiments.md). Every count the encoder passes on
that curve is an edge, at the time the curve crosses the edge's line, quantised to the FPGA clock.
The same function places the edges for the bit-true model backend and for the co-simulation's
encoder emulators, so the two see the same pins cycle for cycle.

Coordinates
-----------
``y = θ·counts_per_rad`` (counts, real) is the angle read on an ideal disc; ``offset_counts``
(an int) is the count at θ = 0. The encoder's count is the number of edge lines at or below the
reading coordinate ``q = y + E·sin(2π·y/N)`` (``E`` = ``once_per_rev_error_counts``, ``N`` =
``lines_per_rev·quadrature`` counts per motor revolution: an eccentric code disc). The edge into
count ``m`` (pins ``QUADRATURE_STATES[m % 4]``) lies at ``q = m - offset_counts + s[m % 4]`` with
the shifts, in counts (90° electrical = 1 count, x4 decoding), of a phase error φ (B lags A by
90° + φ; split ±φ/2 between the channels so the mean line stays in place) and a duty error δ
(each channel high for (½ + δ) of a line period, widened symmetrically about its centre)::

    m % 4 = 1  A rises   s = -φ/180 - 2δ        m % 4 = 3  A falls   s = -φ/180 + 2δ
    m % 4 = 2  B rises   s = +φ/180 - 2δ        m % 4 = 0  B falls   s = +φ/180 + 2δ

so the four quadrature states are 1 + φ/90, 1 - φ/90 + 4δ, 1 + φ/90 and 1 - φ/90 - 4δ counts wide,
at least (90 - |φ| - 360·|δ|)/90 counts
(:class:`~deltaservo.sim.params.Encoder` keeps that >= 10° electrical, so edges keep their order
and |s| < ½). With all three errors 0 the count is ``floor(y) + offset_counts``, exactly
:meth:`DeltaPlant.encoder_counts`, and the schedule is a pure function of the crossing times.

Quantisation and limits
-----------------------
A crossing at ``s·cycles`` FPGA cycles after the window start ``t_n`` (``s`` in (0, 1]) sets the
pins from cycle ``t_n + ceil(s·cycles)`` on, clamped to ``[t_n + 1, t_n + cycles]``: the first
cycle that starts at or after the crossing, never the boundary cycle itself (the co-simulation
loads a window during cycle ``t_n``). Consecutive edges of an axis, across windows too, must be at
least ``max(filter_cycles, 1)`` cycles apart (the decoder's loss-free spacing with reversals, see
:class:`~deltaservo.hdl.quadrature.QuadratureDecoder`), else :class:`EncoderTooFastError`. There
is no guard for the decoder latency any more: an edge in the last ``3 + max(filter_cycles, 1)``
cycles before a strobe is latched by the next one, as on the board.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from deltaservo.firmware_model.timebase import QUADRATURE_STATES, EncoderTooFastError, TimeBaseError

__all__ = [
    "EncoderModel",
    "AxisEncoder",
    "edge_cycles",
    "edge_events",
    "pin_events",
    "hermite_theta",
    "EncoderTooFastError",
    "LastEdge",
]

_TWO_PI = 2.0 * math.pi


def hermite_theta(
    s: float, theta0: float, omega0: float, theta1: float, omega1: float, step_s: float
) -> float:
    """θ (rad) at fraction ``s`` (0..1) of a plant step of ``step_s`` seconds, on the cubic Hermite
    curve through (θ0, ω0) and (θ1, ω1) (rad, rad/s)."""
    s2 = s * s
    s3 = s2 * s
    return (
        (2 * s3 - 3 * s2 + 1) * theta0
        + (s3 - 2 * s2 + s) * step_s * omega0
        + (3 * s2 - 2 * s3) * theta1
        + (s3 - s2) * step_s * omega1
    )


@dataclass(frozen=True)
class EncoderModel:
    """One axis's encoder: its geometry, start count and imperfections (see the module docstring).

    ``counts_per_rad`` counts per joint radian (> 0); ``counts_per_encoder_rev`` counts per motor
    revolution (lines·quadrature, > 0); ``offset_counts`` the count at θ = 0 (int);
    ``phase_error_deg``, ``duty_error``, ``once_per_rev_error_counts`` as in
    :class:`~deltaservo.sim.params.Encoder` (validated there).
    """

    counts_per_rad: float
    counts_per_encoder_rev: int
    offset_counts: int = 0
    phase_error_deg: float = 0.0
    duty_error: float = 0.0
    once_per_rev_error_counts: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.offset_counts, bool) or not isinstance(self.offset_counts, int):
            raise TimeBaseError(f"offset_counts must be an integer, not {self.offset_counts!r}")
        phi, d = self.phase_error_deg / 180.0, 2.0 * self.duty_error
        # shift of the edge into count m, indexed by m % 4 (m the full count, offset included)
        object.__setattr__(self, "_shift", (phi + d, -phi - d, phi - d, -phi + d))
        object.__setattr__(
            self,
            "_ideal",
            self.phase_error_deg == 0 and self.duty_error == 0 and self.once_per_rev_error_counts == 0,
        )

    @classmethod
    def from_params(cls, params, offset_counts: int = 0) -> EncoderModel:
        """The encoder of ``params`` (:class:`~deltaservo.sim.params.RobotParams`)."""
        e = params.encoder
        return cls(
            params.counts_per_rad,
            e.lines_per_rev * e.quadrature,
            offset_counts,
            e.phase_error_deg,
            e.duty_error,
            e.once_per_rev_error_counts,
        )

    # -- the count as a function of the angle -------------------------------------------------
    def _reading(self, y: float) -> float:
        e = self.once_per_rev_error_counts
        return y + e * math.sin(_TWO_PI * y / self.counts_per_encoder_rev) if e else y

    def _level(self, m: int) -> float:
        """Reading coordinate q of the edge into (full) count ``m``."""
        return (m - self.offset_counts) + self._shift[m % 4]

    def _count_at_reading(self, q: float) -> int:
        m = math.floor(q) + self.offset_counts
        if self._ideal:
            return m
        # |shift| < 1/2: the count is floor(q) + offset or one of its neighbours
        if self._level(m + 1) <= q:
            return m + 1
        if self._level(m) <= q:
            return m
        return m - 1

    def count(self, theta_rad: float) -> int:
        """The count the decoder holds at joint angle ``theta_rad`` (= DeltaPlant.encoder_counts()
        for the ideal encoder)."""
        return self._count_at_reading(self._reading(theta_rad * self.counts_per_rad))

    # -- crossings inside one plant step ------------------------------------------------------
    def crossings(
        self, theta0: float, omega0: float, theta1: float, omega1: float, step_s: float
    ) -> list[tuple[float, int]]:
        """The edges on the Hermite curve over one plant step: ``(s, count)`` pairs in time order,
        ``s`` in (0, 1] the crossing as a fraction of the step, ``count`` the count after the edge.
        They walk one count at a time from ``count(theta0)`` to ``count(theta1)`` (reversals inside
        the step included)."""
        cpr = self.counts_per_rad
        y0, y1 = theta0 * cpr, theta1 * cpr
        d0, d1 = omega0 * step_s * cpr, omega1 * step_s * cpr
        c0 = self._count_at_reading(self._reading(y0))
        c1 = self._count_at_reading(self._reading(y1))
        # y(s) = y0 + a1·s + a2·s² + a3·s³
        dy = y1 - y0
        a1, a2, a3 = d0, 3.0 * dy - 2.0 * d0 - d1, -2.0 * dy + d0 + d1
        turns = _turning_points(a1, a2, a3)
        if c0 == c1 and not turns:
            return []
        out: list[tuple[float, int]] = []
        s_a, c_a = 0.0, c0
        for s_b in turns + [1.0]:
            if s_b < 1.0:
                y_b = y0 + ((a3 * s_b + a2) * s_b + a1) * s_b
                c_b = self._count_at_reading(self._reading(y_b))
            else:
                c_b = c1
            if c_b > c_a:
                for m in range(c_a + 1, c_b + 1):
                    out.append((self._solve(y0, a1, a2, a3, self._level(m), s_a, s_b, 1.0), m))
            elif c_b < c_a:
                for m in range(c_a, c_b, -1):
                    out.append((self._solve(y0, a1, a2, a3, self._level(m), s_a, s_b, -1.0), m - 1))
            s_a, c_a = s_b, c_b
        return out

    def _solve(self, y0, a1, a2, a3, level, lo, hi, sign) -> float:
        """s in [lo, hi] where the reading crosses ``level`` on a piece where it moves monotonically
        in direction ``sign``: Newton steps kept inside a shrinking bracket (bisection fallback),
        to 1e-12 of a step (5e-9 cycles at 5000 cycles per step)."""
        e = self.once_per_rev_error_counts
        k = _TWO_PI / self.counts_per_encoder_rev
        s = 0.5 * (lo + hi)
        for _ in range(80):
            y = y0 + ((a3 * s + a2) * s + a1) * s
            dyds = (3.0 * a3 * s + 2.0 * a2) * s + a1
            if e:
                f = y + e * math.sin(k * y) - level
                df = dyds * (1.0 + e * k * math.cos(k * y))
            else:
                f = y - level
                df = dyds
            if f * sign < 0.0:
                lo = s
            else:
                hi = s
            if hi - lo <= 1e-12:
                return hi
            if f == 0.0:
                return s
            step = f / df if df != 0.0 else 2.0  # no slope: bisect
            nxt = s - step
            if not lo < nxt < hi:
                nxt = 0.5 * (lo + hi)
            elif -1e-12 < step < 1e-12:
                return nxt
            s = nxt
        return hi


def _turning_points(a1: float, a2: float, a3: float) -> list[float]:
    """Sorted s in (0, 1) where y'(s) = a1 + 2·a2·s + 3·a3·s² changes sign."""
    qa, qb, qc = 3.0 * a3, 2.0 * a2, a1
    if qa == 0.0:
        roots = [-qc / qb] if qb != 0.0 else []
    else:
        disc = qb * qb - 4.0 * qa * qc
        if disc <= 0.0:  # no sign change (a double root only touches)
            return []
        r = math.sqrt(disc)
        q = -0.5 * (qb + math.copysign(r, qb))  # stable form
        roots = [q / qa, qc / q] if q != 0.0 else [0.0]
    return sorted(s for s in roots if 0.0 < s < 1.0)


def edge_cycles(crossings: list[tuple[float, int]], t_start: int, cycles: int) -> list[tuple[int, int]]:
    """Edges ``(cycle, count)`` of ``crossings`` (from :meth:`EncoderModel.crossings`) in the window
    of ``cycles`` FPGA cycles from ``t_start``: the pins show ``count`` from cycle
    ``t_start + ceil(s·cycles)`` on, clamped to ``[t_start + 1, t_start + cycles]``. A pure function
    of the crossing times (the spacing is checked by :class:`AxisEncoder`)."""
    top = t_start + cycles
    out = []
    for s, count in crossings:
        cyc = t_start + math.ceil(s * cycles)
        out.append((t_start + 1 if cyc <= t_start else (top if cyc > top else cyc), count))
    return out


def pin_events(edges: list[tuple[int, int]]) -> list[tuple[int, int, int]]:
    """``(cycle, a, b)`` pin levels of edges ``(cycle, count)``: ``QUADRATURE_STATES[count % 4]``."""
    states = QUADRATURE_STATES
    return [(cyc, *states[count % 4]) for cyc, count in edges]


def edge_events(crossings: list[tuple[float, int]], t_start: int, cycles: int) -> list[tuple[int, int, int]]:
    """Pin events ``(cycle, a, b)`` of ``crossings``: :func:`pin_events` of :func:`edge_cycles`."""
    return pin_events(edge_cycles(crossings, t_start, cycles))


class AxisEncoder:
    """One axis's encoder over a run: :meth:`window` gives the edges of a plant step and
    checks the decoder's minimum edge spacing against the previous edge (the only state kept).

    ``model`` an :class:`EncoderModel`; ``filter_cycles`` the FILTER_CYCLES the firmware writes
    (0..255); ``axis`` names the axis in error messages.
    """

    def __init__(self, model: EncoderModel, filter_cycles: int, axis: int = 0) -> None:
        if (
            isinstance(filter_cycles, bool)
            or not isinstance(filter_cycles, int)
            or not 0 <= filter_cycles <= 255
        ):
            raise TimeBaseError(f"filter_cycles must be an integer in 0..255, not {filter_cycles!r}")
        self.model = model
        self.filter_cycles = filter_cycles
        self.min_spacing_cycles = max(filter_cycles, 1)
        self.axis = axis
        self.last_edge_cycle: int | None = None
        self.edges = 0

    def window(
        self,
        t_start: int,
        cycles: int,
        theta0: float,
        omega0: float,
        theta1: float,
        omega1: float,
        step_s: float,
    ) -> list[tuple[int, int]]:
        """Edges ``(cycle, count)`` of the plant step from (θ0, ω0) to (θ1, ω1) over ``step_s``
        seconds, the window ``[t_start, t_start + cycles)``; raises :class:`EncoderTooFastError`
        when two edges are closer than ``max(filter_cycles, 1)`` cycles."""
        edges = edge_cycles(self.model.crossings(theta0, omega0, theta1, omega1, step_s), t_start, cycles)
        if not edges:
            return edges
        least, prev = self.min_spacing_cycles, self.last_edge_cycle
        for cyc, _ in edges:
            if prev is not None and cyc - prev < least:
                raise EncoderTooFastError(
                    f"axis {self.axis}: encoder edges at cycles {prev} and {cyc}, closer than the "
                    f"{least} cycles the decoder follows with filter_cycles={self.filter_cycles} "
                    f"(the robot is faster than the encoder interface)"
                )
            prev = cyc
        self.last_edge_cycle = prev
        self.edges += len(edges)
        return edges


class LastEdge:
    """One axis's encoder over a float run: the count and the last counted edge's age and
    direction, what the FPGA latches on a strobe (POSITION, EDGE_AGE_CYCLES, ENC_STATUS.direction),
    from the same Hermite crossings as the bit-true schedule but at their exact times (no FPGA
    clock, no decoder latency: the float backend is the continuous-time reference; both are
    below 7 clocks, 0.14 µs at 50 MHz, against a 1 ms sample).

    ``model`` an :class:`EncoderModel`; ``theta0_rad`` the start angle; ``step_s`` the plant
    step [s]. :meth:`step` is called once per plant step, in order; :meth:`read` gives the
    readings at the end of the last step. Only the last edge matters, so the steps are kept
    until a read and searched from the last one back (one crossing search per read while the
    axis moves, not one per plant step).
    """

    __slots__ = ("model", "step_s", "_count", "_up", "_steps", "_edge_at", "_pending")

    def __init__(self, model: EncoderModel, theta0_rad: float, step_s: float) -> None:
        self.model = model
        self.step_s = step_s
        self._count = model.count(theta0_rad)
        self._up = 0
        self._steps = 0
        self._edge_at = -math.inf  # the last edge, in plant steps since the start
        self._pending: list[tuple[float, float, float, float]] = []

    def step(self, theta0: float, omega0: float, theta1: float, omega1: float) -> None:
        """The plant step from (θ0, ω0) to (θ1, ω1) [rad, rad/s] (consecutive boundaries)."""
        self._pending.append((theta0, omega0, theta1, omega1))

    def read(self) -> tuple[int, float, int]:
        """``(count, age_s, up)`` at the end of the last step: the count, the seconds since the
        last edge (>= 0; ``math.inf`` before the first edge: at rest since ever, like the
        saturated register) and 1 if that edge counted up (0 down, and before any edge)."""
        pending = self._pending
        if pending:
            model, first = self.model, self._steps
            for i in range(len(pending) - 1, -1, -1):
                th0, om0, th1, om1 = pending[i]
                xs = model.crossings(th0, om0, th1, om1, self.step_s)
                if xs:
                    s, c = xs[-1]
                    before = xs[-2][1] if len(xs) > 1 else model.count(th0)
                    self._up = 1 if c > before else 0
                    self._edge_at = first + i + s
                    break
            self._steps = first + len(pending)
            self._count = model.count(pending[-1][2])
            pending.clear()
        return self._count, (self._steps - self._edge_at) * self.step_s, self._up
