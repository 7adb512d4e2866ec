"""Metrics summary, terminal table, CSV time series and JSON summary of closed-loop runs."""

from __future__ import annotations

import csv
import json
import math
import pathlib

import numpy as np

from deltaservo.common import write_text_atomic
from deltaservo.sim import kinematics, metrics
from deltaservo.sim.experiments import EXPERIMENTS, Run
from deltaservo.sim.params import RobotParams

__all__ = ["summarize", "format_table", "write_csv", "write_json"]


def summarize(run: Run, params: RobotParams) -> dict:
    """Per-joint and tool metrics of one run, as plain JSON-ready data."""
    exp = EXPERIMENTS[run.experiment]
    u_limit = params.drive.command_limit_v
    joints = []
    for j in range(3):
        jm = metrics.joint_metrics(
            run.t_s, run.theta_rad[:, j], run.theta_ref_rad[:, j], run.u_v[:, j], u_limit
        )
        entry = jm.as_dict()
        if exp.kind == "step":
            sm = metrics.step_metrics(
                run.t_s,
                run.theta_rad[:, j],
                exp.step_time_s,
                float(run.theta_ref_rad[0, j]),
                exp.step_target_rad,
            )
            entry.update(vars(sm))
        joints.append(entry)
    tool_rms, tool_max = metrics.tool_errors_mm(
        lambda th: kinematics.forward_kinematics(params.geometry, th), run.theta_rad, run.theta_ref_rad
    )
    return {
        "experiment": run.experiment,
        "controller": run.controller,
        "backend": run.backend,
        "joints": joints,
        "tool_rms_error_mm": tool_rms,
        "tool_max_error_mm": tool_max,
        **run.meta.scalars(),
    }


_COLUMNS = [
    ("controller", "{:<13}", None),
    ("joint", "{:>5}", None),
    ("overshoot %", "{:>11.2f}", "overshoot_pct"),
    ("settle s", "{:>8.3f}", "settling_2pct_s"),
    ("rise s", "{:>7.3f}", "rise_10_90_s"),
    ("RMS mrad", "{:>9.3f}", "rms_error_mrad"),
    ("max mrad", "{:>9.3f}", "max_error_mrad"),
    ("peak |u| V", "{:>10.2f}", "peak_u_v"),
    ("sat s", "{:>6.3f}", "saturated_s"),
    ("TV(u) V", "{:>8.1f}", "tv_u_v"),
]


def format_table(summaries: list[dict]) -> str:
    """A fixed-width table: one row per controller and joint, tool errors per controller."""
    if not summaries:
        return ""
    step = "overshoot_pct" in summaries[0]["joints"][0]
    cols = [c for c in _COLUMNS if step or c[2] not in ("overshoot_pct", "settling_2pct_s", "rise_10_90_s")]
    head = " ".join(_pad(name, fmt) for name, fmt, _ in cols)
    lines = [f"{summaries[0]['experiment']} ({summaries[0]['backend']} backend)", head, "-" * len(head)]
    for s in summaries:
        for j, jm in enumerate(s["joints"], start=1):
            cells = []
            for name, fmt, key in cols:
                if key is None:
                    cells.append(fmt.format(s["controller"] if name == "controller" else j))
                else:
                    v = jm[key]
                    cells.append(
                        _pad("n/a", fmt) if isinstance(v, float) and math.isnan(v) else fmt.format(v)
                    )
            lines.append(" ".join(cells))
        lines.append(
            f"{'':<13} tool  RMS {s['tool_rms_error_mm']:.4f} mm, max {s['tool_max_error_mm']:.4f} mm"
        )
    return "\n".join(lines)


def _pad(text: str, fmt: str) -> str:
    width = len(fmt.format(0.0) if "f" in fmt else fmt.format(""))
    align = "<" if "<" in fmt else ">"
    return f"{text:{align}{width}}"


def _write(path, text: str) -> None:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, text)


def write_csv(run: Run, path: pathlib.Path, velocity: str | None = None) -> None:
    """Time series: t_s, then per joint theta_ref_rad, theta_rad, u_v, counts; with
    ``velocity`` (the laws' estimator) a last column "velocity" holding it."""
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    header = ["t_s"]
    for j in range(1, 4):
        header += [f"theta_ref_rad_{j}", f"theta_rad_{j}", f"u_v_{j}", f"counts_{j}"]
    extra = [velocity] if velocity else []
    w.writerow(header + (["velocity"] if velocity else []))
    for k in range(run.t_s.size):
        row = [f"{run.t_s[k]:.6f}"]
        for j in range(3):
            row += [
                f"{run.theta_ref_rad[k, j]:.9f}",
                f"{run.theta_rad[k, j]:.9f}",
                f"{run.u_v[k, j]:.6f}",
                str(int(run.counts[k, j])),
            ]
        w.writerow(row + extra)
    _write(path, buf.getvalue())


def write_json(data, path: pathlib.Path) -> None:
    def clean(o):
        if isinstance(o, float) and math.isnan(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, list):
            return [clean(v) for v in o]
        if isinstance(o, np.generic):
            return o.item()
        return o

    _write(path, json.dumps(clean(data), indent=2) + "\n")
