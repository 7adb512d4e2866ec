"""``deltaservo hdl build --board``: bitstream, pin map and timing report (docs/boards.md).

Every option is checked first (board, PLL clock, core parameters, pins, tools): a bad one is one
line and nothing is written. Place and route takes minutes; when nextpnr's Fmax is below the
clock the build fails with one line and writes nothing.
"""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--board", required=True, help="icebreaker or ulx3s-25f")
    p.add_argument("-o", "--out", required=True, help="output folder (created if missing)")
    p.add_argument(
        "--clk-mhz", type=float, help="core clock from the PLL (default: the board's, docs/boards.md)"
    )
    p.add_argument("--axes", type=int, default=3, help="number of axes, 1..8 (default 3)")
    p.add_argument(
        "--output", help="command outputs: dac, pwm or both (default: dac on icebreaker, both on ulx3s-25f)"
    )
    p.add_argument("--seed", type=int, default=1, help="nextpnr placement seed (default 1)")


def run(args) -> int:
    from deltaservo.common import check_output_folder, require_int, require_number
    from deltaservo.hdl.boards.boards import board
    from deltaservo.hdl.boards.build import build, check_tools
    from deltaservo.hdl.boards.pll import ecp5_pll, ice40_pll
    from deltaservo.hdl.boards.top import BoardTop, make_core
    from deltaservo.hdl.regmap import MAX_AXES, OUTPUT_KINDS

    b = board(args.board)
    clk_hz = b.clk_hz
    if args.clk_mhz is not None:
        require_number("--clk-mhz", args.clk_mhz, 1, 500)
        clk_hz = round(args.clk_mhz * 1e6)
    require_int("--axes", args.axes, 1, MAX_AXES)
    require_int("--seed", args.seed, 0, (1 << 31) - 1)
    output = args.output or b.default_output
    if output not in OUTPUT_KINDS:
        raise ValueError(f"--output must be one of {', '.join(OUTPUT_KINDS)}, not {output!r}")
    (ice40_pll if b.family == "ice40" else ecp5_pll)(b.osc_hz, clk_hz)  # before building anything
    env = check_tools(b)  # after the options (a bad one is named even without the synth extra), before
    # any core exists (one not elaborated would warn UnusedElaboratable)
    core = make_core(args.axes, clk_hz, output)
    top = BoardTop(b, core, clk_hz)  # the PLL setting and the pins, checked here
    check_output_folder(args.out)
    print(
        f"{b.name}: {args.axes} axes ({output}) at {clk_hz / 1e6:g} MHz; synthesis and place and route "
        "take a few minutes",
        flush=True,
    )
    result = build(b, top, args.out, env, seed=args.seed)
    print(f"timing met: nextpnr Fmax {result.fmax_mhz:.1f} MHz at {clk_hz / 1e6:g} MHz (seed {args.seed})")
    for name in result.files:
        print(f"{args.out}/{name}")
    return 0
