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

__all__ = [
    "summarize",
    "format_table",
    "write_csv",
    "write_json",
    "design_record",
    "format_design",
    "summary_header",
]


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


#: the designed constants the console shows, per law parameter class (all are in the JSON)
_SHOWN = {
    "MddsParams": ("c1_1_s", "b_bar"),
    "TdcParams": ("kp_1_s2", "kd_1_s", "g_bar_rad_s2_v"),
    "PidParams": ("kp_v_rad", "ki_v_rad_s", "kd_v_s_rad", "kff_vel_v_s_rad", "kff_acc_v_s2_rad"),
    "AdrcParams": ("wc_rad_s", "wo_rad_s", "b0_rad_s2_v"),
    "CtcParams": ("kp_1_s2", "kd_1_s"),
}


#: controllers not designed on the first-order model (a, b): what the console says instead
_NO_MODEL = {"pid-paper": "the paper's gains", "ctc": "the robot's dynamics along the reference"}


def design_record(
    params: RobotParams, controllers: list[str], experiment, estimator: str | None = None
) -> dict[str, list[dict]]:
    """Per controller, per joint: the design model (``a_1_s``, ``b_rad_s2_v``) and every
    parameter of the law as designed for ``experiment``'s start pose (what the run used);
    ``experiment`` a name of ``EXPERIMENTS`` or an ``Experiment`` (a CSV path, a pick-place cycle)."""
    import dataclasses

    from deltaservo.sim import controllers as ctl
    from deltaservo.sim.experiments import reference_track
    from deltaservo.sim.project import design_of

    exp = EXPERIMENTS[experiment] if isinstance(experiment, str) else experiment
    theta0 = reference_track(exp, params).theta0_rad
    a, b = design_of(params).model(params, theta0)
    kw = {"estimator": estimator} if estimator else {}

    def value(v):  # a schedule along the reference (CTC's feed-forward) as its range, not every sample
        v = v.tolist() if isinstance(v, np.ndarray) else v
        if isinstance(v, (list, tuple)) and len(v) > 16:
            return {"samples": len(v), "min": float(min(v)), "max": float(max(v))}
        return v

    def constants(p) -> dict:  # a law's parameters, JSON-ready (any law, dataclass or not)
        fields = dataclasses.asdict(p) if dataclasses.is_dataclass(p) else dict(getattr(p, "__dict__", {}))
        return {k: value(v) for k, v in fields.items()}

    out = {}
    for name in controllers:
        laws = ctl.build(name, exp, params, theta0, **kw)
        out[name] = [
            {
                "a_1_s": float(a[j]),
                "b_rad_s2_v": float(b[j]),
                "law": type(law.params).__name__,
                **constants(law.params),
            }
            for j, law in enumerate(laws)
        ]
    return out


def format_design(params: RobotParams, design: dict[str, list[dict]]) -> str:
    """The console's account of the design: the project (file, hash), its values that differ from
    the defaults, and per controller and joint a, b and the law's main constants."""
    from deltaservo.sim.project import changed_values, project_record

    rec = project_record(params)
    lines = [f"project: {rec['file'] or 'defaults'} (sha256 {rec['sha256'][:12]})"]
    changed = changed_values(params)
    if changed:
        lines.append(
            "  differs from the defaults: "
            + ", ".join(f"{k} = {v!r} ({'absent' if d is None else d!r})" for k, v, d in changed)
        )
    for name, joints in design.items():
        for j, d in enumerate(joints, start=1):
            shown = _SHOWN.get(d["law"], ())
            consts = "  ".join(f"{k} = {d[k]:.6g}" for k in shown)
            model = _NO_MODEL.get(name) or f"a = {d['a_1_s']:.4g} 1/s, b = {d['b_rad_s2_v']:.4g} rad/(s^2 V)"
            lines.append(f"  {name:<13} joint {j}: {model}" + (f"  {consts}" if consts else ""))
    return "\n".join(lines)


def summary_header(params: RobotParams, design: dict[str, list[dict]]) -> dict:
    """The summary JSON's record of the project (file, sha256, every value) and the designs."""
    from deltaservo.sim.project import project_record

    return {"project": project_record(params), "design": design}
