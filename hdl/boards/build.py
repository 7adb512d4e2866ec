"""Build a board: Amaranth's platform flow with the yowasp tools (synth extra), then the products.

Written to the output folder, all at once and only when timing is met:
``deltaservo.bin`` (iCE40) or ``deltaservo.bit`` (ECP5), the platform's constraint file
(``deltaservo.pcf`` / ``deltaservo.lpf``), ``pinmap.md``, ``timing.txt`` (nextpnr's Fmax and
critical-path report) and ``report.json`` (nextpnr's machine-readable report).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from deltaservo.hdl.boards.boards import Board
from deltaservo.hdl.boards.top import BoardTop, PinUse

__all__ = [
    "BoardToolMissing",
    "TimingNotMet",
    "BoardBuildFailed",
    "BuildResult",
    "check_tools",
    "build",
    "pinmap_markdown",
]

NAME = "deltaservo"

_TOOLS = {"ice40": ("yosys", "nextpnr-ice40", "icepack"), "ecp5": ("yosys", "nextpnr-ecp5", "ecppack")}


class BoardToolMissing(OSError):
    """The synth extra (yowasp tools) or amaranth-boards is not installed."""


class TimingNotMet(OSError):
    """nextpnr's Fmax is below the requested clock."""


class BoardBuildFailed(OSError):
    """A tool of the flow exited with an error."""


@dataclass(frozen=True)
class BuildResult:
    board: str
    clk_hz: int
    fmax_mhz: float
    files: tuple[str, ...]


def check_tools(board: Board) -> dict[str, str]:
    """Environment overrides pointing Amaranth's flow at the yowasp tools (one-line error if absent)."""
    try:
        board.platform_class()
    except ImportError:
        raise BoardToolMissing(
            "amaranth-boards not installed; install the synthesis tools with: pip install -e .[synth]"
        ) from None
    env = {}
    here = Path(sys.executable).parent
    for tool in _TOOLS[board.family]:
        exe = shutil.which(f"yowasp-{tool}") or (
            str(here / f"yowasp-{tool}") if (here / f"yowasp-{tool}").exists() else None
        )
        if exe is None:
            raise BoardToolMissing(
                f"yowasp-{tool} not found; install the synthesis tools with: pip install -e .[synth]"
            )
        env[tool.upper().replace("-", "_")] = exe
    return env


def pinmap_markdown(board: Board, plan: list[PinUse], clk_hz: int) -> str:
    clock = (
        f"Core clock {clk_hz / 1e6:g} MHz from the {board.osc_hz / 1e6:g} MHz oscillator ({board.osc}) "
        f"through the PLL; reset: {board.reset[0]} {board.reset[1]} and PLL lock."
    )
    lines = [
        f"# {board.name}: pin map",
        "",
        clock,
        "",
        "| core port | dir | header pin | package pin |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| `{u.port}` | {'in' if u.direction == 'i' else 'out'} | {u.label} | {u.package_pin} |"
        for u in plan
    ]
    return "\n".join(lines) + "\n"


def _timing_text(log: str, report: dict, clk_hz: int) -> str:
    # the figures after routing (nextpnr also prints an estimate after placement)
    lines = log.splitlines()
    start = max(
        (i for i, ln in enumerate(lines) if "Routing complete" in ln or "Router2 time" in ln), default=0
    )
    keep, on = [], False
    for line in lines[start:]:
        text = line.split(": ", 1)[-1] if line.startswith("Info:") else line
        if "Max frequency for clock" in line or "Critical path report" in line:
            on = True
        if on:
            keep.append(text)
    fmax = dict(report.get("fmax", {}))
    head = [f"target {clk_hz / 1e6:g} MHz"] + [
        f"{k}: achieved {v['achieved']:.2f} MHz, constraint {v['constraint']:.2f} MHz"
        for k, v in fmax.items()
    ]
    return "\n".join(head + [""] + keep) + "\n"


@contextlib.contextmanager
def _quiet(log: Path) -> Iterator[None]:
    """The flow's tools print to the process's own stdout/stderr: into ``log`` instead, so a
    failure is the one line this module raises."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with open(log, "w") as f:
        os.dup2(f.fileno(), 1)
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])


def build(board: Board, top: BoardTop, out: str, env: dict[str, str], *, seed: int = 1) -> BuildResult:
    """Synthesise, place and route ``top``; write the products to ``out`` only if timing is met."""
    from deltaservo.common import StagedOutput

    plat = board.platform_class()()
    plat.add_resources(top.resources())
    pnr = ["--report", "report.json", "--timing-allow-fail", "--seed", str(seed)]
    plan = plat.prepare(
        top, name=NAME, nextpnr_opts=" ".join(pnr), script_after_read="rename -unescape w:* x:* %d"
    )
    with tempfile.TemporaryDirectory(prefix="deltaservo-board-") as tmp:
        run_env = dict(os.environ) | env
        try:
            with _quiet(Path(tmp) / "flow.log"):
                plan.execute_local(tmp, env=run_env)
        except subprocess.CalledProcessError as exc:  # name the tool's last words
            log = ""
            for f in (f"{NAME}.tim", f"{NAME}.rpt"):
                p = Path(tmp) / f
                if p.exists():
                    log = p.read_text()
            errors = [ln for ln in log.splitlines() if "ERROR" in ln] or [str(exc)]
            raise BoardBuildFailed(f"{board.name} build failed: {errors[-1].strip()}") from None
        work = Path(tmp)
        report = json.loads((work / "report.json").read_text())
        fmax = min(v["achieved"] for v in report["fmax"].values())
        if fmax * 1e6 < top.clk_hz:
            raise TimingNotMet(
                f"{board.name}: timing not met at {top.clk_hz / 1e6:g} MHz (nextpnr Fmax "
                f"{fmax:.1f} MHz, seed {seed}); build with a lower --clk-mhz"
            )
        bit = f"{NAME}.bin" if board.family == "ice40" else f"{NAME}.bit"
        cons = f"{NAME}.pcf" if board.family == "ice40" else f"{NAME}.lpf"
        files = (bit, cons, "pinmap.md", "timing.txt", "report.json")
        with StagedOutput(out, list(files)) as stage:
            shutil.copyfile(work / bit, stage / bit)
            shutil.copyfile(work / cons, stage / cons)
            shutil.copyfile(work / "report.json", stage / "report.json")
            (stage / "pinmap.md").write_text(pinmap_markdown(board, top.plan, top.clk_hz))
            (stage / "timing.txt").write_text(
                _timing_text((work / f"{NAME}.tim").read_text(), report, top.clk_hz)
            )
    return BuildResult(board.name, top.clk_hz, fmax, files)
