"""Metrics computed on signals whose figures are known analytically."""

import math

import numpy as np

from deltaservo.sim import metrics


def test_first_order_step_has_no_overshoot_and_textbook_rise_and_settling():
    tau = 0.05
    t = np.arange(0, 2.0, 1e-4)
    y = np.where(t >= 0.1, -(1 - np.exp(-(t - 0.1) / tau)), 0.0)
    m = metrics.step_metrics(t, y, 0.1, 0.0, -1.0)
    assert m.overshoot_pct == 0.0
    assert abs(m.rise_10_90_s - tau * math.log(9)) < 2e-4  # 10-90 % rise = τ·ln 9
    assert abs(m.settling_2pct_s - tau * math.log(50)) < 2e-4  # 2 % band reached at τ·ln 50


def test_second_order_overshoot_matches_damping_formula():
    zeta, wn = 0.3, 40.0
    wd = wn * math.sqrt(1 - zeta**2)
    t = np.arange(0, 1.5, 1e-5)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    m = metrics.step_metrics(t, y, 0.0, 0.0, 1.0)
    expected = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert abs(m.overshoot_pct - expected) < 0.01


def test_response_still_outside_band_at_end_has_no_settling_time():
    t = np.linspace(0, 1, 101)
    m = metrics.step_metrics(t, 0.5 * t, 0.0, 0.0, 1.0)
    assert math.isnan(m.settling_2pct_s)


def test_total_variation_of_square_wave_counts_each_jump():
    u = np.array([0, 10, 10, -10, -10, 10])
    assert metrics.total_variation(u) == 10 + 20 + 20


def test_joint_metrics_time_in_saturation_and_errors():
    t = np.arange(10) * 1e-3
    u = np.array([10, 10, 10, 5, 0, 0, -10, 0, 0, 0], dtype=float)
    ref = np.zeros(10)
    th = np.array([0, 0, 0, 0, 0, 0, 0, 0, 0.002, -0.002])
    m = metrics.joint_metrics(t, th, ref, u, u_limit_v=10.0)
    assert abs(m.saturated_s - 4e-3) < 1e-12
    assert abs(m.max_error_mrad - 2.0) < 1e-9
    assert abs(m.rms_error_mrad - math.sqrt(8e-6 / 10) * 1e3) < 1e-9
    assert m.peak_u_v == 10.0
