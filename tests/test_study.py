"""``deltaservo study``: the spec's checks, the rows, resuming, failed variants (tiny studies)."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import pytest

from deltaservo.sim.cli import main
from deltaservo.sim.study import engine, run_study, tasks_of
from deltaservo.sim.study.spec import SpecError, load_spec

TINY = """
[study]
experiment = "step"
controllers = ["mdds", "adrc"]
duration_s = 0.15
[vary]
"masses.payload_kg" = [0.0, 0.25]
"drive.torque_constant_nm_a" = {min = 0.04, max = 0.06, n = 2}
"""


def _spec(tmp_path: Path, text: str = TINY) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return p


def _rows(folder: Path) -> list[dict[str, str]]:
    with open(folder / "results.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _without_wall(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_a_tiny_grid_gives_one_row_per_variant_controller_and_joint(tmp_path):
    out = tmp_path / "out"
    run_study(_spec(tmp_path), out, progress=False, plots=False)
    rows = _rows(out)
    assert len(rows) == 4 * 2 * 3
    assert {(r["masses.payload_kg"], r["drive.torque_constant_nm_a"]) for r in rows} == {
        ("0.0", "0.04"),
        ("0.0", "0.06"),
        ("0.25", "0.04"),
        ("0.25", "0.06"),
    }
    assert all(r["status"] == "ok" and float(r["rms_error_mrad"]) > 0 for r in rows)
    assert (out / "report.md").read_text().startswith("# Study: step")


def test_a_variant_runs_the_controller_designed_on_the_nominal_robot(tmp_path):
    # the same payload as a variant and as the nominal robot: designed on the nominal (0 kg),
    # MDDS's b̄ is that of the lighter arm; designed on the heavy one it differs
    heavy = tmp_path / "heavy.toml"
    heavy.write_text("[masses]\npayload_kg = 0.5\n")
    base = TINY.split("[vary]")[0]
    a = run_study(
        _spec(tmp_path, base + '[vary]\n"masses.payload_kg" = [0.5]\n'),
        tmp_path / "a",
        progress=False,
        plots=False,
    )
    b = run_study(
        _spec(tmp_path, base + 'params = "heavy.toml"\n'), tmp_path / "b", progress=False, plots=False
    )
    assert [r["rms_error_mrad"] for r in a] != [r["rms_error_mrad"] for r in b]


def test_a_second_run_runs_only_what_is_missing_and_gives_the_same_rows(tmp_path, capsys):
    spec, out = _spec(tmp_path), tmp_path / "out"
    run_study(spec, out, plots=False)
    first = _rows(out)
    files = sorted((out / engine.RUNS).iterdir())
    assert len(files) == 8
    files[3].unlink()
    capsys.readouterr()
    run_study(spec, out, plots=False)
    assert "8 runs (4 variants), 1 to do, 7 finished earlier" in capsys.readouterr().err
    assert _without_wall(_rows(out)) == _without_wall(first)


def test_an_interrupted_study_keeps_every_finished_run(tmp_path):
    spec = load_spec(_spec(tmp_path))
    out = tmp_path / "out"
    tasks = tasks_of(spec)
    seen = []

    def stop_after_two(task, rows):
        seen.append(task)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        engine.execute(out, tasks, progress=False, on_done=stop_after_two)
    assert len(engine.pending(out, tasks)) == len(tasks) - 2
    assert not (out / "results.csv").exists()


def test_a_variant_the_robot_refuses_is_a_failed_row_with_its_reason(tmp_path):
    # each value alone is a valid robot; together the drives cannot hold the arm up
    text = (
        TINY.split("[vary]")[0]
        + '[vary]\n"masses.payload_kg" = [5.0]\n"drive.torque_constant_nm_a" = [0.005]\n'
    )
    rows = run_study(_spec(tmp_path, text), tmp_path / "out", progress=False, plots=False)
    assert {r["status"] for r in rows} == {"failed"}
    assert rows[0]["reason"].startswith("ParamsError: masses and drive: holding the robot")
    assert "\n" not in rows[0]["reason"]


def test_random_draws_are_seeded_and_inside_their_ranges(tmp_path):
    text = TINY.replace("duration_s = 0.15", "duration_s = 0.15\nsamples = 5\nseed = 7").replace(
        '"masses.payload_kg" = [0.0, 0.25]', '"encoder.lines_per_rev" = {min = 200, max = 2000}'
    )
    a = load_spec(_spec(tmp_path, text)).variants()
    b = load_spec(_spec(tmp_path, text)).variants()
    assert a == b and len(a) == 5
    for v in a:
        d = dict(v.values)
        assert isinstance(d["encoder.lines_per_rev"], int) and 200 <= d["encoder.lines_per_rev"] <= 2000
        assert 0.04 <= d["drive.torque_constant_nm_a"] <= 0.06


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("[study]", "[study]\ncolour = 1"), "unknown key study.colour"),
        (("[vary]", "[plot]\n[vary]"), "unknown table [plot]"),
        (('"masses.payload_kg"', '"masses.payload_g"'), "vary: no robot parameter 'masses.payload_g'"),
        (("[0.0, 0.25]", "[]"), "vary.masses.payload_kg is an empty list"),
        (("min = 0.04, max = 0.06", "min = 0.06, max = 0.04"), "min = 0.06 is above max = 0.04"),
        (("[0.0, 0.25]", "[0.0, -1.0]"), "vary.masses.payload_kg = -1.0: masses.payload_kg must be"),
        (('"mdds", "adrc"', '"mdds", "lqr"'), "study.controllers: unknown name 'lqr'"),
    ],
)
def test_bad_spec_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, change, message):
    spec = _spec(tmp_path, TINY.replace(*change, 1))
    out = tmp_path / "out"
    assert main(["study", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_mt_on_the_float_backend_is_refused_before_any_variant_runs(tmp_path, capsys):
    spec = _spec(tmp_path, TINY.replace("duration_s", 'velocity = ["backdiff", "mt"]\nduration_s'))
    with pytest.raises(SpecError, match=r"study\.velocity mt needs the model backend"):
        run_study(spec, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_is_one_line_and_nothing_written(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "out"
    rc = main(["study", str(_spec(tmp_path)), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot reach the scheduler" in err and err.count("\n") == 1
    assert not out.exists()


def test_local_processes_give_the_rows_of_the_in_process_run(tmp_path):
    spec = _spec(tmp_path)
    one = run_study(spec, tmp_path / "one", progress=False, plots=False)
    two = run_study(spec, tmp_path / "two", workers=2, progress=False, plots=False)
    assert _without_wall(_rows(tmp_path / "one")) == _without_wall(_rows(tmp_path / "two"))
    assert len(one) == len(two)
    saved = json.loads(next((tmp_path / "two" / engine.RUNS).iterdir()).read_text())
    assert set(saved) == {"key", "rows"}
    assert os.environ.get("DASK_SCHEDULER_ADDRESS") is None


def test_a_batched_study_gives_the_rows_of_single_runs(tmp_path):
    # PID and ADRC are smooth laws: the batch backend gives their counts exactly (tests/test_batch.py)
    text = (
        TINY.replace('experiment = "step"', 'experiment = "trajectory"')
        .replace('["mdds", "adrc"]', '["pid-tuned", "adrc"]')
        .replace("duration_s = 0.15", "duration_s = 0.05")
    )
    spec = _spec(tmp_path, text)
    run_study(spec, tmp_path / "one", progress=False, plots=False)
    run_study(spec, tmp_path / "batch", batch=4, progress=False, plots=False)
    assert _without_wall(_rows(tmp_path / "batch")) == _without_wall(_rows(tmp_path / "one"))
    assert len(engine.units(tasks_of(load_spec(spec)), 4)) == 2


def test_a_model_backend_study_runs_the_fixed_point_laws_of_the_nominal_design(tmp_path):
    # the bit-true loop of a variant with its axes' laws quantised from the nominal design;
    # against the float study of the same variant the tracking figures agree within 2 %
    # (SQ1.15 command, one plant step of latency in the model backend)
    text = (
        '[study]\nexperiment = "trajectory"\ncontrollers = ["adrc"]\nduration_s = 0.1\n'
        'backend = "model"\n[vary]\n"masses.payload_kg" = [0.5]\n'
    )
    model = run_study(_spec(tmp_path, text), tmp_path / "m", progress=False, plots=False)
    flt = run_study(
        _spec(tmp_path, text.replace('"model"', '"float"')), tmp_path / "f", progress=False, plots=False
    )
    for m, f in zip(model, flt):
        assert m["status"] == "ok", m["reason"]
        assert m["max_error_mrad"] == pytest.approx(f["max_error_mrad"], rel=0.02)
