"""``deltaservo demo``: the main job on its embedded defaults (what ``make demo`` runs).

1. Verilog for the default FPGA build, with the register map as C header, JSON and Markdown
   (``out/hdl/``, as ``deltaservo hdl generate``).
2. The controllers' fixed-point coefficients for the DSP firmware (``out/firmware/``, as
   ``deltaservo export-coeffs``).
3. Both paper experiments with MDDS, the paper's PID and the tuned PID, on the float reference
   backend and on the bit-true DSP + FPGA model backend: metrics tables, CSV, JSON and plots
   (``out/step/``, ``out/trajectory/``).
4. A short co-simulation of the generated Verilog with the firmware model and the robot, compared
   sample for sample with the model backend (``out/cosim/``), when the co-simulation is available.

Every law of every stage uses the ``--velocity`` estimator (the coefficients are exported for it,
and every experiment output and the co-simulation's CSV record it). Every stage's inputs are
checked before the first one runs (a backend that cannot run that estimator is a one-line
error naming ``--velocity``), and the results are staged beside
``out`` and replace its demo parts (:data:`PARTS`) together only when every stage succeeded.
"""

HELP = "generate the FPGA Verilog, export coefficients, run both paper experiments on both backends"

#: the paper's experiments the demo runs
EXPERIMENT_NAMES = ("step", "trajectory")
#: the entries of the output folder the demo writes (replaced as a whole; others are kept)
PARTS = ("hdl", "firmware", *EXPERIMENT_NAMES, "cosim")


def add_arguments(parser):
    from deltaservo.sim.runner import add_velocity_argument

    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default: %(default)s)")
    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")
    parser.add_argument("--no-cosim", action="store_true", help="skip the closing co-simulation")
    add_velocity_argument(parser, "in every experiment's and the co-simulation's outputs")


def _section(title: str) -> None:
    print(f"\n== {title} " + "=" * max(0, 70 - len(title)))


def run(args) -> int:
    import importlib.util
    import pathlib
    import types

    from deltaservo.common import StagedOutput, check_output_folder, write_text_atomic
    from deltaservo.hdl.generate import render
    from deltaservo.sim import report
    from deltaservo.sim.commands import export_coeffs
    from deltaservo.sim.params import RobotParams, load_params
    from deltaservo.sim.runner import BACKENDS, DEFAULT_CONTROLLERS, check_experiment, run_experiment

    # every stage's inputs are checked (and the small outputs rendered) before any work is done
    params = load_params(args.config) if args.config else RobotParams()
    out = pathlib.Path(args.out)
    check_output_folder(out)
    coeff_files, coeff_report = export_coeffs.render_files(
        types.SimpleNamespace(
            config=args.config, controller="all", format="c", c1=None, velocity=args.velocity
        ),
        params,
    )
    controllers = list(DEFAULT_CONTROLLERS)
    for backend in BACKENDS:
        for name in EXPERIMENT_NAMES:
            check_experiment(name, controllers, params, backend, estimator=args.velocity)
    hdl_texts = render()  # last: it takes seconds
    cosim = not args.no_cosim and importlib.util.find_spec("deltaservo.sim.cosim.demo") is not None

    with StagedOutput(out, list(PARTS)) as stage:
        _section("FPGA: Verilog and register map (deltaservo hdl generate)")
        (stage / "hdl").mkdir()
        for name, text in hdl_texts.items():
            write_text_atomic(stage / "hdl" / name, text)
            print(out / "hdl" / name)

        _section("DSP: fixed-point coefficients (deltaservo export-coeffs)")
        (stage / "firmware").mkdir()
        for name, text in coeff_files.items():
            write_text_atomic(stage / "firmware" / name, text)
        print(coeff_report)
        for name in coeff_files:
            print(out / "firmware" / name)

        for backend in BACKENDS:
            for name in EXPERIMENT_NAMES:
                _section(f"Experiment {name}, {backend} backend")
                _, summaries = run_experiment(
                    name, controllers, params, backend=backend, out_dir=stage, estimator=args.velocity
                )
                print(report.format_table(summaries))

        if cosim:
            from deltaservo.sim.cosim import demo as cosim_demo

            _section("Co-simulation: generated Verilog + firmware model + robot")
            cosim_demo.run(params, stage / "cosim", config=args.config, estimator=args.velocity)
    print(f"\nwrote {out}/")
    return 0
