"""Kinematics of the 3-DOF rotary delta robot (paper section 2.1, eqs (1)-(10)).

Conventions (``docs/robot.md``): base frame O-xyz with z up and the platform below the base
(p_z < 0); limb i (1, 2, 3) sits at ψ_i = 0°, 120°, 240° around z; A_i = R_z(ψ_i)·[Lh, 0, 0].
The joint angle θ_i is POSITIVE DOWNWARD: the elbow is B_i = A_i + R_z(ψ_i)·La·[cos θ_i, 0,
-sin θ_i]. θ = 0 puts the upper arms horizontal. C_i = P + R_z(ψ_i)·[Lr, 0, 0].

All functions are vectorised: poses ``p_m`` and angles ``theta_rad`` are arrays ``(..., 3)``
(metres, radians); Jacobians are ``(..., 3, 3)`` with ṗ = J·θ̇. The solutions are the usual
elbow-out branch (elbows outside the arms' plane of rotation pointing away from the axis) and the
platform below the elbows.
"""

from __future__ import annotations

import numpy as np

from deltaservo.sim.params import Geometry

__all__ = [
    "WorkspaceError",
    "PSI_RAD",
    "inverse_kinematics",
    "forward_kinematics",
    "jacobian",
    "jacobian_dot_times",
]

#: Limb azimuths ψ_i (rad): 0°, 120°, 240°.
PSI_RAD = np.deg2rad([0.0, 120.0, 240.0])
_COS_PSI = np.cos(PSI_RAD)
_SIN_PSI = np.sin(PSI_RAD)


class WorkspaceError(ValueError):
    """A pose or a set of joint angles the mechanism cannot take; one line naming it."""


def _fmt_mm(p_m: np.ndarray) -> str:
    return "(" + ", ".join(f"{1e3 * v:.1f}" for v in p_m) + ") mm"


def _fmt_rad(theta_rad: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.4f}" for v in theta_rad) + ") rad"


def _as_triples(name: str, values) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), not {arr.shape}")
    return arr


def inverse_kinematics(geometry: Geometry, p_m) -> np.ndarray:
    """Joint angles θ (rad, positive downward) that put the platform centre P at ``p_m``.

    Follows the paper: per limb the local coordinates c_i of C_i seen from A_i (eq (3)),
    θ3i = acos(c_yi/Lb) (eq (4)), θ2i from the sum of squares (eqs (5)-(6)), θ1i from eq (2);
    the joint angle is θ_i = -θ1i because the paper measures θ1i upward from x_i.
    Eq (3) as printed adds (Lh - Lr); with x_i pointing from O to A_i the offset of C_i from A_i
    is (Lr - Lh), which is used here (it reproduces the 335.4 mm home height).

    Raises :class:`WorkspaceError` naming the first unreachable pose (mm) and its limb.
    """
    p = _as_triples("p_m", p_m)
    La, Lb = geometry.La_m, geometry.Lb_m
    px, py, pz = p[..., 0, None], p[..., 1, None], p[..., 2, None]
    # eq (3): rotate P into limb frame i, shift by the offset of C_i from A_i
    c_x = _COS_PSI * px + _SIN_PSI * py + (geometry.Lr_m - geometry.Lh_m)
    c_y = -_SIN_PSI * px + _COS_PSI * py
    c_z = np.broadcast_to(pz, c_x.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta_3 = np.arccos(c_y / Lb)  # eq (4)
        sin_3 = np.sin(theta_3)
        cos_2 = (c_x**2 + c_y**2 + c_z**2 - La**2 - Lb**2) / (2.0 * La * Lb * sin_3)  # eq (6)
    bad = ~(np.abs(c_y) < Lb) | ~(np.abs(cos_2) <= 1.0)
    if np.any(bad):
        index = tuple(np.argwhere(bad)[0])
        limb = index[-1] + 1
        raise WorkspaceError(
            f"pose {_fmt_mm(p[index[:-1]])} is outside the workspace: limb {limb} cannot reach it"
        )
    theta_2 = -np.arccos(cos_2)  # elbow-out branch: the forearm folds back under the arm
    # eq (2), x and z rows: c_x + j c_z = (k1 + j k2) e^{j θ1}
    k1 = La + Lb * sin_3 * np.cos(theta_2)
    k2 = Lb * sin_3 * np.sin(theta_2)
    theta_1 = np.arctan2(c_z, c_x) - np.arctan2(k2, k1)
    theta_1 = (theta_1 + np.pi) % (2.0 * np.pi) - np.pi
    return -theta_1


def _sphere_centres(geometry: Geometry, theta: np.ndarray):
    """E_i = B_i - R_i·[Lr, 0, 0], the centre of the sphere of radius Lb that holds P, plus
    b_i = ∂E_i/∂θ_i and b'_i = ∂²E_i/∂θ_i², all (..., 3 limbs, 3 xyz)."""
    La = geometry.La_m
    c, s = np.cos(theta), np.sin(theta)
    radial = geometry.Lh_m - geometry.Lr_m + La * c
    E = np.stack([radial * _COS_PSI, radial * _SIN_PSI, -La * s], axis=-1)
    b = np.stack([-La * s * _COS_PSI, -La * s * _SIN_PSI, -La * c], axis=-1)
    b2 = np.stack([-La * c * _COS_PSI, -La * c * _SIN_PSI, La * s], axis=-1)
    return E, b, b2


def forward_kinematics(geometry: Geometry, theta_rad) -> np.ndarray:
    """Platform centre P (m) for joint angles θ (rad, positive downward).

    Closed form: P is the lower intersection of the three spheres of radius Lb around
    E_i = B_i - R_i·[Lr, 0, 0]. Raises :class:`WorkspaceError` naming the first set of angles for
    which the forearms cannot close the loop.
    """
    theta = _as_triples("theta_rad", theta_rad)
    E, _, _ = _sphere_centres(geometry, theta)
    e1 = E[..., 0, :]
    u = E[..., 1, :] - e1
    v = E[..., 2, :] - e1
    n = np.cross(u, v)
    uu = np.sum(u * u, axis=-1)
    vv = np.sum(v * v, axis=-1)
    uv = np.sum(u * v, axis=-1)
    # q = P - E_1 = α u + β v + t n; |q - u| = |q - v| = |q| gives the 2x2 system for α, β
    det = uu * vv - uv * uv
    alpha = 0.5 * (uu * vv - uv * vv) / det
    beta = 0.5 * (vv * uu - uv * uu) / det
    q0 = alpha[..., None] * u + beta[..., None] * v
    nn = np.sum(n * n, axis=-1)
    disc = (geometry.Lb_m**2 - np.sum(q0 * q0, axis=-1)) / nn
    if np.any(~(disc >= 0.0)):
        index = tuple(np.argwhere(~(disc >= 0.0))[0]) if disc.ndim else ()
        raise WorkspaceError(
            f"joint angles {_fmt_rad(theta[index])} are outside the workspace: "
            "the forearms cannot reach a common platform point"
        )
    # the platform hangs below the elbows: pick the root with the lower z
    t = -np.copysign(np.sqrt(disc), n[..., 2])
    return e1 + q0 + t[..., None] * n


def _constraint_terms(geometry: Geometry, theta: np.ndarray, p: np.ndarray | None):
    E, b, b2 = _sphere_centres(geometry, theta)
    if p is None:
        p = forward_kinematics(geometry, theta)
    s = p[..., None, :] - E  # forearm vectors B_i→C_i (eq (8)'s Φ_i)
    sb = np.sum(s * b, axis=-1)  # diagonal of eq (9)'s right factor
    return s, sb, b, b2


def jacobian(geometry: Geometry, theta_rad, p_m=None) -> np.ndarray:
    """J (m/rad, shape (..., 3, 3)) with ṗ = J·θ̇ (paper eqs (7)-(9)).

    From the closure |C_i - B_i| = Lb: s_iᵀ·ṗ = (s_iᵀ·∂B_i/∂θ_i)·θ̇_i with s_i = C_i - B_i, so
    J = [s_1 s_2 s_3]ᵀ⁻¹·diag(s_iᵀ·∂B_i/∂θ_i). ``p_m`` (the FK of θ) may be passed to skip FK.
    """
    theta = _as_triples("theta_rad", theta_rad)
    s, sb, _, _ = _constraint_terms(geometry, theta, None if p_m is None else np.asarray(p_m, float))
    return np.linalg.solve(s, sb[..., None, :] * np.eye(3))


def jacobian_dot_times(geometry: Geometry, theta_rad, omega_rad_s, p_m=None) -> np.ndarray:
    """J̇·θ̇ (m/s², shape (..., 3)) so that p̈ = J·θ̈ + J̇·θ̇ (the velocity part of eq (10)).

    Differentiating s_iᵀ·(ṗ - b_i·θ̇_i) = 0 once more gives
    s_iᵀ·p̈ = (s_iᵀ·b_i)·θ̈_i + s_iᵀ·b'_i·θ̇_i² - |ṡ_i|², with b_i = ∂B_i/∂θ_i,
    b'_i = ∂²B_i/∂θ_i² and ṡ_i = ṗ - b_i·θ̇_i; hence J̇·θ̇ = S⁻¹·[s_iᵀ·b'_i·θ̇_i² - |ṡ_i|²].
    """
    theta = _as_triples("theta_rad", theta_rad)
    omega = _as_triples("omega_rad_s", omega_rad_s)
    s, sb, b, b2 = _constraint_terms(geometry, theta, None if p_m is None else np.asarray(p_m, float))
    p_dot = np.linalg.solve(s, (sb * omega)[..., None])[..., 0]
    s_dot = p_dot[..., None, :] - b * omega[..., None]
    rhs = np.sum(s * b2, axis=-1) * omega**2 - np.sum(s_dot * s_dot, axis=-1)
    return np.linalg.solve(s, rhs[..., None])[..., 0]
