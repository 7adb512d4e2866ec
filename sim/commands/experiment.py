"""``deltaservo experiment NAME``: one of the paper's experiments, pick-place or a CSV path, several
controllers."""

HELP = (
    "run one of the paper's experiments (step, trajectory, or the 4 Hz stress case), the pick-place "
    "cycle or a CSV path and write metrics, CSV, JSON and plots"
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
    parser.add_argument(
        "--controller",
        default="mdds,pid-paper,pid-tuned",
        help="comma-separated controllers (default: %(default)s); see docs/control.md",
    )
    parser.add_argument(
        "--backend",
        default="float",
        choices=["float", "model", "sil", "pil"],
        help="float (reference), model (bit-true DSP + FPGA model), sil (the model with "
        "the generated C firmware's laws, compiled with cc) or pil (that C on an "
        "emulated Cortex-M4); default: %(default)s",
    )
    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")
    from deltaservo.sim.project import add_project_option

    add_project_option(parser)
    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default: %(default)s)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_velocity_argument(parser)


def run(args) -> int:
    from deltaservo.sim import report
    from deltaservo.sim.experiments import resolve
    from deltaservo.sim.pick_place import format_points
    from deltaservo.sim.project import project_from_args
    from deltaservo.sim.runner import parse_controllers, run_experiment

    controllers = parse_controllers(args.controller)
    params = project_from_args(args)  # --project or --config (sim/project.py)
    exp = resolve(args.name, params, path=args.path, cycle_s=args.cycle_s)
    _, summaries = run_experiment(
        args.name,
        controllers,
        params,
        backend=args.backend,
        out_dir=args.out,
        plots=not args.no_plots,
        estimator=args.velocity,
        experiment=exp,
    )
    print(report.format_design(params, report.design_record(params, controllers, exp, args.velocity)))
    print(report.format_table(summaries))
    if exp.kind == "pick-place":
        print(format_points(summaries))
    print(f"wrote {args.out}/{args.name}/")
    return 0
