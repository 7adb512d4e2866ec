"""The float closed loop: plant at the plant rate, controllers at the control rate (ZOH between).

Time base: the control instants are t_k = k·h (h = 1/control_rate_hz). At t_k the encoders are read,
each joint's controller computes its command, and that command reaches the plant
``delay_plant_steps`` plant steps later (the previous command held until then) and is held until
the next one arrives. With the default delay 0 this is the ideal reference with no computation
delay; the bit-true ``model`` backend has one plant step of latency (strobe → commit → LDAC → next
plant boundary), and ``delay_plant_steps=1`` reproduces that in float.

The stepping is :class:`~deltaservo.sim.skeleton.FloatBackend`'s; this module adds the float laws
(:func:`float_control`, the one place they are called).

Estimators. ``backdiff`` reads the count only (:meth:`FloatBackend.run`, the plant advanced a
sample at a time). ``mt`` and ``mtdiff`` read what the FPGA latches on the strobe: the count, the
age of the last counted edge and its direction (:meth:`FloatBackend.run_edges`), the edges placed
on the same Hermite crossings as the bit-true backends (:mod:`deltaservo.sim.encoder`, with the
``[encoder]`` imperfections) but at their exact times: no FPGA clock or decoder latency (< 7
clocks of 20 ns against a 1 ms sample), so the float run needs no clock and stays the
continuous-time reference; the bit-true run differs from it by that and by its formats.
"""

from __future__ import annotations

from deltaservo.sim import controllers
from deltaservo.sim.experiments import Experiment, ReferenceTrack
from deltaservo.sim.params import RobotParams
from deltaservo.sim.results import FloatMeta, Run
from deltaservo.sim.skeleton import Control, EdgeControl, FloatBackend, FloatLog, Schedule

__all__ = ["run_float", "run_laws", "float_control", "float_edge_control"]

#: the plant readings of an estimator that needs the edge timing (:meth:`FloatBackend.run_edges`)
_EDGE_INPUTS = ("counts", "edge_age_s", "edge_up")


def float_control(laws: list[controllers.JointLaw], ref: ReferenceTrack, counts_per_rad: float) -> Control:
    """``control(k, counts)`` of the float backend: each joint's estimator fed its measured angle
    (counts / counts_per_rad [rad]), its law stepped on that measurement and the reference of
    sample k; the estimators' and laws' states live here."""
    states = [law.initial_state(law.params) for law in laws]
    est_states = [law.estimator.initial_state(th0) for law, th0 in zip(laws, ref.theta0_rad)]
    ref_th, ref_om, ref_al = ref.theta_rad.tolist(), ref.omega_rad_s.tolist(), ref.alpha_rad_s2.tolist()
    Reference = controllers.Reference

    def control(k, counts):
        u = [0.0, 0.0, 0.0]
        for j, law in enumerate(laws):
            est_states[j], meas = law.estimator.step(est_states[j], counts[j] / counts_per_rad)
            states[j], u[j] = law.step(
                law.params, states[j], meas, Reference(ref_th[k][j], ref_om[k][j], ref_al[k][j])
            )
        return u

    return control


def float_edge_control(laws: list[controllers.JointLaw], ref: ReferenceTrack) -> EdgeControl:
    """``control(k, counts, edge_age_s, edge_up)`` of the float backend for estimators reading
    the edge timing (inputs ``counts``, ``edge_age_s``, ``edge_up``); otherwise as
    :func:`float_control`."""
    for law in laws:
        if tuple(law.estimator.inputs) != _EDGE_INPUTS:
            raise ValueError(f"estimator {law.estimator.name!r} does not read the edge timing")
    states = [law.initial_state(law.params) for law in laws]
    est_states = [law.estimator.initial_state(th0) for law, th0 in zip(laws, ref.theta0_rad)]
    ref_th, ref_om, ref_al = ref.theta_rad.tolist(), ref.omega_rad_s.tolist(), ref.alpha_rad_s2.tolist()
    Reference = controllers.Reference

    def control(k, counts, ages, ups):
        u = [0.0, 0.0, 0.0]
        for j, law in enumerate(laws):
            est_states[j], meas = law.estimator.step(est_states[j], counts[j], ages[j], ups[j])
            states[j], u[j] = law.step(
                law.params, states[j], meas, Reference(ref_th[k][j], ref_om[k][j], ref_al[k][j])
            )
        return u

    return control


def run_laws(backend: FloatBackend, laws: list[controllers.JointLaw], s: Schedule, progress=None) -> FloatLog:
    """Step ``backend`` over ``s``'s samples with ``laws``: :meth:`FloatBackend.run` when every
    estimator reads only the angle, else :meth:`FloatBackend.run_edges` with ``s.encoders``."""
    if all(tuple(law.estimator.inputs) == ("theta_rad",) for law in laws):
        return backend.run(s.n_samples, float_control(laws, s.ref, s.params.counts_per_rad), progress)
    return backend.run_edges(s.n_samples, float_edge_control(laws, s.ref), s.encoders, progress)


def run_float(
    exp: Experiment,
    controller: str,
    params: RobotParams,
    progress=None,
    delay_plant_steps: int = 0,
    *,
    estimator: str = controllers.DEFAULT_ESTIMATOR,
) -> Run:
    """Run ``exp`` with ``controller`` (a name of :data:`controllers.CONTROLLERS`) on the float backend.

    ``delay_plant_steps``: 0 .. plant steps per sample, the latency from sample to plant.
    ``estimator``: the laws' velocity estimator (a name of :data:`deltaservo.dsp.measure.ESTIMATORS`);
    ``mt`` and ``mtdiff`` step the plant a plant step at a time for the edge timing (module
    docstring).
    ``progress``, if given, is called with the number of samples done every 100 samples.
    """
    s = Schedule.build(exp, params)
    backend = FloatBackend(
        s.plant, params.timing.plant_steps_per_control, delay_plant_steps, s.encoder_counts
    )
    laws = controllers.build(controller, exp, params, s.ref.theta0_rad, estimator=estimator)
    log = run_laws(backend, laws, s, progress)
    name = "float" if delay_plant_steps == 0 else f"float+{delay_plant_steps}step"
    return s.run(
        controller,
        name,
        log.counts,
        log.u_v,
        FloatMeta(params.timing.plant_rate_hz, params.timing.control_rate_hz, delay_plant_steps),
    )
