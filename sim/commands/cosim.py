"""``deltaservo cosim step|trajectory|trajectory-fast``: an experiment on the generated Verilog (cocotb).

Results (``<out>/<name>/<controller>_cosim.csv``, ``waves.fst`` with ``--waves``, ``logs/`` with
``--keep-logs``) replace the previous ones only when the run succeeded; the simulator's own files
(job, progress, result, results.xml, sim.log) live in a run folder of the build cache, removed
after a successful run and kept, and named, after a failed one.
"""

from __future__ import annotations

__all__ = ["HELP", "add_arguments", "run", "INTERNAL_FILES", "estimate_wall_s"]

#: simulator files of a run: in the build cache's run folder; under ``logs/`` with --keep-logs
INTERNAL_FILES = ("cosim_job.json", "cosim_progress", "cosim_result.json", "results.xml", "sim.log")
#: simulated FPGA cycles per wall second, for the up-front estimate (closed loop, measured on the
#: project's machine: Verilator with PGO about 1.1 M, Icarus about 25 k)
_CYCLES_PER_S = {"verilator": 1.0e6, "icarus": 25e3}


class _CosimFailed(ValueError):
    """The co-simulation failed (reported by the CLI as one line)."""


HELP = (
    "co-simulate an experiment on the generated Verilog (Icarus or Verilator) with the firmware model "
    "and the robot"
)


def add_arguments(parser):
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.runner import add_velocity_argument

    parser.add_argument(
        "name",
        choices=list(EXPERIMENTS),
        help="step (Experiment 1), trajectory (Experiment 2) or trajectory-fast (its 4 Hz stress case)",
    )
    parser.add_argument("--controller", default="mdds", help="one controller (default: %(default)s)")
    add_velocity_argument(parser, 'in the CSV as "velocity"')
    parser.add_argument(
        "--sim", default="verilator", choices=["icarus", "verilator"], help="simulator (default: %(default)s)"
    )
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="simulated seconds, one control period .. the experiment's duration (default: all of it)",
    )
    parser.add_argument(
        "--waves",
        action="store_true",
        help="write waves.fst (GTKWave or Surfer) into the output folder (see docs/cosim.md for sizes)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--compare", action="store_true", help="also run the model backend and compare sample for sample"
    )
    parser.add_argument(
        "--keep-logs",
        action="store_true",
        help="keep the simulator's files (job, result, results.xml, sim.log) in <out>/<name>/logs/",
    )
    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")
    parser.add_argument(
        "--out", default="out/cosim", metavar="DIR", help="output folder (default: %(default)s)"
    )


def estimate_wall_s(duration_s: float, simulator: str) -> float:
    """Rough wall time of the simulated window (the build comes on top, once)."""
    from deltaservo.hdl.regmap import DEFAULT_CLK_HZ

    return duration_s * DEFAULT_CLK_HZ / _CYCLES_PER_S[simulator]


def _validate(args, params):
    """Every option checked before any work: returns the simulated duration in seconds."""
    from deltaservo.common import require_number
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.runner import check_experiment

    # the same time base, laws and estimators as the model backend
    check_experiment(args.name, [args.controller], params, "model", estimator=args.velocity)
    exp = EXPERIMENTS[args.name]
    if args.duration is None:
        return exp.duration_s
    h = params.control_period_s
    return require_number("--duration", args.duration, h, exp.duration_s)


def run(args) -> int:
    import pathlib
    import shutil

    from deltaservo.common import check_output_folder
    from deltaservo.sim.cosim.build import run_dir
    from deltaservo.sim.params import RobotParams, load_params

    params = load_params(args.config) if args.config else RobotParams()
    duration_s = _validate(args, params)
    out = pathlib.Path(args.out) / args.name
    check_output_folder(out)
    owns = [
        f"{args.controller}_cosim.csv",
        "waves.fst",
        "logs",
        *INTERNAL_FILES,
    ]  # internal files: left by older versions
    work = run_dir(f"{args.name}-{args.controller}")
    print(
        f"co-simulating {args.name}/{args.controller} (velocity {args.velocity}) on {args.sim}: "
        f"{duration_s:g} s simulated, estimated "
        f"{estimate_wall_s(duration_s, args.sim):.0f} s after the build (log: {work / 'sim.log'}) ..."
    )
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
        status = _run_staged(args, params, out, owns, work, progress, lambda: bar)
    except _CosimFailed:
        raise  # the run folder stays: the message names its log
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {out}/")
    return status


def _run_staged(args, params, out, owns, work, progress, bar):
    import shutil

    from deltaservo.common import StagedOutput
    from deltaservo.sim import report
    from deltaservo.sim.cosim.build import CosimError
    from deltaservo.sim.cosim.closed_loop import run_cosim

    csv_name = owns[0]
    with StagedOutput(out, owns, label=str(out)) as stage:
        try:
            r = run_cosim(
                args.name,
                args.controller,
                simulator=args.sim,
                duration_s=args.duration,
                config=args.config,
                out_dir=work,
                waves=args.waves,
                progress=progress,
                estimator=args.velocity,
            )
        except CosimError as exc:  # the simulation failed: one line, the log (kept) has the rest
            raise _CosimFailed(str(exc)) from None
        finally:
            if bar() is not None:
                bar().close()
        m = r.meta
        report.write_csv(r, stage / csv_name, velocity=args.velocity)
        if args.waves and (work / "waves.fst").is_file():
            shutil.move(work / "waves.fst", stage / "waves.fst")
        if args.keep_logs:
            (stage / "logs").mkdir()
            for name in INTERNAL_FILES:
                if (work / name).is_file():
                    shutil.copy2(work / name, stage / "logs" / name)
        try:
            print(report.format_table([report.summarize(r, params)]))
        except ValueError:  # a window too short for the experiment's metrics (e.g. before the step)
            print(f"(no metrics for a {r.t_s.size}-sample window)")
        rate = m.cosim.loop_cycles / m.cosim.loop_wall_s if m.cosim.loop_wall_s else 0.0
        print(
            f"{m.cosim.loop_cycles} FPGA cycles in {m.cosim.loop_wall_s:.1f} s "
            f"({rate / 1e3:.0f} k cycles/s), "
            f"{m.cosim.python_wakes} Python wakes, {m.cosim.bus_accesses} bus accesses, "
            f"missed deadlines: {len(m.missed_deadlines)}"
        )
        status = 0
        if args.compare:
            import dataclasses

            import numpy as np

            from deltaservo.sim.experiments import EXPERIMENTS
            from deltaservo.sim.model_loop import run_model

            exp = EXPERIMENTS[args.name]
            if args.duration:
                exp = dataclasses.replace(exp, duration_s=args.duration)
            mod = run_model(exp, args.controller, params, estimator=args.velocity)
            same = (
                np.array_equal(mod.counts, r.counts)
                and np.array_equal(mod.u_v, r.u_v)
                and np.array_equal(mod.meta.plant_voltage_v, m.plant_voltage_v)
            )
            print("model backend: " + ("identical, sample for sample" if same else "DIFFERS"))
            status = 0 if same else 1
    if args.waves:
        w = out / "waves.fst"
        size = w.stat().st_size if w.is_file() else 0
        print(f"waves: {w} ({size / 1e6:.1f} MB, {size / 1e3 / max(r.t_s.size, 1):.0f} kB per simulated ms)")
    return status
