"""Linear ADRC (dsp/adrc.py) and its bit-true version (dsp/qadrc.py)."""

from __future__ import annotations

import dataclasses
import math
import random
import re

import numpy as np
import pytest

from deltaservo.dsp import adrc, qadrc
from deltaservo.dsp.control import ControlParamError, Reference
from deltaservo.dsp.fixed import SQ, Instrument
from deltaservo.dsp.measure import Measurement, QMeasurement
from deltaservo.dsp.target import C28X_150MHZ, CycleCounter
from deltaservo.sim import report
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.loop import run_float
from deltaservo.sim.model_loop import run_float_delayed, run_model
from deltaservo.sim.params import RobotParams

H_S = 1e-3
PARAMS = adrc.AdrcParams(wc_rad_s=40.0, wo_rad_s=200.0, b0_rad_s2_v=50.8, h_s=H_S)


def test_eso_gains_put_the_observer_error_poles_at_exp_minus_wo_h():
    l1, l2, l3 = adrc.observer_gains(PARAMS)
    h = H_S
    phi = np.array([[1, h, h * h / 2], [0, 1, h], [0, 0, 1]])
    lc = np.array([[l1], [l2], [l3]]) @ np.array([[1.0, 0.0, 0.0]])
    beta = math.exp(-PARAMS.wo_rad_s * h)
    # characteristic polynomial of the current-form error dynamics Φ(I - L·C) against (z - β)³
    assert np.allclose(np.poly(phi @ (np.eye(3) - lc)), np.poly([beta] * 3), atol=1e-12)


def test_adrc_cancels_a_constant_disturbance_on_a_double_integrator():
    # exact ZOH discretisation of θ̈ = b·u + d: the ESO must find d and drive the error to 0
    b, d = 50.8, -30.0  # d: a gravity-like 30 rad/s² pull
    p = dataclasses.replace(PARAMS, b0_rad_s2_v=b)
    th, om, state = 0.0, 0.0, adrc.initial_state(p)
    for _ in range(600):
        state, u = adrc.step(p, state, Measurement(th, 0.0), Reference(0.0))
        acc = b * u + d
        th, om = th + om * H_S + 0.5 * acc * H_S * H_S, om + acc * H_S
    assert abs(th) < 1e-6
    assert state.z3_rad_s2 == pytest.approx(d, rel=1e-3)


def test_adrc_rejects_an_observer_faster_than_two_over_h():
    with pytest.raises(ControlParamError, match=re.escape("wo_rad_s * h_s must be <= 2, not 2.5")):
        adrc.AdrcParams(40.0, 2500.0, 50.8, H_S)


def test_adrc_tracks_experiment_2_on_the_float_backend_within_1_mrad_rms():
    p = RobotParams()
    s = report.summarize(run_float(EXPERIMENTS["trajectory"], "adrc", p), p)
    for j in s["joints"]:
        # same bandwidth as the tuned PID, whose RMS is 0.59-0.68 mrad; adrc 0.66-0.83 on main
        assert j["rms_error_mrad"] < 1.0
        assert j["max_error_mrad"] < 3.0
        assert j["saturated_s"] == 0.0


def test_adrc_saturated_step_overshoots_less_than_10_percent():
    # the ESO is fed the applied (limited) command: no wind-up while the -1 rad step saturates
    p = RobotParams()
    s = report.summarize(run_float(EXPERIMENTS["step"], "adrc", p), p)
    for j in s["joints"]:
        assert j["saturated_s"] > 0.05
        assert j["overshoot_pct"] < 10.0


def test_qadrc_on_the_model_backend_agrees_with_the_float_law_with_the_same_latency():
    p = RobotParams()
    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=0.3)
    fixed = report.summarize(run_model(exp, "adrc", p), p)
    flt = report.summarize(run_float_delayed(exp, "adrc", p), p)
    for jq, jf in zip(fixed["joints"], flt["joints"]):
        # the command is quantised to SQ1.15 (0.3 mV) and the observer's products floor: the
        # tracking figures agree to well under 1 % (seen: 1e-4 relative), TV(u) within 5 %
        assert jq["rms_error_mrad"] == pytest.approx(jf["rms_error_mrad"], rel=0.01)
        assert jq["max_error_mrad"] == pytest.approx(jf["max_error_mrad"], rel=0.01)
        assert jq["tv_u_v"] == pytest.approx(jf["tv_u_v"], rel=0.05)


def _qlaw():
    return qadrc.coefficients(PARAMS, 63661.98, SQ(1, 15), 10.0)


def test_qadrc_instrumented_step_is_bit_identical_and_charges_the_census():
    law = _qlaw()
    counter = CycleCounter(C28X_150MHZ)
    inst = Instrument()
    probe = law.instrumented(inst, counter)
    rng = random.Random(3)
    s1 = s2 = law.initial_state()
    for k in range(200):
        meas = QMeasurement(rng.randrange(-50, 50), 0)
        ref = law.reference(0.0005 * math.sin(k / 20), 0.01 * math.cos(k / 20), 0.0)
        s1, c1 = law.step(s1, meas, ref)
        s2, c2 = probe.step(s2, meas, ref)
        assert (s1, c1) == (s2, c2)
    assert counter.cycles == 200 * law.step_cycles(C28X_150MHZ)
    assert {p.name for p in inst.probes} >= {"adrc.z1", "adrc.u", "adrc.command"}


def test_qadrc_coefficients_match_the_float_design_to_their_lsb():
    law = _qlaw()
    l1, l2, l3 = adrc.observer_gains(PARAMS)
    want = {"l1": l1, "l2h": l2 * H_S, "l3h2": l3 * H_S * H_S, "kph2": (40.0 * H_S) ** 2}
    for c in law.coefficients:
        if c.name in want:
            assert c.represented == pytest.approx(want[c.name], abs=2.0**-c.fmt.frac_bits)
    assert not law.uses_velocity
