"""``deltaservo hdl``: generate Verilog and register exports, print the register map, estimate size/Fmax."""

from __future__ import annotations

import argparse

__all__ = ["HELP", "add_arguments", "run"]

HELP = (
    "FPGA core: generate Verilog + register map (generate), print an export (regmap), "
    "synthesis figures (report), formal proofs (prove), board bitstreams (build)"
)

_DEVICES = ("ice40-up5k", "ice40-hx8k", "ecp5-25k")
_FORMATS = ("markdown", "c", "json")


def _build_options(p: argparse.ArgumentParser) -> None:
    # defaults None: the project's [build] (sim/project.py; without --project: 3, 50 MHz, both)
    p.add_argument("--axes", type=int, help="number of axes, 1..8 (default: the project's, 3)")
    p.add_argument("--clk-hz", type=int, help="sync clock in Hz (default: the project's, 50000000)")
    p.add_argument("--output", help="command outputs: dac, pwm or both (default: the project's, both)")
    p.add_argument(
        "--sample-rate-hz",
        type=float,
        help="reset strobe rate in Hz (default: the project's timing.control_rate_hz, 1000)",
    )
    p.add_argument("--pwm-hz", type=float, help="reset PWM frequency in Hz (default: the project's, 20000)")
    p.add_argument("--bus", help="host interface: wishbone or spi (default: the project's, wishbone)")
    from deltaservo.sim.project import add_project_option

    add_project_option(p)


def _from_project(args) -> None:
    """Fill the build options not given from the project's [build] (the command line wins)."""
    from deltaservo.sim.project import project_from_args

    project = project_from_args(args)
    b = project.build
    for name, value in (
        ("axes", b.axes),
        ("clk_hz", b.clk_hz),
        ("output", b.output),
        ("sample_rate_hz", float(project.timing.control_rate_hz)),
        ("pwm_hz", float(b.pwm_hz)),
        ("bus", b.bus),
    ):
        if getattr(args, name) is None:
            setattr(args, name, value)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="hdl_command", metavar="ACTION", required=True)
    gen = sub.add_parser("generate", help="write Verilog, C header, registers.md and regmap.json to a folder")
    _build_options(gen)
    gen.add_argument("-o", "--out", required=True, help="output folder (created if missing)")
    reg = sub.add_parser("regmap", help="print (or write) one register-map export")
    _build_options(reg)
    reg.add_argument("--format", choices=_FORMATS, default="markdown")
    reg.add_argument("-o", "--out", help="file to write (default: standard output)")
    rep = sub.add_parser("report", help="synthesise with yowasp yosys/nextpnr; print LUT/FF use and Fmax")
    _build_options(rep)
    rep.add_argument("--device", choices=_DEVICES, default="ice40-up5k")
    rep.add_argument("--freq-mhz", type=float, default=50.0, help="nextpnr target frequency (default 50)")
    rep.add_argument("--seed", type=int, default=1, help="nextpnr placement seed (default 1)")
    rep.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="place and route with seeds SEED .. SEED + N - 1 and print the Fmax spread (default 1)",
    )
    rep.add_argument("--keep", help="keep the synthesis files in this folder")
    from deltaservo.sim.commands import hdl_build, hdl_prove

    hdl_prove.add_arguments(
        sub.add_parser("prove", help="prove the cores' properties (k-induction, SymbiYosys)")
    )
    hdl_build.add_arguments(sub.add_parser("build", help="bitstream, pin map and timing report for a board"))


def _params(args) -> dict:
    return {
        "n_axes": args.axes,
        "clk_hz": args.clk_hz,
        "output": args.output,
        "sample_rate_hz": args.sample_rate_hz,
        "pwm_frequency_hz": args.pwm_hz,
        "bus": args.bus,
    }


def _validate(args) -> None:
    """The build options against the core's own limits, named as typed (the core checks them
    again, by their Python names)."""
    from deltaservo.common import require_int, require_number
    from deltaservo.hdl.regmap import MAX_AXES, MIN_PWM_TOP_CYCLES, OUTPUT_KINDS

    require_int("--axes", args.axes, 1, MAX_AXES)
    clk = require_int("--clk-hz", args.clk_hz, 1_000_000, (1 << 32) - 1)  # CLK_HZ is a 32-bit register
    if args.output not in OUTPUT_KINDS:
        raise ValueError(f"--output must be one of {', '.join(OUTPUT_KINDS)}, not {args.output!r}")
    from deltaservo.hdl.top import BUS_KINDS

    if args.bus not in BUS_KINDS:
        raise ValueError(f"--bus must be one of {', '.join(BUS_KINDS)}, not {args.bus!r}")
    # the 32-bit strobe counter holds 2 .. 2**32 - 1 cycles per sample
    try:
        require_number("--sample-rate-hz", args.sample_rate_hz, clk / ((1 << 32) - 1), clk / 2)
    except ValueError as exc:
        raise ValueError(
            f"{exc} (2 .. 2**32 - 1 cycles of the 32-bit strobe counter at --clk-hz {clk})"
        ) from None
    if args.output in ("pwm", "both"):  # the 16-bit PWM counter, with 8-bit duty resolution at least
        try:
            require_number(
                "--pwm-hz", args.pwm_hz, clk / (2 * ((1 << 16) - 1)), clk / (2 * MIN_PWM_TOP_CYCLES)
            )
        except ValueError as exc:
            raise ValueError(
                f"{exc} (the 16-bit PWM counter with 8-bit duty resolution at --clk-hz {clk})"
            ) from None
    if args.hdl_command == "report":
        require_number("--freq-mhz", args.freq_mhz, 0, 1000, lo_open=True)
        require_int("--seed", args.seed, 0, (1 << 31) - 1)
        require_int("--seeds", args.seeds, 1, MAX_SEEDS)


#: most place-and-route runs of one ``hdl report`` (about a minute each)
MAX_SEEDS = 20


def run(args) -> int:
    from pathlib import Path

    from deltaservo.common import StagedOutput, check_output_folder, write_text_atomic
    from deltaservo.hdl import generate as gen

    if args.hdl_command in ("prove", "build"):  # their own modules (sim/commands/hdl_*.py)
        from deltaservo.sim.commands import hdl_build, hdl_prove

        return {"prove": hdl_prove, "build": hdl_build}[args.hdl_command].run(args)
    _from_project(args)
    _validate(args)
    if args.hdl_command == "generate":
        check_output_folder(args.out)
        texts = gen.render(**_params(args))
        with StagedOutput(args.out, list(texts)) as stage:
            for name, text in texts.items():
                write_text_atomic(stage / name, text)
        for name in texts:
            print(Path(args.out) / name)
        return 0
    if args.hdl_command == "regmap":
        from deltaservo.hdl import export
        from deltaservo.hdl.regmap import build_register_map

        p = _params(args)
        bus = p.pop("bus")
        rm = build_register_map(p.pop("n_axes"), p.pop("clk_hz"), p.pop("output"), **p)
        text = {"markdown": export.markdown, "c": export.c_header, "json": export.json_map}[args.format](
            rm, bus
        )
        if args.out:
            write_text_atomic(args.out, text)
        else:
            print(text, end="")
        return 0
    if args.seeds > 1:  # 6 seeds took 4 min 37 s on the project's machine (docs/performance.md)
        estimate_min = (30 + 45 * args.seeds) / 60
        print(
            f"synthesis, then place and route with {args.seeds} seeds: estimated {estimate_min:.0f} min",
            flush=True,
        )
    reports = gen.synth_reports(
        args.device,
        target_mhz=args.freq_mhz,
        work_dir=args.keep,
        seed=args.seed,
        seeds=args.seeds,
        **_params(args),
    )
    print("\n".join(reports[0].lines() + (gen.seed_spread_lines(reports) if len(reports) > 1 else [])))
    return 0
