"""Performance metrics of a closed-loop run, as the servo-control literature reports them.

All functions take arrays sampled at the control rate: ``t_s`` (N,), joint angles ``theta_rad`` and
references ``theta_ref_rad`` (N, 3), commands ``u_v`` (N, 3). Angles in rad, errors reported in mrad,
tool errors in mm, efforts in V.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "StepMetrics",
    "JointMetrics",
    "step_metrics",
    "joint_metrics",
    "tool_errors_mm",
    "total_variation",
]


@dataclass(frozen=True)
class StepMetrics:
    """Step-response figures of one joint; times in s from the step instant, NaN if never reached."""

    overshoot_pct: float
    settling_2pct_s: float
    rise_10_90_s: float
    steady_state_error_mrad: float


@dataclass(frozen=True)
class JointMetrics:
    """Tracking and effort figures of one joint over a run."""

    rms_error_mrad: float
    max_error_mrad: float
    peak_u_v: float
    rms_u_v: float
    saturated_s: float
    tv_u_v: float

    def as_dict(self) -> dict:
        return asdict(self)


def total_variation(u: np.ndarray) -> float:
    """TV(u) = Σ |u(k) − u(k−1)| in the units of u (the smoothness metric of docs/control.md)."""
    u = np.asarray(u, dtype=float)
    return float(np.abs(np.diff(u)).sum()) if u.size > 1 else 0.0


def step_metrics(t_s, theta_rad, t_step_s: float, start_rad: float, final_rad: float) -> StepMetrics:
    """Overshoot, 2 % settling time and 10–90 % rise time of one joint's step response.

    Overshoot is the largest excursion beyond ``final_rad`` in the direction of the step, in % of the
    step size. Settling time is the first instant after which the response stays within 2 % of the step
    size around ``final_rad``. Steady-state error is the mean error over the last 5 % of the run.
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(theta_rad, dtype=float)
    step = final_rad - start_rad
    if step == 0:
        raise ValueError("step size must be non-zero, not 0")
    after = t >= t_step_s
    t_a, y_a = t[after] - t_step_s, y[after]
    progress = (y_a - start_rad) / step  # 0 at start, 1 at the target
    overshoot = max(0.0, float(progress.max()) - 1.0) * 100.0

    outside = np.abs(progress - 1.0) > 0.02
    if not outside.any():
        settling = 0.0
    elif outside[-1]:
        settling = float("nan")
    else:
        settling = float(t_a[np.nonzero(outside)[0][-1] + 1])

    def first_reach(level):
        idx = np.nonzero(progress >= level)[0]
        return float(t_a[idx[0]]) if idx.size else float("nan")

    rise = first_reach(0.9) - first_reach(0.1)
    tail = max(1, int(0.05 * y_a.size))
    sse = float(np.mean(final_rad - y_a[-tail:])) * 1e3
    return StepMetrics(overshoot, settling, rise, sse)


def joint_metrics(t_s, theta_rad, theta_ref_rad, u_v, u_limit_v: float) -> JointMetrics:
    """Tracking error (reference − measured angle) and effort figures of one joint."""
    t = np.asarray(t_s, dtype=float)
    e = np.asarray(theta_ref_rad, dtype=float) - np.asarray(theta_rad, dtype=float)
    u = np.asarray(u_v, dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    saturated = np.abs(u) >= u_limit_v * (1 - 1e-9)
    return JointMetrics(
        rms_error_mrad=float(np.sqrt(np.mean(e**2))) * 1e3,
        max_error_mrad=float(np.max(np.abs(e))) * 1e3,
        peak_u_v=float(np.max(np.abs(u))),
        rms_u_v=float(np.sqrt(np.mean(u**2))),
        saturated_s=float(saturated.sum()) * dt,
        tv_u_v=total_variation(u),
    )


def tool_errors_mm(forward, theta_rad, theta_ref_rad) -> tuple[float, float]:
    """RMS and max Euclidean tool-point error (mm) between FK(reference) and FK(measured).

    ``forward`` maps (N, 3) joint angles to (N, 3) positions in metres.
    """
    d = forward(np.asarray(theta_ref_rad)) - forward(np.asarray(theta_rad))
    dist = np.linalg.norm(d, axis=-1) * 1e3
    return float(np.sqrt(np.mean(dist**2))), float(dist.max())
