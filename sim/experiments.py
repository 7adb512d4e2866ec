"""The paper's two experiments: their references and their float closed-loop runs.

Experiment 1 (``step``): every joint steps 0 → −1 rad at t = 0.1 s (Table 1).
Experiment 2 (``trajectory``): P_d(t) = [5(1 − cos 2πt), 5(1 − cos 2πt), −335] mm for 1 s, mapped to
the joints through inverse kinematics (Table 2); ``trajectory-fast`` is the same path at 4 Hz;
joint velocity and acceleration references through the
Jacobian (θ̇ = J⁻¹ṗ, θ̈ = J⁻¹(p̈ − J̇θ̇)).

Both are sampled at the control rate (1 kHz, h = 1 ms) with ±10 V effort. A run returns a
:class:`~deltaservo.sim.results.Run` with everything the metrics, the CSV export and the plots need.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from deltaservo.sim import kinematics
from deltaservo.sim.params import RobotParams
from deltaservo.sim.results import Run  # re-exported: a run's typed result lives in sim/results.py

__all__ = ["EXPERIMENTS", "Experiment", "ReferenceTrack", "Run", "reference_track"]


@dataclass(frozen=True)
class Experiment:
    """One experiment of the paper; ``kind`` selects how the reference is built."""

    name: str
    kind: str
    duration_s: float
    description: str
    step_time_s: float = 0.0
    step_target_rad: float = 0.0
    amplitude_m: float = 0.0
    frequency_hz: float = 0.0
    height_m: float = 0.0


EXPERIMENTS = {
    "step": Experiment(
        name="step",
        kind="step",
        duration_s=1.0,
        step_time_s=0.1,
        step_target_rad=-1.0,
        description="Experiment 1: all joints step 0 -> -1 rad at t = 0.1 s",
    ),
    "trajectory": Experiment(
        name="trajectory",
        kind="cartesian",
        duration_s=1.0,
        amplitude_m=0.005,
        frequency_hz=1.0,
        height_m=-0.335,
        description="Experiment 2: P_d(t) = [5(1-cos 2πt), 5(1-cos 2πt), -335] mm for 1 s",
    ),
    # The paper's path is gentle (joint speeds <= 0.2 rad/s); the same path four times as fast
    # (16x the acceleration) shows how the controllers degrade.
    "trajectory-fast": Experiment(
        name="trajectory-fast",
        kind="cartesian",
        duration_s=1.0,
        amplitude_m=0.005,
        frequency_hz=4.0,
        height_m=-0.335,
        description="stress case: Experiment 2's path at 4 Hz, "
        "P_d(t) = [5(1-cos 8πt), 5(1-cos 8πt), -335] mm",
    ),
}


@dataclass(frozen=True)
class ReferenceTrack:
    """Joint references at the control instants t_k = k·h, arrays of shape (N, 3) (t_s: (N,))."""

    t_s: np.ndarray
    theta_rad: np.ndarray
    omega_rad_s: np.ndarray
    alpha_rad_s2: np.ndarray

    @property
    def theta0_rad(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.theta_rad[0])


def _cartesian_path(exp: Experiment, t: np.ndarray):
    w = 2 * math.pi * exp.frequency_hz
    a = exp.amplitude_m
    xy = a * (1 - np.cos(w * t))
    dxy = a * w * np.sin(w * t)
    ddxy = a * w * w * np.cos(w * t)
    zeros = np.zeros_like(t)
    p = np.stack([xy, xy, np.full_like(t, exp.height_m)], axis=-1)
    dp = np.stack([dxy, dxy, zeros], axis=-1)
    ddp = np.stack([ddxy, ddxy, zeros], axis=-1)
    return p, dp, ddp


def reference_track(exp: Experiment, params: RobotParams) -> ReferenceTrack:
    """Sample the experiment's reference at the control rate of ``params``."""
    h = 1.0 / params.timing.control_rate_hz
    n = int(round(exp.duration_s / h))
    t = np.arange(n) * h
    if exp.kind == "step":
        theta = np.where(t[:, None] >= exp.step_time_s - 1e-12, exp.step_target_rad, 0.0) * np.ones(3)
        zeros = np.zeros_like(theta)
        return ReferenceTrack(t, theta, zeros, zeros.copy())
    p, dp, ddp = _cartesian_path(exp, t)
    g = params.geometry
    theta = kinematics.inverse_kinematics(g, p)
    jac = kinematics.jacobian(g, theta)
    omega = np.linalg.solve(jac, dp[..., None])[..., 0]
    jdot_omega = kinematics.jacobian_dot_times(g, theta, omega)
    alpha = np.linalg.solve(jac, (ddp - jdot_omega)[..., None])[..., 0]
    return ReferenceTrack(t, theta, omega, alpha)
