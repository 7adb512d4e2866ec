"""The measurement stage: the backward-difference estimator, float and bit-true, against
independent oracles (exact differences, fixed.py's generic wrap-safe subtraction), its census
against what its instrumented variant charges, and its one-line errors."""

import random

import pytest

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp.control import ControlParamError
from deltaservo.dsp.measure import (
    BackDiff,
    MeasurementFormats,
    QBackDiff,
    QMeasurement,
    check_measurement_formats,
    fixed_estimator,
    float_estimator,
)
from deltaservo.dsp.target import C28X_150MHZ, CORTEX_M4_168MHZ, CycleCounter
from deltaservo.hdl.regmap import build_register_map


def test_float_backdiff_velocity_is_the_difference_of_the_angles_over_h():
    est = BackDiff(2e-3)
    st = est.initial_state(0.5)
    st, m0 = est.step(st, 0.5)
    st, m1 = est.step(st, 0.504)
    assert m0.theta_rad == 0.5 and m0.omega_rad_s == 0.0  # at rest where it started
    assert m1.theta_rad == 0.504 and m1.omega_rad_s == pytest.approx(2.0, rel=1e-12)
    assert st == 0.504


def test_bit_true_backdiff_is_the_wrap_safe_difference_of_the_counter():
    rng = random.Random(5)
    est = QBackDiff()
    inst = est.instrumented()
    for _ in range(3000):
        counts = rng.choice([rng.randint(-(2**31), 2**31 - 1), rng.choice([2**31 - 1, -(2**31)])])
        prev = fx.wrap(
            rng.choice([counts + rng.randint(-600, 600), rng.randint(-(2**31), 2**31)]), F.POSITION
        )
        want = fx.sub(counts, F.POSITION, prev, F.POSITION, F.DPOS)
        assert est.step(prev, counts) == (counts, QMeasurement(counts, want))
        assert inst.step(prev, counts) == (counts, QMeasurement(counts, want))


def test_counter_wrap_gives_the_velocity_of_the_same_motion_away_from_it():
    est = QBackDiff()
    st = est.initial_state(2**31 - 2)
    vels = []
    for counts in (2**31 - 1, -(2**31), -(2**31) + 3):
        st, m = est.step(st, counts)
        vels.append(m.velocity)
    assert vels == [1, 1, 3]


def test_position_only_backdiff_reports_no_velocity_and_skips_the_subtraction():
    est = QBackDiff(velocity=False)
    st, m = est.step(est.initial_state(0), 7)
    assert m == QMeasurement(7, 0) and st == 7
    assert "sub" not in est.step_ops() and "sub" in QBackDiff().step_ops()


@pytest.mark.parametrize("velocity", [True, False])
@pytest.mark.parametrize("target", [C28X_150MHZ, CORTEX_M4_168MHZ], ids=lambda t: t.name)
def test_static_step_cycles_equal_what_an_instrumented_run_charges(velocity, target):
    cc = CycleCounter(target)
    est = QBackDiff(velocity).instrumented(counter=cc)
    st = est.initial_state(0)
    for k in range(10):
        cc.reset()
        st, _ = est.step(st, 3 * k)
        assert cc.cycles == QBackDiff(velocity).step_cycles(target)


def test_instrumented_backdiff_probes_its_difference_under_the_prefix():
    inst = fx.Instrument()
    est = QBackDiff().instrumented(inst, prefix="axis1")
    st = est.initial_state(0)
    for counts in (0, 4, -3):
        st, _ = est.step(st, counts)
    p = inst.probe("axis1.dpos")
    assert (p.min_raw, p.max_raw) == (-7, 4) and p.wraps == 0


def test_backdiff_reads_only_position_a_per_axis_register_of_the_map():
    rm = build_register_map(3, output="dac")
    est = fixed_estimator("backdiff")
    assert est.registers == ("POSITION",)
    assert all(rm.get(r, 0).address >= 0 for r in est.registers)
    assert est.formats == MeasurementFormats(F.POSITION, F.DPOS)


def test_unknown_estimator_name_is_one_line_error_naming_it():
    with pytest.raises(
        ControlParamError, match=r"^unknown estimator 'mdt'; choose from backdiff, mt, mtdiff$"
    ):
        float_estimator("mdt", 1e-3)
    with pytest.raises(ControlParamError, match=r"^h_s must be > 0, not 0$"):
        float_estimator("backdiff", 0.0)


@pytest.mark.parametrize(
    "fmts, name",
    [
        (MeasurementFormats(fx.UQ(32, 0), F.DPOS), "position"),
        (MeasurementFormats(F.POSITION, fx.SQ(33, 0)), "velocity"),
        (MeasurementFormats(F.POSITION, fx.SQ(4, 25)), "velocity"),
    ],
)
def test_measurement_formats_a_law_cannot_hold_are_refused(fmts, name):
    with pytest.raises(
        F.QFormatError,
        match=rf"^measurement {name} format must be signed with at most "
        r"32 integer and 24 fraction bits, not ",
    ):
        check_measurement_formats(fmts)


@pytest.mark.parametrize(
    "controller, reads_velocity",
    [("mdds", True), ("mdds-literal", True), ("pid-tuned", True), ("pid-paper", False)],
)
def test_model_backend_feeds_each_law_the_estimator_its_float_design_names(controller, reads_velocity):
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.model_loop import build_axis_controllers
    from deltaservo.sim.params import RobotParams

    axes, _ = build_axis_controllers(
        controller, EXPERIMENTS["trajectory"], RobotParams(), [5, -6, 7], estimator="backdiff"
    )
    for a, counts0 in zip(axes, (5, -6, 7)):
        assert a.estimator.name == "backdiff" and a.estimator.registers == ("POSITION",)
        assert a.law.meas_formats == a.estimator.formats
        # the paper PID differentiates its error: its estimator skips the velocity
        assert a.law.uses_velocity is a.estimator.velocity is reads_velocity
        assert a.estimator_state == counts0 and a.state == a.law.initial_state()
