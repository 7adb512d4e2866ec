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
from deltaservo.sim.study.tasks import Task

__all__ = ["run_study", "tasks_of", "check_spec", "SpecError", "RESULT_SET"]

#: what the final assembly replaces in the output folder (``runs/`` is kept: it is the progress)
RESULT_SET = ["results.csv", "report.md", "plots", "spec.toml"]


def tasks_of(spec: StudySpec) -> list[Task]:
    """Every task of the spec, variant by variant (controllers, then estimators, inside)."""
    return [
        Task(spec.experiment, spec.duration_s, spec.backend, c, v, spec.nominal, var.index, var.values)
        for var in spec.variants()
        for c in spec.controllers
        for v in spec.velocity
    ]


def check_spec(spec: StudySpec) -> None:
    """What a run needs beyond the spec's own keys, on the nominal robot, before any variant
    runs: every controller's design (and on the model backend its fixed-point coefficients)
    for every estimator (one-line ValueError naming ``study.velocity`` or the controller)."""
    from deltaservo.sim.runner import check_experiment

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
        tasks = tasks_of(spec)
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
        shutil.copyfile(spec_path, stage / "spec.toml")
    return rows


assert RUNS not in RESULT_SET
