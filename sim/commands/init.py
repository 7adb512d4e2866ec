"""``deltaservo init [FILE]``: write a commented project file holding every default.

The values come from the dataclasses of :mod:`deltaservo.sim.params` and
:mod:`deltaservo.sim.project` (their one home); the comments (ranges, units, meaning) are
:data:`COMMENTS`. An existing file is refused unless ``--force``.
"""

from __future__ import annotations

import argparse

__all__ = ["HELP", "add_arguments", "run", "project_text", "COMMENTS", "DEFAULT_FILE"]

HELP = "write a commented project file (robot, FPGA build, controller design) with every default"

#: file written when none is named
DEFAULT_FILE = "deltaservo.toml"

#: table -> (comment, {key: comment}); every key of the project has one
COMMENTS: dict[str, tuple[str, dict[str, str]]] = {
    "": ("", {"gravity_m_s2": ">= 0, m/s^2, acts along -z of the base frame"}),
    "geometry": (
        "link lengths, m, all in (0, 2]; Lb_m > |Lh_m + La_m - Lr_m|",
        {
            "La_m": "upper arm A_i -> B_i",
            "Lb_m": "forearm B_i -> C_i",
            "Lh_m": "base radius O -> A_i",
            "Lr_m": "platform radius P -> C_i",
        },
    ),
    "masses": (
        "kg, all in [0, 100] (Codourey: forearm 2/3 at the elbow, 1/3 at P)",
        {
            "upper_arm_kg": "one upper arm (uniform rod)",
            "elbow_kg": "elbow hardware of one limb",
            "forearm_pair_kg": "the two parallel rods of one limb",
            "platform_kg": "moving platform",
            "payload_kg": "payload at P",
        },
    ),
    "drive": (
        "each joint: brushed DC motor, voltage mode, gearbox",
        {
            "gear_ratio": "N in (0, 1000], motor turns per joint turn",
            "gear_efficiency": "eta in (0, 1]",
            "torque_constant_nm_a": "k_t in (0, 10], motor side",
            "back_emf_v_s_rad": "k_e in (0, 10], motor side",
            "resistance_ohm": "R in (0, 1000] (armature inductance neglected)",
            "rotor_inertia_kg_m2": "J_m in (0, 1], motor side (N^2 J_m at the joint)",
            "viscous_nm_s_rad": "[0, 100], joint side",
            "coulomb_nm": "[0, 100], joint side",
            "coulomb_smoothing_rad_s": "(0, 100], speed scale of coulomb_nm * tanh(omega / this)",
            "amplifier_gain_v_v": "(0, 100], motor volts per command volt",
            "command_limit_v": "(0, 10], command clamp +-volts",
        },
    ),
    "encoder": (
        "incremental, on the motor shaft",
        {
            "lines_per_rev": "integer >= 1",
            "quadrature": "1, 2 or 4 edges per line",
            "phase_error_deg": "B lags A by 90 deg + this (electrical), |.| <= 80",
            "duty_error": "high time minus half a period (fraction), |.| <= 2/9",
            "once_per_rev_error_counts": "eccentric disc, sinusoidal once per motor rev (counts)",
        },
    ),
    "timing": (
        "Hz, integers",
        {
            "plant_rate_hz": "fixed-step physics, 1..100000; a multiple of control_rate_hz",
            "control_rate_hz": "servo sample rate = the FPGA's strobe rate (h = 1 ms in the paper)",
        },
    ),
    "build": (
        "the FPGA build of every command (hdl generate, export-coeffs, model backend, cosim)",
        {
            "axes": "1..8 (the closed loop needs 3: one per joint)",
            "clk_hz": "sync clock, 1000000 .. 2**32 - 1",
            "output": '"dac", "pwm" or "both" (pwm only: the plant gets the bridge mean voltage)',
            "pwm_hz": "reset PWM frequency (16-bit counter, >= 8-bit duty resolution)",
            "bus": '"wishbone" or "spi" (the closed loop runs wishbone)',
        },
    ),
    "design": (
        "controller design constants (docs/control.md)",
        {
            "c1_1_s": "MDDS/TDC manifold slope c1, 1/s, in (0, control_rate_hz)",
            "b_bar_margin": "|b_bar|/b of MDDS/TDC, [1, 100]; absent: the controllers' (per estimator)",
            "pid_bandwidth_rad_s": "tuned PID pole (ADRC, CTC too), rad/s, (0, 10000]; absent: default",
            "a_1_s": "identified joint model b/(s(s+a)), 1/s: one number or [j1, j2, j3]; "
            "absent: the linearised model (deltaservo identify --write writes it)",
            "b_rad_s2_v": "rad/(s^2 V), with a_1_s",
        },
    ),
}


def _examples() -> dict[str, float]:
    """Shown, commented out, for the optional design keys: the PID's default bandwidth (read from
    its home), examples for the others (the b̄ margin's default depends on the estimator)."""
    from deltaservo.sim.project import default_pid_bandwidth

    return {
        "b_bar_margin": 3.0,
        "pid_bandwidth_rad_s": default_pid_bandwidth(),
        "a_1_s": 53.4,
        "b_rad_s2_v": 49.8,
    }


def _value(v: object) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float):
        return repr(v)
    return str(v)


def project_text() -> str:
    """The commented project file of every default (loads as ``Project()``)."""
    from deltaservo.sim.project import Project, as_tables

    tables = as_tables(Project())
    examples = _examples()
    lines = [
        "# deltaservo project file: robot, FPGA build, controller design (docs/howto.md).",
        "# Every key holds its default; delete what you do not change. Every table and key is",
        "# optional; unknown ones are refused. SI units, as in the names.",
        "",
    ]
    for table, (comment, keys) in COMMENTS.items():
        values = tables[table] if table else {"gravity_m_s2": tables["gravity_m_s2"]}
        if table:
            lines += ["", f"[{table}]".ljust(32) + f" # {comment}"]
        for key, text in keys.items():
            if key in values:
                lines.append(f"{key} = {_value(values[key])}".ljust(32) + f" # {text}")
            else:
                lines.append(f"# {key} = {_value(examples[key])}".ljust(32) + f" # {text}")
    return "\n".join(lines) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "file", nargs="?", default=DEFAULT_FILE, metavar="FILE", help="file to write (default: %(default)s)"
    )
    parser.add_argument("--force", action="store_true", help="replace an existing file")


def run(args) -> int:
    from pathlib import Path

    from deltaservo.common import write_text_atomic

    path = Path(args.file)
    if path.exists() and not args.force:
        raise ValueError(f"{args.file} exists; give --force to replace it")
    if path.exists() and not path.is_file():
        raise ValueError(f"{args.file} is not a file")
    write_text_atomic(path, project_text())
    print(path)
    return 0
