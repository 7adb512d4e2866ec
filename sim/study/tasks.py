"""One unit of a study's work: one robot variant, one controller, one velocity estimator.

:func:`run_task` is a pure function of its :class:`Task` (a picklable record, sent as is to a
local process or a Dask worker), so where it runs cannot change its rows. The controllers are
designed on the DESIGN robot: the nominal robot's physical tables (geometry, masses, drive,
gravity) with the variant's ``encoder`` and ``timing`` (the servo is built for the sensor and the
sample rate it runs with; its model of the arm is the nominal one), and run on the variant.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from deltaservo.sim.params import RobotParams

__all__ = ["Task", "run_task", "run_tasks_batch", "batch_group", "design_robot", "METRICS", "task_key"]

#: the per-joint metric columns of a row, in order (sim.metrics.JointMetrics, plus the step's)
METRICS = (
    "rms_error_mrad",
    "max_error_mrad",
    "peak_u_v",
    "rms_u_v",
    "saturated_s",
    "tv_u_v",
    "overshoot_pct",
    "settling_2pct_s",
    "rise_10_90_s",
    "steady_state_error_mrad",
    "tool_rms_error_mm",
    "tool_max_error_mm",
)


@dataclass(frozen=True)
class Task:
    """experiment (name), duration_s (None: its own), backend, controller, velocity (estimator
    name), nominal (the robot the design starts from), variant_index, values (path -> value)."""

    experiment: str
    duration_s: float | None
    backend: str
    controller: str
    velocity: str
    nominal: RobotParams
    variant_index: int
    values: tuple[tuple[str, Any], ...]


def task_key(task: Task) -> str:
    """A stable file name of everything that decides the task's rows (16 hex digits)."""
    what = {
        "experiment": task.experiment,
        "duration_s": task.duration_s,
        "backend": task.backend,
        "controller": task.controller,
        "velocity": task.velocity,
        "nominal": repr(task.nominal),
        "values": task.values,
    }
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()[:16]


def design_robot(nominal: RobotParams, variant: RobotParams) -> RobotParams:
    """The nominal robot with the variant's encoder and timing (see the module docstring)."""
    return dataclasses.replace(nominal, encoder=variant.encoder, timing=variant.timing)


def _experiment(task: Task):
    from deltaservo.sim.experiments import EXPERIMENTS

    exp = EXPERIMENTS[task.experiment]
    return exp if task.duration_s is None else dataclasses.replace(exp, duration_s=task.duration_s)


def _variant(task: Task) -> RobotParams:
    tables: dict[str, Any] = {}
    for path, v in task.values:
        if "." in path:
            t, k = path.split(".", 1)
            tables.setdefault(t, {})[k] = v
        else:
            tables[path] = v
    return task.nominal.with_overrides(tables)


def _run_float(exp, task: Task, params: RobotParams, design: RobotParams):
    from deltaservo.sim import controllers
    from deltaservo.sim.loop import float_control
    from deltaservo.sim.results import FloatMeta
    from deltaservo.sim.skeleton import FloatBackend, Schedule

    s = Schedule.build(exp, params)
    laws = controllers.build(task.controller, exp, design, s.ref.theta0_rad, estimator=task.velocity)
    backend = FloatBackend(s.plant, params.timing.plant_steps_per_control, 0, s.encoder_counts)
    log = backend.run(s.n_samples, float_control(laws, s.ref, params.counts_per_rad))
    meta = FloatMeta(params.timing.plant_rate_hz, params.timing.control_rate_hz, 0)
    return s.run(task.controller, "float", log.counts, log.u_v, meta)


def _run_model(exp, task: Task, params: RobotParams, design: RobotParams):
    from deltaservo.sim import controllers
    from deltaservo.sim.experiments import reference_track
    from deltaservo.sim.model_loop import HdlModelPort, _fixed_point_law, run_model_with

    ref = reference_track(exp, params)
    designs = controllers.build(task.controller, exp, design, ref.theta0_rad, estimator=task.velocity)
    # the variant's loop asks each axis for its law: it gets the nominal design's, quantised
    modules = [(lambda d, cpr, fmts, _j=j: _fixed_point_law(designs[_j], cpr, fmts)) for j in range(3)]
    rate = params.timing.control_rate_hz
    return run_model_with(
        exp,
        task.controller,
        params,
        fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, rate),
        modules=modules,
        estimator=task.velocity,
    )


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".strip()[:300]


def _failed_rows(base: dict[str, Any], wall: float, exc: BaseException | str) -> list[dict[str, Any]]:
    nan = dict.fromkeys(METRICS, math.nan)
    why = exc if isinstance(exc, str) else _reason(exc)
    return [{**base, "joint": j, **nan, "wall_s": wall, "status": "failed", "reason": why} for j in (1, 2, 3)]


def _ok_rows(base: dict[str, Any], wall: float, summary: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for j, joint in enumerate(summary["joints"], start=1):
        m = {k: float(joint.get(k, math.nan)) for k in METRICS}
        m["tool_rms_error_mm"] = float(summary["tool_rms_error_mm"])
        m["tool_max_error_mm"] = float(summary["tool_max_error_mm"])
        rows.append({**base, "joint": j, **m, "wall_s": wall, "status": "ok", "reason": ""})
    return rows


def _base(task: Task) -> dict[str, Any]:
    base: dict[str, Any] = {"variant": task.variant_index, **dict(task.values)}
    base.update(controller=task.controller, velocity=task.velocity)
    return base


def batch_group(task: Task) -> tuple | None:
    """What tasks must share to run in one batch (:mod:`deltaservo.sim.batch`), or None when
    the task cannot (not the float backend, not ``backdiff``, or its variant is refused)."""
    if task.backend != "float" or task.velocity != "backdiff":
        return None
    try:
        p = _variant(task)
    except ValueError:
        return None
    e = p.encoder
    if e.phase_error_deg or e.duty_error or e.once_per_rev_error_counts:
        return None
    return (task.experiment, task.duration_s, task.controller, repr(task.nominal), p.timing)


def run_tasks_batch(tasks: list[Task]) -> list[list[dict[str, Any]]]:
    """The rows of each task (as :func:`run_task`), the variants stepped together by the batch
    float backend; the tasks must share one :func:`batch_group`. The wall time of each row is
    the batch's divided by its size."""
    from deltaservo.sim import report
    from deltaservo.sim.batch import run_batch
    from deltaservo.sim.skeleton import make_run

    t0 = time.perf_counter()
    params = [_variant(t) for t in tasks]
    designs = [design_robot(t.nominal, p) for t, p in zip(tasks, params)]
    exp = _experiment(tasks[0])
    with np.errstate(all="ignore"):
        result = run_batch(exp, tasks[0].controller, params, designs)
    wall = (time.perf_counter() - t0) / len(tasks)
    from deltaservo.sim.experiments import reference_track
    from deltaservo.sim.results import FloatMeta

    out = []
    for i, (t, p) in enumerate(zip(tasks, params)):
        if result.errors[i]:
            out.append(_failed_rows(_base(t), wall, result.errors[i]))
            continue
        ref = reference_track(exp, p)
        meta = FloatMeta(p.timing.plant_rate_hz, p.timing.control_rate_hz, 0)
        run = make_run(exp, p, ref, t.controller, "float", result.counts[i], result.u_v[i], meta)
        out.append(_ok_rows(_base(t), wall, report.summarize(run, p)))
    return out


def run_task(task: Task) -> list[dict[str, Any]]:
    """The task's rows, one per joint: ``variant``, the varied values, ``controller``,
    ``velocity``, every metric (:data:`METRICS`, NaN where it does not apply), ``wall_s``,
    ``status`` ("ok" or "failed") and ``reason`` (one line for a failure, else empty). Never
    raises for a variant that fails: the row says why."""
    from deltaservo.sim import report

    t0 = time.perf_counter()
    base = _base(task)
    try:
        params = _variant(task)
        design = design_robot(task.nominal, params)
        exp = _experiment(task)
        with np.errstate(all="ignore"):
            run = (_run_float if task.backend == "float" else _run_model)(exp, task, params, design)
            if not np.all(np.isfinite(run.theta_rad)):
                raise FloatingPointError("the plant blew up (non-finite joint angles)")
            summary = report.summarize(run, params)
    except Exception as exc:  # noqa: BLE001 (a failed variant is a row, not a crashed study)
        return _failed_rows(base, time.perf_counter() - t0, exc)
    return _ok_rows(base, time.perf_counter() - t0, summary)
