"""``deltaservo cosim step|trajectory``: a paper experiment on the generated Verilog (cocotb)."""

from __future__ import annotations

__all__ = ["HELP", "add_arguments", "run"]

HELP = "co-simulate an experiment on the generated Verilog (Icarus or Verilator) with the firmware model and the robot"


def add_arguments(parser):
    parser.add_argument("name", choices=["step", "trajectory"], help="experiment 1 (step) or 2 (trajectory)")
    parser.add_argument("--controller", default="mdds", help="one controller (default: %(default)s)")
    parser.add_argument("--sim", default="verilator", choices=["icarus", "verilator"],
                        help="simulator (default: %(default)s)")
    parser.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the whole experiment)")
    parser.add_argument("--waves", action="store_true", help="write waves.fst (GTKWave or Surfer) into the output folder")
    parser.add_argument("--compare", action="store_true", help="also run the model backend and compare sample for sample")
    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")
    parser.add_argument("--out", default="out/cosim", metavar="DIR", help="output folder (default: %(default)s)")


def run(args) -> int:
    import pathlib

    from deltaservo.sim import report
    from deltaservo.sim.cosim.closed_loop import run_cosim
    from deltaservo.sim.params import RobotParams, load_params

    params = load_params(args.config) if args.config else RobotParams()
    out = pathlib.Path(args.out) / args.name
    out.mkdir(parents=True, exist_ok=True)
    print(f"co-simulating {args.name}/{args.controller} on {args.sim} (progress in {out / 'sim.log'}) ...")
    r = run_cosim(args.name, args.controller, simulator=args.sim, duration_s=args.duration,
                  config=args.config, out_dir=out, waves=args.waves)
    m = r.meta
    report.write_csv(r, out / f"{args.controller}_cosim.csv")
    try:
        print(report.format_table([report.summarize(r, params)]))
    except ValueError:  # a window too short for the experiment's metrics (e.g. before the step)
        print(f"(no metrics for a {r.t_s.size}-sample window)")
    rate = m["loop_cycles"] / m["loop_wall_s"] if m["loop_wall_s"] else 0.0
    print(f"{m['loop_cycles']} FPGA cycles in {m['loop_wall_s']:.1f} s ({rate / 1e3:.0f} k cycles/s), "
          f"{m['python_wakes']} Python wakes, {m['bus_accesses']} bus accesses, "
          f"missed deadlines: {len(m['missed_deadlines'])}")
    if args.compare:
        import dataclasses

        import numpy as np

        from deltaservo.sim.experiments import EXPERIMENTS
        from deltaservo.sim.model_loop import run_model

        exp = EXPERIMENTS[args.name]
        if args.duration:
            exp = dataclasses.replace(exp, duration_s=args.duration)
        mod = run_model(exp, args.controller, params)
        same = (np.array_equal(mod.counts, r.counts) and np.array_equal(mod.u_v, r.u_v)
                and np.array_equal(mod.meta["plant_voltage_v"], m["plant_voltage_v"]))
        print("model backend: " + ("identical, sample for sample" if same else "DIFFERS"))
        if not same:
            return 1
    if args.waves:
        print(f"waves: {out / 'waves.fst'}")
    print(f"wrote {out}/")
    return 0
