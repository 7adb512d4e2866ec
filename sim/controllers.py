"""The controllers the experiments compare, built for a robot from its first-order joint model.

Each entry builds one :class:`JointLaw` per joint: a pure step function of :mod:`deltaservo.dsp`
with its parameters, and the float estimator feeding it its measurement
(:mod:`deltaservo.dsp.measure`; the bit-true backend runs the fixed-point estimator of the same
name). The design model (a, b) is the linearised joint at the experiment's start pose
(:func:`deltaservo.sim.dynamics.joint_first_order_model`), i.e. what the identification of
the paper's section 3.1 recovers (``tests/test_identify.py`` shows it does).

| name          | law                                                                          |
|---------------|------------------------------------------------------------------------------|
| mdds          | MDDS eqs (30)-(36), c1 = 20, b̄ = -3·b, saturation-aware u_es (anti-windup)   |
| mdds-literal  | the same, literal u_es update (no anti-windup)                               |
| tdc           | time-delay control with MDDS's equivalent gains (K_P = c1/h, K_D = c1 + 1/h) |
| pid-paper     | the paper's PID gains (Table 1 for the step, Table 2 for the trajectory)     |
| pid-tuned     | pole-placement PID on b/(s(s+a)) with feed-forward and anti-windup           |
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from deltaservo.dsp import mdds, pid, tdc
from deltaservo.dsp.control import Reference
from deltaservo.dsp.measure import FloatEstimator, Measurement, float_estimator
from deltaservo.sim.dynamics import joint_first_order_model
from deltaservo.sim.experiments import Experiment
from deltaservo.sim.params import RobotParams

__all__ = [
    "CONTROLLERS",
    "JointLaw",
    "Reference",
    "build",
    "MDDS_C1_1_S",
    "DEFAULT_ESTIMATOR",
]

#: The paper's manifold slope (Table 2: c1 = c2 = c3 = 20).
MDDS_C1_1_S = 20.0
#: |b̄| / b. The one-step law needs |b̄| >= 1.4·b_true with backward-difference velocity and no
#: latency (docs/control.md); b rises about 19 % with the arms at -1 rad, and the bit-true loop adds
#: one plant step (100 µs) of latency. With 2.0 the delayed loop falls into a ±10 V limit cycle on
#: the step; 3.0 is stable with and without the latency, and smoother (docs/experiments.md).
B_BAR_MARGIN = 3.0
#: the measurement stage's estimator (the only one today: the backward difference)
DEFAULT_ESTIMATOR = "backdiff"

P = TypeVar("P")  # a law's parameters
S = TypeVar("S")  # a law's state


@dataclass(frozen=True)
class JointLaw(Generic[P, S]):
    """A control law for one joint, ``state, u_v = step(params, state, meas, ref)`` from
    ``initial_state(params)``, and the float ``estimator`` making ``meas`` from the encoder."""

    name: str
    step: Callable[[P, S, Measurement, Reference], tuple[S, float]]
    initial_state: Callable[[P], S]
    params: P
    estimator: FloatEstimator[float]


#: builds a joint's law from (experiment, robot, a [1/s], b [rad/(s²·V)], estimator)
LawFactory = Callable[[Experiment, RobotParams, float, float, FloatEstimator[float]], JointLaw[Any, Any]]


def _design_model(exp: Experiment, params: RobotParams, theta0_rad) -> tuple[np.ndarray, np.ndarray]:
    return joint_first_order_model(params, theta0_rad)


def _mdds_params(a: float, b: float, params: RobotParams, anti_windup: bool) -> mdds.MddsParams:
    return mdds.MddsParams(
        c1_1_s=MDDS_C1_1_S,
        b_bar=mdds.choose_b_bar(b, B_BAR_MARGIN),
        a_1_s=a,
        h_s=params.control_period_s,
        u_limit_v=params.drive.command_limit_v,
        anti_windup=anti_windup,
    )


def _mdds(anti_windup: bool) -> LawFactory:
    def make(
        exp: Experiment, params: RobotParams, a: float, b: float, est: FloatEstimator[float]
    ) -> JointLaw[mdds.MddsParams, mdds.MddsState]:
        return JointLaw("mdds", mdds.step, mdds.initial_state, _mdds_params(a, b, params, anti_windup), est)

    return make


def _tdc(
    exp: Experiment, params: RobotParams, a: float, b: float, est: FloatEstimator[float]
) -> JointLaw[tdc.TdcParams, tdc.TdcState]:
    return JointLaw("tdc", tdc.step, tdc.initial_state, tdc.from_mdds(_mdds_params(a, b, params, True)), est)


def _pid_paper(
    exp: Experiment, params: RobotParams, a: float, b: float, est: FloatEstimator[float]
) -> JointLaw[pid.PidParams, pid.PidState]:
    table = 1 if exp.kind == "step" else 2
    p = pid.paper_params(table, h_s=params.control_period_s, u_limit_v=params.drive.command_limit_v)
    return JointLaw("pid-paper", pid.step, pid.initial_state, p, est)


def _pid_tuned(
    exp: Experiment, params: RobotParams, a: float, b: float, est: FloatEstimator[float]
) -> JointLaw[pid.PidParams, pid.PidState]:
    p = pid.tuned_params(a, b, h_s=params.control_period_s, u_limit_v=params.drive.command_limit_v)
    return JointLaw("pid-tuned", pid.step, pid.initial_state, p, est)


CONTROLLERS: dict[str, LawFactory] = {
    "mdds": _mdds(True),
    "mdds-literal": _mdds(False),
    "tdc": _tdc,
    "pid-paper": _pid_paper,
    "pid-tuned": _pid_tuned,
}


def build(
    name: str,
    exp: Experiment,
    params: RobotParams,
    theta0_rad=(0.0, 0.0, 0.0),
    *,
    estimator: str = DEFAULT_ESTIMATOR,
) -> list[JointLaw[Any, Any]]:
    """One law per joint for controller ``name``, designed on the model at ``theta0_rad``, fed by
    the float estimator ``estimator`` (a name of :data:`deltaservo.dsp.measure.ESTIMATORS`; the
    bit-true backends run the fixed-point estimator of the same name)."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
    a, b = _design_model(exp, params, theta0_rad)
    return [
        CONTROLLERS[name](
            exp,
            params,
            float(a[j]),
            float(b[j]),
            float_estimator(estimator, params.control_period_s, counts_per_rad=params.counts_per_rad),
        )
        for j in range(3)
    ]
