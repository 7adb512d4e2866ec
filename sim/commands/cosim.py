"""``deltaservo cosim step|trajectory``: a paper experiment on the generated Verilog (cocotb)."""

from __future__ import annotations

__all__ = ["HELP", "add_arguments", "run"]


class _CosimFailed(ValueError):
    """The co-simulation failed (reported by the CLI as one line)."""

HELP = "co-simulate an experiment on the generated Verilog (Icarus or Verilator) with the firmware model and the robot"


def add_arguments(parser):
    parser.add_argument("name", choices=["step", "trajectory"], help="experiment 1 (step) or 2 (trajectory)")
    parser.add_argument("--controller", default="mdds", help="one controller (default: %(default)s)")
    parser.add_argument("--sim", default="verilator", choices=["icarus", "verilator"],
                        help="simulator (default: %(default)s)")
    parser.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the whole experiment)")
    parser.add_argument("--waves", action="store_true",
                        help="write waves.fst (GTKWave or Surfer) into the output folder (see docs/cosim.md for sizes)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--compare", action="store_true", help="also run the model backend and compare sample for sample")
    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")
    parser.add_argument("--out", default="out/cosim", metavar="DIR", help="output folder (default: %(default)s)")


def run(args) -> int:
    import pathlib

    from deltaservo.sim import report
    from deltaservo.sim.cosim.build import CosimError
    from deltaservo.sim.cosim.closed_loop import run_cosim
    from deltaservo.sim.params import RobotParams, load_params

    params = load_params(args.config) if args.config else RobotParams()
    out = pathlib.Path(args.out) / args.name
    out.mkdir(parents=True, exist_ok=True)
    print(f"co-simulating {args.name}/{args.controller} on {args.sim} (log: {out / 'sim.log'}) ...")
    bar = None
    progress = None
    if not args.no_progress:
        from tqdm import tqdm

        def progress(done_s, total_s):
            nonlocal bar
            if bar is None:  # the first report: the build and configuration are over
                bar = tqdm(total=round(total_s * 1000), unit="ms", desc="simulated", leave=True)
            bar.update(round(done_s * 1000) - bar.n)
    try:
        r = run_cosim(args.name, args.controller, simulator=args.sim, duration_s=args.duration,
                      config=args.config, out_dir=out, waves=args.waves, progress=progress)
    except CosimError as exc:  # the simulation failed: one line, the log has the rest
        raise _CosimFailed(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    m = r.meta
    report.write_csv(r, out / f"{args.controller}_cosim.csv")
    try:
        print(report.format_table([report.summarize(r, params)]))
    except ValueError:  # a window too short for the experiment's metrics (e.g. before the step)
        print(f"(no metrics for a {r.t_s.size}-sample window)")
    rate = m.cosim.loop_cycles / m.cosim.loop_wall_s if m.cosim.loop_wall_s else 0.0
    print(f"{m.cosim.loop_cycles} FPGA cycles in {m.cosim.loop_wall_s:.1f} s ({rate / 1e3:.0f} k cycles/s), "
          f"{m.cosim.python_wakes} Python wakes, {m.cosim.bus_accesses} bus accesses, "
          f"missed deadlines: {len(m.missed_deadlines)}")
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
                and np.array_equal(mod.meta.plant_voltage_v, m.plant_voltage_v))
        print("model backend: " + ("identical, sample for sample" if same else "DIFFERS"))
        if not same:
            return 1
    if args.waves:
        w = out / "waves.fst"
        size = w.stat().st_size if w.is_file() else 0
        print(f"waves: {w} ({size / 1e6:.1f} MB, {size / 1e3 / max(r.t_s.size, 1):.0f} kB per simulated ms)")
    print(f"wrote {out}/")
    return 0
