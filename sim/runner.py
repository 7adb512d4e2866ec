"""Run an experiment with several controllers on one backend and write its outputs to a folder.

The outputs of one experiment on one backend (``<name>/<controller>_<backend>.csv``,
``<name>/summary_<backend>.json``, the plots in ``<name>/<backend>/``) are one result set: a run
replaces it as a whole, through a staging folder, only once every run and plot is done
(:class:`deltaservo.common.StagedOutput`); the other backend's results beside it are kept.
"""

from __future__ import annotations

import contextlib
import pathlib
import sys
import time

from deltaservo.common import StagedOutput, check_output_folder
from deltaservo.sim import report
from deltaservo.sim.controllers import DEFAULT_ESTIMATOR
from deltaservo.sim.experiments import EXPERIMENTS, Run
from deltaservo.sim.params import RobotParams

__all__ = [
    "BACKENDS",
    "DEFAULT_CONTROLLERS",
    "run_experiment",
    "validate_controllers",
    "parse_controllers",
    "check_backend",
    "check_experiment",
    "check_velocity",
    "add_velocity_argument",
    "result_set",
    "estimate_wall_s",
]

DEFAULT_CONTROLLERS = ("mdds", "pid-paper", "pid-tuned")
BACKENDS = ("float", "model", "sil", "pil")
#: wall seconds per plant step, per backend, for the up-front estimate (measured on the project's
#: 2-core machine, shared: float about 40 µs, model about 100 µs, at 10 and 100 kHz plant rates;
#: sil as model, pil with instruction counting off about 2x model: firmware-c's guesses)
_STEP_COST_S = {"float": 40e-6, "model": 100e-6, "sil": 100e-6, "pil": 200e-6}
#: a run estimated to take longer than this says so before it starts, and reports each run done
LONG_RUN_S = 20.0


def validate_controllers(names: list[str], option: str = "--controller") -> list[str]:
    """``names`` if it is a non-empty list of known, distinct controller names; otherwise a
    one-line ValueError naming ``option``."""
    from deltaservo.sim.controllers import CONTROLLERS

    if not names:
        raise ValueError(f"{option} names no controller; choose from {', '.join(CONTROLLERS)}")
    seen = set()
    for n in names:
        if not isinstance(n, str) or not n.strip():
            raise ValueError(f"{option} has an empty controller name; choose from {', '.join(CONTROLLERS)}")
        if n not in CONTROLLERS:
            raise ValueError(f"unknown controller {n!r}; choose from {', '.join(CONTROLLERS)}")
        if n in seen:
            raise ValueError(f"{option} names {n!r} twice")
        seen.add(n)
    return names


def parse_controllers(text: str, option: str = "--controller") -> list[str]:
    """The comma-separated names of ``text`` (spaces around names ignored), validated by
    :func:`validate_controllers`: an empty or blank name (``""``, ``"mdds,,pid-paper"``) is an
    error, not skipped."""
    return validate_controllers([n.strip() for n in text.split(",")], option)


def check_backend(backend: str, params: RobotParams) -> None:
    """What a backend needs of the parameters beyond their own ranges, checked before any run:
    the model backend's time base counts the plant and control periods in whole cycles of the
    FPGA clock."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    if backend == "sil":
        from deltaservo.sim.sil import check_tools

        check_tools()
    if backend == "pil":
        from deltaservo.sim.pil import check_tools

        check_tools()
    if backend in ("model", "sil", "pil"):  # sil and pil run the model backend's loop
        from deltaservo.dsp.target import C28X_150MHZ
        from deltaservo.firmware_model.timebase import TimeBase, TimeBaseError
        from deltaservo.hdl.regmap import DEFAULT_CLK_HZ

        try:
            TimeBase(
                clk_hz=DEFAULT_CLK_HZ,
                plant_rate_hz=params.timing.plant_rate_hz,
                control_rate_hz=params.timing.control_rate_hz,
                dsp_clock_hz=C28X_150MHZ.clock_hz,
            )
        except TimeBaseError as exc:
            raise ValueError(f"timing: {exc} (the model backend's FPGA clock)") from None


def check_experiment(
    name: str,
    controllers: list[str],
    params: RobotParams,
    backend: str,
    *,
    estimator: str = DEFAULT_ESTIMATOR,
) -> None:
    """Everything a run of ``name`` needs, checked before the first run starts (one-line
    ValueError): known experiment, controllers and backend, an estimator the backend runs
    (:func:`check_velocity`), a reachable reference, a stable plant, and every controller's
    design (on the model backend also its fixed-point coefficients)."""
    from deltaservo.sim import controllers as ctl
    from deltaservo.sim.experiments import reference_track
    from deltaservo.sim.plant import DeltaPlant

    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose from {', '.join(EXPERIMENTS)}")
    validate_controllers(controllers)
    check_backend(backend, params)
    check_velocity(estimator, backend)
    exp = EXPERIMENTS[name]
    ref = reference_track(exp, params)
    counts = list(DeltaPlant(params, theta0_rad=ref.theta0_rad).encoder_counts())
    for c in controllers:
        ctl.build(c, exp, params, ref.theta0_rad, estimator=estimator)
        if backend in ("model", "sil", "pil"):
            from deltaservo.sim.model_loop import build_axis_controllers

            build_axis_controllers(c, exp, params, counts, estimator=estimator)


def result_set(backend: str) -> list[str]:
    """Names (patterns) in ``<out>/<experiment>/`` that belong to one backend's results."""
    return [f"*_{backend}.csv", f"summary_{backend}.json", backend]


def estimate_wall_s(name: str, n_controllers: int, params: RobotParams, backend: str) -> float:
    """Rough wall time of :func:`run_experiment` (plant steps times a measured cost per step)."""
    steps = EXPERIMENTS[name].duration_s * params.timing.plant_rate_hz
    return n_controllers * steps * _STEP_COST_S.get(backend, _STEP_COST_S["model"])


def add_velocity_argument(parser, recorded: str = 'in the CSV and the summary JSON as "velocity"') -> None:
    """The ``--velocity`` option of ``experiment``, ``cosim`` and ``demo``: the estimator of every
    law (``dest="velocity"``, default :data:`~deltaservo.sim.controllers.DEFAULT_ESTIMATOR`);
    ``recorded`` says where the command writes it."""
    from deltaservo.dsp.measure import ESTIMATORS

    parser.add_argument(
        "--velocity",
        choices=list(ESTIMATORS),
        default=DEFAULT_ESTIMATOR,
        help="velocity estimator of every law: backdiff (backward difference of the counts), mt "
        "(M/T method on the FPGA's edge timing) or mtdiff (mt's interpolated position, "
        f"differenced); default: %(default)s; recorded {recorded} (docs/control.md)",
    )


def check_velocity(velocity: str, backend: str) -> None:
    """A one-line ValueError naming ``--velocity`` unless ``velocity`` is an estimator (a name of
    ``dsp.measure.ESTIMATORS``) the backend can run ("cosim" runs every one the model does)."""
    from deltaservo.dsp.measure import ESTIMATORS

    if not isinstance(velocity, str) or velocity not in ESTIMATORS:
        raise ValueError(f"--velocity must be one of {', '.join(ESTIMATORS)}, not {velocity!r}")
    if velocity in ("mt", "mtdiff") and backend == "float":
        raise ValueError(
            f"--velocity {velocity} needs the model backend: the float backend does not yet "
            "supply the encoder's edge times (issue 12 item 1)"
        )
    if velocity in ("mt", "mtdiff") and backend in ("sil", "pil"):
        raise ValueError(
            f"--velocity {velocity} cannot run on the {backend} backend: the C generator "
            "translates only the backdiff estimator (docs/firmware-c.md)"
        )


def _runner(backend: str):
    if backend == "float":
        from deltaservo.sim.loop import run_float

        return run_float
    if backend == "model":
        from deltaservo.sim.model_loop import run_model

        return run_model
    if backend == "sil":
        from deltaservo.sim.sil import run_sil

        return run_sil
    if backend == "pil":
        from deltaservo.sim.pil import run_pil

        return run_pil
    raise ValueError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")


def run_experiment(
    name: str,
    controllers: list[str],
    params: RobotParams,
    backend: str = "float",
    out_dir: pathlib.Path | None = None,
    plots: bool = True,
    progress: bool = True,
    *,
    estimator: str = DEFAULT_ESTIMATOR,
) -> tuple[list[Run], list[dict]]:
    """Run experiment ``name`` once per controller; write CSV, JSON and PNGs under ``out_dir/name``.

    Everything is validated before anything runs; nothing is written until every run and plot is
    done, and then this backend's result set in ``out_dir/name`` is replaced as a whole
    (:func:`result_set`). A failure or Ctrl-C leaves ``out_dir`` as it was.

    ``estimator``: every law's velocity estimator (a name of ``dsp.measure.ESTIMATORS``, passed
    to the backend's runner), recorded as "velocity" in each summary run entry and as the CSV's
    last column.
    """
    check_experiment(name, controllers, params, backend, estimator=estimator)
    run = _runner(backend)
    exp = EXPERIMENTS[name]
    folder = pathlib.Path(out_dir) / name if out_dir is not None else None
    if folder is not None:
        check_output_folder(folder)
    estimate = estimate_wall_s(name, len(controllers), params, backend)
    long_run = estimate > LONG_RUN_S
    if long_run:
        print(
            f"{name} on the {backend} backend: {len(controllers)} runs of {exp.duration_s:g} s at a "
            f"{params.timing.plant_rate_hz} Hz plant rate, estimated {estimate:.0f} s",
            file=sys.stderr,
        )
    from tqdm import tqdm

    staged = StagedOutput(folder, result_set(backend)) if folder is not None else contextlib.nullcontext()
    with staged as stage:  # entered first, so that a failure in a run also says where the old results are
        runs, summaries = [], []
        t0 = time.perf_counter()
        for i, ctrl in enumerate(controllers, start=1):
            n = int(round(exp.duration_s * params.timing.control_rate_hz))
            # a bar only on a terminal: in a log it is a wall of carriage returns
            with tqdm(
                total=n,
                desc=f"{name}/{ctrl}/{backend}",
                unit="sample",
                disable=not (progress and sys.stderr.isatty()),
                leave=False,
            ) as bar:
                r = run(exp, ctrl, params, progress=bar.update, estimator=estimator)
            if long_run:
                print(
                    f"  {name}/{ctrl}/{backend} done ({i} of {len(controllers)}, "
                    f"{time.perf_counter() - t0:.0f} s)",
                    file=sys.stderr,
                )
            runs.append(r)
            summaries.append(report.summarize(r, params) | {"velocity": estimator})
        if stage is not None:
            for r in runs:
                report.write_csv(r, stage / f"{r.controller}_{backend}.csv", velocity=estimator)
            report.write_json(
                {"experiment": name, "backend": backend, "runs": summaries}, stage / f"summary_{backend}.json"
            )
            if plots:
                from deltaservo.sim.plots import plot_runs

                plot_runs(runs, stage / backend)
    return runs, summaries
