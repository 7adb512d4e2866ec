"""``deltaservo study``: a robustness study over robot variants (docs/study.md)."""

HELP = "run a controller study over robot variants from a TOML spec (resumable; local or Dask)"


def add_arguments(parser):
    parser.add_argument("spec", metavar="SPEC.toml", help="the study spec (docs/study.md)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (resumed if it exists)")
    parser.add_argument(
        "--workers", type=int, default=1, metavar="N", help="local processes (default: %(default)s)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="run on a Dask distributed cluster at this address instead of local processes",
    )
    parser.add_argument(
        "--batch",
        type=int,
        default=1,
        metavar="N",
        help="float backend: step up to N variants of one controller together (batch backend; "
        "faster from about N = 64; default: %(default)s, one at a time)",
    )
    parser.add_argument("--no-plots", action="store_true", help="write the tables only")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def run(args) -> int:
    from deltaservo.sim.study import run_study

    if args.scheduler is not None and args.workers != 1:
        raise ValueError("--workers and --scheduler exclude each other (the cluster has its own workers)")
    rows = run_study(
        args.spec,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        batch=args.batch,
        plots=not args.no_plots,
        progress=not args.quiet,
    )
    failed = sum(1 for r in rows if r["status"] != "ok") // 3
    if not args.quiet:
        print(f"study: {len(rows) // 3} runs, {failed} failed; results in {args.out}/results.csv, report.md")
    return 0
