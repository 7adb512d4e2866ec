"""The paper's claims on the float closed loop: MDDS beats both PIDs, without overshoot.

These run the whole 1 s experiments (3 coupled joints, default plant rate) once per controller.
"""

import functools
import subprocess
import sys

import numpy as np
import pytest

from deltaservo.sim import report
from deltaservo.sim.experiments import EXPERIMENTS, reference_track
from deltaservo.sim.loop import run_float
from deltaservo.sim.params import RobotParams

PARAMS = RobotParams()


@functools.cache
def _summary(experiment, controller):
    run = run_float(EXPERIMENTS[experiment], controller, PARAMS)
    return report.summarize(run, PARAMS)


def _rms(experiment, controller):
    return [j["rms_error_mrad"] for j in _summary(experiment, controller)["joints"]]


@pytest.mark.parametrize("experiment", ["trajectory", "trajectory-fast"])
@pytest.mark.parametrize("pid_name", ["pid-paper", "pid-tuned"])
def test_mdds_with_anti_windup_tracks_the_trajectory_with_lower_rms_error_than_pid(experiment, pid_name):
    for j, (m, p) in enumerate(zip(_rms(experiment, "mdds"), _rms(experiment, pid_name)), start=1):
        assert m < p, f"joint {j}: MDDS {m:.3f} mrad vs {pid_name} {p:.3f} mrad"


def test_mdds_with_anti_windup_has_lower_step_rms_error_than_the_paper_pid():
    for j, (m, p) in enumerate(zip(_rms("step", "mdds"), _rms("step", "pid-paper")), start=1):
        assert m < p, f"joint {j}: MDDS {m:.3f} mrad vs pid-paper {p:.3f} mrad"


def test_mdds_step_brakes_along_its_manifold_with_time_constant_1_over_c1():
    # Once on s = c1·x1 + x2 = 0 the error obeys ẋ1 = -c1·x1: it shrinks by exp(-c1·Δt). This is why
    # the tuned PID (triple pole at 40 rad/s) reaches -1 rad sooner on the saturated step
    # (docs/experiments.md): MDDS with c1 = 20 starts braking when |x2| = c1·|x1|.
    from deltaservo.sim.controllers import MDDS_C1_1_S

    run = run_float(EXPERIMENTS["step"], "mdds", PARAMS)
    e = run.theta_ref_rad[:, 0] - run.theta_rad[:, 0]
    t = run.t_s
    i0, i1 = np.searchsorted(t, [0.25, 0.30])  # after the saturated transit, before quantisation
    measured = np.log(e[i1] / e[i0]) / (t[i1] - t[i0])
    assert measured == pytest.approx(-MDDS_C1_1_S, rel=0.1)


def test_mdds_with_anti_windup_step_overshoot_below_1_percent():
    for j, jm in enumerate(_summary("step", "mdds")["joints"], start=1):
        assert jm["overshoot_pct"] < 1.0, f"joint {j}: {jm['overshoot_pct']:.2f} %"


def test_literal_mdds_winds_up_on_the_saturated_step():
    # control.md: without anti-windup the saturated -1 rad step overshoots by tens of percent.
    for jm in _summary("step", "mdds-literal")["joints"]:
        assert jm["overshoot_pct"] > 10.0
        assert jm["peak_u_v"] == pytest.approx(PARAMS.drive.command_limit_v)


def test_trajectory_reference_reproduces_the_cartesian_path_through_fk():
    from deltaservo.sim import kinematics

    ref = reference_track(EXPERIMENTS["trajectory"], PARAMS)
    p = kinematics.forward_kinematics(PARAMS.geometry, ref.theta_rad)
    t = ref.t_s
    xy = 0.005 * (1 - np.cos(2 * np.pi * t))
    assert np.max(np.abs(p[:, 0] - xy)) < 1e-9 and np.max(np.abs(p[:, 1] - xy)) < 1e-9
    assert np.max(np.abs(p[:, 2] + 0.335)) < 1e-9
    # Velocity reference: FK's Jacobian maps it back to the analytic path velocity.
    jac = kinematics.jacobian(PARAMS.geometry, ref.theta_rad)
    v = np.einsum("nij,nj->ni", jac, ref.omega_rad_s)
    assert np.max(np.abs(v[:, 0] - 0.005 * 2 * np.pi * np.sin(2 * np.pi * t))) < 1e-9


def test_experiment_cli_rejects_unknown_controller_in_one_line(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "deltaservo.sim",
            "experiment",
            "step",
            "--controller",
            "mdds,bogus",
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "'bogus'" in lines[0] and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()
