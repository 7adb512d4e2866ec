"""A study's results: ``results.csv`` (one row per variant × controller × velocity × joint),
``report.md`` (tables) and its plots (``plots/pareto.png``, ``plots/heatmap.png``).

Per variant and controller the report takes the WORST joint (largest RMS error; TV(u) summed
over the joints): a servo is as good as its worst axis.
"""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from deltaservo.common import write_text_atomic
from deltaservo.sim.study.spec import StudySpec
from deltaservo.sim.study.tasks import METRICS

__all__ = ["columns", "write_csv", "summarise", "write_report"]

_TAIL = ("wall_s", "status", "reason")


def columns(spec: StudySpec) -> list[str]:
    """results.csv's columns, in order."""
    return ["variant", *spec.axes, "controller", "velocity", "joint", *METRICS, *_TAIL]


def _fmt(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_csv(path: Path, spec: StudySpec, rows: list[dict[str, Any]]) -> None:
    """``rows`` as CSV (empty cells for NaN), atomically."""
    buf = io.StringIO()
    cols = columns(spec)
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in cols])
    write_text_atomic(path, buf.getvalue())


def _num(v: Any) -> float:
    return math.nan if v is None or v == "" else float(v)


def summarise(rows: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """(controller, velocity) -> per variant: ``variant``, the values, ``rms`` (worst joint's RMS
    error, mrad), ``tv`` (TV(u) summed over joints, V), ``status``, ``reason``."""
    by: dict[tuple[str, str, int], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by[(r["controller"], r["velocity"], int(r["variant"]))].append(r)
    out: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for (c, v, i), rs in by.items():
        ok = all(r["status"] == "ok" for r in rs)
        rms = max(_num(r["rms_error_mrad"]) for r in rs) if ok else math.nan
        tv = sum(_num(r["tv_u_v"]) for r in rs) if ok else math.nan
        out[(c, v)].append(
            {
                "variant": i,
                "rms": rms,
                "tv": tv,
                "status": "ok" if ok else "failed",
                "reason": next((r["reason"] for r in rs if r["reason"]), ""),
                "row": rs[0],
            }
        )
    return out


def _pareto(points: list[tuple[float, float, str]]) -> list[tuple[float, float, str]]:
    """The non-dominated (tv, rms) points (lower is better in both)."""
    pts = sorted(points)
    front, best = [], math.inf
    for tv, rms, name in pts:
        if rms < best:
            front.append((tv, rms, name))
            best = rms
    return front


def _plots(folder: Path, spec: StudySpec, table) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deltaservo.common import write_bytes_atomic

    folder.mkdir(parents=True, exist_ok=True)
    made = []
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    medians = []
    for (c, v), vs in sorted(table.items()):
        ok = [x for x in vs if x["status"] == "ok"]
        if not ok:
            continue
        label = c if len(spec.velocity) == 1 else f"{c}/{v}"
        ax.scatter([x["tv"] for x in ok], [x["rms"] for x in ok], s=14, alpha=0.6, label=label)
        medians.append(
            (float(np.median([x["tv"] for x in ok])), float(np.median([x["rms"] for x in ok])), label)
        )
    front = _pareto(medians)
    if len(front) > 1:
        ax.plot([p[0] for p in front], [p[1] for p in front], "k--", lw=0.8, label="Pareto front (medians)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("TV(u), summed over joints [V]")
    ax.set_ylabel("RMS error, worst joint [mrad]")
    ax.set_title(f"{spec.experiment}: each point one robot variant")
    ax.legend(fontsize=7)
    made.append(_save(fig, folder / "pareto.png", write_bytes_atomic))
    plt.close(fig)
    paths = list(spec.axes)
    if len(paths) >= 2 and spec.samples == 0:  # a heat map needs the grid
        px, py = paths[0], paths[1]
        xs, ys = list(spec.axes[px]), list(spec.axes[py])
        keys = sorted(table)
        fig, axs = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 3.0), squeeze=False)
        for ax, key in zip(axs[0], keys):
            grid = np.full((len(ys), len(xs)), np.nan)
            cells: dict[tuple[int, int], list[float]] = defaultdict(list)
            for x in table[key]:
                row = x["row"]
                if row.get(px) in xs and row.get(py) in ys:
                    cells[(ys.index(row[py]), xs.index(row[px]))].append(x["rms"])
            for (i, j), vals in cells.items():
                grid[i, j] = np.nanmax(vals) if not all(math.isnan(v) for v in vals) else np.nan
            im = ax.imshow(np.log10(grid), origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs], fontsize=6)
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys], fontsize=6)
            ax.set_xlabel(px, fontsize=7)
            ax.set_ylabel(py, fontsize=7)
            ax.set_title("/".join(key) if len(spec.velocity) > 1 else key[0], fontsize=8)
            fig.colorbar(im, ax=ax, label="log10 RMS mrad (worst)")
        fig.tight_layout()
        made.append(_save(fig, folder / "heatmap.png", write_bytes_atomic))
        plt.close(fig)
    return made


def _save(fig, path: Path, write) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write(path, buf.getvalue())
    return path.name


def write_report(folder: Path, spec: StudySpec, rows: list[dict[str, Any]], plots: bool = True) -> None:
    """report.md (and the plots under ``plots/``) of ``rows`` into ``folder``."""
    table = summarise(rows)
    n_var = len({int(r["variant"]) for r in rows})
    lines = [
        f"# Study: {spec.experiment} on the {spec.backend} backend",
        "",
        f"{n_var} robot variants × {len(spec.controllers)} controllers × {len(spec.velocity)} "
        f"estimators; varied: {', '.join(spec.axes) or 'nothing'}"
        + (f" ({spec.samples} seeded draws, seed {spec.seed})" if spec.samples else " (full grid)")
        + ". Controllers designed on the nominal robot, run on every variant. Per variant the "
        "worst joint's RMS error and TV(u) summed over the joints.",
        "",
        "| controller | velocity | ok | failed | median RMS mrad | worst RMS mrad | median TV(u) V |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    worst_lines = [
        "| controller | velocity | worst RMS mrad | TV(u) V | variant |",
        "|---|---|---:|---:|---|",
    ]
    for (c, v), vs in sorted(table.items()):
        ok = [x for x in vs if x["status"] == "ok"]
        med = f"{np.median([x['rms'] for x in ok]):.4g}" if ok else "-"
        tvm = f"{np.median([x['tv'] for x in ok]):.4g}" if ok else "-"
        worst = max(ok, key=lambda x: x["rms"]) if ok else None
        lines.append(
            f"| {c} | {v} | {len(ok)} | {len(vs) - len(ok)} | {med} | {worst['rms']:.4g} | {tvm} |"
            if worst
            else f"| {c} | {v} | 0 | {len(vs)} | - | - | - |"
        )
        if worst:
            vals = ", ".join(f"{p} = {worst['row'].get(p)!r}" for p in spec.axes)
            worst_lines.append(
                f"| {c} | {v} | {worst['rms']:.4g} | {worst['tv']:.4g} | {worst['variant']}: {vals} |"
            )
    lines += ["", "## Worst case per controller", "", *worst_lines]
    failed = [(k, x) for k, vs in sorted(table.items()) for x in vs if x["status"] != "ok"]
    if failed:
        lines += [
            "",
            "## Failed runs",
            "",
            "| controller | velocity | variant | reason |",
            "|---|---|---|---|",
        ]
        lines += [f"| {k[0]} | {k[1]} | {x['variant']} | {x['reason']} |" for k, x in failed[:50]]
        if len(failed) > 50:
            lines.append(f"| … | | | {len(failed) - 50} more in results.csv |")
    if plots:
        made = _plots(folder / "plots", spec, table)
        lines += ["", "## Plots", ""]
        if "pareto.png" in made:
            lines += [
                "RMS error against TV(u), one point per variant:",
                "",
                "![Pareto](plots/pareto.png)",
                "",
            ]
        if "heatmap.png" in made and len(spec.axes) >= 2:
            px, py = list(spec.axes)[:2]
            lines += [
                f"Worst-joint RMS error over {px} × {py} (worst over the other varied parameters):",
                "",
                "![heat map](plots/heatmap.png)",
            ]
    write_text_atomic(folder / "report.md", "\n".join(lines) + "\n")
