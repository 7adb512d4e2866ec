"""Study gain tuning (sim/study/tune.py, a spec's [tune]): the rule, its record, its checks.

Tiny runs: 60 ms of Experiment 2, one search pass."""

from __future__ import annotations

import csv
import dataclasses

import pytest

from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.params import RobotParams
from deltaservo.sim.study import run_study
from deltaservo.sim.study.spec import SpecError, load_spec
from deltaservo.sim.study.tune import _evaluate, tune_controller

EXP = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=0.06)

SPEC = """
[study]
experiment = "trajectory"
controllers = ["pid-tuned"]
duration_s = 0.06
[vary]
"masses.payload_kg" = [0.0, 0.3]
[tune]
tv_budget_v = {budget}
passes = 1
"""


def test_with_a_loose_budget_the_tuned_gains_track_no_worse_than_the_design():
    design_rms, _ = _evaluate(EXP, "pid-tuned", RobotParams(), "backdiff", ())
    t = tune_controller(EXP, "pid-tuned", RobotParams(), "backdiff", 1000.0, 1)
    assert t.within_budget and t.rms_error_mrad < design_rms
    # the recorded figures are those of a run with the recorded factors (independent re-run)
    assert _evaluate(EXP, "pid-tuned", RobotParams(), "backdiff", t.factors) == (t.rms_error_mrad, t.tv_u_v)


def test_a_budget_below_the_designs_tv_is_met_by_softer_gains():
    _, design_tv = _evaluate(EXP, "adrc", RobotParams(), "backdiff", ())
    t = tune_controller(EXP, "adrc", RobotParams(), "backdiff", 0.7 * design_tv, 1)
    assert t.within_budget and t.tv_u_v <= 0.7 * design_tv
    assert dict(t.factors)["wc_rad_s"] < 1.0


def test_a_tuned_study_records_the_gains_and_runs_the_nominal_variant_with_them(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC.format(budget=1000.0))
    out = tmp_path / "out"
    rows = run_study(spec, out, progress=False, plots=False)
    with open(out / "tuning.csv", newline="") as fh:
        tuning = list(csv.DictReader(fh))
    assert [r["gain"] for r in tuning] == ["kp_v_rad", "ki_v_rad_s", "kd_v_s_rad"]
    assert "## Tuned gains" in (out / "report.md").read_text()
    # variant 0 is the nominal robot: its worst joint is the tuning's nominal run
    worst = max(r["rms_error_mrad"] for r in rows if r["variant"] == 0)
    assert worst == pytest.approx(float(tuning[0]["rms_error_mrad"]), rel=1e-12)
    # resuming finds the tuning and every run: nothing is run again
    assert len(list((out / "runs").glob("tune-*.json"))) == 1
    again = run_study(spec, out, progress=False, plots=False)
    assert [r["wall_s"] for r in again] == [r["wall_s"] for r in rows]
    # the batch backend applies the same factors (PID: identical counts, so identical rows)
    batched = run_study(spec, tmp_path / "batched", batch=2, progress=False, plots=False)
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert [{k: v for k, v in r.items() if k != "wall_s"} for r in batched] == strip


@pytest.mark.parametrize(
    ("tune", "message"),
    [
        ("tv_budget_v = 0.0", "tune.tv_budget_v must be a number in (0, 10000]"),
        ("tv_budget_v = 20000", "tune.tv_budget_v must be a number in (0, 10000]"),
        ("passes = 2", "tune.tv_budget_v is missing"),
        ("tv_budget_v = 5\npasses = 9", "tune.passes must be an integer in 1..5"),
        ("tv_budget_v = 5\nbudget = 3", "unknown key tune.budget"),
    ],
)
def test_bad_tune_entries_are_one_line_errors_naming_the_key(tmp_path, tune, message):
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC.split("[tune]")[0] + "[tune]\n" + tune + "\n")
    with pytest.raises(SpecError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        load_spec(spec)
