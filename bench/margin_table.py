"""The b̄ margin table per estimator (docs/experiments.md, "Choice of b̄ per estimator"): MDDS on
the model backend (bit-true DSP + FPGA model, one plant step of command latency) for each
|b̄|/b and estimator, with ``sim/controllers.py``'s B_BAR_MARGIN entry of that estimator
overridden (its rest band as committed).

Usage: python bench/margin_table.py ESTIMATOR[,..] MARGIN[,..] [EXPERIMENT[,..] [ROBOT.toml]]
(experiments default ``step,trajectory``; ROBOT.toml as ``--config``, e.g. an ``[encoder]``
with imperfections). Prints one Markdown row per (estimator, margin):
step joint 1 overshoot %, RMS mrad, TV(u) V and TV(u) of the last 0.3 s (at rest); trajectory
RMS mrad and TV(u) V of joints 1 / 2 / 3 (RMS against the measured angle, as the metrics table).
"""

import sys

import numpy as np

from deltaservo.sim import controllers
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import run_model
from deltaservo.sim.params import RobotParams, load_params


def run_mdds(exp, params, estimator, controller="mdds"):
    """The model backend's run of ``controller`` with ``estimator``."""
    return run_model(exp, controller, params, estimator=estimator)


def figures(run):
    """(RMS error mrad per joint, TV(u) V per joint, TV(u) of the last 0.3 s per joint, overshoot %)."""
    e = run.theta_ref_rad - run.theta_rad
    u = run.u_v
    rest = run.t_s >= run.t_s[-1] - 0.3
    tv = np.abs(np.diff(u, axis=0)).sum(axis=0)
    tv_rest = np.abs(np.diff(u[rest], axis=0)).sum(axis=0)
    rms = np.sqrt((e**2).mean(axis=0)) * 1e3
    final, start = run.theta_ref_rad[-1], run.theta_ref_rad[0]
    # overshoot: the largest excursion beyond the final value in the step's direction, % of the step
    progress = [(run.theta_rad[:, j] - start[j]) / (final[j] - start[j]) for j in range(3)]
    os_pct = [
        max(0.0, float(p.max()) - 1.0) * 100 if final[j] != start[j] else 0.0 for j, p in enumerate(progress)
    ]
    return rms, tv, tv_rest, os_pct


def main(argv):
    ests = argv[0].split(",")
    margins = [float(m) for m in argv[1].split(",")]
    exps = argv[2].split(",") if len(argv) > 2 else ["step", "trajectory"]
    params = load_params(argv[3]) if len(argv) > 3 else RobotParams()
    for est in ests:
        for m in margins:
            controllers.B_BAR_MARGIN[est] = m
            cells = [est, f"{m:g}"]
            for name in exps:
                r = run_mdds(EXPERIMENTS[name], params, est)
                rms, tv, tv_rest, os_pct = figures(r)
                if name == "step":
                    cells.append(f"{os_pct[0]:.2f} / {rms[0]:.2f} / {tv[0]:.0f} / {tv_rest[0]:.1f}")
                else:
                    cells.append(
                        " / ".join(f"{x:.3f}" for x in rms) + " ; " + " / ".join(f"{x:.1f}" for x in tv)
                    )
            print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
