"""``deltaservo demo``: the main job on its embedded defaults (what ``make demo`` runs)."""

HELP = "run both paper experiments with MDDS and PID, print the metrics and write plots and data"


def add_arguments(parser):
    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default: %(default)s)")
    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")


def run(args) -> int:
    from deltaservo.sim import report
    from deltaservo.sim.params import RobotParams, load_params
    from deltaservo.sim.runner import DEFAULT_CONTROLLERS, run_experiment

    params = load_params(args.config) if args.config else RobotParams()
    for name in ("step", "trajectory"):
        _, summaries = run_experiment(name, list(DEFAULT_CONTROLLERS), params, out_dir=args.out)
        print(report.format_table(summaries))
        print()
    print(f"wrote {args.out}/")
    return 0
