"""PID step-function properties, the paper-gain interpretation and the tuned PID's design spec,
against hand derivations and an exact ZOH servo simulated here."""

import math

import numpy as np
import pytest
from zoh_servo import ZohServo

from deltaservo.dsp import pid
from deltaservo.dsp.control import ControlParamError, Reference
from deltaservo.dsp.measure import BackDiff, Measurement

A_1_S = 53.5
B = 50.8
H_S = 1e-3
COUNTS_PER_RAD = 400_000 / (2.0 * math.pi)


def run(params, reference, n, *, d_v=0.0, quantise=True):
    """reference: k -> Reference. Returns θ (at each sample, before the command) and u."""
    plant = ZohServo(A_1_S, B, H_S, d_v)
    state, est = pid.initial_state(params), BackDiff(H_S)
    est_state = est.initial_state(0.0)
    theta, u_out = [], []
    for k in range(n):
        angle = round(plant.theta * COUNTS_PER_RAD) / COUNTS_PER_RAD if quantise else plant.theta
        theta.append(plant.theta)
        est_state, meas = est.step(est_state, angle)
        state, u = pid.step(params, state, meas, reference(k))
        u_out.append(u)
        plant.step(u)
    return np.array(theta), np.array(u_out)


def step_ref(target):
    return lambda k: Reference(target)


def test_first_samples_match_the_parallel_form_by_hand():
    p = pid.PidParams(
        kp_v_rad=2.0, ki_v_rad_s=100.0, kd_v_s_rad=0.5, derivative_on="error", anti_windup="none"
    )
    s = pid.initial_state(p)
    s, u0 = pid.step(p, s, Measurement(0.0, 0.0), Reference(0.1))  # e = 0.1, no derivative yet
    assert u0 == pytest.approx(2.0 * 0.1)
    assert s.integral_v == pytest.approx(H_S * 100.0 * 0.1)
    s, u1 = pid.step(p, s, Measurement(0.02, 20.0), Reference(0.1))  # e = 0.08, ė = -20 rad/s
    assert u1 == pytest.approx(2.0 * 0.08 + H_S * 100.0 * 0.1 + 0.5 * (0.08 - 0.1) / H_S)


def test_derivative_on_measurement_does_not_kick_on_a_reference_step():
    kick = dict(kp_v_rad=0.0, kd_v_s_rad=1.0)
    _, u_err = pid.step(pid.PidParams(**kick, derivative_on="error"), _primed(), AT_REST, Reference(0.1))
    _, u_meas = pid.step(
        pid.PidParams(**kick, derivative_on="measurement"), _primed(), AT_REST, Reference(0.1)
    )
    assert u_err == 10.0  # 0.1 rad / 1 ms = 100 V demanded, limited
    assert u_meas == 0.0


AT_REST = Measurement(0.0, 0.0)


def _primed():
    p = pid.PidParams(kp_v_rad=0.0)
    state, _ = pid.step(p, pid.initial_state(p), AT_REST, Reference(0.0))
    return state


def test_derivative_filter_is_first_order_with_time_constant_tf():
    tf = 0.01
    p = pid.PidParams(kp_v_rad=0.0, kd_v_s_rad=0.2, derivative_filter_s=tf)
    s = pid.initial_state(p)
    out = []
    for k in range(50):  # constant velocity 1 rad/s -> raw D = -0.2 V
        s, u = pid.step(p, s, Measurement((k + 1) * H_S, 1.0), Reference(0.0))
        out.append(u)
    k = np.arange(1, 51)
    expected = -0.2 * (1.0 - (tf / (tf + H_S)) ** k)  # backward Euler of Tf·ḋ + d = d_raw
    np.testing.assert_allclose(out, expected, rtol=1e-12)


def test_clamp_anti_windup_holds_the_integral_while_saturated_and_error_pushes_on():
    held = pid.PidParams(kp_v_rad=50.0, ki_v_rad_s=10.0, anti_windup="clamp")
    free = pid.PidParams(kp_v_rad=50.0, ki_v_rad_s=10.0, anti_windup="none")
    sh, sf = pid.initial_state(held), pid.initial_state(free)
    for _ in range(100):  # stuck joint, e = 1 rad: P alone demands 50 V
        sh, uh = pid.step(held, sh, AT_REST, Reference(1.0))
        sf, uf = pid.step(free, sf, AT_REST, Reference(1.0))
    assert uh == uf == 10.0
    assert sh.integral_v == 0.0
    assert sf.integral_v == pytest.approx(100 * H_S * 10.0 * 1.0)
    # Error reversing sign while still saturated: integration resumes (it unwinds).
    # (P = -15 V, I = 30 V: v = 15 V is beyond +10 V but e = -0.3 rad pulls it back.)
    sh, uh = pid.step(held, sh._replace(integral_v=30.0), Measurement(1.3, 0.0), Reference(1.0))
    assert uh == 10.0
    assert sh.integral_v == pytest.approx(30.0 - H_S * 10.0 * 0.3)


def test_back_calculation_integral_converges_to_hand_derived_fixed_point():
    # Constant e: I* = u_lim - P + Tt·ki·e solves I = I + h·ki·e + (h/Tt)·(u_lim - P - I).
    p = pid.PidParams(kp_v_rad=20.0, ki_v_rad_s=200.0, anti_windup="back_calculation", tracking_time_s=0.02)
    s = pid.initial_state(p)
    for _ in range(2000):
        s, u = pid.step(p, s, AT_REST, Reference(1.0))
    assert u == 10.0
    assert s.integral_v == pytest.approx(10.0 - 20.0 + 0.02 * 200.0 * 1.0, rel=1e-9)


def test_anti_windup_stops_integral_windup_overshoot_on_saturated_step():
    overshoot = {}
    for mode in ("none", "back_calculation", "clamp"):
        theta, u = run(pid.tuned_params(A_1_S, B, anti_windup=mode), step_ref(-1.0), 1500)
        assert (abs(u) == 10.0).sum() > 50  # saturated for a good while
        overshoot[mode] = 100.0 * max(0.0, -1.0 - theta.min())
        assert theta[-1] == pytest.approx(-1.0, abs=1e-3)
    assert overshoot["none"] > 20.0
    assert overshoot["back_calculation"] < 2.0
    assert overshoot["clamp"] < 0.2 * overshoot["none"]


def test_paper_gains_are_read_per_degree():
    p = pid.paper_params(1)
    assert p.kp_v_rad == pytest.approx(0.5 * 180.0 / math.pi)
    assert p.kd_v_s_rad == pytest.approx(0.01 * 180.0 / math.pi)
    q = pid.paper_params(2)
    assert (q.kp_v_rad, q.ki_v_rad_s) == pytest.approx((0.8 * 180 / math.pi, 0.01 * 180 / math.pi))
    with pytest.raises(ControlParamError, match=r"^table must be 1 or 2, not 3$"):
        pid.paper_params(3)


def test_literal_v_per_rad_reading_barely_moves_while_per_degree_reaches_the_step():
    literal = pid.PidParams(kp_v_rad=0.5, kd_v_s_rad=0.01, anti_windup="none", derivative_on="error")
    theta_lit, _ = run(literal, step_ref(-1.0), 300)
    theta_deg, _ = run(pid.paper_params(1), step_ref(-1.0), 300)
    # Literal: dominant pole ≈ -b·Kp/a ≈ -0.47 1/s -> about 14 % of the way after 0.3 s.
    assert abs(theta_lit[-1]) < 0.2
    assert abs(theta_deg[-1] + 1.0) < 0.02


def test_tuned_pid_poles_are_a_triple_pole_at_minus_bandwidth():
    # Input disturbance d, reference 0: θ(s) = b·d / (s + ω)³, so θ(t) = b·d·t²·e^(-ωt) / 2.
    w, d_v = 40.0, 0.5
    p = pid.tuned_params(A_1_S, B, bandwidth_rad_s=w, feedforward=False)
    theta, u = run(p, step_ref(0.0), 400, d_v=d_v, quantise=False)
    assert abs(u).max() < 10.0
    t = np.arange(400) * H_S
    expected = B * d_v * t**2 * np.exp(-w * t) / 2.0
    peak = B * d_v * 2.0 / (w * w * math.e**2)
    assert theta.max() == pytest.approx(peak, rel=0.05)
    assert np.max(np.abs(theta - expected)) < 0.05 * peak


def test_tuned_pid_i_pd_small_step_has_no_overshoot_and_settles_at_7_5_over_bandwidth():
    # setpoint_weight = 0: θ/θd = ω³/(s + ω)³, step response 1 - e^(-ωt)(1 + ωt + (ωt)²/2).
    w, target = 40.0, -0.02
    p = pid.tuned_params(A_1_S, B, bandwidth_rad_s=w, setpoint_weight=0.0)
    theta, u = run(p, step_ref(target), 500)
    assert abs(u).max() < 10.0
    wt = w * np.arange(500) * H_S
    expected = target * (1.0 - np.exp(-wt) * (1.0 + wt + wt**2 / 2.0))
    assert np.max(np.abs(theta - expected)) < 0.03 * abs(target)
    assert theta.min() > target * 1.005  # overshoot below 0.5 %
    outside = np.nonzero(np.abs(theta - target) > 0.02 * abs(target))[0]
    assert outside[-1] * H_S == pytest.approx(7.5 / w, rel=0.1)


def test_feedforward_cuts_tracking_error_on_a_smooth_reference():
    # The paper's 1 - cos path, at joint level: θd = A·(1 - cos 2πt).
    amp, w = 0.06, 2.0 * math.pi

    def ref(k):
        t = k * H_S
        return Reference(
            amp * (1 - math.cos(w * t)), amp * w * math.sin(w * t), amp * w * w * math.cos(w * t)
        )

    thetas = {}
    for ff in (True, False):
        theta, _ = run(pid.tuned_params(A_1_S, B, feedforward=ff), ref, 1000)
        thetas[ff] = theta
    target = np.array([ref(k).theta_rad for k in range(1000)])
    rms = {ff: np.sqrt(np.mean((thetas[ff] - target) ** 2)) for ff in thetas}
    assert rms[True] < 0.1 * rms[False]


@pytest.mark.parametrize(
    "call, message",
    [
        (
            lambda: pid.tuned_params(53.5, 50.8, bandwidth_rad_s=10.0),
            r"^bandwidth_rad_s must be >= a_1_s/3 = 17.8333 \(kd >= 0\), not 10$",
        ),
        (lambda: pid.tuned_params(53.5, 0.0), r"^b_rad_s2_v must be > 0, not 0$"),
        (
            lambda: pid.PidParams(1.0, anti_windup="off"),
            r"^anti_windup must be one of \('none', 'clamp', 'back_calculation'\), not 'off'$",
        ),
        (lambda: pid.PidParams(-1.0), r"^kp_v_rad must be >= 0, not -1$"),
        (
            lambda: pid.PidParams(1.0, tracking_time_s=1e-4),
            r"^tracking_time_s must be 0 or >= h_s = 0.001, not 0.0001$",
        ),
        (lambda: pid.PidParams(1.0, setpoint_weight=1.5), r"^setpoint_weight must be in \[0, 1\], not 1.5$"),
    ],
)
def test_bad_pid_parameters_raise_one_line_value_errors(call, message):
    with pytest.raises(ValueError, match=message):
        call()
