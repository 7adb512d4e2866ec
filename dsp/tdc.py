"""Discrete time-delay control (TDC, time-delay estimation; Youcef-Toumi, Hsia & Gao 1990), one joint.

Plant θ̈ = -a·θ̇ + ḡ·u + H with ḡ > 0 the assumed input gain [rad/(s²·V)] and H everything else
(gravity, coupling, friction, gain error), estimated one sample late from the last applied command:

    θ̇(k) from the measurement,        θ̈^(k) = (θ̇(k) - θ̇(k-1)) / h       (backward difference)
    Ĥ(k) = θ̈^(k) + a·θ̇(k-1) - ḡ·u(k-1)                                  (Ĥ(0) = 0)
    u(k) = [θ̈d + a·θ̇(k) - Ĥ(k) + K_D·(θ̇d - θ̇(k)) + K_P·(θd - θ(k))] / ḡ,   limited to ±u_limit_v

``use_applied_u=True`` puts the LIMITED u(k-1) into Ĥ (what the plant really received: the usual
TDC anti-windup); ``False`` uses the computed one.

Equivalence with MDDS (:mod:`deltaservo.dsp.mdds`): with ḡ = -b̄, K_P = c1/h, K_D = c1 + 1/h
(error poles at -c1 and -1/h) and ``use_applied_u`` = MDDS ``anti_windup``, both laws give the same
u(k) whenever the reference samples satisfy θ̇d(k) - θ̇d(k-1) = h·θ̈d(k-1) (steps, ramps, any
reference integrated forward by Euler). :func:`from_mdds` builds those parameters;
:func:`with_poles` builds the softer-pole variant that isolates the one-step (pole -1/h) choice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from deltaservo.dsp.control import ControlParamError, Reference, check_positive, clamp
from deltaservo.dsp.mdds import MddsParams
from deltaservo.dsp.measure import Measurement

__all__ = ["TdcParams", "TdcState", "initial_state", "step", "from_mdds", "with_poles"]


@dataclass(frozen=True)
class TdcParams:
    """kp_1_s2: K_P > 0 [1/s²]; kd_1_s: K_D >= 0 [1/s]; g_bar_rad_s2_v: ḡ > 0 [rad/(s²·V)];
    a_1_s: known velocity pole a >= 0 [1/s]; h_s > 0 [s]; u_limit_v > 0 [V];
    use_applied_u: estimate H from the limited previous command (default True)."""

    kp_1_s2: float
    kd_1_s: float
    g_bar_rad_s2_v: float
    a_1_s: float
    h_s: float
    u_limit_v: float = 10.0
    use_applied_u: bool = True

    def __post_init__(self) -> None:
        check_positive("kp_1_s2", self.kp_1_s2)
        check_positive("kd_1_s", self.kd_1_s, allow_zero=True)
        check_positive("g_bar_rad_s2_v", self.g_bar_rad_s2_v)
        check_positive("a_1_s", self.a_1_s, allow_zero=True)
        check_positive("h_s", self.h_s)
        check_positive("u_limit_v", self.u_limit_v)


class TdcState(NamedTuple):
    """omega_prev_rad_s: θ̇(k-1); u_prev_v: u(k-1) (limited or not, per
    ``use_applied_u``); primed: False before the first sample (then Ĥ = 0). Reset: at rest, u = 0."""

    omega_prev_rad_s: float
    u_prev_v: float
    primed: bool


def initial_state(params: TdcParams) -> TdcState:
    """Reset state: at rest, u = 0."""
    return TdcState(0.0, 0.0, False)


def step(params: TdcParams, state: TdcState, meas: Measurement, ref: Reference) -> tuple[TdcState, float]:
    """One sample of TDC on ``meas`` (θ, θ̇); returns (new state, u_v limited to ±u_limit_v)."""
    h = params.h_s
    g = params.g_bar_rad_s2_v
    a = params.a_1_s
    omega = meas.omega_rad_s
    h_hat = 0.0
    if state.primed:
        alpha = (omega - state.omega_prev_rad_s) / h
        h_hat = alpha + a * state.omega_prev_rad_s - g * state.u_prev_v
    e = ref.theta_rad - meas.theta_rad
    e_dot = ref.omega_rad_s - omega
    u = (ref.alpha_rad_s2 + a * omega - h_hat + params.kd_1_s * e_dot + params.kp_1_s2 * e) / g
    u_v = clamp(u, params.u_limit_v)
    return TdcState(omega, u_v if params.use_applied_u else u, True), u_v


def from_mdds(mdds_params: MddsParams) -> TdcParams:
    """TDC gains equal to an MDDS law: ḡ = -b̄, K_P = c1/h, K_D = c1 + 1/h."""
    p = mdds_params
    return TdcParams(
        kp_1_s2=p.c1_1_s / p.h_s,
        kd_1_s=p.c1_1_s + 1.0 / p.h_s,
        g_bar_rad_s2_v=-p.b_bar,
        a_1_s=p.a_1_s,
        h_s=p.h_s,
        u_limit_v=p.u_limit_v,
        use_applied_u=p.anti_windup,
    )


def with_poles(mdds_params: MddsParams, fast_pole_1_s: float) -> TdcParams:
    """Softer-pole TDC: error poles at -c1 and -fast_pole_1_s (instead of -1/h); same ḡ, a, h, limit.

    fast_pole_1_s: > 0 [1/s], at most 1/h (1/h reproduces :func:`from_mdds`).
    """
    p = mdds_params
    fast = check_positive("fast_pole_1_s", fast_pole_1_s)
    if fast > 1.0 / p.h_s * (1.0 + 1e-12):
        raise ControlParamError(f"fast_pole_1_s must be <= 1/h_s = {1.0 / p.h_s:g}, not {fast:g}")
    return TdcParams(
        kp_1_s2=p.c1_1_s * fast,
        kd_1_s=p.c1_1_s + fast,
        g_bar_rad_s2_v=-p.b_bar,
        a_1_s=p.a_1_s,
        h_s=p.h_s,
        u_limit_v=p.u_limit_v,
        use_applied_u=p.anti_windup,
    )
