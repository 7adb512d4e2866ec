"""``deltaservo experiment step|trajectory``: one of the paper's experiments, several controllers."""

HELP = (
    "run one of the paper's experiments (step, trajectory, or the 4 Hz stress case) and write metrics, "
    "CSV, JSON and plots"
)


def add_arguments(parser):
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.runner import add_velocity_argument

    parser.add_argument(
        "name",
        choices=list(EXPERIMENTS),
        help="step (Experiment 1), trajectory (Experiment 2) or trajectory-fast (its 4 Hz stress case)",
    )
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
    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default: %(default)s)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_velocity_argument(parser)


def run(args) -> int:
    from deltaservo.sim import report
    from deltaservo.sim.params import RobotParams, load_params
    from deltaservo.sim.runner import parse_controllers, run_experiment

    controllers = parse_controllers(args.controller)
    params = load_params(args.config) if args.config else RobotParams()
    _, summaries = run_experiment(
        args.name,
        controllers,
        params,
        backend=args.backend,
        out_dir=args.out,
        plots=not args.no_plots,
        estimator=args.velocity,
    )
    print(report.format_table(summaries))
    print(f"wrote {args.out}/{args.name}/")
    return 0
