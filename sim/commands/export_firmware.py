"""``deltaservo export-firmware``: the servo firmware in C99, generated from the bit-true model.

Builds the axes the model backend runs for ``--controller`` (designed for ``--experiment``'s start
pose, as ``experiment --backend model`` does), translates their estimators and laws to C
(:mod:`deltaservo.firmware_model.firmware_c`) and writes ``deltaservo_control.h`` /
``deltaservo_control.c`` with the headers they include (``deltaservo_coeffs.h``,
``deltaservo_regs.h``). Everything is generated before the first file is written; each file is
staged and replaced together (``deltaservo.common.StagedOutput``). docs/firmware-c.md explains the output.
"""

from __future__ import annotations

import argparse

__all__ = ["HELP", "add_arguments", "run"]

HELP = "write the servo firmware (laws, estimators, interrupt) as C99 generated from the bit-true model"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--controller",
        default="mdds",
        metavar="NAME",
        help="the controller of every axis (default: %(default)s; see docs/control.md)",
    )
    parser.add_argument(
        "--experiment",
        default="step",
        metavar="NAME",
        help="experiment whose start pose the laws are designed for (default: %(default)s)",
    )
    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")
    from deltaservo.sim.project import add_project_option

    add_project_option(parser)
    parser.add_argument(
        "-o", "--out", required=True, metavar="DIR", help="output folder (created if missing)"
    )


def run(args) -> int:
    from pathlib import Path

    from deltaservo.common import StagedOutput, check_output_folder, write_text_atomic
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.model_loop import build_loop
    from deltaservo.sim.project import project_from_args
    from deltaservo.sim.runner import validate_controllers
    from deltaservo.sim.sil import firmware_files

    if args.experiment not in EXPERIMENTS:
        raise ValueError(
            f"--experiment: unknown experiment {args.experiment!r}; choose from {', '.join(EXPERIMENTS)}"
        )
    params = project_from_args(args)  # --project or --config (sim/project.py)
    check_output_folder(args.out)
    try:
        validate_controllers([args.controller])
        files = firmware_files(build_loop(EXPERIMENTS[args.experiment], args.controller, params))
    except ValueError as exc:  # unknown, without a fixed-point law, or not expressible in C
        raise ValueError(f"--controller {args.controller}: {exc}") from None
    from deltaservo.sim import report

    print(report.format_design(params, report.design_record(params, [args.controller], args.experiment)))
    out = Path(args.out)
    with StagedOutput(out, list(files)) as stage:  # all four files or none (as export-coeffs)
        for name, text in files.items():
            write_text_atomic(stage / name, text)
    for name in files:
        print(out / name)
    return 0
