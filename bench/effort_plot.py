"""u(t) of MDDS with the backward difference and with mtdiff beside the tuned PID, Experiment 2 on
the model backend (bit-true DSP + FPGA model), one panel per joint, like the paper's Fig 10
(docs/experiments.md, "Smooth effort"; the committed image is docs/img/effort_estimators_model.png).

Usage: python bench/effort_plot.py OUT.png [ROBOT.toml]
Runs mdds/backdiff, mdds/mtdiff and pid-tuned/backdiff (each with sim/controllers.py's design for
its estimator) and prints each run's TV(u) per joint.
"""

import io
import pathlib
import sys

import numpy as np

from deltaservo.common import write_bytes_atomic
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import run_model
from deltaservo.sim.params import RobotParams, load_params

RUNS = (("mdds", "backdiff"), ("mdds", "mtdiff"), ("pid-tuned", "backdiff"))


def run_with(exp, controller, params, estimator):
    """The model backend's run of ``controller`` with ``estimator``."""
    return run_model(exp, controller, params, estimator=estimator)


def main(argv):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = argv[0]
    params = load_params(argv[1]) if len(argv) > 1 else RobotParams()
    exp = EXPERIMENTS["trajectory"]
    fig, axes = plt.subplots(3, 1, figsize=(7, 5.5), sharex=True)
    for ctrl, est in RUNS:
        r = run_with(exp, ctrl, params, est)
        tv = np.abs(np.diff(r.u_v, axis=0)).sum(axis=0)
        label = f"{ctrl}, {est}"
        print(f"{label:20s} TV(u) V " + " / ".join(f"{x:.1f}" for x in tv))
        for j, ax in enumerate(axes):
            ax.plot(r.t_s, r.u_v[:, j], lw=0.8, label=f"{label} (TV {tv[j]:.0f} V)")
    for j, ax in enumerate(axes):
        ax.set_ylabel(f"joint {j + 1}\nu [V]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Experiment 2, model backend: command u(t)", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    write_bytes_atomic(pathlib.Path(out), buf.getvalue())


if __name__ == "__main__":
    main(sys.argv[1:])
