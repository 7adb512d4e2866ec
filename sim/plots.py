"""PNG plots like the paper's Fig 6 (step) and Figs 8–10 (trajectory): response, error, effort."""

from __future__ import annotations

import io
import pathlib

from deltaservo.common import write_bytes_atomic
from deltaservo.sim.experiments import Run

__all__ = ["plot_runs"]


def plot_runs(runs: list[Run], out_dir: pathlib.Path) -> list[pathlib.Path]:
    """Write ``<experiment>_response.png``, ``_error.png`` and ``_effort.png``; return their paths.

    Each figure has one panel per joint and one line per controller (the reference dashed).
    Each PNG is rendered in memory and written atomically: an interrupt never leaves half a plot.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    name = runs[0].experiment
    backend = runs[0].backend
    paths = []
    panels = [
        ("response", "joint angle [rad]", lambda r, j: r.theta_rad[:, j], True),
        (
            "error",
            "error θd − θ [mrad]",
            lambda r, j: 1e3 * (r.theta_ref_rad[:, j] - r.theta_rad[:, j]),
            False,
        ),
        ("effort", "command u [V]", lambda r, j: r.u_v[:, j], False),
    ]
    for kind, ylabel, series, with_ref in panels:
        fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
        for j, ax in enumerate(axes):
            if with_ref:
                ax.plot(runs[0].t_s, runs[0].theta_ref_rad[:, j], "k--", lw=1, label="command")
            for r in runs:
                ax.plot(r.t_s, series(r, j), lw=1.2, label=r.controller)
            ax.set_ylabel(f"joint {j + 1}\n{ylabel}")
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="best", fontsize=8)
        axes[-1].set_xlabel("time [s]")
        fig.suptitle(f"{name}: {kind} ({backend} backend)")
        fig.tight_layout()
        path = out_dir / f"{name}_{kind}.png"
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        write_bytes_atomic(path, buf.getvalue())
        paths.append(path)
    return paths
