"""Joint-space dynamics of the delta robot: Codourey's simplified model (paper eqs (11)-(15)).

Readable, vectorised reference model; :mod:`deltaservo.sim.plant` integrates the same equations
with a scalar hot path and is tested against :func:`forward_dynamics`.

Model (all at the joint side, θ positive downward, ``docs/robot.md``)::

    τ_motor = I_b·θ̈ + m_nt·Jᵀ·(p̈ + g·ẑ) + τ_arm(θ) + τ_friction(θ̇) - τ_d,   p̈ = J·θ̈ + J̇·θ̇
    ⇔  M(θ)·θ̈ = τ_motor - m_nt·Jᵀ·(J̇·θ̇ + g·ẑ) - τ_arm(θ) - τ_friction(θ̇) + τ_d
    M(θ) = I_b·𝟙 + m_nt·JᵀJ
    I_b  = La²·(m_arm/3 + m_elbow + (2/3)·m_forearm) + N²·J_m
    m_nt = m_platform + m_payload + 3·(1/3)·m_forearm
    τ_arm(θ_i)   = -g·La·(m_arm/2 + m_elbow + (2/3)·m_forearm)·cos θ_i     (gravity pulls toward +θ)
    τ_motor      = η·N·k_t·i,  i = (k_amp·u - k_e·N·θ̇)/R                 (inductance neglected)
    τ_friction   = b_v·θ̇ + τ_c·tanh(θ̇/ω_s)

The armature inductance is left out: for a small brushed motor L/R is well under 1 ms, against a
mechanical time constant M/D near 19 ms and a 1 ms control period.
"""

from __future__ import annotations

import numpy as np

from deltaservo.sim.kinematics import forward_kinematics, jacobian, jacobian_dot_times
from deltaservo.sim.params import RobotParams

__all__ = [
    "joint_inertia_kg_m2",
    "platform_mass_kg",
    "arm_gravity_lever_kg_m",
    "mass_matrix",
    "motor_torque_nm",
    "friction_torque_nm",
    "gravity_torque_nm",
    "coriolis_torque_nm",
    "forward_dynamics",
    "potential_energy_j",
    "kinetic_energy_j",
    "joint_first_order_model",
]


def joint_inertia_kg_m2(params: RobotParams) -> float:
    """I_b (kg·m²): upper arm as a rod about its end, elbow masses at La, reflected rotor."""
    m, d = params.masses, params.drive
    return (
        params.geometry.La_m**2 * (m.upper_arm_kg / 3.0 + m.elbow_kg + (2.0 / 3.0) * m.forearm_pair_kg)
        + d.gear_ratio**2 * d.rotor_inertia_kg_m2
    )


def platform_mass_kg(params: RobotParams) -> float:
    """m_nt (kg): platform, payload and a third of each of the three forearm pairs."""
    m = params.masses
    return m.platform_kg + m.payload_kg + m.forearm_pair_kg


def arm_gravity_lever_kg_m(params: RobotParams) -> float:
    """First mass moment of one upper arm and its elbow masses about the joint (kg·m)."""
    m = params.masses
    return params.geometry.La_m * (m.upper_arm_kg / 2.0 + m.elbow_kg + (2.0 / 3.0) * m.forearm_pair_kg)


def mass_matrix(params: RobotParams, theta_rad) -> np.ndarray:
    """M(θ) = I_b·𝟙 + m_nt·JᵀJ (kg·m², shape (..., 3, 3))."""
    J = jacobian(params.geometry, theta_rad)
    return joint_inertia_kg_m2(params) * np.eye(3) + platform_mass_kg(params) * np.swapaxes(J, -1, -2) @ J


def motor_torque_nm(params: RobotParams, u_v, omega_rad_s) -> np.ndarray:
    """Joint torque η·N·k_t·(k_amp·u - k_e·N·θ̇)/R (N·m) for the applied command ``u_v`` (V;
    the caller clamps it) at joint speed ``omega_rad_s``."""
    d = params.drive
    current_a = (
        d.amplifier_gain_v_v * np.asarray(u_v, float)
        - d.back_emf_v_s_rad * d.gear_ratio * np.asarray(omega_rad_s, float)
    ) / d.resistance_ohm
    return d.gear_efficiency * d.gear_ratio * d.torque_constant_nm_a * current_a


def friction_torque_nm(params: RobotParams, omega_rad_s) -> np.ndarray:
    """Viscous plus smooth Coulomb friction b_v·θ̇ + τ_c·tanh(θ̇/ω_s) (N·m, opposes motion)."""
    d = params.drive
    omega = np.asarray(omega_rad_s, float)
    return d.viscous_nm_s_rad * omega + d.coulomb_nm * np.tanh(omega / d.coulomb_smoothing_rad_s)


def gravity_torque_nm(params: RobotParams, theta_rad) -> np.ndarray:
    """G(θ) = m_nt·g·Jᵀ·ẑ + τ_arm(θ) (N·m): the torque the motors must supply to hold still.
    Negative near home: gravity pulls arms and platform toward +θ (down)."""
    theta = np.asarray(theta_rad, float)
    J = jacobian(params.geometry, theta)
    g = params.gravity_m_s2
    return platform_mass_kg(params) * g * J[..., 2, :] - g * arm_gravity_lever_kg_m(params) * np.cos(theta)


def coriolis_torque_nm(params: RobotParams, theta_rad, omega_rad_s) -> np.ndarray:
    """Centrifugal and Coriolis torque m_nt·Jᵀ·J̇·θ̇ (N·m)."""
    geometry = params.geometry
    J = jacobian(geometry, theta_rad)
    acc = jacobian_dot_times(geometry, theta_rad, omega_rad_s)
    return platform_mass_kg(params) * np.einsum("...ji,...j->...i", J, acc)


def forward_dynamics(params: RobotParams, theta_rad, omega_rad_s, u_v, disturbance_nm=0.0) -> np.ndarray:
    """θ̈ (rad/s²) for applied commands ``u_v`` (V, not clamped here) and an external joint
    torque ``disturbance_nm`` (N·m, adds to the motor torque)."""
    rhs = (
        motor_torque_nm(params, u_v, omega_rad_s)
        + np.asarray(disturbance_nm, float)
        - friction_torque_nm(params, omega_rad_s)
        - gravity_torque_nm(params, theta_rad)
        - coriolis_torque_nm(params, theta_rad, omega_rad_s)
    )
    return np.linalg.solve(mass_matrix(params, theta_rad), rhs[..., None])[..., 0]


def potential_energy_j(params: RobotParams, theta_rad) -> np.ndarray:
    """Gravitational energy (J) relative to the base plane: platform plus arms and elbows."""
    theta = np.asarray(theta_rad, float)
    z_m = forward_kinematics(params.geometry, theta)[..., 2]
    g = params.gravity_m_s2
    return platform_mass_kg(params) * g * z_m - g * arm_gravity_lever_kg_m(params) * np.sum(
        np.sin(theta), axis=-1
    )


def kinetic_energy_j(params: RobotParams, theta_rad, omega_rad_s) -> np.ndarray:
    """½·θ̇ᵀ·M(θ)·θ̇ (J)."""
    omega = np.asarray(omega_rad_s, float)
    return 0.5 * np.einsum("...i,...ij,...j->...", omega, mass_matrix(params, theta_rad), omega)


def joint_first_order_model(params: RobotParams, theta_rad=(0.0, 0.0, 0.0)):
    """Per-joint linearised model θ̈ = -a·θ̇ + b·u near the pose ``theta_rad``.

    Returns ``(a_1_s, b_rad_s2_v)``, two arrays of shape (3,): a = D/M_ii and b = K_u/M_ii with
    D = η·N²·k_t·k_e/R + b_v (back-EMF plus viscous damping), K_u = η·N·k_t·k_amp/R and M_ii the
    diagonal of M(θ). Coupling, gravity, Coriolis and Coulomb friction are left to the
    disturbance (the Coulomb law's slope at rest, τ_c/ω_s, is a stiction effect, not damping).
    Defaults near home: a ≈ 53.4 1/s, b ≈ 50.8 rad/(s²·V).
    """
    M_ii = np.diagonal(mass_matrix(params, np.asarray(theta_rad, float)), axis1=-2, axis2=-1)
    d = params.drive
    return d.damping_nm_s_rad / M_ii, d.torque_per_volt_nm_v / M_ii
