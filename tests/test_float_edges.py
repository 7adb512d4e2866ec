"""mt and mtdiff on the float backend (sim/encoder.py LastEdge, FloatBackend.run_edges): the float
loop reads what the FPGA latches on the strobe (count, age of the last edge, its direction),
checked against registers synthesised independently from the motion (tests/mt_motion.py), and
the float loop against the bit-true model backend on Experiment 2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mt_motion import synthesise

from deltaservo.sim import report
from deltaservo.sim.encoder import EncoderModel, LastEdge
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.loop import run_float
from deltaservo.sim.model_loop import run_model
from deltaservo.sim.params import RobotParams

P = RobotParams()
CPR = P.counts_per_rad
CLK = 50_000_000
STEP_S = P.plant_step_s
PER = P.timing.plant_steps_per_control
Y0 = 1000.3  # counts


def _sine(t):  # ±40 counts at 2 Hz: reversals every 0.25 s
    return Y0 + 40.0 * np.sin(2 * np.pi * 2.0 * t)


def _sine_rate(t):
    return 40.0 * 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t)


def _last_edge_readings(model: EncoderModel, duration_s: float):
    """Per sample (every PER plant steps) LastEdge's (count, age [clocks], up) along the sine."""
    n_steps = int(round(duration_s / STEP_S))
    t = np.arange(n_steps + 1) * STEP_S
    th, om = (_sine(t) / CPR).tolist(), (_sine_rate(t) / CPR).tolist()
    e = LastEdge(model, th[0], STEP_S)
    out = []
    for i in range(n_steps):
        if i % PER == 0:
            count, age_s, up = e.read()
            out.append((count, age_s * CLK, up))
        e.step(th[i], om[i], th[i + 1], om[i + 1])
    return out


def test_float_last_edge_is_what_the_decoder_latches_through_reversals():
    got = _last_edge_readings(EncoderModel(CPR, P.encoder.lines_per_rev * P.encoder.quadrature), 0.6)
    reg = synthesise(_sine, 0.6)  # an independent crossing finder on a fine grid, clock-quantised
    first = int(np.nonzero(reg.age_cycles < CLK // 1000)[0][0])
    assert all(math.isinf(a) for _, a, _ in got[:first])  # before the first edge: at rest since ever
    for k in range(first, len(got)):
        count, age, up = got[k]
        assert count == reg.counts[k], k
        assert up == reg.up[k], k
        # the register's edge is the first clock at or after the crossing: 0 <= exact - register < 1
        assert 0.0 <= age - reg.age_cycles[k] < 1.0 + 1e-6, k
    assert set(reg.up[first:].tolist()) == {0, 1}  # both directions were checked


def test_float_last_edge_with_an_imperfect_encoder_counts_as_the_encoder_model():
    params = P.with_overrides(
        {"encoder": {"phase_error_deg": 10.0, "duty_error": 0.05, "once_per_rev_error_counts": 1.0}}
    )
    model = EncoderModel.from_params(params)
    t = np.arange(0, 2001) * STEP_S
    th, om = (_sine(t) / CPR).tolist(), (_sine_rate(t) / CPR).tolist()
    e = LastEdge(model, th[0], STEP_S)
    prev = e.read()[0]
    for i in range(2000):
        e.step(th[i], om[i], th[i + 1], om[i + 1])
        count, age_s, up = e.read()
        assert count == model.count(th[i + 1])
        if count != prev:  # the last edge's direction is the way the count moved
            assert up == (1 if count > prev else 0)
            assert 0.0 <= age_s < STEP_S
        prev = count


def _model(controller: str, estimator: str):
    return run_model(EXPERIMENTS["trajectory"], controller, P, estimator=estimator)


def _figures(run):
    s = report.summarize(run, P)["joints"]
    return np.array([j["rms_error_mrad"] for j in s]), np.array([j["tv_u_v"] for j in s])


@pytest.fixture(scope="module")
def float_mdds_mtdiff():
    return run_float(EXPERIMENTS["trajectory"], "mdds", P, estimator="mtdiff", delay_plant_steps=1)


def test_float_pid_with_mtdiff_matches_the_bit_true_model_within_one_percent_on_experiment_2():
    fl = run_float(EXPERIMENTS["trajectory"], "pid-tuned", P, estimator="mtdiff", delay_plant_steps=1)
    rms_f, tv_f = _figures(fl)
    rms_m, tv_m = _figures(_model("pid-tuned", "mtdiff"))
    np.testing.assert_allclose(rms_f, rms_m, rtol=0.01)
    np.testing.assert_allclose(tv_f, tv_m, rtol=0.01)


def test_float_mdds_with_mtdiff_matches_the_bit_true_model_within_a_few_percent_on_experiment_2(
    float_mdds_mtdiff,
):
    """RMS error within 3 % and TV(u) within 10 % per joint (measured: 1 % and 7 %, the bit-true
    formats and the FPGA clock being the difference), both far below backdiff's TV(u)."""
    rms_f, tv_f = _figures(float_mdds_mtdiff)
    rms_m, tv_m = _figures(_model("mdds", "mtdiff"))
    np.testing.assert_allclose(rms_f, rms_m, rtol=0.03)
    np.testing.assert_allclose(tv_f, tv_m, rtol=0.10)
    _, tv_backdiff = _figures(
        run_float(EXPERIMENTS["trajectory"], "mdds", P, delay_plant_steps=1, estimator="backdiff")
    )
    assert np.all(3 * tv_f < tv_backdiff), (tv_f, tv_backdiff)


def test_float_mt_runs_with_imperfect_encoders_and_keeps_the_ideal_tracking():
    exp = EXPERIMENTS["trajectory"]
    params = P.with_overrides(
        {"encoder": {"phase_error_deg": 10.0, "duty_error": 0.05, "once_per_rev_error_counts": 1.0}}
    )
    imperfect = run_float(exp, "pid-tuned", params, estimator="mt")
    ideal = run_float(exp, "pid-tuned", P, estimator="mt")
    assert not np.array_equal(imperfect.counts, ideal.counts)  # the imperfections reached the edges
    np.testing.assert_allclose(_figures(imperfect)[0], _figures(ideal)[0], rtol=0.05)
