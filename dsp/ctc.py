"""Computed torque control (CTC) with PD on the error, one joint, float only.

The robot model (Codourey's, :mod:`deltaservo.sim.dynamics`) does not live here (the DSP layer
does not import the simulator): the factory in :mod:`deltaservo.sim.controllers` evaluates it
along the reference, sample by sample, and hands this law the arrays. Joint j's torque at
sample k is

    τ(k) = τ_ff(k) + M_jj(k)·[kp·(θd - θ) + kd·(θ̇d - θ̇)] + D·θ̇
    τ_ff = [M(θd)·θ̈d + m_nt·Jᵀ·J̇·θ̇d + G(θd) + τ_c·tanh(θ̇d/ω_s)]_j       (the model's inverse)
    u_v  = clamp(τ / K_u, ±u_limit_v)

with M_jj the diagonal of the mass matrix on the reference, D the linear damping (back-EMF plus
viscous) and K_u the stall torque per volt, both of the drive model. Per-joint form: the coupled
terms come from the reference of all joints (the law sees only its own measurement), the linear
damping from the measured θ̇ (so that it cancels the plant's own), the PD is decentralised. With
an exact model the error obeys ë + kd·ė + kp·e = 0: kp = ω², kd = 2ω is a double pole at -ω.

Latency: u(k) uses the measurement of sample k. After the last sample of the arrays the last
value is held (the reference holds too). Reset: :func:`initial_state` (sample 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

from deltaservo.dsp.control import ControlParamError, Reference, check_finite, check_positive, clamp
from deltaservo.dsp.measure import Measurement

__all__ = ["CtcParams", "CtcState", "initial_state", "step"]


@dataclass(frozen=True)
class CtcParams:
    """Parameters of one joint's computed-torque law.

    tau_ff_nm: model torque τ_ff per sample [N·m] (the reference's length, >= 1 entry);
    inertia_kg_m2: M_jj per sample [kg·m²] (> 0, same length); damping_nm_s_rad: D >= 0;
    torque_per_volt_nm_v: K_u > 0 [N·m/V]; kp_1_s2 > 0 [1/s²], kd_1_s >= 0 [1/s]; h_s > 0 [s];
    u_limit_v > 0 [V].
    """

    tau_ff_nm: tuple[float, ...] = field(repr=False)
    inertia_kg_m2: tuple[float, ...] = field(repr=False)
    damping_nm_s_rad: float
    torque_per_volt_nm_v: float
    kp_1_s2: float
    kd_1_s: float
    h_s: float
    u_limit_v: float = 10.0

    def __post_init__(self) -> None:
        n = len(self.tau_ff_nm)
        if n == 0 or len(self.inertia_kg_m2) != n:
            raise ControlParamError(
                f"tau_ff_nm and inertia_kg_m2 must have the same length >= 1, not {n} and "
                f"{len(self.inertia_kg_m2)}"
            )
        if not all(m > 0.0 for m in self.inertia_kg_m2):
            raise ControlParamError("inertia_kg_m2 must be > 0 at every sample")
        for t in (self.tau_ff_nm[0], self.tau_ff_nm[-1]):
            check_finite("tau_ff_nm", t)
        check_positive("damping_nm_s_rad", self.damping_nm_s_rad, allow_zero=True)
        check_positive("torque_per_volt_nm_v", self.torque_per_volt_nm_v)
        check_positive("kp_1_s2", self.kp_1_s2)
        check_positive("kd_1_s", self.kd_1_s, allow_zero=True)
        check_positive("h_s", self.h_s)
        check_positive("u_limit_v", self.u_limit_v)


class CtcState(NamedTuple):
    """k: index of this sample in the model arrays (reset 0)."""

    k: int


def initial_state(params: CtcParams) -> CtcState:
    """Reset state: sample 0."""
    return CtcState(0)


def step(params: CtcParams, state: CtcState, meas: Measurement, ref: Reference) -> tuple[CtcState, float]:
    """One sample of CTC on ``meas`` (θ, θ̇); returns (new state, u_v limited to ±u_limit_v)."""
    p = params
    i = min(state.k, len(p.tau_ff_nm) - 1)
    e = ref.theta_rad - meas.theta_rad
    e_dot = ref.omega_rad_s - meas.omega_rad_s
    tau = p.tau_ff_nm[i] + p.inertia_kg_m2[i] * (p.kp_1_s2 * e + p.kd_1_s * e_dot)
    tau += p.damping_nm_s_rad * meas.omega_rad_s
    return CtcState(state.k + 1), clamp(tau / p.torque_per_volt_nm_v, p.u_limit_v)
