"""The controllers the experiments compare, built for a robot from its first-order joint model.

Each entry builds one :class:`JointLaw` per joint: a pure step function of :mod:`deltaservo.dsp`
with its parameters, and the float estimator feeding it its measurement
(:mod:`deltaservo.dsp.measure`; the bit-true backend runs the fixed-point estimator of the same
name). The design model (a, b) is the linearised joint at the experiment's start pose
(:func:`deltaservo.sim.dynamics.joint_first_order_model`), i.e. what the identification of
the paper's section 3.1 recovers (``tests/test_identify.py`` shows it does).

| name          | law                                                                          |
|---------------|------------------------------------------------------------------------------|
| mdds          | MDDS eqs (30)-(36), c1 = 20, b̄ = -margin·b, saturation-aware u_es (anti-windup) |
| mdds-literal  | the same, literal u_es update (no anti-windup)                               |
| tdc           | time-delay control with MDDS's equivalent gains (K_P = c1/h, K_D = c1 + 1/h) |
| pid-paper     | the paper's PID gains (Table 1 for the step, Table 2 for the trajectory)     |
| pid-tuned     | pole-placement PID on b/(s(s+a)) with feed-forward and anti-windup           |
| adrc          | linear ADRC, ωc = the tuned PID's bandwidth, ωo = 5·ωc, b0 = b               |
| ctc           | computed torque on the Codourey model along the reference, PD (float only)   |
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np

from deltaservo.dsp import adrc, ctc, mdds, pid, tdc
from deltaservo.dsp.control import Reference
from deltaservo.dsp.measure import FloatEstimator, Measurement, float_estimator
from deltaservo.sim import dynamics
from deltaservo.sim.dynamics import joint_first_order_model
from deltaservo.sim.experiments import Experiment
from deltaservo.sim.params import RobotParams

__all__ = [
    "CONTROLLERS",
    "JointLaw",
    "Reference",
    "build",
    "MDDS_C1_1_S",
    "B_BAR_MARGIN",
    "b_bar_margin",
    "DEFAULT_ESTIMATOR",
]

#: The paper's manifold slope (Table 2: c1 = c2 = c3 = 20).
MDDS_C1_1_S = 20.0
#: |b̄| / b per estimator: the margin is part of the design chosen with the estimator (issue 12
#: item 5; the table in docs/experiments.md, "Choice of b̄ per estimator", model backend with its
#: one plant step of command latency). The one-step law needs |b̄| >= 1.4·b_true with
#: backward-difference velocity and no latency (docs/control.md); b rises about 19 % with the arms
#: at -1 rad. backdiff: 2.0 falls into a ±10 V limit cycle on the delayed step, 3.0 is stable.
#: mtdiff: unstable at 2.0, marginal at 2.5 (TV(u) 85-120 V); 6.0 halves the tuned PID's TV(u) on
#: Experiment 2 at <= 0.02 mrad and gives the 4 Hz path its lowest error. mt lags more (the edge
#: age): only 6.0 brings it near 0.03 mrad.
B_BAR_MARGIN: dict[str, float] = {"backdiff": 3.0, "mt": 6.0, "mtdiff": 6.0}
#: MDDS's rest band per estimator (dsp/mdds.py): dead zones on the position error [counts] and on
#: the measured velocity [counts/sample] while the reference is at rest, against the limit cycle at
#: rest (docs/experiments.md, "Limit cycle at rest"); (0, 0): none. backdiff keeps the paper's law
#: (its figures unchanged); mt is not recommended and was not tuned for it.
REST_BAND_COUNTS: dict[str, tuple[float, float]] = {
    "backdiff": (0.0, 0.0),
    "mt": (0.0, 0.0),
    "mtdiff": (3.0, 0.75),
}
#: the measurement stage's default estimator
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


def b_bar_margin(estimator: str) -> float:
    """|b̄| / b of the MDDS/TDC design fed by ``estimator`` (a name of
    :data:`deltaservo.dsp.measure.ESTIMATORS`); one-line ValueError for an unknown name."""
    try:
        return B_BAR_MARGIN[estimator]
    except KeyError:
        raise ValueError(
            f"no b̄ margin for estimator {estimator!r}; known: {', '.join(B_BAR_MARGIN)}"
        ) from None


def _mdds_params(
    a: float, b: float, params: RobotParams, anti_windup: bool, estimator: str
) -> mdds.MddsParams:
    band_counts, band_counts_per_sample = REST_BAND_COUNTS.get(estimator, (0.0, 0.0))
    return mdds.MddsParams(
        c1_1_s=MDDS_C1_1_S,
        b_bar=mdds.choose_b_bar(b, b_bar_margin(estimator)),
        a_1_s=a,
        h_s=params.control_period_s,
        u_limit_v=params.drive.command_limit_v,
        anti_windup=anti_windup,
        rest_band_rad=band_counts / params.counts_per_rad,
        rest_band_rad_s=band_counts_per_sample / (params.counts_per_rad * params.control_period_s),
    )


def _mdds(anti_windup: bool) -> LawFactory:
    def make(
        exp: Experiment, params: RobotParams, a: float, b: float, est: FloatEstimator[float]
    ) -> JointLaw[mdds.MddsParams, mdds.MddsState]:
        return JointLaw(
            "mdds", mdds.step, mdds.initial_state, _mdds_params(a, b, params, anti_windup, est.name), est
        )

    return make


def _tdc(
    exp: Experiment, params: RobotParams, a: float, b: float, est: FloatEstimator[float]
) -> JointLaw[tdc.TdcParams, tdc.TdcState]:
    return JointLaw(
        "tdc", tdc.step, tdc.initial_state, tdc.from_mdds(_mdds_params(a, b, params, True, est.name)), est
    )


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


# --- baselines of issue 13 (docs/control.md, "ADRC" and "CTC"): the tuned PID's bandwidth -------


#: the tuned PID's ω (its default, so that the baselines follow a change of the PID's rule)
_PID_BANDWIDTH_RAD_S = float(inspect.signature(pid.tuned_params).parameters["bandwidth_rad_s"].default)


def _adrc(
    exp: Experiment, params: RobotParams, a: float, b: float, est: FloatEstimator[float]
) -> JointLaw[adrc.AdrcParams, adrc.AdrcState]:
    p = adrc.design(
        b,
        bandwidth_rad_s=_PID_BANDWIDTH_RAD_S,
        h_s=params.control_period_s,
        u_limit_v=params.drive.command_limit_v,
    )
    return JointLaw("adrc", adrc.step, adrc.initial_state, p, est)


def _ctc(joint: int) -> LawFactory:
    """CTC of ``joint``: the Codourey model evaluated along the experiment's reference."""

    def make(
        exp: Experiment, params: RobotParams, a: float, b: float, est: FloatEstimator[float]
    ) -> JointLaw[ctc.CtcParams, ctc.CtcState]:
        from deltaservo.sim.experiments import reference_track

        ref = reference_track(exp, params)
        th, om, al = ref.theta_rad, ref.omega_rad_s, ref.alpha_rad_s2
        m = dynamics.mass_matrix(params, th)
        d = params.drive
        tau = (
            np.einsum("kij,kj->ki", m, al)
            + dynamics.coriolis_torque_nm(params, th, om)
            + dynamics.gravity_torque_nm(params, th)
            + d.coulomb_nm * np.tanh(om / d.coulomb_smoothing_rad_s)
        )
        w = _PID_BANDWIDTH_RAD_S
        p = ctc.CtcParams(
            tuple(tau[:, joint].tolist()),
            tuple(m[:, joint, joint].tolist()),
            d.damping_nm_s_rad,
            d.torque_per_volt_nm_v,
            kp_1_s2=w * w,
            kd_1_s=2.0 * w,
            h_s=params.control_period_s,
            u_limit_v=d.command_limit_v,
        )
        return JointLaw("ctc", ctc.step, ctc.initial_state, p, est)

    return make


#: controllers whose law differs per joint: name -> factory of joint j's factory
PER_JOINT: dict[str, Callable[[int], LawFactory]] = {"ctc": _ctc}

CONTROLLERS: dict[str, LawFactory] = {
    "mdds": _mdds(True),
    "mdds-literal": _mdds(False),
    "tdc": _tdc,
    "pid-paper": _pid_paper,
    "pid-tuned": _pid_tuned,
    "adrc": _adrc,
    "ctc": _ctc(0),  # build() asks PER_JOINT for joints 1 and 2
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
        (PER_JOINT[name](j) if name in PER_JOINT else CONTROLLERS[name])(
            exp,
            params,
            float(a[j]),
            float(b[j]),
            float_estimator(estimator, params.control_period_s, counts_per_rad=params.counts_per_rad),
        )
        for j in range(3)
    ]
