"""mtdiff's line calibration (dsp/mtdiff.py): with the quadrature phase and duty errors of a real
encoder the x4 lines are unevenly spaced by their quadrature class, and mtdiff learns each class's
offset online. Oracles: the line shifts of the encoder model (sim/encoder.py's module docstring,
written out here from φ and δ), the true angle at each strobe, the estimator without the
calibration, and the ideal encoder's figures."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from deltaservo.dsp import mtdiff as md
from deltaservo.dsp import mtstep
from deltaservo.dsp.mt import EdgeTiming, min_edge_cycles
from deltaservo.dsp.mtdiff import MTDiff, QMTDiff
from deltaservo.hdl.regmap import build_register_map
from deltaservo.sim import report
from deltaservo.sim.encoder import EncoderModel, LastEdge
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.loop import run_float
from deltaservo.sim.params import RobotParams, load_params

CLK = 50_000_000
H = 1e-3
CPR = 63662.0
STEP_S = 1e-4
DMIN = min_edge_cycles(3)
DIR_LSB = build_register_map(3, output="dac").definition("ENC_STATUS").field("direction").lsb
PHASE_DEG, DUTY = 10.0, 0.05
IMPERFECT = Path(__file__).resolve().parents[1] / "bench" / "configs" / "imperfect_encoder.toml"


def _y(t):  # counts: 1.5-4 counts/sample with a slow swing, the speeds of Experiment 2
    return 1000.3 + 2500.0 * t + 300.0 * t * t + 60.0 * math.sin(2 * math.pi * 1.5 * t)


def _w(t):  # counts/s
    return 2500.0 + 600.0 * t + 60.0 * 2 * math.pi * 1.5 * math.cos(2 * math.pi * 1.5 * t)


def _readings(enc: EncoderModel, duration_s: float):
    """Per sample: (count, age [s], up) as LastEdge latches them, and the true y [counts]."""
    le = LastEdge(enc, _y(0.0) / CPR, STEP_S)
    out, per = [], round(H / STEP_S)
    for k in range(round(duration_s / H)):
        for i in range(per):
            t0, t1 = (k * per + i) * STEP_S, (k * per + i + 1) * STEP_S
            le.step(_y(t0) / CPR, _w(t0) / CPR, _y(t1) / CPR, _w(t1) / CPR)
        out.append((*le.read(), _y(t1)))
    return out


def _run_float_estimator(readings, gain):
    est = MTDiff(H, CPR, DMIN / CLK)
    st = est.initial_state(readings[0][3] / CPR)
    err = []
    saved = md.CAL_GAIN
    md.CAL_GAIN = gain
    try:
        for n, a, u, y in readings:
            st, m = est.step(st, n, a, u)
            err.append(m.theta_rad * CPR - y)
    finally:
        md.CAL_GAIN = saved
    return st, np.array(err)


@pytest.fixture(scope="module")
def imperfect_readings():
    return _readings(EncoderModel(CPR, 8000, 0, PHASE_DEG, DUTY), 1.5)


def test_mtdiff_learns_the_encoders_line_offsets_of_each_quadrature_class(imperfect_readings):
    st, _ = _run_float_estimator(imperfect_readings, md.CAL_GAIN)
    phi, d = PHASE_DEG / 180.0, 2.0 * DUTY
    # the edge into count m by m % 4 (B falls, A rises, B rises, A falls): zero-sum by design
    truth = (phi + d, -phi - d, phi - d, -phi + d)
    np.testing.assert_allclose(st.line_offsets, truth, atol=0.01)


def test_the_calibration_cuts_mtdiffs_position_error_against_the_true_angle_tenfold(imperfect_readings):
    _, err_cal = _run_float_estimator(imperfect_readings, md.CAL_GAIN)
    _, err_raw = _run_float_estimator(imperfect_readings, 0.0)
    k = slice(500, None)  # after 0.5 s of learning
    rms = [float(np.std(e[k])) for e in (err_cal, err_raw)]
    assert rms[1] > 0.05  # the uneven lines: a tenth of a count
    assert rms[0] < rms[1] / 10


def test_bit_true_mtdiff_learns_the_offsets_of_the_float_one_and_its_two_steps_agree(imperfect_readings):
    timing = EdgeTiming(CLK // 1000, DMIN, DIR_LSB)
    plain, inst = QMTDiff(timing), QMTDiff(timing).instrumented()
    s0 = s1 = plain.initial_state(imperfect_readings[0][0])
    for n, a, u, _ in imperfect_readings:
        words = (n, min(round(a * CLK), 2**32 - 1) if math.isfinite(a) else 2**32 - 1, u << DIR_LSB)
        s0, m0 = plain.step(s0, *words)
        s1, m1 = inst.step(s1, *words)
        assert (s0, m0) == (s1, m1)
    fl, _ = _run_float_estimator(imperfect_readings, md.CAL_GAIN)
    got = np.array(s0[6:]) / 2.0**16
    np.testing.assert_allclose(got, fl.line_offsets, atol=2e-3)
    assert max(abs(x) for x in s0[6:]) <= mtstep.CAL_BOUND


def _figures(params, duration_s):
    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=duration_s)
    run = run_float(exp, "mdds", params, estimator="mtdiff", delay_plant_steps=1)
    s = report.summarize(run, params)["joints"]
    return np.array([j["rms_error_mrad"] for j in s]), np.array([j["tv_u_v"] for j in s])


def test_mdds_with_mtdiff_keeps_tv_within_2x_of_the_ideal_encoder_and_0_03_mrad_with_the_imperfect_one(
    monkeypatch,
):
    """Issue 12 on a 0.6 s float window of Experiment 2 (the whole run on the model backend is in
    docs/experiments.md); without the calibration the same window is several times rougher."""
    imperfect = load_params(IMPERFECT)
    assert imperfect.encoder.phase_error_deg == PHASE_DEG and imperfect.encoder.duty_error == DUTY
    _, tv_ideal = _figures(RobotParams(), 0.6)
    rms, tv = _figures(imperfect, 0.6)
    assert np.all(tv <= 2.0 * tv_ideal)
    assert np.all(rms <= 0.03)
    monkeypatch.setattr(md, "CAL_GAIN", 0.0)
    _, tv_raw = _figures(imperfect, 0.6)
    assert np.all(tv_raw > 3.0 * tv_ideal)
