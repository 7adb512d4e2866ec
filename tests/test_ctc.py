"""Computed torque control (dsp/ctc.py) and its factory on the Codourey model."""

from __future__ import annotations

import math

import pytest

from deltaservo.dsp import ctc
from deltaservo.dsp.control import ControlParamError, Reference
from deltaservo.dsp.measure import Measurement
from deltaservo.sim import report
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.loop import run_float
from deltaservo.sim.params import RobotParams

H_S = 1e-3
W = 40.0


def _params(n=1, tau=0.0, inertia=0.02, damping=0.3, ku=1.9):
    return ctc.CtcParams((tau,) * n, (inertia,) * n, damping, ku, W * W, 2 * W, H_S)


def test_ctc_error_decays_with_the_double_pole_of_its_pd_on_an_exact_model():
    # one joint M·θ̈ = K_u·u - D·θ̇ + τ_ext, the law's model exact (τ_ff = -τ_ext): from an initial
    # error e0 the error must follow e0·(1 + ωt)·exp(-ωt) (ZOH of 1 ms: within 2 % of e0)
    m, d, ku, tau_ext = 0.02, 0.3, 1.9, 0.4
    p = _params(tau=-tau_ext, inertia=m, damping=d, ku=ku)
    e0, th, om, state = 0.01, -0.01, 0.0, ctc.initial_state(p)
    worst = 0.0
    for k in range(300):
        t = k * H_S
        worst = max(worst, abs(-th - e0 * (1 + W * t) * math.exp(-W * t)))
        state, u = ctc.step(p, state, Measurement(th, om), Reference(0.0))
        for _ in range(20):  # fine semi-implicit Euler within the sample
            om += (ku * u - d * om + tau_ext) / m * (H_S / 20)
            th += om * (H_S / 20)
    assert worst < 0.02 * e0


def test_ctc_holds_its_last_model_sample_past_the_end_of_the_arrays():
    p = ctc.CtcParams((1.0, 2.0), (0.02, 0.02), 0.0, 2.0, W * W, 2 * W, H_S)
    s = ctc.initial_state(p)
    us = []
    for _ in range(4):
        s, u = ctc.step(p, s, Measurement(0.0, 0.0), Reference(0.0))
        us.append(u)
    assert us == [0.5, 1.0, 1.0, 1.0]


def test_ctc_rejects_model_arrays_of_different_lengths():
    with pytest.raises(ControlParamError, match="same length >= 1, not 2 and 1"):
        ctc.CtcParams((1.0, 2.0), (0.02,), 0.0, 2.0, W * W, 2 * W, H_S)


def test_ctc_tracks_experiment_2_on_the_float_backend_within_0_05_mrad_rms():
    # the plant is the model the law inverts: what is left is the encoder's quantisation, the
    # ZOH and the decentralised PD (seen 0.005-0.009 mrad RMS on main)
    p = RobotParams()
    s = report.summarize(run_float(EXPERIMENTS["trajectory"], "ctc", p), p)
    for j in s["joints"]:
        assert j["rms_error_mrad"] < 0.05
        assert j["max_error_mrad"] < 0.1


def test_ctc_loses_its_edge_when_the_payload_differs_from_its_model():
    # designed on the nominal robot, run on a robot carrying 0.5 kg more: the model's inverse
    # is wrong and the PD has no integral to absorb the gravity error: from 0.005-0.009 mrad
    # to about 5 mrad RMS (seen on main), worse than the tuned PID's 1 mrad (what the study shows)
    from deltaservo.sim import controllers
    from deltaservo.sim.loop import float_control
    from deltaservo.sim.skeleton import FloatBackend, Schedule

    nominal = RobotParams()
    heavy = nominal.with_overrides({"masses": {"payload_kg": 0.5}})
    exp = EXPERIMENTS["trajectory"]
    s = Schedule.build(exp, heavy)
    laws = controllers.build("ctc", exp, nominal, s.ref.theta0_rad, estimator="backdiff")
    log = FloatBackend(s.plant, heavy.timing.plant_steps_per_control, 0, s.encoder_counts).run(
        s.n_samples, float_control(laws, s.ref, heavy.counts_per_rad)
    )
    err = s.ref.theta_rad - log.counts / heavy.counts_per_rad
    rms_mrad = float((err**2).mean() ** 0.5) * 1e3
    assert rms_mrad > 1.0
