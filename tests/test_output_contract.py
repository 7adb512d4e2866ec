"""The output-folder contract (docs/development.md, "Output-folder contract"): a run replaces its
result set as a whole, keeps what is not its own, and an interrupted run leaves the previous
results byte-identical with no partial file anywhere."""

import json
import signal
import subprocess
import sys
import time

import pytest

from deltaservo.sim import cli


def _snapshot(root):
    if not root.exists():
        return None
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))
    }


def _is_png(data: bytes) -> bool:
    return data.startswith(b"\x89PNG\r\n\x1a\n") and data.endswith(b"IEND\xaeB`\x82")


def test_a_rerun_replaces_its_backends_results_as_a_whole_and_keeps_the_others(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "step").mkdir(parents=True)
    (out / "step" / "pid-tuned_model.csv").write_text("the model backend's results")
    (out / "step" / "summary_model.json").write_text("{}")
    assert (
        cli.main(["experiment", "step", "--controller", "mdds,pid-paper", "--no-plots", "--out", str(out)])
        == 0
    )
    assert (
        cli.main(["experiment", "step", "--controller", "mdds", "--out", str(out)]) == 0
    )  # fewer, with plots
    files = _snapshot(out / "step")
    assert sorted(files) == [
        "float",
        "float/step_effort.png",
        "float/step_error.png",
        "float/step_response.png",
        "mdds_float.csv",
        "pid-tuned_model.csv",
        "summary_float.json",
        "summary_model.json",
    ]
    summary = json.loads(files["summary_float.json"])
    assert [r["controller"] for r in summary["runs"]] == ["mdds"]  # the summary lists exactly the CSVs there
    assert files["pid-tuned_model.csv"] == b"the model backend's results"
    assert all(_is_png(files[f"float/step_{k}.png"]) for k in ("effort", "error", "response"))
    assert cli.main(["experiment", "step", "--controller", "pid-paper", "--no-plots", "--out", str(out)]) == 0
    assert sorted(_snapshot(out / "step")) == [
        "pid-paper_float.csv",
        "pid-tuned_model.csv",
        "summary_float.json",
        "summary_model.json",
    ]  # old plots gone too
    assert sorted(p.name for p in out.iterdir()) == ["step"]  # no staging folder left
    capsys.readouterr()


def _staging(out):
    """Staging folders of ``out/step``: beside it, or inside it when it exists."""
    return [p for p in [*out.glob(".step.staging-*"), *out.glob("step/.step.staging-*")] if p.is_dir()]


def _pngs(out):
    return [p for s in _staging(out) for p in (s / "float").glob("*.png")]


def _staged_csvs(out):
    return [p for s in _staging(out) for p in s.glob("*.csv")]


#: moments to interrupt at: (label, condition on the output folder). The staging folder exists
#: from the start of the simulation: empty while it simulates.
MOMENTS = [
    ("while simulating", lambda out: bool(_staging(out))),
    ("after the csv is staged", lambda out: bool(_staged_csvs(out))),
    ("after the first plot is staged", lambda out: len(_pngs(out)) >= 1),
    ("after the second plot is staged", lambda out: len(_pngs(out)) >= 2),
]


@pytest.fixture(scope="module")
def previous(tmp_path_factory):
    """A folder holding a complete earlier run (plots on), and its bytes."""
    out = tmp_path_factory.mktemp("prev") / "out"
    assert cli.main(["experiment", "step", "--controller", "pid-tuned", "--out", str(out)]) == 0
    return out, _snapshot(out)


def _interrupt(argv, out, when):
    proc = subprocess.Popen(
        [sys.executable, "-m", "deltaservo.sim", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    t0 = time.monotonic()
    try:
        while proc.poll() is None and time.monotonic() - t0 < 60:
            if when(out):
                proc.send_signal(signal.SIGINT)
                break
            time.sleep(0.002)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err


@pytest.mark.parametrize("label, when", MOMENTS, ids=[m[0] for m in MOMENTS])
def test_sigint_while_an_experiment_writes_leaves_the_previous_results_intact(previous, label, when):
    out, before = previous
    code, err = _interrupt(["experiment", "step", "--controller", "mdds", "--out", str(out)], out, when)
    assert code == 130 and "interrupted" in err and "Traceback" not in err, err
    assert _snapshot(out) == before  # byte-identical: no new, no partial, no missing file
    assert not any(p.name.startswith(".") for p in out.rglob("*"))  # no staging or temporary file left
    assert f"previous results unchanged in {out / 'step'}" in err


def test_sigint_during_a_first_run_leaves_no_folder(tmp_path):
    out = tmp_path / "new" / "out"
    code, err = _interrupt(
        ["experiment", "step", "--controller", "mdds", "--out", str(out)], out, lambda o: len(_pngs(o)) >= 1
    )
    assert code == 130 and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []  # not even the parent folders it created


@pytest.mark.cosim
@pytest.mark.slow
def test_cosim_results_hold_no_simulator_files_unless_keep_logs(tmp_path, capsys):
    out = tmp_path / "cosim"
    argv = ["cosim", "step", "--sim", "icarus", "--duration", "0.002", "--no-progress", "--out", str(out)]
    assert cli.main(argv + ["--keep-logs"]) == 0
    kept = _snapshot(out / "step")
    assert "mdds_cosim.csv" in kept and "logs/sim.log" in kept and "logs/results.xml" in kept
    assert cli.main(argv) == 0
    assert sorted(_snapshot(out / "step")) == ["mdds_cosim.csv"]  # the logs of the first run went with it
    assert sorted(p.name for p in out.iterdir()) == ["step"]
    capsys.readouterr()
