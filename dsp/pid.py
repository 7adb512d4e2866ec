"""PID for one joint, parallel form, in SI units: error in rad, command in V.

    P = kp·(β·θd - θ)                        β = setpoint_weight (1: plain error)
    D = kd·ė, ė = θ̇d - θ̇  ("measurement": analytic θ̇d minus the measured θ̇, no kick on steps)
          or  ė = (e(k) - e(k-1)) / h        ("error": the textbook form, kicks on reference steps)
        optionally low-passed: D(k) = D(k-1) + h/(Tf + h)·(kd·ė - D(k-1))   (backward Euler, Tf >= 0)
    FF = kff_vel·θ̇d + kff_acc·θ̈d           (velocity/acceleration feed-forward)
    v  = P + I + D + FF,  u = clamp(v, ±u_limit_v)
    I(k+1) = I(k) + h·ki·e(k)                (forward Euler; I is held in volts, reset 0)
           + (h/Tt)·(u - v)                  ("back_calculation", Tt = tracking_time_s)
      or skipped while v is beyond the limit and e drives it further ("clamp": conditional
      integration), or always integrated ("none").

Units of the paper's gains (Tables 1 and 2: Kp 0.5 / Ki 0 / Kd 0.01 and Kp 0.8 / Ki 0.01 /
Kd 0.002) are not stated. :func:`paper_params` reads them as volts per DEGREE of error, with Ki per
degree-second and Kd per degree/second (``PAPER_GAIN_SCALE_RAD = π/180`` rad per unit). The
literal V/rad reading gives a dominant closed-loop pole near -b·Kp/a ≈ -0.5 1/s (the -1 rad step
takes seconds: the robot barely moves in the paper's 100 ms window); V/count (63 662 counts/rad)
gives 32 kV/rad, pure bang-bang. Per degree, Table 1 gives Kp = 28.6 V/rad, Kd = 0.57 V·s/rad:
ωn ≈ 38 rad/s, ζ ≈ 1.1 on the identified joint, a response of the order the paper shows. See
docs/control.md.

:func:`tuned_params` is the fair baseline: gains from the identified model b/(s(s+a)) by pole
placement (triple pole at -ω), velocity/acceleration feed-forward and anti-windup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from deltaservo.dsp.control import ControlParamError, Reference, check_finite, check_positive, clamp
from deltaservo.dsp.measure import Measurement

__all__ = [
    "PidParams",
    "PidState",
    "initial_state",
    "step",
    "paper_params",
    "tuned_params",
    "PAPER_GAIN_SCALE_RAD",
    "ANTI_WINDUP_MODES",
    "DERIVATIVE_SOURCES",
]

#: rad per unit of error in the paper's PID tables (interpretation: the gains are per degree).
PAPER_GAIN_SCALE_RAD = math.pi / 180.0
ANTI_WINDUP_MODES = ("none", "clamp", "back_calculation")
DERIVATIVE_SOURCES = ("measurement", "error")

# Paper tables: (Kp, Ki, Kd) per degree, per degree·s, per degree/s.
_PAPER_GAINS = {1: (0.5, 0.0, 0.01), 2: (0.8, 0.01, 0.002)}


@dataclass(frozen=True)
class PidParams:
    """PID parameters (all gains >= 0).

    kp_v_rad [V/rad]; ki_v_rad_s [V/(rad·s)]; kd_v_s_rad [V·s/rad]; h_s > 0 [s]; u_limit_v > 0 [V];
    anti_windup: one of ``ANTI_WINDUP_MODES``; tracking_time_s: back-calculation Tt >= h_s [s]
    (0 = default √(Ti·Td), or Ti if kd = 0, but not below h_s); derivative_filter_s: Tf >= 0 [s]
    (0 = no filter); derivative_on: one of ``DERIVATIVE_SOURCES``; setpoint_weight β in [0, 1];
    kff_vel_v_s_rad [V·s/rad], kff_acc_v_s2_rad [V·s²/rad]: feed-forward gains (any sign).
    """

    kp_v_rad: float
    ki_v_rad_s: float = 0.0
    kd_v_s_rad: float = 0.0
    h_s: float = 1e-3
    u_limit_v: float = 10.0
    anti_windup: str = "clamp"
    tracking_time_s: float = 0.0
    derivative_filter_s: float = 0.0
    derivative_on: str = "measurement"
    setpoint_weight: float = 1.0
    kff_vel_v_s_rad: float = 0.0
    kff_acc_v_s2_rad: float = 0.0

    def __post_init__(self) -> None:
        check_positive("kp_v_rad", self.kp_v_rad, allow_zero=True)
        check_positive("ki_v_rad_s", self.ki_v_rad_s, allow_zero=True)
        check_positive("kd_v_s_rad", self.kd_v_s_rad, allow_zero=True)
        h = check_positive("h_s", self.h_s)
        check_positive("u_limit_v", self.u_limit_v)
        if self.anti_windup not in ANTI_WINDUP_MODES:
            raise ControlParamError(
                f"anti_windup must be one of {ANTI_WINDUP_MODES}, not {self.anti_windup!r}"
            )
        if self.derivative_on not in DERIVATIVE_SOURCES:
            raise ControlParamError(
                f"derivative_on must be one of {DERIVATIVE_SOURCES}, not {self.derivative_on!r}"
            )
        tt = check_positive("tracking_time_s", self.tracking_time_s, allow_zero=True)
        if 0.0 < tt < h:
            raise ControlParamError(f"tracking_time_s must be 0 or >= h_s = {h:g}, not {tt:g}")
        check_positive("derivative_filter_s", self.derivative_filter_s, allow_zero=True)
        beta = check_finite("setpoint_weight", self.setpoint_weight)
        if not 0.0 <= beta <= 1.0:
            raise ControlParamError(f"setpoint_weight must be in [0, 1], not {beta:g}")
        check_finite("kff_vel_v_s_rad", self.kff_vel_v_s_rad)
        check_finite("kff_acc_v_s2_rad", self.kff_acc_v_s2_rad)

    @property
    def effective_tracking_time_s(self) -> float:
        """Back-calculation Tt actually used [s] (>= h_s)."""
        if self.tracking_time_s > 0.0:
            return self.tracking_time_s
        if self.ki_v_rad_s == 0.0 or self.kp_v_rad == 0.0:
            return self.h_s
        ti = self.kp_v_rad / self.ki_v_rad_s
        td = self.kd_v_s_rad / self.kp_v_rad
        return max(math.sqrt(ti * td) if td > 0.0 else ti, self.h_s)


class PidState(NamedTuple):
    """error_prev_rad: e(k-1); integral_v: I(k) [V] (reset 0);
    derivative_v: filtered D(k-1) [V] (reset 0); primed: False before the first sample (then the
    "error"-source derivative is 0)."""

    error_prev_rad: float
    integral_v: float
    derivative_v: float
    primed: bool


def initial_state(params: PidParams) -> PidState:
    """Reset state: integral and derivative terms zero, unprimed."""
    return PidState(0.0, 0.0, 0.0, False)


def step(params: PidParams, state: PidState, meas: Measurement, ref: Reference) -> tuple[PidState, float]:
    """One sample of PID on ``meas`` (θ; θ̇ for the derivative on the measurement); returns
    (new state, u_v limited to ±u_limit_v)."""
    p = params
    h = p.h_s
    e = ref.theta_rad - meas.theta_rad
    if p.derivative_on == "measurement":
        e_dot = ref.omega_rad_s - meas.omega_rad_s
    else:
        e_dot = (e - state.error_prev_rad) / h if state.primed else 0.0
    d_raw = p.kd_v_s_rad * e_dot
    if p.derivative_filter_s > 0.0:
        d = state.derivative_v + h / (p.derivative_filter_s + h) * (d_raw - state.derivative_v)
    else:
        d = d_raw
    prop = p.kp_v_rad * (p.setpoint_weight * ref.theta_rad - meas.theta_rad)
    ff = p.kff_vel_v_s_rad * ref.omega_rad_s + p.kff_acc_v_s2_rad * ref.alpha_rad_s2
    v = prop + state.integral_v + d + ff
    u = clamp(v, p.u_limit_v)
    integral = state.integral_v
    increment = h * p.ki_v_rad_s * e
    if p.anti_windup == "none":
        integral += increment
    elif p.anti_windup == "clamp":
        # Integrate unless saturated and the error would push further into the limit.
        if not ((v > p.u_limit_v and increment > 0.0) or (v < -p.u_limit_v and increment < 0.0)):
            integral += increment
    else:
        integral += increment + h / p.effective_tracking_time_s * (u - v)
    return PidState(e, integral, d, True), u


def paper_params(table: int, *, h_s: float = 1e-3, u_limit_v: float = 10.0) -> PidParams:
    """The paper's PID (table 1: point-to-point, table 2: tracking) read as gains per degree.

    Error derivative from backward differences of the error (as a plain DSP PID), no filter,
    no feed-forward, no anti-windup (the paper mentions none).
    """
    if table not in _PAPER_GAINS:
        raise ControlParamError(f"table must be 1 or 2, not {table!r}")
    kp, ki, kd = _PAPER_GAINS[table]
    scale = 1.0 / PAPER_GAIN_SCALE_RAD  # per degree -> per rad
    return PidParams(
        kp_v_rad=kp * scale,
        ki_v_rad_s=ki * scale,
        kd_v_s_rad=kd * scale,
        h_s=h_s,
        u_limit_v=u_limit_v,
        anti_windup="none",
        derivative_on="error",
    )


def tuned_params(
    a_1_s: float,
    b_rad_s2_v: float,
    *,
    bandwidth_rad_s: float = 40.0,
    h_s: float = 1e-3,
    u_limit_v: float = 10.0,
    anti_windup: str = "back_calculation",
    derivative_filter_s: float = 0.0,
    setpoint_weight: float = 1.0,
    feedforward: bool = True,
) -> PidParams:
    """PID tuned on the identified joint θ̈ = -a·θ̇ + b·u by pole placement.

    Rule: with D on (θ̇d - θ̇) and P on e, the loop's characteristic polynomial
    s³ + (a + b·kd)·s² + b·kp·s + b·ki is set to (s + ω)³, so
    kd = (3ω - a)/b, kp = 3ω²/b, ki = ω³/b. Feed-forward kff_vel = a/b, kff_acc = 1/b inverts the
    model, so on a smooth reference the error obeys exactly that polynomial (independent of the
    reference) and with ``setpoint_weight`` = 0 a small step follows ω³/(s + ω)³ (no overshoot,
    2 % settling at ω·t ≈ 7.5). A filter (Tf > 0) adds a pole at -1/Tf; keep Tf << 1/(3ω).

    a_1_s >= 0 [1/s]; b_rad_s2_v > 0 [rad/(s²·V)]; bandwidth_rad_s: ω > a/3 (kd >= 0) [rad/s],
    default 40 (2 % settling ≈ 190 ms, close to MDDS c1 = 20's 4/c1 = 200 ms).
    """
    a = check_positive("a_1_s", a_1_s, allow_zero=True)
    b = check_positive("b_rad_s2_v", b_rad_s2_v)
    w = check_positive("bandwidth_rad_s", bandwidth_rad_s)
    if 3.0 * w < a:
        raise ControlParamError(f"bandwidth_rad_s must be >= a_1_s/3 = {a / 3.0:g} (kd >= 0), not {w:g}")
    return PidParams(
        kp_v_rad=3.0 * w * w / b,
        ki_v_rad_s=w**3 / b,
        kd_v_s_rad=(3.0 * w - a) / b,
        h_s=h_s,
        u_limit_v=u_limit_v,
        anti_windup=anti_windup,
        derivative_filter_s=derivative_filter_s,
        derivative_on="measurement",
        setpoint_weight=setpoint_weight,
        kff_vel_v_s_rad=a / b if feedforward else 0.0,
        kff_acc_v_s2_rad=1.0 / b if feedforward else 0.0,
    )
