"""``deltaservo identify``: first-order servo model (a, b) from a voltage step, recorded or simulated."""

import math

HELP = "identify a joint's first-order servo model b/(s+a) from a voltage step (CSV file or --simulate)"

#: longest --duration-s: the first-order model holds near the home pose; a 2 V step turns the joint
#: at about 1.9 rad/s, so after 0.5 s it is ~0.9 rad away and the fit is 19 % off the linearised
#: model (at 1 s the arm has fallen through the workspace and the fit fails)
MAX_DURATION_S = 0.5


def add_arguments(parser):
    parser.add_argument(
        "csv", nargs="?", metavar="FILE.csv", help="step record with columns time_s,command_v,encoder_counts"
    )
    parser.add_argument(
        "--simulate",
        action="store_true",
        help="step the simulated robot (+ and - step, averaged) instead of reading a file",
    )
    parser.add_argument(
        "--joint", type=int, default=1, metavar="N", help="joint 1-3 for --simulate (default: %(default)s)"
    )
    parser.add_argument(
        "--step-v",
        type=float,
        default=2.0,
        metavar="V",
        help="step size in volts for --simulate, up to the command limit (default: %(default)s)",
    )
    parser.add_argument(
        "--duration-s",
        type=float,
        default=0.15,
        metavar="S",
        help=f"record length after the step for --simulate, at most {MAX_DURATION_S:g} s "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--counts-per-rad",
        type=float,
        metavar="X",
        help="encoder counts per joint radian for FILE.csv (default: from the robot parameters)",
    )
    parser.add_argument("--config", metavar="FILE", help="robot parameters (TOML, see docs/robot.md)")


def _method_lines(result):
    lines = []
    for name, m in (("least squares", result.least_squares), ("two-index", result.two_index)):
        lines.append(
            f"  {name:13s}  a = {m.a_1_s:8.3f} 1/s  b = {m.b_rad_s2_v:8.3f} rad/(s^2 V)  "
            f"tau = {1e3 * m.tau_s:7.3f} ms  K = {m.gain_rad_s_v:7.4f} rad/(s V)  "
            f"R2(velocity) = {m.r_squared:.5f}  RMS = {m.rms_residual_rad_s:.3g} rad/s, "
            f"{1e6 * m.rms_residual_rad:.3g} urad"
        )
    return lines


def _validate(args, params) -> None:
    """Every numeric option within what the model and the encoder allow, before any work."""
    from deltaservo.common import require_int, require_number
    from deltaservo.sim.params import MAX_COUNTS_PER_REV

    if args.counts_per_rad is not None:  # a joint turn must fit the 32-bit position counter
        require_number(
            "--counts-per-rad", args.counts_per_rad, 0, MAX_COUNTS_PER_REV / (2 * math.pi), lo_open=True
        )
    if args.simulate:
        require_int("--joint", args.joint, 1, 3)
        require_number("--step-v", args.step_v, 0, params.drive.command_limit_v, lo_open=True)
        require_number("--duration-s", args.duration_s, 0, MAX_DURATION_S, lo_open=True)


def run(args) -> int:
    from deltaservo.sim import identify
    from deltaservo.sim.params import RobotParams, load_params

    params = load_params(args.config) if args.config else RobotParams()
    if args.simulate == (args.csv is not None):
        raise ValueError(
            "give either FILE.csv or --simulate, not " + ("both" if args.simulate else "neither")
        )
    _validate(args, params)
    if args.csv is not None:
        cpr = args.counts_per_rad if args.counts_per_rad is not None else params.counts_per_rad
        data = identify.load_step_csv(args.csv)
        result = identify.identify_step(*data, cpr)
        print(
            f"{args.csv}: step of {result.step_v:g} V at t = {result.step_time_s:g} s, "
            f"{data.t_s.size} samples, {cpr:g} counts/rad, noise ratio {result.noise_ratio:.3g}"
        )
        print("\n".join(_method_lines(result)))
        return 0

    from deltaservo.sim.dynamics import joint_first_order_model

    joint = args.joint - 1
    result = identify.identify_joint(params, joint=joint, step_v=args.step_v, duration_s=args.duration_s)
    a_model, b_model = joint_first_order_model(params)
    print(
        f"simulated joint {args.joint}: steps of ±{args.step_v:g} V for {args.duration_s:g} s "
        "from the home pose"
    )
    for label, r in (("+ step", result.positive), ("- step", result.negative)):
        print(label)
        print("\n".join(_method_lines(r)))
    print(
        f"mean (least squares)  a = {result.a_1_s:.3f} 1/s  b = {result.b_rad_s2_v:.3f} rad/(s^2 V)  "
        f"tau = {1e3 / result.a_1_s:.3f} ms  K = {result.b_rad_s2_v / result.a_1_s:.4f} rad/(s V)"
    )
    print(
        f"mean (two-index)      a = {result.two_index_a_1_s:.3f} 1/s  "
        f"b = {result.two_index_b_rad_s2_v:.3f} rad/(s^2 V)"
    )
    print(
        f"linearised model      a = {a_model[joint]:.3f} 1/s  b = {b_model[joint]:.3f} rad/(s^2 V)  "
        f"(error {100 * (result.a_1_s / a_model[joint] - 1):+.2f} %, "
        f"{100 * (result.b_rad_s2_v / b_model[joint] - 1):+.2f} %)"
    )
    return 0
