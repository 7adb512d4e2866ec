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
"""

HELP = "generate the FPGA Verilog, export coefficients, run both paper experiments on both backends"


def add_arguments(parser):
    parser.add_argument("--out", default="out", metavar="DIR", help="output folder (default: %(default)s)")
    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")
    parser.add_argument("--no-cosim", action="store_true", help="skip the closing co-simulation")


def _section(title: str) -> None:
    print(f"\n== {title} " + "=" * max(0, 70 - len(title)))


def run(args) -> int:
    import pathlib
    import types

    from deltaservo.sim import report
    from deltaservo.sim.commands import export_coeffs
    from deltaservo.sim.params import RobotParams, load_params
    from deltaservo.sim.runner import DEFAULT_CONTROLLERS, run_experiment

    params = load_params(args.config) if args.config else RobotParams()
    out = pathlib.Path(args.out)

    _section("FPGA: Verilog and register map (deltaservo hdl generate)")
    from deltaservo.hdl.generate import generate

    for path in generate(out / "hdl"):
        print(path)

    _section("DSP: fixed-point coefficients (deltaservo export-coeffs)")
    export_coeffs.run(types.SimpleNamespace(config=args.config, controller="all", format="c", c1=None,
                                            out=str(out / "firmware")))

    for backend in ("float", "model"):
        for name in ("step", "trajectory"):
            _section(f"Experiment {name}, {backend} backend")
            _, summaries = run_experiment(name, list(DEFAULT_CONTROLLERS), params, backend=backend,
                                          out_dir=out)
            print(report.format_table(summaries))

    if not args.no_cosim:
        import importlib.util

        if importlib.util.find_spec("deltaservo.sim.cosim.demo") is not None:
            from deltaservo.sim.cosim import demo as cosim_demo

            _section("Co-simulation: generated Verilog + firmware model + robot")
            cosim_demo.run(params, out / "cosim", config=args.config)
    print(f"\nwrote {out}/")
    return 0
