"""Linear ADRC (active disturbance rejection control, Gao 2003), one joint, second order.

Plant seen by the law: θ̈ = f + b0·u, with b0 > 0 the assumed input gain [rad/(s²·V)] and f the
total disturbance (damping -a·θ̇, gravity, coupling, friction, the error in b0), estimated by an
extended state observer (ESO) on the measured angle only: z1 ≈ θ, z2 ≈ θ̇, z3 ≈ f.

Discrete ESO in the "current" form (Miklosovic, Radke & Gao, ACC 2006): with h the sample
interval, Φ = [[1, h, h²/2], [0, 1, h], [0, 0, 1]], Γ = b0·[h²/2, h, 0] and C = [1, 0, 0], at
sample k

    z̄(k)   = ẑ(k) + L·(θ(k) - ẑ1(k))                 correction with this sample's angle
    u(k)   = [θ̈d + kp·(θd - z̄1) + kd·(θ̇d - z̄2) - z̄3] / b0,   u_v = clamp(u, ±u_limit_v)
    ẑ(k+1) = Φ·z̄(k) + Γ·u_v(k)                       prediction with the APPLIED command

    L = [1 - β³, (3/(2h))·(1 - β)²·(1 + β), (1 - β)³/h²],   β = exp(-ωo·h)

puts the three eigenvalues of the observer's error dynamics Φ·(I - L·C) at β (the discrete image
of a triple pole at -ωo). kp = ωc², kd = 2ωc places the tracking error's poles at -ωc (double).

Anti-windup: the observer is driven by the limited command u_v, so saturation is not mistaken for
a disturbance (z3 does not wind up); there is no integrator to clamp.

Only θ of the measurement is read (the ESO is its own velocity estimator; :attr:`uses_velocity`
of the fixed-point law is False). Latency: u(k) uses θ(k) (zero added delay). Reset:
:func:`initial_state` (ẑ = (θ0, 0, 0) once primed by the first angle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from deltaservo.dsp.control import ControlParamError, Reference, check_positive, clamp
from deltaservo.dsp.measure import Measurement

__all__ = ["AdrcParams", "AdrcState", "initial_state", "step", "observer_gains", "design"]


@dataclass(frozen=True)
class AdrcParams:
    """Parameters of one joint's linear ADRC.

    wc_rad_s: controller bandwidth ωc > 0 [rad/s] (kp = ωc², kd = 2ωc).
    wo_rad_s: observer bandwidth ωo > 0 [rad/s] (ESO poles at exp(-ωo·h)); ωo·h <= 2.
    b0_rad_s2_v: assumed input gain b0 > 0 [rad/(s²·V)].
    h_s: sampling interval h > 0 [s]; u_limit_v: bounded effort ±u_limit_v > 0 [V].
    """

    wc_rad_s: float
    wo_rad_s: float
    b0_rad_s2_v: float
    h_s: float
    u_limit_v: float = 10.0

    def __post_init__(self) -> None:
        check_positive("wc_rad_s", self.wc_rad_s)
        wo = check_positive("wo_rad_s", self.wo_rad_s)
        check_positive("b0_rad_s2_v", self.b0_rad_s2_v)
        h = check_positive("h_s", self.h_s)
        check_positive("u_limit_v", self.u_limit_v)
        if wo * h > 2.0:
            raise ControlParamError(f"wo_rad_s * h_s must be <= 2, not {wo * h:g}")

    @property
    def kp_1_s2(self) -> float:
        return self.wc_rad_s**2

    @property
    def kd_1_s(self) -> float:
        return 2.0 * self.wc_rad_s


class AdrcState(NamedTuple):
    """ẑ(k), the observer's prediction for this sample: z1_rad, z2_rad_s, z3_rad_s2;
    primed: False before the first sample (then ẑ1 is taken from the first angle)."""

    z1_rad: float
    z2_rad_s: float
    z3_rad_s2: float
    primed: bool


def observer_gains(params: AdrcParams) -> tuple[float, float, float]:
    """(l1, l2 [1/s], l3 [1/s²]): the current-form ESO gains placing Φ·(I - L·C) at β³."""
    h = params.h_s
    beta = math.exp(-params.wo_rad_s * h)
    return (1.0 - beta**3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / h, (1.0 - beta) ** 3 / (h * h))


def initial_state(params: AdrcParams) -> AdrcState:
    """Reset state: unprimed (the first sample sets ẑ1 = θ, ẑ2 = ẑ3 = 0)."""
    return AdrcState(0.0, 0.0, 0.0, False)


def step(params: AdrcParams, state: AdrcState, meas: Measurement, ref: Reference) -> tuple[AdrcState, float]:
    """One sample of ADRC on ``meas.theta_rad``; returns (new state, u_v limited to ±u_limit_v)."""
    h, b0 = params.h_s, params.b0_rad_s2_v
    l1, l2, l3 = observer_gains(params)
    y = meas.theta_rad
    if state.primed:
        z1, z2, z3 = state.z1_rad, state.z2_rad_s, state.z3_rad_s2
    else:
        z1, z2, z3 = y, 0.0, 0.0
    e = y - z1
    z1 += l1 * e
    z2 += l2 * e
    z3 += l3 * e
    w = params.wc_rad_s
    u = (ref.alpha_rad_s2 + w * w * (ref.theta_rad - z1) + 2.0 * w * (ref.omega_rad_s - z2) - z3) / b0
    u_v = clamp(u, params.u_limit_v)
    bu = b0 * u_v
    nxt = AdrcState(z1 + h * z2 + 0.5 * h * h * (z3 + bu), z2 + h * (z3 + bu), z3, True)
    return nxt, u_v


def design(
    b_rad_s2_v: float,
    *,
    bandwidth_rad_s: float,
    h_s: float,
    u_limit_v: float = 10.0,
    observer_ratio: float = 5.0,
    b0_margin: float = 1.0,
) -> AdrcParams:
    """The bandwidth rule: ωc = ``bandwidth_rad_s``, ωo = ``observer_ratio``·ωc (Gao's 3..10),
    b0 = ``b0_margin``·b (b > 0 the identified input gain [rad/(s²·V)])."""
    b = check_positive("b_rad_s2_v", b_rad_s2_v)
    ratio = check_positive("observer_ratio", observer_ratio)
    margin = check_positive("b0_margin", b0_margin)
    return AdrcParams(bandwidth_rad_s, ratio * bandwidth_rad_s, margin * b, h_s, u_limit_v)
