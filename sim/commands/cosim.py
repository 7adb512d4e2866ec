"""``deltaservo cosim NAME``: an experiment (a paper's, pick-place or a CSV path) on the generated
Verilog (cocotb).

Results (``<out>/<name>/<controller>_cosim.csv``, ``waves.fst`` + ``waves.gtkw`` with ``--waves``,
``logs/`` with ``--keep-logs``) replace the previous ones only when the run succeeded; the
simulator's own files (job, progress, result, results.xml, sim.log) live in a run folder of the
build cache, removed after a successful run and kept, and named, after a failed one.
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
    from deltaservo.sim.runner import add_reference_arguments, add_velocity_argument

    parser.add_argument(
        "name",
        choices=list(EXPERIMENTS),
        help="step (Experiment 1), trajectory (Experiment 2), trajectory-fast (its 4 Hz stress case), "
        "pick-place (the Adept cycle) or path (a reference from --path FILE.csv); docs/paths.md",
    )
    add_reference_arguments(parser)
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
        help="write waves.fst and a GTKWave save file waves.gtkw into the output folder "
        "(cost per scope: docs/cosim.md, Waves)",
    )
    parser.add_argument(
        "--waves-scope",
        metavar="SCOPE",
        help="what --waves traces: top (testbench pins only), axis (plus decoders, command, "
        "outputs, safety), all, or a depth N (default: all; implies --waves)",
    )
    parser.add_argument(
        "--waves-from-ms",
        type=float,
        metavar="MS",
        help="start tracing at this simulated time (default: 0; implies --waves)",
    )
    parser.add_argument(
        "--waves-to-ms",
        type=float,
        metavar="MS",
        help="stop tracing at this simulated time (default: the end; implies --waves)",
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
    from deltaservo.sim.project import add_project_option

    add_project_option(parser)
    parser.add_argument(
        "--out", default="out/cosim", metavar="DIR", help="output folder (default: %(default)s)"
    )


def estimate_wall_s(duration_s: float, simulator: str, clk_hz: int | None = None) -> float:
    """Rough wall time of the simulated window at ``clk_hz`` (default: the default build's clock;
    the build comes on top, once)."""
    from deltaservo.hdl.regmap import DEFAULT_CLK_HZ

    return duration_s * (clk_hz or DEFAULT_CLK_HZ) / _CYCLES_PER_S[simulator]


def _validate(args, params):
    """Every option checked before any work: returns the experiment (with its --path or
    --cycle-s) and the simulated duration in seconds."""
    from deltaservo.common import require_number
    from deltaservo.sim.experiments import resolve
    from deltaservo.sim.runner import check_experiment

    exp = resolve(args.name, params, path=args.path, cycle_s=args.cycle_s)
    # the same time base, laws and estimators as the model backend
    check_experiment(args.name, [args.controller], params, "model", estimator=args.velocity, experiment=exp)
    if args.duration is None:
        return exp, exp.duration_s
    h = params.control_period_s
    return exp, require_number("--duration", args.duration, h, exp.duration_s)


def _waves_options(args, duration_s: float):
    """The waves options (None without any waves option), checked against the run's duration."""
    from deltaservo.common import require_number
    from deltaservo.sim.cosim.waves import WavesOptions, parse_scope

    given = (args.waves_scope, args.waves_from_ms, args.waves_to_ms)
    if not args.waves and all(v is None for v in given):
        return None
    try:
        scope = parse_scope(args.waves_scope if args.waves_scope is not None else "all")
    except ValueError:
        raise ValueError(
            f"--waves-scope must be top, axis, all or a depth >= 1, not {args.waves_scope!r}"
        ) from None
    run_ms = duration_s * 1e3
    lo = hi = None
    if args.waves_from_ms is not None:
        lo = require_number("--waves-from-ms", args.waves_from_ms, 0.0, run_ms, hi_open=True)
    if args.waves_to_ms is not None:
        hi = require_number("--waves-to-ms", args.waves_to_ms, lo or 0.0, run_ms, lo_open=True)
    return WavesOptions(scope, None if lo is None else lo / 1e3, None if hi is None else hi / 1e3)


def run(args) -> int:
    import pathlib
    import shutil

    from deltaservo.common import check_output_folder
    from deltaservo.sim import report
    from deltaservo.sim.cosim.build import run_dir
    from deltaservo.sim.project import project_from_args

    params = project_from_args(args)  # --project or --config (sim/project.py)
    exp, duration_s = _validate(args, params)
    waves = _waves_options(args, duration_s)
    out = pathlib.Path(args.out) / args.name
    check_output_folder(out)
    owns = [
        f"{args.controller}_cosim.csv",
        "waves.fst",
        "waves.gtkw",
        "logs",
        *INTERNAL_FILES,
    ]  # internal files: left by older versions
    work = run_dir(f"{args.name}-{args.controller}")
    print(report.format_design(params, report.design_record(params, [args.controller], exp, args.velocity)))
    print(
        f"co-simulating {args.name}/{args.controller} (velocity {args.velocity}) on {args.sim}: "
        f"{duration_s:g} s simulated, estimated "
        f"{estimate_wall_s(duration_s, args.sim, params.build.clk_hz):.0f} s after the build "
        f"(log: {work / 'sim.log'}) ..."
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
        status = _run_staged(args, params, exp, out, owns, work, progress, lambda: bar, waves)
    except _CosimFailed:
        raise  # the run folder stays: the message names its log
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {out}/")
    return status


def _run_staged(args, params, exp, out, owns, work, progress, bar, waves):
    import shutil

    from deltaservo.common import StagedOutput
    from deltaservo.sim import report
    from deltaservo.sim.cosim.build import CosimError
    from deltaservo.sim.cosim.closed_loop import run_cosim

    csv_name = owns[0]
    with StagedOutput(out, owns, label=str(out)) as stage:
        try:
            r = run_cosim(
                exp,
                args.controller,
                simulator=args.sim,
                duration_s=args.duration,
                project=params,  # --project or --config, with its build and design
                out_dir=work,
                waves=waves or False,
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
        for name in ("waves.fst", "waves.gtkw"):
            if waves is not None and (work / name).is_file():
                shutil.move(work / name, stage / name)
        if args.keep_logs:
            (stage / "logs").mkdir()
            for name in INTERNAL_FILES:
                if (work / name).is_file():
                    shutil.copy2(work / name, stage / "logs" / name)
        try:
            summary = report.summarize(r, params)
            print(report.format_table([summary]))
            print(f"(metrics over the simulated window, {r.t_s.size * params.control_period_s:g} s)")
            if exp.kind == "pick-place":
                from deltaservo.sim.experiments import extra_metrics
                from deltaservo.sim.pick_place import format_points

                print(format_points([summary | extra_metrics(exp, r, params)]))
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

            from deltaservo.sim.model_loop import run_model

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
    if waves is not None:
        w = out / "waves.fst"
        size = w.stat().st_size if w.is_file() else 0
        lo_s = waves.from_s or 0.0
        hi_s = waves.to_s if waves.to_s is not None else r.t_s.size * params.control_period_s
        ms = max((hi_s - lo_s) * 1e3, 1e-9)
        print(
            f"waves: {w} (scope {waves.scope}, {lo_s * 1e3:g}..{hi_s * 1e3:g} ms: {size / 1e6:.1f} MB, "
            f"{size / 1e3 / ms:.0f} kB per traced ms); open with: gtkwave {w} {out / 'waves.gtkw'}"
        )
    return status
