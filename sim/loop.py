"""The float closed loop: plant at the plant rate, controllers at the control rate (ZOH between).

Time base: the control instants are t_k = k·h (h = 1/control_rate_hz). At t_k the encoders are read,
each joint's controller computes its command, and that command reaches the plant
``delay_plant_steps`` plant steps later (the previous command held until then) and is held until
the next one arrives. With the default delay 0 this is the ideal reference with no computation
delay; the bit-true ``model`` backend has one plant step of latency (strobe → commit → LDAC → next
plant boundary), and ``delay_plant_steps=1`` reproduces that in float.

The stepping is :class:`~deltaservo.sim.skeleton.FloatBackend`'s; this module adds the float laws
(:func:`float_control`, the one place they are called).
"""

from __future__ import annotations

from deltaservo.sim import controllers
from deltaservo.sim.experiments import Experiment, ReferenceTrack
from deltaservo.sim.params import RobotParams
from deltaservo.sim.results import FloatMeta, Run
from deltaservo.sim.skeleton import Control, FloatBackend, Schedule

__all__ = ["run_float", "float_control"]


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
    ``estimator``: the laws' velocity estimator (a name of ``dsp.measure.ESTIMATORS``).
    ``progress``, if given, is called with the number of samples done every 100 samples.
    """
    s = Schedule.build(exp, params)
    backend = FloatBackend(
        s.plant, params.timing.plant_steps_per_control, delay_plant_steps, s.encoder_counts
    )
    laws = controllers.build(controller, exp, params, s.ref.theta0_rad, estimator=estimator)
    log = backend.run(s.n_samples, float_control(laws, s.ref, params.counts_per_rad), progress)
    name = "float" if delay_plant_steps == 0 else f"float+{delay_plant_steps}step"
    return s.run(
        controller,
        name,
        log.counts,
        log.u_v,
        FloatMeta(params.timing.plant_rate_hz, params.timing.control_rate_hz, delay_plant_steps),
    )
