"""MDDS (eqs 30-36) and its TDC twin against an exact ZOH servo simulated here, and against a
closed-loop matrix built by hand from the equations."""

import math
import random

import numpy as np
import pytest
from zoh_servo import ZohServo

from deltaservo.dsp import mdds, tdc
from deltaservo.dsp.control import ControlParamError, Reference
from deltaservo.dsp.measure import BackDiff, Measurement

A_1_S = 53.5  # control.md's joint near home
B = 50.8
H_S = 1e-3
C1 = 20.0
COUNTS_PER_RAD = 400_000 / (2.0 * math.pi)


def run(module, params, target_rad, n, *, quantise=False, d_v=0.0):
    plant = ZohServo(A_1_S, B, H_S, d_v)
    state, est = module.initial_state(params), BackDiff(H_S)
    est_state = est.initial_state(0.0)
    theta, omega, u_out, states = [], [], [], []
    for _ in range(n):
        angle = round(plant.theta * COUNTS_PER_RAD) / COUNTS_PER_RAD if quantise else plant.theta
        theta.append(plant.theta)
        omega.append(plant.omega)
        est_state, meas = est.step(est_state, angle)
        state, u = module.step(params, state, meas, Reference(target_rad))
        u_out.append(u)
        states.append(state)
        plant.step(u)
    return np.array(theta), np.array(omega), np.array(u_out), states


def closed_loop_matrix(a, b, h, c1, b_bar):
    """Linear closed loop (reference 0, no limit) written from eqs (30)-(36) and the ZOH plant.

    State z = [θ, ω, θ_prev, x2*, u_es]; each quantity is a row vector over z."""
    e = np.eye(5)
    theta, omega, theta_prev, x2s, ues = e
    v = (theta - theta_prev) / h
    x1, x2 = -theta, -v
    ues_new = ues - (x2 - x2s) / (b_bar * h)
    sliding = c1 * (x1 + h * x2)
    u = -(a * v) / b_bar - (sliding + x2) / (b_bar * h) + ues_new
    phi = math.exp(-a * h)
    g1 = (1.0 - phi) / a
    theta_next = theta + omega * g1 + b * u * (h - g1) / a
    omega_next = phi * omega + b * u * g1
    return np.vstack([theta_next, omega_next, theta, -sliding, ues_new])


def test_literal_law_first_sample_matches_eq36_by_hand():
    p = mdds.MddsParams(c1_1_s=C1, b_bar=-76.0, a_1_s=A_1_S, h_s=H_S, u_limit_v=1e9)
    s = mdds.initial_state(p)
    # θ(0) = 0.001 rad measured, θd = -0.01: x1 = -0.011, θ̇ = 1 rad/s, x2 = -1, f = a·1.
    s, u = mdds.step(p, s, Measurement(0.001, 1.0), Reference(-0.01))
    x1, x2, f = -0.011, -1.0, A_1_S
    expected = -f / -76.0 - (C1 * (x1 + H_S * x2) + x2) / (-76.0 * H_S)
    assert u == pytest.approx(expected, rel=1e-12)
    assert s.u_es_v == 0.0 and s.x2_star_rad_s == pytest.approx(-C1 * (x1 + H_S * x2))


def test_b_bar_equal_to_true_b_is_unstable_with_backward_difference_velocity():
    def radius(m):
        return max(abs(np.linalg.eigvals(closed_loop_matrix(A_1_S, B, H_S, C1, -m * B))))

    assert radius(1.0) > 1.05
    assert radius(1.5) < 1.0 and radius(2.0) < radius(1.5)
    # The step function agrees: with |b̄| = b and no limit a tiny step grows without bound.
    p = mdds.MddsParams(C1, -B, A_1_S, H_S, u_limit_v=1e12)
    _, _, u, _ = run(mdds, p, -1e-3, 300)
    assert abs(u[-50:]).max() > 1e3 * abs(u[:5]).max()


def test_error_decays_on_manifold_with_time_constant_1_over_c1():
    # Small step (no saturation), b̄ = -2b (stable, see above), exact angle measurement.
    p = mdds.MddsParams(C1, -2.0 * B, A_1_S, H_S, u_limit_v=10.0)
    target = -5e-3
    theta, omega, u, _ = run(mdds, p, target, 300)
    assert abs(u).max() < 10.0
    t = np.arange(300) * H_S
    x1 = target - theta
    x2 = -omega
    # x1(k+1) = (1 - c1·h)·x1(k) on the manifold ≈ exp(-c1·t): within 2 % of the step.
    assert np.max(np.abs(x1 / target - np.exp(-C1 * t))[20:]) < 0.02
    # s = c1·x1 + x2 ≈ 0 once the ≈17 ms ring of the velocity estimate has died (t > 80 ms).
    s = C1 * x1 + x2
    assert np.max(np.abs(s[80:])) < 0.02 * C1 * abs(target)


def test_anti_windup_overshoot_below_1_percent_literal_far_more_on_saturated_step():
    n = 1500
    overshoot = {}
    for aw in (False, True):
        p = mdds.MddsParams(C1, mdds.choose_b_bar(B), A_1_S, H_S, 10.0, anti_windup=aw)
        theta, _, u, _ = run(mdds, p, -1.0, n, quantise=True)
        assert abs(u).max() == 10.0  # the step does saturate
        overshoot[aw] = 100.0 * max(0.0, -1.0 - theta.min())
        assert theta[-1] == pytest.approx(-1.0, abs=1e-3)
    assert overshoot[True] < 1.0
    assert overshoot[False] > 20.0


def test_variants_identical_when_not_saturated():
    runs = [run(mdds, mdds.MddsParams(C1, -1.5 * B, A_1_S, H_S, 10.0, aw), -2e-3, 200)[2] for aw in (0, 1)]
    assert np.array_equal(runs[0], runs[1])


def test_constant_disturbance_is_rejected_and_u_es_converges_to_minus_it():
    d_v = 1.7  # input-side disturbance: θ̈ = -aθ̇ + b(u + d)
    p = mdds.MddsParams(C1, mdds.choose_b_bar(B), A_1_S, H_S, 10.0)
    theta, _, u, states = run(mdds, p, -0.01, 1000, d_v=d_v)
    assert states[-1].u_es_v == pytest.approx(-d_v, abs=1e-3)
    assert u[-1] == pytest.approx(-d_v, abs=1e-3)
    assert abs(theta[-1] + 0.01) < 1e-6


@pytest.mark.parametrize("anti_windup", [False, True])
def test_tdc_with_mdds_gains_gives_the_same_command_for_consistent_reference(anti_windup):
    p = mdds.MddsParams(C1, -76.0, A_1_S, H_S, 10.0, anti_windup)
    q = tdc.from_mdds(p)
    assert q.kp_1_s2 == C1 / H_S and q.kd_1_s == C1 + 1.0 / H_S
    rng = random.Random(7)
    plant = ZohServo(A_1_S, B, H_S, d_v=0.8)
    sm, st = mdds.initial_state(p), tdc.initial_state(q)
    est = BackDiff(H_S)
    est_state = est.initial_state(0.0)
    theta_d, omega_d, alpha_d = 0.0, 0.0, 0.0
    saturated = 0
    for k in range(600):
        # Reference integrated forward by Euler (ω_d(k) - ω_d(k-1) = h·α_d(k-1)), a fast
        # move that saturates, then random smaller accelerations.
        theta_d += H_S * omega_d
        omega_d += H_S * alpha_d
        alpha_d = (-400.0 if k < 50 else 400.0 if k < 100 else 0.0) + rng.uniform(-20.0, 20.0)
        ref = Reference(theta_d, omega_d, alpha_d)
        est_state, meas = est.step(est_state, round(plant.theta * COUNTS_PER_RAD) / COUNTS_PER_RAD)
        sm, um = mdds.step(p, sm, meas, ref)
        st, ut = tdc.step(q, st, meas, ref)  # TDC shadows MDDS on the same measurements
        assert ut == pytest.approx(um, rel=1e-9, abs=1e-9)
        saturated += abs(um) == 10.0
        plant.step(um)
    assert 20 < saturated < 580  # both regimes exercised


def test_tdc_softer_pole_at_1_over_h_is_from_mdds():
    p = mdds.MddsParams(C1, -76.0, A_1_S, H_S)
    assert tdc.with_poles(p, 1.0 / H_S) == tdc.from_mdds(p)
    soft = tdc.with_poles(p, 200.0)
    assert soft.kp_1_s2 == pytest.approx(C1 * 200.0) and soft.kd_1_s == pytest.approx(C1 + 200.0)
    with pytest.raises(ControlParamError, match=r"^fast_pole_1_s must be <= 1/h_s = 1000, not 2000$"):
        tdc.with_poles(p, 2000.0)


def test_choose_b_bar_applies_the_1_5_rule():
    assert mdds.choose_b_bar(50.8) == pytest.approx(-76.2)
    assert mdds.choose_b_bar(50.8, margin=2.0) == pytest.approx(-101.6)
    with pytest.raises(ControlParamError, match=r"^margin must be >= 1.5 \(\|b_bar\| >= 1.5\*b\), not 1$"):
        mdds.choose_b_bar(50.8, margin=1.0)
    with pytest.raises(ValueError, match=r"^b_identified must be > 0, not -3$"):
        mdds.choose_b_bar(-3.0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(b_bar=76.0), r"^b_bar must be < 0 \(error coordinates\), not 76$"),
        (dict(c1_1_s=0.0), r"^c1_1_s must be > 0, not 0$"),
        (dict(h_s=0.06), r"^c1_1_s \* h_s must be < 1, not 1.2$"),
        (dict(u_limit_v=float("nan")), r"^u_limit_v must be finite, not nan$"),
    ],
)
def test_bad_mdds_parameters_raise_one_line_value_errors(kwargs, message):
    base = dict(c1_1_s=C1, b_bar=-76.0, a_1_s=A_1_S, h_s=H_S)
    with pytest.raises(ControlParamError, match=message):
        mdds.MddsParams(**{**base, **kwargs})
