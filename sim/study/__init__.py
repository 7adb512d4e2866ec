"""``deltaservo study``: controllers designed once on the nominal robot, run over robot variants.

:mod:`.spec` reads and checks the spec, :mod:`.tasks` runs one variant × controller × estimator
(a pure function), :mod:`.engine` runs the tasks where asked and keeps every finished one,
:mod:`.output` assembles results.csv and report.md. :func:`run_study` is the whole command.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

from deltaservo.common import StagedOutput, check_output_folder
from deltaservo.sim.study.engine import RUNS, connect, execute, load_rows, pending
from deltaservo.sim.study.spec import SpecError, StudySpec, load_spec
from deltaservo.sim.study.tasks import Task, task_key
from deltaservo.sim.study.tune import TUNABLE, Tuned, tune_controller

__all__ = ["run_study", "tasks_of", "tune_spec", "check_spec", "SpecError", "RESULT_SET"]

#: what the final assembly replaces in the output folder (``runs/`` is kept: it is the progress)
RESULT_SET = ["results.csv", "report.md", "plots", "spec.toml", "tuning.csv"]


def tasks_of(spec: StudySpec, tuned: dict[str, Tuned] | None = None) -> list[Task]:
    """Every task of the spec, variant by variant (controllers, then estimators, inside);
    ``tuned``: controller -> its tuning (:mod:`.tune`), whose factors the tasks carry."""
    tuned = tuned or {}
    return [
        Task(
            spec.experiment,
            spec.duration_s,
            spec.backend,
            c,
            v,
            spec.nominal,
            var.index,
            var.values,
            tuned[c].factors if c in tuned else (),
        )
        for var in spec.variants()
        for c in spec.controllers
        for v in spec.velocity
    ]


def tune_spec(spec: StudySpec, out_dir: Path, progress: bool = True) -> dict[str, Tuned]:
    """Each controller's tuning on the nominal robot (``[tune]``, :mod:`.tune`), kept in
    ``<out>/runs/tune-<key>.json`` so that a resumed study does not tune again."""
    import dataclasses
    import hashlib
    import json

    from deltaservo.common import write_text_atomic
    from deltaservo.sim.study.tasks import _experiment

    assert spec.tune is not None
    out: dict[str, Tuned] = {}
    for c in spec.controllers:
        probe = Task(spec.experiment, spec.duration_s, "float", c, spec.velocity[0], spec.nominal, 0, ())
        what = [task_key(probe), spec.tune.tv_budget_v, spec.tune.passes]
        key = hashlib.sha256(json.dumps(what).encode()).hexdigest()[:16]
        path = out_dir / RUNS / f"tune-{key}.json"
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            out[c] = Tuned(
                str(d["controller"]),
                tuple((str(n), float(k)) for n, k in d["factors"]),
                float(d["rms_error_mrad"]),
                float(d["tv_u_v"]),
                tuple((str(n), float(v)) for n, v in d["gains"]),
                bool(d["within_budget"]),
                int(d["runs"]),
            )
            continue
        except (OSError, ValueError, TypeError, KeyError):
            pass
        if progress:
            print(f"study: tuning {c} on the nominal robot", file=sys.stderr)
        t = tune_controller(
            _experiment(probe), c, spec.nominal, spec.velocity[0], spec.tune.tv_budget_v, spec.tune.passes
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps(dataclasses.asdict(t), indent=1) + "\n")
        out[c] = t
    return out


def write_tuning(path: Path, tuned: dict[str, Tuned], budget_v: float) -> None:
    """tuning.csv: one row per controller and gain (factor, value on the nominal robot's joint
    1) with the nominal run's worst-joint RMS error and summed TV(u)."""
    import csv
    import io

    from deltaservo.common import write_text_atomic

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "controller",
            "gain",
            "factor",
            "value",
            "rms_error_mrad",
            "tv_u_v",
            "tv_budget_v",
            "within_budget",
            "runs",
        ]
    )
    for c, t in tuned.items():
        for (name, k), (_, v) in zip(t.factors, t.gains):
            w.writerow(
                [
                    c,
                    name,
                    repr(k),
                    repr(v),
                    repr(t.rms_error_mrad),
                    repr(t.tv_u_v),
                    repr(budget_v),
                    t.within_budget,
                    t.runs,
                ]
            )
    write_text_atomic(path, buf.getvalue())


def tuning_section(tuned: dict[str, Tuned], budget_v: float) -> str:
    """report.md's section on the tuned gains."""
    lines = [
        "",
        "## Tuned gains",
        "",
        (
            f"Coordinate search on the nominal robot (docs/study.md), TV(u) budget {budget_v:g} V "
            "summed over the joints; every variant ran with these factors on its design's gains."
        ),
        "",
        "| controller | gains (factor → value) | nominal RMS mrad | nominal TV(u) V | within budget | runs |",
        "|---|---|---:|---:|---|---:|",
    ]
    for c, t in tuned.items():
        g = ", ".join(f"{n} ×{k:.3g} → {v:.4g}" for (n, k), (_, v) in zip(t.factors, t.gains))
        lines.append(
            f"| {c} | {g} | {t.rms_error_mrad:.4g} | {t.tv_u_v:.4g} | "
            f"{'yes' if t.within_budget else 'no'} | {t.runs} |"
        )
    return "\n".join(lines) + "\n"


def check_spec(spec: StudySpec) -> None:
    """What a run needs beyond the spec's own keys, on the nominal robot, before any variant
    runs: every controller's design (and on the model backend its fixed-point coefficients)
    for every estimator (one-line ValueError naming ``study.velocity`` or the controller)."""
    from deltaservo.sim.runner import check_experiment

    if spec.tune is not None:
        for c in spec.controllers:
            if c not in TUNABLE:
                raise SpecError(f"[tune]: no tunable gains known for controller {c!r}")
    for v in spec.velocity:
        try:
            check_experiment(spec.experiment, list(spec.controllers), spec.nominal, spec.backend, estimator=v)
        except ValueError as exc:
            msg = str(exc).replace("--velocity", "study.velocity")
            raise SpecError(f"on the nominal robot: {msg}") from None


def run_study(
    spec_path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    batch: int = 1,
    plots: bool = True,
    progress: bool = True,
) -> list[dict]:
    """Run (or resume) the study of ``spec_path`` into ``out``; returns the rows. ``batch`` > 1
    steps float-backend variants of one controller together (:mod:`deltaservo.sim.batch`).
    Bad input is a one-line ValueError before anything is written."""
    spec = load_spec(spec_path)
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 256:
        raise ValueError(f"--workers must be an integer in 1..256, not {workers!r}")
    if isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 100_000:
        raise ValueError(f"--batch must be an integer in 1..100000, not {batch!r}")
    check_spec(spec)
    out_dir = Path(out)
    check_output_folder(out_dir)
    client = connect(scheduler) if scheduler else None
    try:
        tuned = tune_spec(spec, out_dir, progress) if spec.tune is not None else {}
        tasks = tasks_of(spec, tuned)
        todo = pending(out_dir, tasks)
        if progress:
            earlier = len(tasks) - len(todo)
            n_var = len(tasks) // (len(spec.controllers) * len(spec.velocity))
            print(
                f"study: {len(tasks)} runs ({n_var} variants), {len(todo)} to do"
                + (f", {earlier} finished earlier" if earlier else ""),
                file=sys.stderr,
            )
        if todo:
            execute(out_dir, todo, workers=workers, client=client, batch=batch, progress=progress)
    finally:
        if client is not None:
            client.close()
    rows = load_rows(out_dir, tasks)
    from deltaservo.sim.study.output import write_csv, write_report

    with StagedOutput(out_dir, RESULT_SET) as stage:
        write_csv(stage / "results.csv", spec, rows)
        write_report(stage, spec, rows, plots=plots)
        if spec.tune is not None:
            write_tuning(stage / "tuning.csv", tuned, spec.tune.tv_budget_v)
            with open(stage / "report.md", "a", encoding="utf-8") as f:
                f.write(tuning_section(tuned, spec.tune.tv_budget_v))
        shutil.copyfile(spec_path, stage / "spec.toml")
    return rows


assert RUNS not in RESULT_SET
