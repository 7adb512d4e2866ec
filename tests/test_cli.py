"""The command line: every subcommand is there, and a user's mistake is one line, never a traceback.

Each bad value below is refused before the command does any work (parsing, reading the config, or
checking its own arguments), so the whole table runs in seconds; a guard fails a case that starts
working instead (more than ``GUARD_S`` seconds).
"""

from __future__ import annotations

import importlib
import pathlib
import re
import signal
import subprocess
import sys

import pytest

from deltaservo.sim import cli

GUARD_S = 60


class _WorkStarted(BaseException):
    """Raised by the guard: a command accepted the bad value and started working."""


@pytest.fixture
def guarded(tmp_path, monkeypatch):
    """Run in an empty folder (default output folders land there) under a time guard."""
    monkeypatch.chdir(tmp_path)

    def expire(signum, frame):
        raise _WorkStarted(f"still running after {GUARD_S} s: the bad value was accepted")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(GUARD_S)
    yield tmp_path
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def _main(argv, capsys):
    """(exit status, stdout, stderr) of ``deltaservo ARGV`` run in this process."""
    try:
        status = cli.main(argv)
    except SystemExit as exc:  # argparse refuses by exiting
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


BAD_CONFIG = "[timing]\ncontrol_rate_hz = -1000\n"

# (argv, what the one line must name: the bad value and, where the parser words it, the option)
BAD_VALUES = {
    "demo --config (missing file)": (["demo", "--config", "missing.toml"], ["missing.toml"]),
    "demo --config (bad key value)": (
        ["demo", "--config", "bad.toml"],
        ["bad.toml", "control_rate_hz", "-1000"],
    ),
    "demo --bogus": (["demo", "--bogus"], ["--bogus"]),
    "experiment NAME": (["experiment", "nosuch"], ["'nosuch'"]),
    "experiment --backend": (["experiment", "step", "--backend", "fpga"], ["--backend", "'fpga'"]),
    "experiment --controller": (["experiment", "step", "--controller", "nosuch"], ["'nosuch'"]),
    "experiment --config": (["experiment", "step", "--config", "bad.toml"], ["bad.toml", "control_rate_hz"]),
    "identify --joint": (["identify", "--simulate", "--joint", "4"], ["--joint", "4"]),
    "identify --step-v": (["identify", "--simulate", "--step-v", "abc"], ["--step-v", "'abc'"]),
    "identify FILE.csv": (["identify", "missing.csv"], ["missing.csv"]),
    "hdl generate --axes (not an integer)": (
        ["hdl", "generate", "--axes", "x", "-o", "o"],
        ["--axes", "'x'"],
    ),
    "hdl generate --axes (out of range)": (["hdl", "generate", "--axes", "99", "-o", "o"], ["axes", "99"]),
    "hdl generate --output": (["hdl", "generate", "--output", "can", "-o", "o"], ["output", "'can'"]),
    "hdl generate without -o": (["hdl", "generate"], ["-o/--out"]),
    "hdl report --device": (["hdl", "report", "--device", "gw1n"], ["--device", "'gw1n'"]),
    "hdl report --seeds": (["hdl", "report", "--seeds", "0"], ["seeds", "0"]),
    "export-coeffs --format": (["export-coeffs", "--format", "vhdl", "-o", "o"], ["--format", "'vhdl'"]),
    "export-coeffs --c1": (["export-coeffs", "--c1", "-3", "-o", "o"], ["c1", "-3"]),
    "export-firmware --controller": (
        ["export-firmware", "--controller", "nosuch", "-o", "o"],
        ["--controller", "'nosuch'"],
    ),
    "export-firmware --experiment": (
        ["export-firmware", "--experiment", "nosuch", "-o", "o"],
        ["--experiment", "'nosuch'"],
    ),
    "cosim NAME": (["cosim", "nosuch"], ["'nosuch'"]),
    "cosim --sim": (["cosim", "step", "--sim", "modelsim"], ["--sim", "'modelsim'"]),
    "cosim --config": (["cosim", "step", "--config", "missing.toml"], ["missing.toml"]),
    "study SPEC.toml": (["study", "missing.toml", "--out", "o"], ["missing.toml"]),
    "study --workers": (["study", "missing.toml", "--out", "o", "--workers", "x"], ["--workers", "'x'"]),
    "experiment --velocity": (["experiment", "step", "--velocity", "tacho"], ["--velocity", "'tacho'"]),
    "cosim --velocity": (["cosim", "step", "--velocity", "tacho"], ["--velocity", "'tacho'"]),
    "demo --velocity": (["demo", "--velocity", "tacho"], ["--velocity", "'tacho'"]),
    "export-coeffs --velocity": (
        ["export-coeffs", "--velocity", "tacho", "-o", "o"],
        ["--velocity", "'tacho'"],
    ),
}


@pytest.mark.parametrize("case", list(BAD_VALUES))
def test_a_bad_value_is_one_line_naming_it_with_exit_status_2(case, guarded, capsys):
    argv, names = BAD_VALUES[case]
    (guarded / "bad.toml").write_text(BAD_CONFIG)
    status, _, err = _main(argv, capsys)
    assert status == 2, err
    assert err.count("\n") == 1 and err.endswith("\n"), f"not one line: {err!r}"
    assert err.startswith("deltaservo") and ": error: " in err
    assert "Traceback" not in err
    for name in names:
        assert name in err, f"{name!r} not named in {err!r}"


def test_every_subcommand_has_a_bad_value_case():
    covered = {argv[0] if argv[0] != "hdl" else f"hdl {argv[1]}" for argv, _ in BAD_VALUES.values()}
    expected = {name for name in cli.COMMANDS if name != "hdl"} | {"hdl generate", "hdl report"}
    assert expected <= covered


# Issue 15 (item 6): these used to name the internal identifier (n_axes, duration_s, c1_1_s).
@pytest.mark.parametrize(
    "argv, option",
    [
        (["hdl", "generate", "--axes", "99", "-o", "o"], "--axes"),
        (["identify", "--simulate", "--duration-s", "-1"], "--duration-s"),
        (["export-coeffs", "--c1", "-3", "-o", "o"], "--c1"),
    ],
)
def test_a_checked_value_is_named_as_the_option_the_user_typed(argv, option, guarded, capsys):
    status, _, err = _main(argv, capsys)
    assert status == 2 and err.count("\n") == 1
    assert option in err


def test_the_console_script_refuses_a_bad_value_in_one_line_without_a_traceback(tmp_path):
    script = pathlib.Path(sys.executable).with_name("deltaservo")
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "deltaservo.sim"]
    result = subprocess.run(
        [*command, "identify", "--simulate", "--joint", "4"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert result.returncode == 2
    assert result.stderr == "deltaservo identify: error: --joint must be an integer in 1..3, not 4\n"
    assert result.stdout == ""


def test_every_command_module_is_registered_with_its_help():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == set(cli.COMMANDS)
    for name, module_name in cli.COMMANDS.items():
        module = importlib.import_module(f"deltaservo.sim.commands.{module_name}")
        assert sub.choices[name].description == module.HELP


def test_console_help_lists_every_command_and_exits_zero(capsys):
    status, out, _ = _main(["--help"], capsys)
    assert status == 0
    assert out.startswith("usage: deltaservo")
    for name in cli.COMMANDS:
        assert re.search(rf"^    {re.escape(name)}(\s|$)", out, re.MULTILINE), name


@pytest.mark.parametrize("failure", ["missing", "broken"])
def test_a_command_module_that_fails_to_import_is_an_error_not_a_missing_command(
    failure, monkeypatch, capsys
):
    module = "deltaservo.sim.commands.cosim"
    if failure == "missing":  # import finds None in sys.modules: ModuleNotFoundError
        monkeypatch.setitem(sys.modules, module, None)
    else:  # the module itself raises while importing
        real = cli._load

        def load(name):
            if name == "cosim":
                raise SyntaxError("invalid syntax (cosim.py, line 3)\n  a second line")
            return real(name)

        monkeypatch.setattr(cli, "_load", load)
    monkeypatch.delenv("DELTASERVO_TRACEBACK", raising=False)
    with pytest.raises(cli.CommandLoadError, match="'cosim' command cannot be loaded"):
        cli.build_parser()
    status, out, err = _main(["demo", "--help"], capsys)  # any command: the CLI is broken as a whole
    assert status == 1 and out == ""
    assert err.startswith("deltaservo: error: the 'cosim' command cannot be loaded: ")
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_failing_command_import_shows_its_traceback_on_request(monkeypatch):
    monkeypatch.setitem(sys.modules, "deltaservo.sim.commands.cosim", None)
    monkeypatch.setenv("DELTASERVO_TRACEBACK", "1")
    with pytest.raises(cli.CommandLoadError) as info:
        cli.main(["demo", "--help"])
    assert isinstance(info.value.__cause__, ModuleNotFoundError)


# --- the velocity estimator (--velocity): passed to every stage, recorded in every output --------


def test_experiment_records_the_default_estimator_when_velocity_is_not_given(guarded, capsys):
    import csv
    import json

    from deltaservo.sim.controllers import DEFAULT_ESTIMATOR

    status, _, err = _main(["experiment", "step", "--controller", "pid-paper", "--no-plots"], capsys)
    assert status == 0, err
    rows = list(csv.reader((guarded / "out" / "step" / "pid-paper_float.csv").read_text().splitlines()))
    assert rows[0][-1] == "velocity" and {r[-1] for r in rows[1:]} == {DEFAULT_ESTIMATOR}
    summary = json.loads((guarded / "out" / "step" / "summary_float.json").read_text())
    assert [r["velocity"] for r in summary["runs"]] == [DEFAULT_ESTIMATOR]


def test_demo_passes_velocity_to_its_coefficients_experiments_and_cosimulation(guarded, capsys, monkeypatch):
    from deltaservo.hdl import generate
    from deltaservo.sim import runner
    from deltaservo.sim.cosim import demo as cosim_demo

    seen = []
    monkeypatch.setattr(generate, "render", dict)
    monkeypatch.setattr(runner, "check_experiment", lambda *a, estimator: seen.append(("check", estimator)))

    def run_experiment(name, controllers, params, *, backend, out_dir, estimator):
        seen.append((f"{name}/{backend}", estimator))
        return [], []

    def cosim(params, out_dir, config=None, *, estimator):
        seen.append(("cosim", estimator))
        return True

    monkeypatch.setattr(runner, "run_experiment", run_experiment)
    monkeypatch.setattr(cosim_demo, "run", cosim)
    status, _, err = _main(["demo", "--velocity", "mtdiff"], capsys)
    assert status == 0, err
    stages = {s for s, _ in seen}
    assert {"check", "cosim", "step/model", "trajectory/float", "trajectory/pil"} <= stages
    assert {e for _, e in seen} == {"mtdiff"}
    header = (guarded / "out" / "firmware" / "deltaservo_coeffs.h").read_text()
    assert '#define DS_EST_NAME "mtdiff"' in header
