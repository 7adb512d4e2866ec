"""Run an experiment with several controllers on one backend and write its outputs to a folder."""

from __future__ import annotations

import pathlib
import sys

from deltaservo.sim import report
from deltaservo.sim.experiments import EXPERIMENTS, Run
from deltaservo.sim.params import RobotParams

__all__ = ["BACKENDS", "DEFAULT_CONTROLLERS", "run_experiment", "validate_controllers"]

DEFAULT_CONTROLLERS = ("mdds", "pid-paper", "pid-tuned")
BACKENDS = ("float", "model")


def validate_controllers(names: list[str]) -> list[str]:
    from deltaservo.sim.controllers import CONTROLLERS

    for n in names:
        if n not in CONTROLLERS:
            raise ValueError(f"unknown controller {n!r}; choose from {', '.join(CONTROLLERS)}")
    return names


def _check_velocity(velocity: str | None, backend: str) -> None:
    """A one-line ValueError naming ``--velocity`` unless the backend can run that estimator."""
    from deltaservo.dsp.measure import ESTIMATORS

    if velocity is None:
        return
    if velocity not in ESTIMATORS:
        raise ValueError(f"--velocity must be one of {', '.join(ESTIMATORS)}, not {velocity!r}")
    if velocity == "mt" and backend == "float":
        raise ValueError("--velocity mt needs the model backend: the float backend does not yet "
                         "supply the encoder's edge times (issue 12 item 1)")


def _runner(backend: str):
    if backend == "float":
        from deltaservo.sim.loop import run_float

        return run_float
    if backend == "model":
        from deltaservo.sim.model_loop import run_model

        return run_model
    raise ValueError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")


def run_experiment(
    name: str,
    controllers: list[str],
    params: RobotParams,
    backend: str = "float",
    out_dir: pathlib.Path | None = None,
    plots: bool = True,
    progress: bool = True,
    velocity: str | None = None,
) -> tuple[list[Run], list[dict]]:
    """Run experiment ``name`` once per controller; write CSV, JSON and PNGs under ``out_dir/name``.

    ``velocity``: the laws' estimator (a name of ``dsp.measure.ESTIMATORS``), recorded as
    "velocity" in each summary run entry and as a CSV column; None: backdiff, not recorded (the
    outputs stay those from before the option). Everything is validated before anything runs or
    is written.
    """
    from contextlib import nullcontext

    from deltaservo.sim.controllers import velocity_estimator

    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose from {', '.join(EXPERIMENTS)}")
    validate_controllers(controllers)
    _check_velocity(velocity, backend)
    run = _runner(backend)
    exp = EXPERIMENTS[name]
    runs, summaries = [], []
    from tqdm import tqdm

    for ctrl in controllers:
        n = int(round(exp.duration_s * params.timing.control_rate_hz))
        # a bar only on a terminal: in a log it is a wall of carriage returns
        with tqdm(total=n, desc=f"{name}/{ctrl}/{backend}", unit="sample",
                  disable=not (progress and sys.stderr.isatty()), leave=False) as bar, \
                velocity_estimator(velocity) if velocity else nullcontext():
            r = run(exp, ctrl, params, progress=bar.update)
        runs.append(r)
        summaries.append(report.summarize(r, params))
        if velocity:
            summaries[-1]["velocity"] = velocity
    if out_dir is not None:
        folder = pathlib.Path(out_dir) / name
        for r in runs:
            report.write_csv(r, folder / f"{r.controller}_{backend}.csv", velocity=velocity)
        report.write_json({"experiment": name, "backend": backend, "runs": summaries},
                          folder / f"summary_{backend}.json")
        if plots:
            from deltaservo.sim.plots import plot_runs

            plot_runs(runs, folder / backend)
    return runs, summaries
