"""Bad and edge-case inputs of issue 15, one test per kind, several cases each.

Every refusal is checked the same way (:func:`_refused`): exit status 2, one line on stderr
naming the option or key, nothing on stdout (refused before any work), no traceback, and the
output folder byte-identical to what it was: previous results left alone, or still absent.
The commands run in-process through ``cli.main`` (a traceback would fail the test by itself).
"""

import math
import pathlib

import numpy as np
import pytest

from deltaservo.sim import cli

PREVIOUS = {  # a folder of previous results, as a user would have it
    "step/mdds_float.csv": b"t_s,theta_ref_rad_1\n0.000000,0.0\n",
    "step/summary_float.json": b'{"runs": []}\n',
    "step/float/step_error.png": b"\x89PNG previous plot",
    "hdl/deltaservo_top.v": b"// previous Verilog\n",
    "cosim/step/mdds_cosim.csv": b"t_s\n0.0\n",
    "deltaservo_coeffs.h": b"/* previous */\n",
}


def _snapshot(root):
    if not root.exists():
        return None
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))
    }


def _fill(root):
    for rel, data in PREVIOUS.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)


@pytest.fixture(params=["previous results", "absent"])
def out(request, tmp_path):
    """The output folder: one holding previous results, or one that does not exist yet."""
    root = tmp_path / "out"
    if request.param == "previous results":
        _fill(root)
    return root


def _refused(capsys, argv, out, *needles):
    before = _snapshot(out)
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    o, e = capsys.readouterr()
    assert code == 2, (o, e)
    assert e.count("\n") == 1 and e.startswith("deltaservo"), e
    assert "Traceback" not in e and o == ""
    for needle in needles:
        assert needle in e, e
    assert _snapshot(out) == before  # byte-identical, or still absent
    return e


def _toml(tmp_path, text):
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return str(path)


# --- kind 2: a failure part-way through a multi-step command -----------------------------------
def test_failed_multi_step_command_leaves_the_folder_as_it_was(tmp_path, capsys, out, monkeypatch):
    # coefficients that do not fit: refused before the demo writes its Verilog
    cfg = _toml(tmp_path, "[encoder]\nlines_per_rev = 1\nquadrature = 1\n")
    _refused(capsys, ["demo", "--no-cosim", "--config", cfg, "--out", str(out)], out, "coefficient g = ")

    # a rate the model backend's time base cannot count: refused before the float runs start
    cfg = _toml(tmp_path, "[timing]\nplant_rate_hz = 30000\n")
    _refused(
        capsys,
        ["demo", "--no-cosim", "--config", cfg, "--out", str(out)],
        out,
        "timing: plant_rate_hz must divide clk_hz = 50000000",
    )
    _refused(capsys, ["cosim", "step", "--config", cfg, "--out", str(out)], out, "timing: plant_rate_hz")

    # a failure in the demo's third stage, after Verilog (a stand-in: rendering takes seconds) and
    # coefficients were staged
    from deltaservo.hdl import generate
    from deltaservo.sim import runner

    monkeypatch.setattr(generate, "render", lambda **build: {"deltaservo_top.v": "// new Verilog\n"})

    def failing_experiment(name, controllers, params, backend="float", out_dir=None, **kw):
        (out_dir / name).mkdir()
        (out_dir / name / f"mdds_{backend}.csv").write_text("partial")
        raise ValueError("simulated failure in the experiments")

    monkeypatch.setattr(runner, "run_experiment", failing_experiment)
    capsys.readouterr()
    before = _snapshot(out)
    assert cli.main(["demo", "--no-cosim", "--out", str(out)]) == 2
    assert "simulated failure in the experiments" in capsys.readouterr().err
    assert _snapshot(out) == before
    monkeypatch.undo()

    # an experiment whose second controller fails: the first one's results are not written either
    from deltaservo.sim import loop

    real = loop.run_float

    def second_fails(exp, ctrl, params, **kw):
        if ctrl == "pid-paper":
            raise ValueError("simulated failure of the second run")
        return real(exp, ctrl, params, **kw)

    monkeypatch.setattr(loop, "run_float", second_fails)
    before = _snapshot(out)
    assert (
        cli.main(["experiment", "step", "--controller", "mdds,pid-paper", "--no-plots", "--out", str(out)])
        == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "simulated failure of the second run" in err
    assert _snapshot(out) == before


def test_failed_cosim_keeps_the_previous_result_and_its_csv(tmp_path, capsys, out, monkeypatch):
    from deltaservo.sim.cosim import build, closed_loop

    monkeypatch.setenv("DELTASERVO_COSIM_CACHE", str(tmp_path / "cache"))

    def failing_cosim(*a, out_dir=None, **kw):
        (out_dir / "sim.log").write_text("the simulator's log")
        raise build.CosimError(f"IndexError: index 0 is out of bounds (log: {out_dir / 'sim.log'})")

    monkeypatch.setattr(closed_loop, "run_cosim", failing_cosim)
    before = _snapshot(out)
    assert cli.main(["cosim", "step", "--sim", "icarus", "--no-progress", "--out", str(out / "cosim")]) == 2
    _, e = capsys.readouterr()
    assert e.count("\n") == 1 and "IndexError" in e
    if before is not None:
        assert f"previous results unchanged in {out / 'cosim' / 'step'}" in e
    assert _snapshot(out) == before
    log = e.split("(log: ")[1].split(")")[0]  # the failed run's log is kept, outside the results
    assert pathlib.Path(log).read_text() == "the simulator's log" and str(tmp_path / "cache") in log


# --- kind 3: unbounded work ----------------------------------------------------------------------
@pytest.mark.parametrize(
    "argv, toml, needle",
    [
        (
            ["experiment", "step"],
            "[timing]\nplant_rate_hz = 100000000\n",
            "timing.plant_rate_hz must be an integer in 1..100000, not 100000000",
        ),
        (
            ["experiment", "step"],
            "[timing]\ncontrol_rate_hz = 1000000\n",
            "timing.control_rate_hz must be an integer in 1..100000, not 1000000",
        ),
        (
            ["identify", "--simulate", "--duration-s", "1e6"],
            None,
            "--duration-s must be a number in (0, 0.5], not 1000000.0",
        ),
        (
            ["cosim", "step", "--duration", "1e9"],
            None,
            "--duration must be a number in [0.001, 1], not 1000000000.0",
        ),
        (
            ["cosim", "step", "--duration", "100"],
            None,
            "--duration must be a number in [0.001, 1], not 100.0",
        ),
        (["hdl", "report", "--seeds", "1000"], None, "--seeds must be an integer in 1..20, not 1000"),
    ],
)
def test_work_without_a_bound_is_refused_before_it_starts(tmp_path, capsys, out, argv, toml, needle):
    if toml is not None:
        argv = argv + ["--config", _toml(tmp_path, toml)]
    if argv[0] in ("experiment", "cosim"):
        argv = argv + ["--out", str(out)]
    _refused(capsys, argv, out, needle)


# --- kind 4: what used to end in a traceback or an internal error --------------------------------
@pytest.mark.parametrize(
    "argv, toml, needle",
    [
        (["experiment", "step", "--controller", ""], None, "--controller has an empty controller name"),
        (
            ["experiment", "step", "--controller", "", "--no-plots"],
            None,
            "--controller has an empty controller name",
        ),
        (
            ["experiment", "step", "--controller", "mdds,,pid-paper"],
            None,
            "--controller has an empty controller name",
        ),
        (["experiment", "step", "--controller", " "], None, "--controller has an empty controller name"),
        (
            ["experiment", "step", "--controller", "mdds,pid-paper,mdds"],
            None,
            "--controller names 'mdds' twice",
        ),
        (["cosim", "step", "--controller", ""], None, "--controller has an empty controller name"),
        (
            ["cosim", "step", "--duration", "0.0005"],
            None,
            "--duration must be a number in [0.001, 1], not 0.0005",
        ),
        (
            ["experiment", "step"],
            "[encoder]\nlines_per_rev = 100000000000000000000\n",
            "encoder.lines_per_rev must be an integer in 1..2147483648",
        ),
        (
            ["experiment", "step"],
            "[encoder]\nlines_per_rev = 20000000\n",
            "more than the 32-bit position counter holds",
        ),
        (
            ["experiment", "step"],
            "[masses]\npayload_kg = 1e30\n",
            "masses.payload_kg must be a number in [0, 100], not 1e+30",
        ),
        (["experiment", "step"], "[masses]\npayload_kg = 50\n", "holding the robot at the home pose needs"),
    ],
)
def test_former_tracebacks_are_one_line_refusals(tmp_path, capsys, out, argv, toml, needle):
    if toml is not None:
        argv = argv + ["--config", _toml(tmp_path, toml)]
    _refused(capsys, argv + ["--out", str(out)], out, needle)


def test_every_controller_design_is_checked_before_the_first_run(tmp_path, capsys, out, monkeypatch):
    from deltaservo.sim import model_loop

    def no_run(*a, **kw):
        raise AssertionError("a run started before every design was checked")

    monkeypatch.setattr(model_loop, "run_model", no_run)
    cfg = _toml(tmp_path, "[drive]\nrotor_inertia_kg_m2 = 1\n")  # mdds's coefficients do not fit
    argv = ["experiment", "step", "--backend", "model", "--controller", "pid-paper,mdds", "--config", cfg]
    _refused(capsys, [*argv, "--out", str(out)], out, "coefficient g = ")


# --- kind 5: files real users have ---------------------------------------------------------------
def _step_csv_text(newline):
    a, b, cpr = 53.5, 50.8, 400_000 / (2 * math.pi)
    t = np.arange(0.0, 0.22, 1e-3)
    tp = np.clip(t - 0.02, 0.0, None)
    theta = b / a * 2.0 * (tp - (1.0 - np.exp(-a * tp)) / a)
    rows = ["time_s,command_v,encoder_counts"] + [
        f"{ti:.6f},{2.0 if ti >= 0.02 - 1e-12 else 0.0},{math.floor(th * cpr)}" for ti, th in zip(t, theta)
    ]
    return newline.join(rows) + newline


@pytest.mark.parametrize("bom", [b"", b"\xef\xbb\xbf"], ids=["no BOM", "BOM"])
@pytest.mark.parametrize("newline", ["\n", "\r\n"], ids=["LF", "CRLF"])
def test_utf8_csv_and_toml_with_or_without_bom_and_crlf_are_read(tmp_path, capsys, bom, newline):
    csv_path = tmp_path / "step.csv"
    csv_path.write_bytes(bom + _step_csv_text(newline).encode())
    assert cli.main(["identify", str(csv_path)]) == 0
    assert "least squares  a =   53." in capsys.readouterr().out
    toml = tmp_path / "robot.toml"
    toml.write_bytes(
        bom + newline.join(["[masses]", "payload_kg = 0.5", "[drive]", "gear_ratio = 60", ""]).encode()
    )
    assert cli.main(["export-coeffs", "--config", str(toml), "-o", str(tmp_path / "fw")]) == 0
    assert (tmp_path / "fw" / "deltaservo_coeffs.h").is_file()


@pytest.mark.parametrize(
    "data, needle",
    [
        ("time_s,command_v,encoder_counts\n0,0,0\n".encode("utf-16"), "not UTF-8 text"),
        (b"time_s;command_v;encoder_counts\n0;0;0\n", "missing column 'time_s'"),
    ],
)
def test_csv_that_is_not_utf8_or_not_comma_separated_is_refused(tmp_path, capsys, out, data, needle):
    path = tmp_path / "step.csv"
    path.write_bytes(data)
    _refused(capsys, ["identify", str(path)], out, needle, str(path))


# --- kind 6: messages name what the user typed ---------------------------------------------------
@pytest.mark.parametrize(
    "argv, toml, needles",
    [
        (
            ["experiment", "step"],
            "[drive]\ngear_ratio = inf\n",
            ["drive.gear_ratio must be a finite number in (0, 1000], not inf"],
        ),
        (
            ["identify", "--simulate", "--step-v", "inf"],
            None,
            ["--step-v must be a finite number in (0, 10], not inf"],
        ),
        (["identify", "--simulate", "--duration-s", "nan"], None, ["--duration-s must be a finite number"]),
        (
            ["identify", "x.csv", "--counts-per-rad", "-1"],
            None,
            ["--counts-per-rad must be a number in (0, "],
        ),
        (["export-coeffs", "--c1", "0"], None, ["--c1 must be a number in (0, 1000), not 0.0"]),
        (["hdl", "generate", "--axes", "0"], None, ["--axes must be an integer in 1..8, not 0"]),
        (["hdl", "generate", "--pwm-hz", "inf"], None, ["--pwm-hz must be a finite number"]),
        (
            ["experiment", "step", "--config", "missing.toml"],
            None,
            ["params file 'missing.toml' cannot be read"],
        ),
    ],
)
def test_messages_name_the_option_or_key_as_typed_and_say_finite(
    tmp_path, capsys, out, argv, toml, needles, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    if toml is not None:
        argv = argv + ["--config", _toml(tmp_path, toml)]
    if argv[0] in ("export-coeffs", "hdl"):
        argv = argv + ["-o", str(out)]
    elif argv[0] != "identify":
        argv = argv + ["--out", str(out)]
    _refused(capsys, argv, out, *needles)


@pytest.mark.parametrize(
    "command",
    [
        ["experiment", "step", "--no-plots", "--out"],
        ["cosim", "step", "--out"],
        ["demo", "--no-cosim", "--out"],
        ["export-coeffs", "-o"],
        ["hdl", "generate", "-o"],
    ],
)
def test_an_output_path_under_a_file_is_named_as_given_not_as_a_temporary(tmp_path, capsys, command):
    blocker = tmp_path / "results.txt"
    blocker.write_text("a file, not a folder")
    target = blocker / "sub"
    e = _refused(capsys, command + [str(target)], tmp_path, f"{blocker} is a file")
    assert str(target) in e and "staging" not in e and ".tmp" not in e
