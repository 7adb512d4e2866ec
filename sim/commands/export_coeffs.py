"""``deltaservo export-coeffs``: the controllers' quantised coefficients for the DSP firmware.

Designs the laws the experiments use (:mod:`deltaservo.sim.controllers`: MDDS with anti-windup,
and the tuned PID, on the joint model at the home pose), quantises them
(:mod:`deltaservo.dsp.coeffs`) for the command word of :mod:`deltaservo.hdl.formats`, and writes
``deltaservo_coeffs.h`` + ``deltaservo_regs.h`` (``--format c``) or ``deltaservo_coeffs.json`` +
``regmap.json`` (``--format json``). The laws are designed and quantised for the ``--velocity``
estimator, whose constants the coefficient file carries too (:mod:`deltaservo.dsp.cheader`).
Everything is validated and rendered before the first file is written; each file is replaced
atomically.
"""

from __future__ import annotations

import argparse

__all__ = ["HELP", "add_arguments", "run", "LAWS", "render_files"]

HELP = "write the controllers' quantised coefficients (C header or JSON) and the register-map header"

#: --controller choice -> (set name, registry name in deltaservo.sim.controllers)
LAWS = {"mdds": ("mdds", "mdds"), "pid": ("pid", "pid-tuned")}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from deltaservo.sim.runner import add_velocity_argument

    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")
    parser.add_argument(
        "--controller",
        choices=["mdds", "pid", "all"],
        default="all",
        help="which law's coefficients (default: %(default)s; pid = the tuned PID)",
    )
    parser.add_argument("--format", choices=["c", "json"], default="c", help="output format (default: c)")
    parser.add_argument(
        "--c1",
        type=float,
        metavar="X",
        help="MDDS manifold slope c1 in 1/s, 0 < c1 < the control rate (default: the paper's 20)",
    )
    add_velocity_argument(parser, "in the coefficient file with the estimator's constants")
    parser.add_argument(
        "-o", "--out", required=True, metavar="DIR", help="output folder (created if missing)"
    )


def _estimator(args, params):
    """The bit-true estimator of ``--velocity`` on the default FPGA build, and its export set."""
    from deltaservo.dsp import coeffs
    from deltaservo.dsp.measure import fixed_estimator
    from deltaservo.hdl.regmap import build_register_map
    from deltaservo.sim.controllers import DEFAULT_ESTIMATOR
    from deltaservo.sim.model_loop import default_edge_timing
    from deltaservo.sim.runner import check_velocity

    velocity = getattr(args, "velocity", None) or DEFAULT_ESTIMATOR
    check_velocity(velocity, "model")
    est = fixed_estimator(velocity, timing=default_edge_timing(params))
    clk_hz = build_register_map().clk_hz
    return velocity, est, coeffs.estimator_set(est, clk_hz, params.control_period_s, params.counts_per_rad)


def _sets(args, params, velocity, meas_formats):
    import dataclasses

    from deltaservo.dsp import coeffs
    from deltaservo.dsp.fixed import SQ
    from deltaservo.hdl import formats as hf
    from deltaservo.sim import controllers
    from deltaservo.sim.experiments import EXPERIMENTS

    cmd_fmt = SQ(hf.COMMAND_BITS - hf.COMMAND_FRAC_BITS, hf.COMMAND_FRAC_BITS)
    fs = hf.COMMAND_FULL_SCALE_V
    names = list(LAWS) if args.controller == "all" else [args.controller]
    sets = []
    for name in names:
        kind, registry = LAWS[name]
        laws = controllers.build(registry, EXPERIMENTS["step"], params, estimator=velocity)
        for j, law in enumerate(laws):
            p = law.params
            if kind == "mdds":
                if args.c1 is not None:
                    p = dataclasses.replace(p, c1_1_s=args.c1)
                sets.append(coeffs.mdds_set(p, j, params.counts_per_rad, cmd_fmt, fs, meas_formats))
            else:
                sets.append(coeffs.pid_set(p, j, params.counts_per_rad, cmd_fmt, fs, meas_formats))
    return sets


def render_files(args, params) -> tuple[dict[str, str], str]:
    """File name -> text of every output, and the quantisation report (nothing written).
    ``--c1`` must lie in (0, control rate): the discrete manifold needs c1·h < 1; ``--velocity``
    (``args.velocity``; absent: the default estimator) a name of ``dsp.measure.ESTIMATORS``."""
    from deltaservo.common import require_number
    from deltaservo.dsp import cheader, coeffs
    from deltaservo.hdl import export
    from deltaservo.hdl.regmap import build_register_map

    if args.c1 is not None:
        require_number("--c1", args.c1, 0, params.timing.control_rate_hz, lo_open=True, hi_open=True)
    velocity, est, est_set = _estimator(args, params)
    sets = _sets(args, params, velocity, est.formats)
    rm = build_register_map(3, sample_rate_hz=float(params.timing.control_rate_hz))
    if args.format == "c":
        files = {
            "deltaservo_coeffs.h": cheader.c_header(sets, est_set),
            "deltaservo_regs.h": export.c_header(rm),
        }
    else:
        files = {
            "deltaservo_coeffs.json": cheader.json_text(sets, est_set),
            "regmap.json": export.json_map(rm),
        }
    return files, coeffs.report(sets)


def run(args) -> int:
    from pathlib import Path

    from deltaservo.common import StagedOutput, check_output_folder, write_text_atomic
    from deltaservo.sim.params import RobotParams, load_params

    params = load_params(args.config) if args.config else RobotParams()
    check_output_folder(args.out)
    files, report = render_files(args, params)
    out = Path(args.out)
    with StagedOutput(out, list(files)) as stage:
        for name, text in files.items():
            write_text_atomic(stage / name, text)
    print(report)
    for name in files:
        print(out / name)
    return 0
