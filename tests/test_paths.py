"""References from a CSV (sim/paths.py): every bad file refused with one line naming the file, the
line and the column, before any work; good files put on the control grid against independent
oracles (Experiment 2's analytic reference, its float run)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deltaservo.sim import cli, paths
from deltaservo.sim.experiments import EXPERIMENTS, reference_track, resolve
from deltaservo.sim.loop import run_float
from deltaservo.sim.params import RobotParams

PARAMS = RobotParams()
EXP2 = EXPERIMENTS["trajectory"]


def _write(tmp_path, text, name="path.csv", raw: bytes | None = None):
    f = tmp_path / name
    if raw is not None:
        f.write_bytes(raw)
    else:
        f.write_text(text)
    return f


def _rows(header, rows):
    return header + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n"


def _exp2_joint_csv(tmp_path, derivatives: bool, name="exp2.csv"):
    tr = reference_track(EXP2, PARAMS)
    cols = [tr.t_s[:, None], tr.theta_rad]
    header = "t_s,theta1_rad,theta2_rad,theta3_rad"
    if derivatives:
        cols += [tr.omega_rad_s, tr.alpha_rad_s2]
        header += ",omega1_rad_s,omega2_rad_s,omega3_rad_s,alpha1_rad_s2,alpha2_rad_s2,alpha3_rad_s2"
    return _write(tmp_path, _rows(header, np.hstack(cols)), name), tr


def _line(t_s, p_mm):
    return f"{t_s},{p_mm[0]},{p_mm[1]},{p_mm[2]}"


HOME = (0.0, 0.0, -335.0)
GOOD = ["t_s,x_mm,y_mm,z_mm", _line(0, HOME), _line(0.01, HOME), _line(0.02, HOME)]
LIMIT = paths.speed_limit_rad_s(PARAMS)

# (file text, fragments the one-line message must hold; "{f}" is the file's path)
BAD_FILES = {
    "empty": ("", ["{f}: empty file"]),
    "no time column": ("x_mm,y_mm,z_mm\n0,0,-335\n", ["{f} line 1", "time column"]),
    "two time columns": ("t_s,t_ms,x_mm,y_mm,z_mm\n", ["{f} line 1", "exactly one time column"]),
    "no coordinates": ("t_s,foo\n0,1\n", ["{f} line 1", "one set of coordinates"]),
    "two coordinate sets": (
        "t_s,x_mm,y_mm,z_mm,theta1_rad,theta2_rad,theta3_rad\n",
        ["one set of coordinates"],
    ),
    "missing z": ("t_s,x_mm,y_mm\n0,0,0\n", ["{f} line 1", "missing column 'z_mm'"]),
    "mixed units": ("t_s,x_mm,y_mm,z_m\n", ["one set of coordinates"]),
    "unknown column": ("t_s,x_mm,y_mm,z_mm,speed\n", ["{f} line 1", "unknown column 'speed'"]),
    "duplicate column": ("t_s,x_mm,x_mm,y_mm,z_mm\n", ["column 'x_mm' appears twice"]),
    "half the derivatives": (
        "t_s,theta1_rad,theta2_rad,theta3_rad,omega1_rad_s,omega2_rad_s,omega3_rad_s\n",
        ["missing column 'alpha1_rad_s2'", "all six or none"],
    ),
    "one row": ("\n".join(GOOD[:2]) + "\n", ["{f}: 1 data row(s)", "at least 2"]),
    "not a number": (
        "\n".join(GOOD[:2] + ["0.01,abc,0,-335"]) + "\n",
        ["{f} line 3", "x_mm 'abc' is not a number"],
    ),
    "not finite": (
        "\n".join(GOOD[:2] + ["0.01,0,nan,-335"]) + "\n",
        ["{f} line 3", "y_mm 'nan' is not finite"],
    ),
    "short row": ("\n".join(GOOD[:2] + ["0.01,0,0"]) + "\n", ["{f} line 3", "3 cells, the header has 4"]),
    "time repeats": ("\n".join(GOOD[:3] + [_line(0.01, HOME)]) + "\n", ["{f} line 4", "time must increase"]),
    "time jumps": ("\n".join(GOOD[:2] + [_line(0.2, HOME)]) + "\n", ["{f} line 3", "jumps 0.2 s", "0.05 s"]),
    "unreachable pose": (
        "\n".join(GOOD + [_line(0.03, (500.0, 0.0, -335.0))]) + "\n",
        ["{f} line 5", "pose (500.0, 0.0, -335.0) mm is outside the workspace"],
    ),
    "unreachable angles": (
        "t_s,theta1_rad,theta2_rad,theta3_rad\n0,0,0,0\n0.001,0,0,0\n0.002,0,0,3.1\n",
        ["{f} line 4", "joint angles (0.0000, 0.0000, 3.1000) rad are outside the workspace"],
    ),
    # a joint ramp 10 % faster than the no-load speed (9.6 rad/s by default)
    "too fast": (
        _rows(
            "t_s,theta1_rad,theta2_rad,theta3_rad",
            [(k * 1e-3, 1.1 * LIMIT * k * 1e-3, 0, 0) for k in range(50)],
        ),
        ["{f} line 2", "joint 1 at 10.6 rad/s", "no-load speed 9.6 rad/s"],
    ),
    # from rest at 1000 rad/s²: slow at first, but the inertia alone needs about 17 V
    "too much effort": (
        _rows(
            "t_s,theta1_rad,theta2_rad,theta3_rad",
            [(k * 1e-3, 0.5 * 1000 * (k * 1e-3) ** 2, 0, 0) for k in range(10)],
        ),
        ["{f} line 2", "joint 1 needs", "more than the drives' ±10 V"],
    ),
    "derivatives off the control grid": (
        (
            "t_s,theta1_rad,theta2_rad,theta3_rad,omega1_rad_s,omega2_rad_s,omega3_rad_s,"
            "alpha1_rad_s2,alpha2_rad_s2,alpha3_rad_s2\n0,0,0,0,0,0,0,0,0,0\n0.0015,0,0,0,0,0,0,0,0,0\n"
        ),
        ["{f} line 1", "only with rows on the 1000 Hz control grid"],
    ),
    "too long a run": (
        "\n".join(["t_s,x_mm,y_mm,z_mm"] + [_line(0.05 * k, HOME) for k in range(12_002)]) + "\n",
        ["{f}: 600.05 s is 600051 control samples", "more than 600000"],
    ),
}


@pytest.mark.parametrize("case", BAD_FILES)
def test_a_bad_csv_is_refused_with_one_line_naming_the_file_and_the_first_bad_line(case, tmp_path):
    text, fragments = BAD_FILES[case]
    f = _write(tmp_path, text)
    with pytest.raises(paths.PathError) as err:
        paths.load_path_csv(f, PARAMS)
    message = str(err.value)
    assert "\n" not in message
    for frag in fragments:
        assert frag.format(f=f) in message


def test_a_file_that_is_not_utf8_or_missing_or_too_large_is_refused(tmp_path, monkeypatch):
    bad = _write(tmp_path, "", raw=b"t_s,x_mm,y_mm,z_mm\n\xff\xfe\n")
    with pytest.raises(paths.PathError, match="not UTF-8 text"):
        paths.load_path_csv(bad, PARAMS)
    with pytest.raises(paths.PathError, match=r"missing\.csv: cannot be read"):
        paths.load_path_csv(tmp_path / "missing.csv", PARAMS)
    big = _write(tmp_path, "\n".join(GOOD) + "\n", "big.csv")
    monkeypatch.setattr(paths, "MAX_FILE_BYTES", 40)
    with pytest.raises(paths.PathError, match=r"big.csv: \d+ bytes, more than the 40"):
        paths.load_path_csv(big, PARAMS)


def test_the_speed_limit_is_the_motors_no_load_speed_through_the_gearbox():
    d = PARAMS.drive  # 2.4 V/V · 10 V / (0.05 V·s/rad · 50)
    assert (
        pytest.approx(d.amplifier_gain_v_v * d.command_limit_v / (d.back_emf_v_s_rad * d.gear_ratio)) == LIMIT
    )
    assert pytest.approx(9.6) == LIMIT
    # at that speed the back-EMF alone takes the whole command: the inverse dynamics agree
    weightless = RobotParams(gravity_m_s2=0.0)
    u = paths.feedforward_command_v(weightless, np.zeros((1, 3)), np.full((1, 3), LIMIT), np.zeros((1, 3)))
    emf_v = d.back_emf_v_s_rad * d.gear_ratio * LIMIT / d.amplifier_gain_v_v
    assert emf_v == pytest.approx(d.command_limit_v)
    assert np.all(u > d.command_limit_v)  # friction comes on top


def test_a_joint_csv_equal_to_experiment_2s_reference_reproduces_its_float_run_exactly(tmp_path):
    f, tr = _exp2_joint_csv(tmp_path, derivatives=True)
    exp = resolve("path", PARAMS, path=str(f))
    assert not exp.path.resampled and exp.duration_s == EXP2.duration_s
    ref = reference_track(exp, PARAMS)
    for a, b in (
        (ref.theta_rad, tr.theta_rad),
        (ref.omega_rad_s, tr.omega_rad_s),
        (ref.alpha_rad_s2, tr.alpha_rad_s2),
    ):
        np.testing.assert_array_equal(a, b)
    from_csv = run_float(exp, "mdds", PARAMS)
    built_in = run_float(EXP2, "mdds", PARAMS)
    np.testing.assert_array_equal(from_csv.counts, built_in.counts)
    np.testing.assert_array_equal(from_csv.u_v, built_in.u_v)
    assert np.any(built_in.counts != built_in.counts[0])  # it moved: not a trivial agreement


def test_joint_angles_alone_get_their_rates_from_the_spline_close_to_the_analytic_ones(tmp_path):
    f, tr = _exp2_joint_csv(tmp_path, derivatives=False)
    ref = paths.load_path_csv(f, PARAMS)
    np.testing.assert_array_equal(ref.theta_rad, tr.theta_rad)  # on the grid: used as given
    assert np.abs(ref.omega_rad_s - tr.omega_rad_s).max() < 1e-6  # of 0.2 rad/s
    assert np.abs(ref.alpha_rad_s2 - tr.alpha_rad_s2).max() < 1e-3  # of 1.2 rad/s²


def test_tool_positions_every_10_ms_are_resampled_to_experiment_2s_joint_reference(tmp_path):
    t = np.arange(101) * 0.01
    xy = 5 * (1 - np.cos(2 * np.pi * t))
    f = _write(tmp_path, _rows("t_s,x_mm,y_mm,z_mm", np.stack([t, xy, xy, np.full_like(t, -335)], 1)))
    ref = paths.load_path_csv(f, PARAMS)
    tr = reference_track(EXP2, PARAMS)
    assert ref.resampled and ref.n_samples == 1001  # t = 0 .. 1 s, both ends
    assert np.abs(ref.theta_rad[:1000] - tr.theta_rad).max() < 1e-7  # rad: about 0.02 µm at the tool
    assert np.abs(ref.omega_rad_s[:1000] - tr.omega_rad_s).max() < 1e-4
    assert np.abs(ref.alpha_rad_s2[:1000] - tr.alpha_rad_s2).max() < 1e-2


def test_units_bom_crlf_comments_and_blank_lines_are_accepted(tmp_path):
    t = np.arange(5) * 0.001
    th = np.stack([0.01 * t, -0.02 * t, 0.03 * t], 1)
    plain = _write(
        tmp_path, _rows("t_s,theta1_rad,theta2_rad,theta3_rad", np.hstack([t[:, None], th])), "a.csv"
    )
    lines = ["# exported by a spreadsheet", "theta3_deg,t_ms,theta1_deg,theta2_deg", ""]
    lines += [
        f"{math.degrees(c)!r},{1e3 * a!r},{math.degrees(x)!r},{math.degrees(y)!r}"
        for a, (x, y, c) in zip(t.tolist(), th.tolist())
    ]
    styled = _write(tmp_path, "", "b.csv", raw=("\ufeff" + "\r\n".join(lines) + "\r\n").encode("utf-8"))
    a, b = paths.load_path_csv(plain, PARAMS), paths.load_path_csv(styled, PARAMS)
    assert b.kind == "joint" and not b.resampled
    np.testing.assert_allclose(b.theta_rad, a.theta_rad, rtol=0, atol=1e-15)


def test_a_resampled_sample_out_of_bounds_names_the_two_rows_around_it(tmp_path):
    # rows 40 ms apart whose spline between the last two rows needs more than the no-load speed
    f = _write(
        tmp_path,
        _rows("t_s,theta1_rad,theta2_rad,theta3_rad", [(0, 0, 0, 0), (0.04, 0, 0, 0), (0.08, 0.5, 0, 0)]),
    )
    with pytest.raises(paths.PathError, match=r"between lines \d and \d, t = 0\.0\d+ s: joint 1 at"):
        paths.load_path_csv(f, PARAMS)


def test_the_path_option_pairs_only_with_the_path_experiment():
    with pytest.raises(ValueError, match=r"needs --path FILE\.csv"):
        resolve("path", PARAMS)
    with pytest.raises(ValueError, match="--path goes with the path experiment"):
        resolve("step", PARAMS, path="x.csv")
    with pytest.raises(ValueError, match="--cycle-s goes with the pick-place experiment"):
        resolve("path", PARAMS, path="x.csv", cycle_s=1.0)


def _main(argv, capsys):
    try:
        status = cli.main(argv)
    except SystemExit as exc:
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


@pytest.mark.parametrize("command", ["experiment", "cosim"])
def test_the_cli_refuses_a_bad_csv_in_one_line_with_exit_2_and_writes_nothing(
    command, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    f = _write(tmp_path, BAD_FILES["time repeats"][0], "bad.csv")
    status, _, err = _main([command, "path", "--path", "bad.csv", "--out", "out"], capsys)
    assert status == 2
    assert err.count("\n") == 1 and "bad.csv line 4" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()
    assert f.exists()


def test_the_cli_runs_a_csv_path_on_the_model_backend_and_records_it(tmp_path, capsys, monkeypatch):
    import json

    monkeypatch.chdir(tmp_path)
    t = np.arange(21) * 0.01  # 0.2 s, 10 ms rows
    x = 2 * (1 - np.cos(np.pi * t / 0.2))
    _write(tmp_path, _rows("t_s,x_mm,y_mm,z_mm", np.stack([t, x, 0 * t, np.full_like(t, -335)], 1)), "p.csv")
    argv = [
        "experiment",
        "path",
        "--path",
        "p.csv",
        "--backend",
        "model",
        "--controller",
        "mdds",
        "--no-plots",
    ]
    status, _, err = _main(argv, capsys)
    assert status == 0, err
    summary = json.loads((tmp_path / "out" / "path" / "summary_model.json").read_text())
    run = summary["runs"][0]
    assert summary["experiment"] == "path" and run["backend"] == "model"
    assert run["path"]["file"] == "p.csv" and run["path"]["kind"] == "position" and run["path"]["resampled"]
    assert run["tool_max_error_mm"] < 0.1  # a gentle 4 mm move followed within 0.1 mm
