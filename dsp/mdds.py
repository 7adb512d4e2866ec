"""MDDS (manifold deformation design scheme), n = 2, one joint: the paper's eqs (30)-(36).

Error coordinates: x1 = θd - θ [rad], x2 = θ̇d - θ̇ [rad/s]. For a joint identified as
θ̈ = -a·θ̇ + b·u (b > 0), ẋ2 = f + b̄·u + (lumped disturbance) with f = θ̈d + a·θ̇ and b̄ ≈ -b < 0:
in error coordinates a positive voltage LOWERS x2, so b̄ is negative.

Per sample (h = sampling interval, u_es(0) = 0):

    x2*(t)   = -c1·[x1(t-h) + h·x2(t-h)]              target predicted one sample earlier  (30)
    u_es(t)  = u_es(t-h) - [x2(t) - x2*(t)] / (b̄·h)   one-sample-late disturbance estimate (35)
    u(t)     = -f/b̄ - {c1·[x1 + h·x2] + x2} / (b̄·h) + u_es(t)                             (36)
    u_v      = clamp(u, ±u_limit_v)

Rest band (``rest_band_rad`` δ1 >= 0, ``rest_band_rad_s`` δ2 >= 0; both 0 = the paper's law):
while the reference is at rest (θ̇d = θ̈d = 0 exactly, a held set point) the law sees the dead
zones of the position error and of the measured velocity, x1 - clamp(x1, ±δ1) and
θ̇ - clamp(θ̇, ±δ2) (the velocity also in f). Inside both the command holds (x2* = 0 from the
second such sample on, so u_es stops and u = u_es). Why: at rest u_es integrates x1 (it gains
c1·x1/|b̄| per sample when x2 = 0), and an encoder's position is known only to within a count,
so no measured x1 is ever exactly 0: the integrator winds until the joint crosses a line, the
error flips sign, and the joint hunts across one or two lines for ever; and every line crossed
moves the measured velocity by up to a count per sample, which through the one-step law's
velocity gain (about 0.2 V per count/sample on the default robot, eight times the Coulomb
friction's 0.026 V) kicks the joint over the next line (docs/experiments.md, "Limit cycle at
rest"). The cost: a static error of up to δ1 at rest, and no damping of a drift slower than δ2
until the error leaves δ1; none while the reference moves.

Algebraically this is discrete time-delay control with K_P = c1/h, K_D = c1 + 1/h (see
:mod:`deltaservo.dsp.tdc`). θ and θ̇ come from the measurement stage (:mod:`deltaservo.dsp.measure`;
the backward difference of the encoder angle today). Latency: u(t) uses the measurement of the
same sample (zero added delay).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from deltaservo.dsp.control import ControlParamError, Reference, check_finite, check_positive, clamp
from deltaservo.dsp.measure import Measurement

__all__ = ["MddsParams", "MddsState", "initial_state", "step", "choose_b_bar", "B_BAR_MARGIN"]

#: Smallest and default |b̄| / b_identified (see :func:`choose_b_bar`).
B_BAR_MARGIN = 1.5


@dataclass(frozen=True)
class MddsParams:
    """Parameters of one joint's MDDS law.

    c1_1_s: manifold slope c1 > 0 [1/s] (error time constant 1/c1; the paper uses 20).
    b_bar: assumed input gain in error coordinates, < 0 [rad/(s²·V)] (see :func:`choose_b_bar`).
    a_1_s: identified velocity pole a >= 0 [1/s] (used in f = θ̈d + a·θ̇).
    h_s: sampling interval h > 0 [s] (paper: 1e-3). Requires c1·h < 1.
    u_limit_v: bounded effort ±u_limit_v > 0 [V] (paper: 10).
    anti_windup: predict x2* from the limited command (True) or the literal law (False).
    rest_band_rad: dead zone δ1 >= 0 [rad] on x1 while the reference is at rest (0: none);
    rest_band_rad_s: dead zone δ2 >= 0 [rad/s] on the measured velocity then (see the module
    docstring).
    """

    c1_1_s: float
    b_bar: float
    a_1_s: float
    h_s: float
    u_limit_v: float = 10.0
    anti_windup: bool = True
    rest_band_rad: float = 0.0
    rest_band_rad_s: float = 0.0

    def __post_init__(self) -> None:
        c1 = check_positive("c1_1_s", self.c1_1_s)
        b_bar = check_finite("b_bar", self.b_bar)
        if b_bar >= 0.0:
            raise ControlParamError(f"b_bar must be < 0 (error coordinates), not {b_bar:g}")
        check_positive("a_1_s", self.a_1_s, allow_zero=True)
        h = check_positive("h_s", self.h_s)
        check_positive("u_limit_v", self.u_limit_v)
        check_positive("rest_band_rad", self.rest_band_rad, allow_zero=True)
        check_positive("rest_band_rad_s", self.rest_band_rad_s, allow_zero=True)
        if c1 * h >= 1.0:
            raise ControlParamError(f"c1_1_s * h_s must be < 1, not {c1 * h:g}")


class MddsState(NamedTuple):
    """State between samples (reset values from :func:`initial_state`).

    x2_star_rad_s: x2*(t) predicted at the previous sample (unused until ``primed``).
    u_es_v: disturbance estimate u_es(t-h) [V] (reset 0).
    primed: False until the first sample has been processed (u_es(0) = 0, eq 35).
    """

    x2_star_rad_s: float
    u_es_v: float
    primed: bool


def initial_state(params: MddsParams) -> MddsState:
    """Reset state: u_es = 0, unprimed."""
    return MddsState(0.0, 0.0, False)


def step(params: MddsParams, state: MddsState, meas: Measurement, ref: Reference) -> tuple[MddsState, float]:
    """One sample of MDDS on ``meas`` (θ, θ̇); returns (new state, u_v limited to ±u_limit_v)."""
    h = params.h_s
    c1 = params.c1_1_s
    bh = params.b_bar * h
    omega = meas.omega_rad_s
    x1 = ref.theta_rad - meas.theta_rad
    if ref.omega_rad_s == 0.0 and ref.alpha_rad_s2 == 0.0:  # a held set point: the rest band
        x1 -= clamp(x1, params.rest_band_rad)
        omega -= clamp(omega, params.rest_band_rad_s)
    x2 = ref.omega_rad_s - omega
    u_es = state.u_es_v
    if state.primed:
        u_es = u_es - (x2 - state.x2_star_rad_s) / bh
    f = ref.alpha_rad_s2 + params.a_1_s * omega
    sliding = c1 * (x1 + h * x2)
    u = -f / params.b_bar - (sliding + x2) / bh + u_es
    u_v = clamp(u, params.u_limit_v)
    x2_star_next = -sliding
    if params.anti_windup:
        # What the plant will really do next: the limited command, not the computed one.
        x2_star_next += bh * (u_v - u)
    return MddsState(x2_star_next, u_es, True), u_v


def choose_b_bar(b_identified: float, margin: float = B_BAR_MARGIN) -> float:
    """b̄ for an identified input gain b > 0 [rad/(s²·V)]: returns -margin·b (< 0).

    Rule |b̄| >= 1.5·b (margin >= 1.5, default 1.5). With exact velocity TDC/MDDS is stable for
    0 < b/|b̄| < 2; with the backward-difference velocity the measured velocity lags half a sample,
    and the one-step law's closed loop (linearised, h = 1 ms, c1 = 20) is unstable below
    |b̄| ≈ 1.40·b for a = 53.5 1/s (≈ 1.60·b for a pure double integrator): |b̄| = b is a
    ±7-9 V limit cycle once saturation bounds it. At 1.5·b the loop rings at ≈ 165 Hz, decaying
    with ≈ 67 ms; at 2·b the ring decays with ≈ 17 ms. Larger margins also absorb b rising ~19 %
    with the arm pose, at the price of a slower disturbance estimate.
    """
    b = check_positive("b_identified", b_identified)
    margin = check_finite("margin", margin)
    if margin < B_BAR_MARGIN:
        raise ControlParamError(f"margin must be >= {B_BAR_MARGIN:g} (|b_bar| >= 1.5*b), not {margin:g}")
    return -margin * b
