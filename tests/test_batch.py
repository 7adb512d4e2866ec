"""The batch float backend (sim/batch.py) against the single-run float backend, variant by variant.

Short runs (80 ms of Experiment 2) of three payload variants in one batch."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from deltaservo.sim import report
from deltaservo.sim.batch import BatchPlant, check_batch, run_batch
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.loop import run_float
from deltaservo.sim.params import RobotParams

EXP = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=0.08)
VARIANTS = [RobotParams().with_overrides({"masses": {"payload_kg": x}}) for x in (0.0, 0.2, 0.5)]


def test_numpy_cos_and_sin_agree_with_the_math_module_bit_for_bit():
    # the batch plant's premise: only tanh (the Coulomb law) may differ in its last bit
    x = np.random.default_rng(5).uniform(-1.5, 1.5, 20_000)
    assert np.array_equal(np.cos(x), [math.cos(v) for v in x])
    assert np.array_equal(np.sin(x), [math.sin(v) for v in x])


def test_pid_in_a_batch_gives_the_counts_of_single_runs():
    # PID is smooth: last-bit differences of tanh cannot flip an encoder count here
    batch = run_batch(EXP, "pid-tuned", VARIANTS)
    for i, p in enumerate(VARIANTS):
        single = run_float(EXP, "pid-tuned", p, estimator="backdiff")  # the batch backend's estimator
        assert np.array_equal(batch.counts[i], single.counts)
        assert np.array_equal(batch.u_v[i], single.u_v)
        assert batch.errors[i] == ""


def test_mdds_in_a_batch_gives_every_metric_of_single_runs_within_1_percent():
    # the one-step law's quantisation dither amplifies a count flipped by a last-bit difference
    # (numpy's tanh is not math.tanh), so its runs need not be identical: metrics within 1 %
    batch = run_batch(EXP, "mdds", VARIANTS)
    for i, p in enumerate(VARIANTS):
        single = run_float(EXP, "mdds", p, estimator="backdiff")
        b_run = dataclasses.replace(single, theta_rad=batch.counts[i] / p.counts_per_rad, u_v=batch.u_v[i])
        got, want = report.summarize(b_run, p), report.summarize(single, p)
        for jb, js in zip(got["joints"], want["joints"]):
            for key in ("rms_error_mrad", "max_error_mrad", "tv_u_v", "peak_u_v"):
                assert jb[key] == pytest.approx(js[key], rel=0.01)


@pytest.mark.parametrize("ctrl", ["mdds", "mdds-literal", "tdc", "pid-tuned", "pid-paper", "adrc"])
def test_laws_stepped_as_arrays_give_the_commands_of_the_scalar_laws(ctrl):
    # no plant: random encoder counts around the reference, both controls fed the same
    from deltaservo.sim import controllers
    from deltaservo.sim.batch import _vector_control
    from deltaservo.sim.experiments import reference_track
    from deltaservo.sim.loop import float_control

    exp = EXPERIMENTS["step"]
    refs = [reference_track(exp, p) for p in VARIANTS]
    laws = [
        controllers.build(ctrl, exp, p, r.theta0_rad, estimator="backdiff") for p, r in zip(VARIANTS, refs)
    ]
    cpr = np.array([[p.counts_per_rad] for p in VARIANTS])
    vector = _vector_control(laws, refs, cpr)
    scalar = [float_control(row, r, p.counts_per_rad) for row, r, p in zip(laws, refs, VARIANTS)]
    rng = np.random.default_rng(11)
    for k in range(300):
        counts = np.floor(refs[0].theta_rad[k] * cpr + rng.integers(-300, 300, (3, 3))).astype(np.int64)
        u = vector(k, counts)
        for i, ctl in enumerate(scalar):
            assert u[i].tolist() == list(ctl(k, counts[i].tolist())), (k, i)


def test_a_variant_that_blows_up_is_frozen_and_the_others_go_on():
    plant = BatchPlant(VARIANTS, np.zeros((3, 3)))
    plant.advance(np.array([[0.1] * 3, [math.nan] * 3, [0.1] * 3]), 5)
    assert plant.failed.tolist() == [False, True, False]
    assert plant.reason[1].startswith("ValueError: u_v must be finite")
    assert np.all(plant.theta_rad[1] == 0.0) and np.all(plant.theta_rad[0] != 0.0)


def test_a_batch_refuses_variants_with_different_timing():
    other = RobotParams().with_overrides({"timing": {"control_rate_hz": 500}})
    with pytest.raises(ValueError, match="must share timing"):
        check_batch([VARIANTS[0], other])
