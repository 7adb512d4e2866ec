"""The delta robot's standard pick-and-place benchmark: the Adept cycle, scaled to this robot.

The cycle: from the pick point up 25 mm, across 305 mm, down 25 mm to the place point, a dwell,
and back the same way, a dwell; all times scaled by ``scale`` (:func:`workspace_scale`) in space:

* Where: in the paper's working plane z = -335 mm (Experiment 2's), centred on the z axis, across
  along x: pick at (-W/2, 0, z0), place at (+W/2, 0, z0), W = 305·scale mm, lift 25·scale mm.
* Scale: the largest in (0, 1] (to 0.01, rounded down) for which every point of the cycle has an
  inverse kinematics solution with the Jacobian's condition number at most :data:`COND_MAX` (a
  well-conditioned part of the workspace: the tool-to-joint gain differs by at most that factor
  between directions). The default robot takes the cycle unscaled (scale 1; its condition number
  stays below 2 on the cycle, and its workspace reaches about 424 mm from the axis at z0).
* Timing: ``cycle_s`` is the motion time of the round trip (both half cycles), the dwells
  (``dwell_s`` each, at place and at pick) come on top; a run lasts cycle_s + 2·dwell_s.
  Within a half cycle the three segments get durations proportional to the square root of
  their lengths, so all three reach the same peak acceleration.
* Profile: each segment is a jerk-limited (S-curve, seven-phase) move of length L in time T,
  starting and ending at rest: jerk ±J for T/9, constant acceleration for T/9, jerk ∓J for T/9,
  cruise for T/3, and the mirror image; peak speed 1.5·L/T, peak acceleration 6.75·L/T²,
  jerk J = 60.75·L/T³ (:func:`scurve`).
"""

from __future__ import annotations

import math

import numpy as np

from deltaservo.sim import kinematics, metrics
from deltaservo.sim.params import RobotParams

__all__ = [
    "LIFT_M",
    "ACROSS_M",
    "PLANE_Z_M",
    "COND_MAX",
    "DEFAULT_CYCLE_S",
    "CYCLE_RANGE_S",
    "DWELL_S",
    "SETTLE_BAND_MM",
    "scurve",
    "workspace_scale",
    "waypoints_m",
    "cartesian_path",
    "arrivals_s",
    "summary",
    "format_points",
]

#: the Adept cycle's lift and traverse (m)
LIFT_M = 0.025
ACROSS_M = 0.305
#: the working plane of the paper's Experiment 2 (m)
PLANE_Z_M = -0.335
#: largest condition number of the Jacobian the scaled cycle may meet
COND_MAX = 3.0
#: default motion time of a round trip (s): the drives follow it with the peak feed-forward
#: command at about half the ±10 V limit (docs/paths.md shows the figures)
DEFAULT_CYCLE_S = 1.6
#: accepted cycle times (s); a short one is also refused when the drives cannot follow it
CYCLE_RANGE_S = (0.2, 20.0)
#: time held at each point (s): where the settling time is measured
DWELL_S = 0.25
#: settling band around a point (mm): about 0.3 mrad, 20 encoder counts, of joint error near home
SETTLE_BAND_MM = 0.05


def scurve(length: float, duration_s: float, t_s):
    """Distance, speed and acceleration (s, v, a; arrays like ``t_s``) of the seven-phase S-curve
    covering ``length`` in ``duration_s`` from rest to rest (phases in the module docstring);
    before 0 it rests at 0, after ``duration_s`` at ``length``. Piecewise cubic, evaluated exactly."""
    T = float(duration_s)
    tj = T / 9.0
    jerk = 60.75 * length / T**3
    phases = [(tj, jerk), (tj, 0.0), (tj, -jerk), (T / 3.0, 0.0), (tj, -jerk), (tj, 0.0), (tj, jerk)]
    t = np.clip(np.asarray(t_s, dtype=float), 0.0, T)
    s, v, a = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    s0 = v0 = a0 = 0.0
    start = 0.0
    for i, (dur, j) in enumerate(phases):
        last = i == len(phases) - 1
        inside = (t >= start) & ((t < start + dur) | last)
        tau = t[inside] - start
        a[inside] = a0 + j * tau
        v[inside] = v0 + a0 * tau + j * tau**2 / 2
        s[inside] = s0 + v0 * tau + a0 * tau**2 / 2 + j * tau**3 / 6
        s0 += v0 * dur + a0 * dur**2 / 2 + j * dur**3 / 6
        v0 += a0 * dur + j * dur**2 / 2
        a0 += j * dur
        start += dur
    done = np.asarray(t_s, dtype=float) >= T
    s[done], v[done], a[done] = length, 0.0, 0.0
    return s, v, a


def waypoints_m(scale: float) -> np.ndarray:
    """The cycle's corners (4, 3) [m]: pick, above pick, above place, place."""
    w, lift = ACROSS_M * scale, LIFT_M * scale
    return np.array(
        [
            [-w / 2, 0.0, PLANE_Z_M],
            [-w / 2, 0.0, PLANE_Z_M + lift],
            [w / 2, 0.0, PLANE_Z_M + lift],
            [w / 2, 0.0, PLANE_Z_M],
        ]
    )


def _fits(params: RobotParams, scale: float) -> bool:
    corners = waypoints_m(scale)
    pts = np.concatenate(
        [np.linspace(a, b, 1 + int(np.linalg.norm(b - a) / 1e-3)) for a, b in zip(corners[:-1], corners[1:])]
    )
    try:
        theta = kinematics.inverse_kinematics(params.geometry, pts)
        cond = np.linalg.cond(kinematics.jacobian(params.geometry, theta))
    except (kinematics.WorkspaceError, np.linalg.LinAlgError):
        return False
    return bool(np.all(cond <= COND_MAX))


def workspace_scale(params: RobotParams) -> float:
    """The cycle's scale for ``params`` (module docstring); ValueError if not even a 1 % cycle fits."""
    if _fits(params, 1.0):
        return 1.0
    if not _fits(params, 0.01):
        raise ValueError(
            f"pick-place: the cycle does not fit this robot's workspace at z = {PLANE_Z_M * 1e3:g} mm "
            f"(not even at 1 % scale with the Jacobian's condition number <= {COND_MAX:g})"
        )
    lo, hi = 0.01, 1.0
    for _ in range(30):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _fits(params, mid) else (lo, mid)
    return math.floor(lo * 100) / 100


def _segments(scale: float, cycle_s: float, dwell_s: float):
    """[(start_s, duration_s, from_m, to_m)] of the six moves; dwells are the gaps."""
    c = waypoints_m(scale)
    lengths = [LIFT_M * scale, ACROSS_M * scale, LIFT_M * scale]
    roots = [math.sqrt(x) for x in lengths]
    durs = [cycle_s / 2 * r / sum(roots) for r in roots]
    out, t = [], 0.0
    for legs in (((0, 1), (1, 2), (2, 3)), ((3, 2), (2, 1), (1, 0))):
        for (a, b), d in zip(legs, durs):
            out.append((t, d, c[a], c[b]))
            t += d
        t += dwell_s
    return out


def arrivals_s(cycle_s: float, dwell_s: float) -> tuple[float, float]:
    """(arrival at the place point, arrival back at the pick point) [s from the start]."""
    return cycle_s / 2, cycle_s + dwell_s


def cartesian_path(params: RobotParams, cycle_s: float, dwell_s: float, t_s: np.ndarray):
    """p, ṗ, p̈ (each (N, 3), m, m/s, m/s²) of the cycle at the instants ``t_s``; before the
    start and after the last move the tool rests at the pick point."""
    scale = workspace_scale(params)
    t = np.asarray(t_s, dtype=float)
    p = np.broadcast_to(waypoints_m(scale)[0], (t.size, 3)).copy()
    dp, ddp = np.zeros_like(p), np.zeros_like(p)
    for start, dur, a, b in _segments(scale, cycle_s, dwell_s):
        length = float(np.linalg.norm(b - a))
        unit = (b - a) / length
        mask = t >= start
        s, v, acc = scurve(length, dur, t[mask] - start)
        p[mask] = a + s[:, None] * unit
        dp[mask] = v[:, None] * unit
        ddp[mask] = acc[:, None] * unit
    return p, dp, ddp


def summary(t_s, theta_rad, params: RobotParams, cycle_s: float, dwell_s: float) -> dict:
    """The pick-place figures of a run (measured angles ``theta_rad`` (N, 3) at ``t_s``): per
    point ("place", then "pick") the tool error at arrival, the settling time and the error at
    the end of its dwell (:func:`~deltaservo.sim.metrics.point_settling`), JSON-ready."""
    scale = workspace_scale(params)
    c = waypoints_m(scale)
    out: dict = {"pick_place_scale": scale, "cycle_s": cycle_s, "dwell_s": dwell_s, "points": []}
    for name, point, t_arrive in zip(("place", "pick"), (c[3], c[0]), arrivals_s(cycle_s, dwell_s)):
        err = metrics.point_errors_mm(
            lambda th: kinematics.forward_kinematics(params.geometry, th), theta_rad, point
        )
        m = metrics.point_settling(t_s, err, t_arrive, t_arrive + dwell_s, SETTLE_BAND_MM)
        out["points"].append({"point": name, "position_mm": [float(v) * 1e3 for v in point], **m.as_dict()})
    return out


def format_points(summaries: list[dict]) -> str:
    """Console lines of the pick-place figures of ``summaries`` (runner summaries with a
    ``"pick_place"`` entry): one line per controller and point."""
    lines = []
    for s in summaries:
        pp = s["pick_place"]
        for p in pp["points"]:
            settling_s = p["settling_s"]
            settle = "not settled" if math.isnan(settling_s) else f"settled in {settling_s * 1e3:.0f} ms"
            lines.append(
                f"{s['controller']:<13} {p['point']:<5} error {p['error_at_arrival_mm']:.4f} mm at "
                f"arrival, {settle} (band {p['band_mm']:g} mm), {p['error_at_end_mm']:.4f} mm after "
                f"{pp['dwell_s']:g} s"
            )
    return "\n".join(lines)
