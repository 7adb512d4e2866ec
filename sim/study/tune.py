"""Gain tuning on the nominal robot (a spec's ``[tune]`` table, docs/study.md).

Rule: each controller starts from its documented design (every factor 1) and a coordinate
search multiplies one gain at a time by each of :data:`STEPS`, keeping the best candidate, for
``passes`` passes over its :data:`TUNABLE` gains. "Best" is lexicographic: a candidate whose
TV(u) (summed over the three joints, V) is within ``tv_budget_v`` beats one that is not; among
those within the budget the lowest worst-joint RMS error wins; among those over it the lowest
TV(u). Each candidate is one float-backend run of the spec's experiment on the nominal robot,
with the spec's first velocity estimator; a candidate the law refuses (its parameter checks) or
that fails in the run is skipped. The result is a set of factors on the design's gains: every
variant's law is designed as before (on its design robot, :func:`.tasks.design_robot`) and
then scaled by them, so a tuned study still runs the same rule on every variant.

Cost: at most ``passes · 4 · len(TUNABLE[c])`` runs per controller (24 for a PID, 2 passes).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["TUNABLE", "STEPS", "scale_laws", "tune_controller", "Tuned"]

#: the gains the search may scale, per controller (fields of the law's parameters)
TUNABLE: dict[str, tuple[str, ...]] = {
    "mdds": ("c1_1_s", "b_bar"),
    "mdds-literal": ("c1_1_s", "b_bar"),
    "tdc": ("kp_1_s2", "kd_1_s"),
    "pid-paper": ("kp_v_rad", "ki_v_rad_s", "kd_v_s_rad"),
    "pid-tuned": ("kp_v_rad", "ki_v_rad_s", "kd_v_s_rad"),
    "adrc": ("wc_rad_s", "wo_rad_s"),
    "ctc": ("kp_1_s2", "kd_1_s"),
}
#: the multipliers tried on the current factor of one gain per coordinate step
STEPS = (0.5, 1 / math.sqrt(2), math.sqrt(2), 2.0)


@dataclasses.dataclass(frozen=True)
class Tuned:
    """A controller's tuning: ``factors`` (gain -> multiplier on the design), the nominal run's
    ``rms_error_mrad`` (worst joint) and ``tv_u_v`` (summed), ``gains`` (gain -> value on the
    nominal robot's joint 1), ``within_budget``, ``runs`` (candidates run)."""

    controller: str
    factors: tuple[tuple[str, float], ...]
    rms_error_mrad: float
    tv_u_v: float
    gains: tuple[tuple[str, float], ...]
    within_budget: bool
    runs: int


def scale_laws(laws: Sequence[Any], factors: Sequence[tuple[str, float]]) -> list[Any]:
    """``laws`` (JointLaw) with each named gain of their parameters multiplied by its factor
    (the parameters' own checks apply: ValueError for a refused value)."""
    if not factors:
        return list(laws)
    out = []
    for law in laws:
        changes = {name: getattr(law.params, name) * k for name, k in factors}
        out.append(dataclasses.replace(law, params=dataclasses.replace(law.params, **changes)))
    return out


def _evaluate(exp, controller: str, robot, estimator: str, factors) -> tuple[float, float] | None:
    """(worst-joint RMS error mrad, TV(u) summed V) of one nominal run, None if refused/failed."""
    from deltaservo.sim import controllers, report
    from deltaservo.sim.loop import float_control
    from deltaservo.sim.results import FloatMeta
    from deltaservo.sim.skeleton import FloatBackend, Schedule

    try:
        s = Schedule.build(exp, robot)
        laws = scale_laws(
            controllers.build(controller, exp, robot, s.ref.theta0_rad, estimator=estimator), factors
        )
        backend = FloatBackend(s.plant, robot.timing.plant_steps_per_control, 0, s.encoder_counts)
        with np.errstate(all="ignore"):
            log = backend.run(s.n_samples, float_control(laws, s.ref, robot.counts_per_rad))
        meta = FloatMeta(robot.timing.plant_rate_hz, robot.timing.control_rate_hz, 0)
        run = s.run(controller, "float", log.counts, log.u_v, meta)
        if not np.all(np.isfinite(run.theta_rad)):
            return None
        joints = report.summarize(run, robot)["joints"]
    except (ValueError, ArithmeticError):
        return None
    rms = max(float(j["rms_error_mrad"]) for j in joints)
    tv = sum(float(j["tv_u_v"]) for j in joints)
    return (rms, tv) if math.isfinite(rms) and math.isfinite(tv) else None


def _score(result: tuple[float, float] | None, budget: float) -> tuple[int, float]:
    if result is None:
        return (2, math.inf)
    rms, tv = result
    return (0, rms) if tv <= budget else (1, tv)


def tune_controller(exp, controller: str, robot, estimator: str, tv_budget_v: float, passes: int) -> Tuned:
    """The coordinate search of the module docstring for ``controller`` on ``robot``."""
    from deltaservo.sim import controllers

    names = TUNABLE[controller]
    factors = dict.fromkeys(names, 1.0)
    best = _evaluate(exp, controller, robot, estimator, ())
    runs = 1
    for _ in range(passes):
        improved = False
        for name in names:
            for step in STEPS:
                trial = {**factors, name: factors[name] * step}
                got = _evaluate(exp, controller, robot, estimator, tuple(trial.items()))
                runs += 1
                if _score(got, tv_budget_v) < _score(best, tv_budget_v):
                    factors, best, improved = trial, got, True
        if not improved:
            break
    rms, tv = best if best is not None else (math.nan, math.nan)
    ref0 = (0.0, 0.0, 0.0)
    try:
        from deltaservo.sim.experiments import reference_track

        ref0 = reference_track(exp, robot).theta0_rad
    except ValueError:
        pass
    law = scale_laws(
        controllers.build(controller, exp, robot, ref0, estimator=estimator), tuple(factors.items())
    )[0]
    gains = tuple((n, float(getattr(law.params, n))) for n in names)
    return Tuned(
        controller,
        tuple(factors.items()),
        float(rms),
        float(tv),
        gains,
        best is not None and tv <= tv_budget_v,
        runs,
    )
