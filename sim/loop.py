"""The float closed loop: plant at the plant rate, controllers at the control rate (ZOH between).

Time base: the control instants are t_k = k·h (h = 1/control_rate_hz). At t_k the encoders are read,
each joint's controller computes its command, and that command is held on the plant until t_{k+1}
(``plant_rate_hz / control_rate_hz`` plant steps). This backend models no computation delay; the
bit-true ``model`` backend adds the DSP's latency between strobe and commit.
"""

from __future__ import annotations

import numpy as np

from deltaservo.sim import controllers
from deltaservo.sim.experiments import Experiment, Run, reference_track
from deltaservo.sim.params import RobotParams
from deltaservo.sim.plant import DeltaPlant

__all__ = ["run_float"]


def run_float(exp: Experiment, controller: str, params: RobotParams, progress=None) -> Run:
    """Run ``exp`` with ``controller`` (a name of :data:`controllers.CONTROLLERS`) on the float backend.

    ``progress``, if given, is called with the number of samples done every 100 samples.
    """
    ref = reference_track(exp, params)
    laws = controllers.build(controller, exp, params, ref.theta0_rad)
    n_sub = params.timing.plant_steps_per_control
    plant = DeltaPlant(params, theta0_rad=ref.theta0_rad)
    cpr = params.counts_per_rad
    n = ref.t_s.size
    theta = np.empty((n, 3))
    u_log = np.empty((n, 3))
    counts_log = np.empty((n, 3), dtype=np.int64)
    states = [law.initial_state(law.params, th0) for law, th0 in zip(laws, ref.theta0_rad)]
    ref_th, ref_om, ref_al = ref.theta_rad.tolist(), ref.omega_rad_s.tolist(), ref.alpha_rad_s2.tolist()
    Reference = controllers.Reference
    for k in range(n):
        counts = plant.encoder_counts()
        u = [0.0, 0.0, 0.0]
        for j, law in enumerate(laws):
            theta_meas = counts[j] / cpr
            states[j], u[j] = law.step(
                law.params, states[j], theta_meas, Reference(ref_th[k][j], ref_om[k][j], ref_al[k][j])
            )
            theta[k, j] = theta_meas
        u_log[k] = u
        counts_log[k] = counts
        plant.advance(u, n_sub)
        if progress is not None and k % 100 == 99:
            progress(100)
    return Run(exp.name, controller, "float", ref.t_s, ref.theta_rad, theta, u_log, counts_log,
               meta={"plant_rate_hz": params.timing.plant_rate_hz,
                     "control_rate_hz": params.timing.control_rate_hz})
