"""The pick-place experiment (sim/pick_place.py): the S-curve against numerical derivatives, the
cycle's geometry and scale against the workspace rule, the float run reaching its points, the
arrival metrics on hand-made signals, the cycle time's range and the CLI on the model backend."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from deltaservo.sim import cli, kinematics, metrics, paths
from deltaservo.sim import pick_place as pp
from deltaservo.sim.experiments import EXPERIMENTS, check_reference, extra_metrics, reference_track, resolve
from deltaservo.sim.loop import run_float
from deltaservo.sim.model_loop import run_model
from deltaservo.sim.params import Geometry, RobotParams

PARAMS = RobotParams()
EXP = EXPERIMENTS["pick-place"]


def test_the_s_curve_covers_its_length_from_rest_to_rest_with_bounded_jerk():
    length, dur = 0.305, 0.4
    t = np.linspace(-0.01, dur + 0.01, 420_001)
    s, v, a = pp.scurve(length, dur, t)
    dt = t[1] - t[0]
    # independent: the speed and acceleration are the derivatives of the distance
    np.testing.assert_allclose(np.gradient(s, dt)[1:-1], v[1:-1], atol=1e-6)
    np.testing.assert_allclose(np.gradient(v, dt)[2:-2], a[2:-2], atol=1e-3)
    assert s[0] == 0 and s[-1] == length and v[-1] == 0 and a[-1] == 0
    assert np.all(np.diff(s) >= 0)
    assert v.max() == pytest.approx(1.5 * length / dur, rel=1e-9)
    assert a.max() == pytest.approx(6.75 * length / dur**2, rel=1e-6)
    jerk = np.abs(np.diff(a)) / dt
    assert jerk.max() <= 60.75 * length / dur**3 * (1 + 1e-6)


def test_the_default_robot_takes_the_adept_cycle_unscaled_at_z_minus_335_mm():
    assert pp.workspace_scale(PARAMS) == 1.0
    c = pp.waypoints_m(1.0) * 1e3
    np.testing.assert_allclose(c[1] - c[0], [0, 0, 25])
    np.testing.assert_allclose(c[2] - c[1], [305, 0, 0])
    np.testing.assert_allclose(c[3] - c[2], [0, 0, -25])
    assert c[0][2] == -335.0 and c[0][0] == -c[3][0]


def test_a_smaller_robot_gets_the_largest_scale_that_keeps_the_cycle_well_conditioned():
    # the default links at 60 %: its home is at z = -201 mm, the cycle's plane near its workspace's floor
    small = dataclasses.replace(PARAMS, geometry=Geometry(La_m=0.12, Lb_m=0.27, Lh_m=0.081, Lr_m=0.021))
    scale = pp.workspace_scale(small)
    assert 0.01 <= scale < 1.0
    assert pp._fits(small, scale) and not pp._fits(small, scale + 0.02)
    theta = kinematics.inverse_kinematics(small.geometry, pp.waypoints_m(scale))
    assert np.linalg.cond(kinematics.jacobian(small.geometry, theta)).max() <= pp.COND_MAX


def test_the_reference_rests_at_the_place_and_pick_points_during_the_dwells():
    ref = reference_track(EXP, PARAMS)
    p = kinematics.forward_kinematics(PARAMS.geometry, ref.theta_rad)
    c = pp.waypoints_m(1.0)
    t_place, t_pick = pp.arrivals_s(EXP.cycle_s, EXP.dwell_s)
    at_place = (ref.t_s >= t_place) & (ref.t_s <= t_place + EXP.dwell_s)
    at_pick = ref.t_s >= t_pick
    assert np.abs(p[at_place] - c[3]).max() < 1e-9 and np.abs(p[at_pick] - c[0]).max() < 1e-9
    assert np.abs(ref.omega_rad_s[at_place]).max() < 1e-9
    assert np.abs(p[:, 2] - (-0.335)).max() == pytest.approx(0.025, abs=1e-9)  # the lift
    assert ref.t_s[-1] == pytest.approx(EXP.cycle_s + 2 * EXP.dwell_s - PARAMS.control_period_s)


def test_the_default_cycle_needs_about_half_the_drives_command_limit():
    ref = reference_track(EXP, PARAMS)
    u = paths.feedforward_command_v(PARAMS, ref.theta_rad, ref.omega_rad_s, ref.alpha_rad_s2)
    assert 0.4 * 10 < np.abs(u).max() < 0.6 * 10
    check_reference(EXP, PARAMS)  # accepted


def test_mdds_on_float_reaches_both_points_within_0_1_mm_and_settles_in_the_dwell():
    run = run_float(EXP, "mdds", PARAMS)
    assert np.abs(run.u_v).max() < PARAMS.drive.command_limit_v  # followed without saturating
    figures = extra_metrics(EXP, run, PARAMS)["pick_place"]
    assert [p["point"] for p in figures["points"]] == ["place", "pick"]
    for p in figures["points"]:
        assert p["error_at_arrival_mm"] < 0.1
        assert p["settling_s"] < 0.05
        assert p["error_at_end_mm"] < 0.01


def test_point_settling_is_the_time_until_the_error_stays_in_the_band():
    t = np.arange(10) * 0.01
    e = np.array([9, 5, 0.5, 2, 0.5, 0.2, 0.1, 0.1, 0.1, 3.0])
    m = metrics.point_settling(t, e, 0.01, 0.08, band_mm=1.0)  # window: samples 1..8
    assert m.error_at_arrival_mm == 5 and m.error_at_end_mm == 0.1
    assert m.settling_s == pytest.approx(0.04 - 0.01)  # sample 4 on, after the 2 mm at sample 3
    assert metrics.point_settling(t, e, 0.05, 0.08, 1.0).settling_s == 0.0
    assert math.isnan(metrics.point_settling(t, e, 0.05, 0.09, 1.0).settling_s)  # ends outside
    with pytest.raises(ValueError, match="no sample in the window"):
        metrics.point_settling(t, e, 0.5, 0.6, 1.0)
    forward = lambda th: th  # noqa: E731 - identity "kinematics": the angles are the position
    d = metrics.point_errors_mm(forward, np.array([[0.001, 0, 0], [0, 0.003, 0.004]]), [0, 0, 0])
    np.testing.assert_allclose(d, [1.0, 5.0])


@pytest.mark.parametrize(
    ("cycle_s", "message"),
    [
        (0.1, r"--cycle-s must be a number in \[0.2, 20\], not 0.1"),
        (25.0, r"--cycle-s must be a number in \[0.2, 20\], not 25.0"),
        (float("nan"), "--cycle-s must be a finite number"),
    ],
)
def test_a_cycle_time_out_of_range_is_refused_naming_the_option(cycle_s, message):
    with pytest.raises(ValueError, match=message):
        resolve("pick-place", PARAMS, cycle_s=cycle_s)


def test_a_cycle_the_drives_cannot_follow_is_refused_before_any_run():
    exp = resolve("pick-place", PARAMS, cycle_s=0.8)  # peak joint speed just over 9.6 rad/s
    with pytest.raises(ValueError, match=r"0\.8 s cycle \(--cycle-s\), at t = .*faster than the drives"):
        check_reference(exp, PARAMS)
    exp = resolve("pick-place", PARAMS, cycle_s=0.9)  # slow enough, but needs more than 10 V
    with pytest.raises(ValueError, match=r"0\.9 s cycle .* more than the drives' ±10 V"):
        check_reference(exp, PARAMS)


def _main(argv, capsys):
    try:
        status = cli.main(argv)
    except SystemExit as exc:
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


def test_the_cli_refuses_a_cycle_the_drives_cannot_follow_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    status, _, err = _main(["experiment", "pick-place", "--cycle-s", "0.5", "--out", "out"], capsys)
    assert status == 2 and err.count("\n") == 1 and "--cycle-s" in err
    assert not (tmp_path / "out").exists()
    status, _, err = _main(["experiment", "step", "--cycle-s", "2"], capsys)
    assert status == 2 and "--cycle-s goes with the pick-place experiment" in err


def test_the_cli_runs_pick_place_with_its_cycle_time_and_records_its_points(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = ["experiment", "pick-place", "--cycle-s", "1.2", "--controller", "pid-tuned", "--no-plots"]
    status, out, err = _main(argv, capsys)
    assert status == 0, err
    assert "place error" in out and "pick  error" in out
    run = json.loads((tmp_path / "out" / "pick-place" / "summary_float.json").read_text())["runs"][0]
    figures = run["pick_place"]
    assert figures["cycle_s"] == 1.2 and figures["pick_place_scale"] == 1.0
    assert len(run["joints"]) == 3 and run["tool_max_error_mm"] > 0
    for p in figures["points"]:
        assert p["error_at_arrival_mm"] < 1.0 and p["error_at_end_mm"] < 0.1


def test_the_model_backend_follows_the_start_of_the_cycle_as_the_float_backend_does():
    # the first 0.15 s: the lift at a 1 s cycle (91 ms) and the start of the traverse
    exp = dataclasses.replace(resolve("pick-place", PARAMS, cycle_s=1.0), duration_s=0.15)
    mod = run_model(exp, "mdds", PARAMS)
    flt = run_float(exp, "mdds", PARAMS, delay_plant_steps=1)  # the model's one plant step of latency
    fk = lambda th: kinematics.forward_kinematics(PARAMS.geometry, th)  # noqa: E731
    moved_mm = np.linalg.norm(fk(mod.theta_ref_rad[-1]) - fk(mod.theta_ref_rad[0])) * 1e3
    assert moved_mm > 20
    assert metrics.tool_errors_mm(fk, mod.theta_rad, mod.theta_ref_rad)[1] < 0.3  # float: 0.21 mm too
    assert metrics.tool_errors_mm(fk, mod.theta_rad, flt.theta_rad)[1] < 0.02
