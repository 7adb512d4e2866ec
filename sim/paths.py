"""References users bring: a CSV of tool positions or joint angles, checked and put on the control grid.

File format (UTF-8 with or without a byte-order mark, LF or CRLF lines, ``,`` separated; lines
starting with ``#`` and blank lines are skipped; line numbers in messages count every line, the
header is usually line 1). The header names, in any order, exactly one time column and one
complete set of coordinates, each with its unit; any other column is refused (a typo such as
``z_mn`` must not silently drop a coordinate):

=====================  =========================================================================
time                   ``t_s`` or ``t_ms``
tool positions         ``x_mm,y_mm,z_mm`` or ``x_m,y_m,z_m`` (the platform centre P in the base
                       frame, z up, the platform below the base: z < 0, docs/robot.md)
joint angles           ``theta1_rad,theta2_rad,theta3_rad`` or ``theta1_deg,...`` (positive
                       downward, 0 = arms horizontal)
optional, with joints  ``omega1_rad_s..omega3_rad_s`` and ``alpha1_rad_s2..alpha3_rad_s2`` (or
                       ``_deg_s``/``_deg_s2``, the angles' unit): the velocity and acceleration
                       references, all six or none; only with rows on the control grid
=====================  =========================================================================

Rules, checked in this order, before any run (:class:`PathError`, one line naming the file, the
first bad line and its column):

1. At most :data:`MAX_FILE_BYTES` bytes and :data:`MAX_ROWS` data rows; at least 2 rows.
2. Every cell a finite number; time strictly increasing, rows at most :data:`MAX_ROW_STEP_S` apart.
3. The control grid: the run starts at the first row's time (output t_s = file time - first time)
   and has one sample per control period h up to the last row (at most :data:`MAX_SAMPLES`).
   Rows already on that grid (|t_i - t_0 - i·h| <= 1e-6·h) are used as given; otherwise the
   coordinates are resampled by a not-a-knot cubic spline through the rows (C², so the
   velocity and acceleration references are continuous). Missing derivative references are the
   spline's derivatives (for positions, θ̇ = J⁻¹ṗ and θ̈ = J⁻¹(p̈ - J̇θ̇) as in Experiment 2).
4. Reachable: every sample's pose has an inverse kinematics solution (positions), or the
   forearms close at every sample's angles (joints; forward kinematics).
5. Within the drives' speed: |θ̇_j| <= ω_max = k_amp·u_lim / (k_e·N) (the motor's no-load speed
   at the command limit, through the gearbox; 9.6 rad/s by default), :func:`speed_limit_rad_s`.
6. Within the drives' effort: the command an exact follower needs, from the inverse dynamics
   (:func:`feedforward_command_v`), within ±u_lim (±10 V by default).

A resampled sample between two rows is named by both ("between lines 5 and 6, t = 0.123 s").
"""

from __future__ import annotations

import csv
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from deltaservo.sim import kinematics
from deltaservo.sim.params import RobotParams

__all__ = [
    "PathError",
    "PathReference",
    "load_path_csv",
    "joint_references",
    "speed_limit_rad_s",
    "feedforward_command_v",
    "check_drive_limits",
    "MAX_FILE_BYTES",
    "MAX_ROWS",
    "MAX_SAMPLES",
    "MAX_ROW_STEP_S",
]

#: largest CSV read: 64 MiB, about a million rows of 7 numbers
MAX_FILE_BYTES = 64 << 20
#: most data rows: a million (the parsed columns take tens of MB)
MAX_ROWS = 1_000_000
#: most control samples of a run: 10 minutes at 1 kHz; the reference arrays take 58 MB and the
#: float backend about 40 µs per plant step, i.e. minutes per controller at 10 plant steps a sample
MAX_SAMPLES = 600_000
#: largest time step between two rows: a cubic spline across a longer gap invents the motion
MAX_ROW_STEP_S = 0.05

_TIME = {"t_s": 1.0, "t_ms": 1e-3}
_POSITION = {"mm": 1e-3, "m": 1.0}
_ANGLE = {"rad": 1.0, "deg": math.pi / 180.0}


class PathError(ValueError):
    """A CSV path that cannot be run; the message is one line naming the file and the line."""


@dataclass(frozen=True, eq=False)
class PathReference:
    """A validated reference from ``source`` (its ``sha256``): joint references at the control
    instants t_k = k·h of ``control_rate_hz``, arrays ``theta_rad``, ``omega_rad_s``,
    ``alpha_rad_s2`` of shape (N, 3); ``kind`` "position" or "joint"; ``resampled`` whether the
    rows were off the control grid."""

    source: str
    sha256: str
    kind: str
    control_rate_hz: int
    resampled: bool
    theta_rad: np.ndarray
    omega_rad_s: np.ndarray
    alpha_rad_s2: np.ndarray

    @property
    def n_samples(self) -> int:
        return int(self.theta_rad.shape[0])


def speed_limit_rad_s(params: RobotParams) -> float:
    """ω_max = k_amp·u_lim / (k_e·N) [rad/s]: the joint speed at which the back-EMF equals the
    largest motor voltage, so no command can go faster (friction only lowers it)."""
    d = params.drive
    return d.amplifier_gain_v_v * d.command_limit_v / (d.back_emf_v_s_rad * d.gear_ratio)


def feedforward_command_v(params: RobotParams, theta_rad, omega_rad_s, alpha_rad_s2) -> np.ndarray:
    """The commands (V, (N, 3), not clamped) that make the plant model follow the reference exactly:
    u = (M·θ̈ + C + G + friction) / (η·N·k_t·k_amp/R) + k_e·N·θ̇ / k_amp (sim/dynamics.py)."""
    from deltaservo.sim import dynamics

    d = params.drive
    torque = (
        np.einsum("...ij,...j->...i", dynamics.mass_matrix(params, theta_rad), alpha_rad_s2)
        + dynamics.coriolis_torque_nm(params, theta_rad, omega_rad_s)
        + dynamics.gravity_torque_nm(params, theta_rad)
        + dynamics.friction_torque_nm(params, omega_rad_s)
    )
    back_emf = d.back_emf_v_s_rad * d.gear_ratio * np.asarray(omega_rad_s) / d.amplifier_gain_v_v
    return torque / d.torque_per_volt_nm_v + back_emf


def check_drive_limits(params: RobotParams, theta_rad, omega_rad_s, alpha_rad_s2, where, error=PathError):
    """Rules 5 and 6 of the module docstring; ``where(k)`` names sample k in the message."""
    limit = speed_limit_rad_s(params)
    fast = np.abs(omega_rad_s) > limit
    if fast.any():
        k, j = (int(i) for i in np.argwhere(fast)[0])
        raise error(
            f"{where(k)}: joint {j + 1} at {abs(omega_rad_s[k, j]):.3g} rad/s is faster than the drives' "
            f"no-load speed {limit:.3g} rad/s "
            "(amplifier_gain_v_v·command_limit_v/(back_emf_v_s_rad·gear_ratio))"
        )
    u_lim = params.drive.command_limit_v
    u = feedforward_command_v(params, theta_rad, omega_rad_s, alpha_rad_s2)
    over = np.abs(u) > u_lim
    if over.any():
        k, j = (int(i) for i in np.argwhere(over)[0])
        raise error(
            f"{where(k)}: joint {j + 1} needs {u[k, j]:.3g} V to follow (inverse dynamics), more than "
            f"the drives' ±{u_lim:g} V (drive.command_limit_v)"
        )


def joint_references(geometry, p_m, dp_m_s, ddp_m_s2):
    """θ, θ̇, θ̈ (each (N, 3)) of a tool path p, ṗ, p̈ [m, m/s, m/s²]: inverse kinematics, then
    θ̇ = J⁻¹ṗ and θ̈ = J⁻¹(p̈ - J̇θ̇). Raises :class:`~deltaservo.sim.kinematics.WorkspaceError`."""
    theta = kinematics.inverse_kinematics(geometry, p_m)
    jac = kinematics.jacobian(geometry, theta)
    omega = np.linalg.solve(jac, dp_m_s[..., None])[..., 0]
    jdot_omega = kinematics.jacobian_dot_times(geometry, theta, omega)
    alpha = np.linalg.solve(jac, (ddp_m_s2 - jdot_omega)[..., None])[..., 0]
    return theta, omega, alpha


# --- reading -----------------------------------------------------------------------------------
def _columns(path: Path, header: list[str], header_line: int):
    """(time column, its scale, kind, coordinate columns, their scale, derivative columns or None)."""

    def fail(msg):
        raise PathError(f"{path} line {header_line}: {msg}")

    seen = set()
    for name in header:
        if name in seen:
            fail(f"column {name!r} appears twice")
        seen.add(name)
    times = [n for n in header if n in _TIME]
    if len(times) != 1:
        fail(f"needs exactly one time column, t_s or t_ms (header: {','.join(header)})")
    sets = []
    for unit in _POSITION:
        cols = [f"{a}_{unit}" for a in "xyz"]
        if any(c in seen for c in cols):
            sets.append(("position", cols, _POSITION[unit], unit))
    for unit in _ANGLE:
        cols = [f"theta{j}_{unit}" for j in (1, 2, 3)]
        if any(c in seen for c in cols):
            sets.append(("joint", cols, _ANGLE[unit], unit))
    if len(sets) != 1:
        fail(
            "needs one set of coordinates: x_mm,y_mm,z_mm (or _m) or theta1_rad,theta2_rad,theta3_rad "
            f"(or _deg) (header: {','.join(header)})"
        )
    kind, cols, scale, unit = sets[0]
    for c in cols:
        if c not in seen:
            fail(f"missing column {c!r} (header: {','.join(header)})")
    derivs = None
    if kind == "joint":
        dcols = [f"omega{j}_{unit}_s" for j in (1, 2, 3)] + [f"alpha{j}_{unit}_s2" for j in (1, 2, 3)]
        present = [c for c in dcols if c in seen]
        if present and len(present) != 6:
            missing = next(c for c in dcols if c not in seen)
            fail(f"missing column {missing!r}: the velocity and acceleration references come all six or none")
        derivs = dcols if present else None
    known = set(times) | set(cols) | set(derivs or ())
    for name in header:
        if name not in known:
            accepted = "t_s|t_ms, x_mm|x_m.., theta1_rad|theta1_deg.., omega1_rad_s.., alpha1_rad_s2.."
            fail(f"unknown column {name!r} (accepted: {accepted}; docs/paths.md)")
    return times[0], _TIME[times[0]], kind, cols, scale, derivs


def _read(path: Path):
    """(header columns, data rows as (line number, cells))."""
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise PathError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    if size > MAX_FILE_BYTES:
        raise PathError(f"{path}: {size} bytes, more than the {MAX_FILE_BYTES} a path file may have")
    try:
        text = path.read_bytes().decode("utf-8-sig")  # "CSV UTF-8" of spreadsheets starts with a BOM
    except OSError as exc:
        raise PathError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise PathError(f"{path}: not UTF-8 text") from None
    header, rows = None, []
    for line_no, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or not any(c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if header is None:
            header = ([c.strip() for c in row], line_no)
            continue
        rows.append((line_no, row))
        if len(rows) > MAX_ROWS:
            raise PathError(f"{path} line {line_no}: more than {MAX_ROWS} data rows")
    if header is None:
        raise PathError(f"{path}: empty file, expected a header such as t_s,x_mm,y_mm,z_mm")
    return header, rows


def load_path_csv(path, params: RobotParams) -> PathReference:
    """The :class:`PathReference` of the CSV at ``path`` for ``params`` (format and rules: the
    module docstring); :class:`PathError` naming the file and the first bad line otherwise."""
    from scipy.interpolate import CubicSpline

    path = Path(path)
    (header, header_line), rows = _read(path)
    tcol, tscale, kind, cols, scale, derivs = _columns(path, header, header_line)
    names = [tcol, *cols, *(derivs or ())]
    index = [header.index(n) for n in names]
    if len(rows) < 2:
        raise PathError(f"{path}: {len(rows)} data row(s), a path needs at least 2")
    data = np.empty((len(rows), len(names)))
    lines = np.array([ln for ln, _ in rows])
    for r, (line_no, row) in enumerate(rows):
        if len(row) != len(header):
            raise PathError(f"{path} line {line_no}: {len(row)} cells, the header has {len(header)}")
        for c, (i, name) in enumerate(zip(index, names)):
            cell = row[i].strip()
            try:
                value = float(cell)
            except ValueError:
                raise PathError(f"{path} line {line_no}: {name} {cell!r} is not a number") from None
            if not math.isfinite(value):
                raise PathError(f"{path} line {line_no}: {name} {cell!r} is not finite")
            data[r, c] = value
    t = data[:, 0] * tscale
    step = np.diff(t)
    for r in range(1, len(rows)):
        if not step[r - 1] > 0:
            raise PathError(
                f"{path} line {lines[r]}: {tcol} {data[r, 0]:g} is not after the previous row's "
                f"{data[r - 1, 0]:g} (time must increase)"
            )
        if step[r - 1] > MAX_ROW_STEP_S * (1 + 1e-9):  # rows written as k·0.05 may step 0.05 + 1 ulp
            raise PathError(
                f"{path} line {lines[r]}: {tcol} jumps {step[r - 1]:g} s after the previous row, more "
                f"than {MAX_ROW_STEP_S:g} s (the longest step a row may take)"
            )
    h = params.control_period_s
    rel = t - t[0]
    n = int(math.floor(rel[-1] / h + 1e-6)) + 1
    if n > MAX_SAMPLES:
        raise PathError(
            f"{path}: {rel[-1]:g} s is {n} control samples at {params.timing.control_rate_hz} Hz, more than "
            f"{MAX_SAMPLES}"
        )
    on_grid = n == len(rows) and bool(np.all(np.abs(rel - np.arange(n) * h) <= 1e-6 * h))
    if derivs is not None and not on_grid:
        raise PathError(
            f"{path} line {header_line}: {derivs[0]}.. are accepted only with rows on the "
            f"{params.timing.control_rate_hz} Hz control grid (t = t0 + k·{h:g} s)"
        )
    coords = data[:, 1:4] * scale
    spline = CubicSpline(rel, coords, axis=0, bc_type="not-a-knot")
    tk = np.arange(n) * h
    values = coords if on_grid else spline(tk)
    after = np.searchsorted(rel, tk + 1e-9 * h)  # sample k lies at or after row after-1

    def where(k):
        r = int(after[k]) - 1
        if on_grid or abs(rel[r] - tk[k]) <= 1e-6 * h:
            return f"{path} line {lines[r]}"
        return f"{path} between lines {lines[r]} and {lines[r + 1]}, t = {tk[k] + t[0]:.6g} s"

    g = params.geometry
    if kind == "position":
        for k in _first_bad_pose(g, values):
            raise PathError(f"{where(k)}: pose {_mm(values[k])} is outside the workspace")
        theta, omega, alpha = joint_references(g, values, spline(tk, 1), spline(tk, 2))
    else:
        theta = values
        for k in _first_bad_angles(g, theta):
            raise PathError(f"{where(k)}: joint angles {_rad(theta[k])} are outside the workspace")
        if derivs is not None:
            omega, alpha = data[:, 4:7] * scale, data[:, 7:10] * scale
        else:
            omega, alpha = spline(tk, 1), spline(tk, 2)
    check_drive_limits(params, theta, omega, alpha, where)
    return PathReference(
        source=str(path),
        sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
        kind=kind,
        control_rate_hz=params.timing.control_rate_hz,
        resampled=not on_grid,
        theta_rad=np.ascontiguousarray(theta, dtype=float),
        omega_rad_s=np.ascontiguousarray(omega, dtype=float),
        alpha_rad_s2=np.ascontiguousarray(alpha, dtype=float),
    )


def _first_bad_pose(geometry, p_m):
    """The index of the first unreachable pose (as a one-element list), or [] (vectorised IK
    first; the per-sample search only when something failed)."""
    try:
        kinematics.inverse_kinematics(geometry, p_m)
        return []
    except kinematics.WorkspaceError:
        pass
    for k in range(p_m.shape[0]):
        try:
            kinematics.inverse_kinematics(geometry, p_m[k])
        except kinematics.WorkspaceError:
            return [k]
    return []  # pragma: no cover - the vectorised call failed, so one sample does


def _first_bad_angles(geometry, theta_rad):
    try:
        kinematics.forward_kinematics(geometry, theta_rad)
        return []
    except kinematics.WorkspaceError:
        pass
    for k in range(theta_rad.shape[0]):
        try:
            kinematics.forward_kinematics(geometry, theta_rad[k])
        except kinematics.WorkspaceError:
            return [k]
    return []  # pragma: no cover


def _mm(p_m) -> str:
    return "(" + ", ".join(f"{1e3 * v:.1f}" for v in p_m) + ") mm"


def _rad(theta) -> str:
    return "(" + ", ".join(f"{v:.4f}" for v in theta) + ") rad"
