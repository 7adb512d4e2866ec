"""Servo identification from an open-loop voltage step (the paper's section 3.1).

The joint is modelled as the first-order velocity servo ω/U = b/(s + a) (eq 18), i.e.
θ̈ = -a·θ̇ + b·u, with K = b/a the velocity gain [rad/(s·V)] and τ = 1/a [s]. Two estimates come
from one record (``t_s``, ``u_v``, ``counts``; command u[k] is held from t[k] to t[k+1], counts
read at t[k]):

* two-index (the paper): K = Δω_ss/ΔU, τ = time from the step to 63.2 % of Δω_ss, from the
  interval velocities Δθ/Δt (centred 5-sample mean for the crossing);
* least squares (returned as the result): the position after the step, which needs no
  differentiation, θ(t') = c0 + c1·t' + c2·(1 - e^(-t'/τ)) with c2 = -K·ΔU·τ, c1 = ω0 + K·ΔU
  (a step from any steady speed ω0). The three linear coefficients are solved exactly for each τ,
  and τ is found by a log-spaced scan refined with :func:`scipy.optimize.minimize_scalar`.

Fit quality is reported for both, against the measured interval velocities (R², RMS residual)
and against the position (RMS residual). Data that cannot give a trustworthy answer raise
:class:`IdentificationError` with one line: no step, several steps, too few samples, a record
shorter than 5 τ after the step, a command at the amplifier limit, counts that wrap or stick,
no motion or motion against the command, or noise above ``max_noise_ratio``.

:func:`identify_joint` does it on the simulated robot (:mod:`deltaservo.sim.plant`): the other two
joints are held by a stiff PID, the tested joint is first held too (so its command settles at the
gravity-balancing voltage), then stepped open loop by +ΔU and, from the same start, by -ΔU; the
two results are averaged to cancel gravity and Coulomb friction to first order.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = [
    "IdentificationError",
    "StepData",
    "MethodEstimate",
    "StepIdentification",
    "JointIdentification",
    "identify_step",
    "load_step_csv",
    "simulate_step",
    "identify_joint",
    "CSV_COLUMNS",
    "MIN_SAMPLES",
]

CSV_COLUMNS = ("time_s", "command_v", "encoder_counts")
#: fewest samples accepted after the step (and in the whole record)
MIN_SAMPLES = 20
_SS_FRACTION = 0.2  # last fraction of the record taken as steady state (two-index method)


class IdentificationError(ValueError):
    """The data cannot be identified (one line saying why, naming the value)."""


class StepData(NamedTuple):
    """One step record: t_s [s] increasing; u_v command [V] held from t[k] to t[k+1];
    counts: encoder reading at t[k] [counts] (float64 arrays of equal length)."""

    t_s: np.ndarray
    u_v: np.ndarray
    counts: np.ndarray


@dataclass(frozen=True)
class MethodEstimate:
    """One method's model and its fit quality on the record after the step.

    a_1_s = 1/τ [1/s]; b_rad_s2_v = K/τ [rad/(s²·V)]; tau_s [s]; gain_rad_s_v = K [rad/(s·V)];
    r_squared: of the interval velocities (1 = perfect); rms_residual_rad_s: velocity residual;
    rms_residual_rad: position residual.
    """

    a_1_s: float
    b_rad_s2_v: float
    tau_s: float
    gain_rad_s_v: float
    r_squared: float
    rms_residual_rad_s: float
    rms_residual_rad: float


@dataclass(frozen=True)
class StepIdentification:
    """Result of :func:`identify_step`. a_1_s, b_rad_s2_v: the least-squares values.

    step_v: ΔU [V]; step_time_s: t of the first sample with the new command; omega0_rad_s: speed
    before the step; noise_ratio: RMS position residual / |K·ΔU·τ| (the lag the fit rests on).
    """

    a_1_s: float
    b_rad_s2_v: float
    two_index: MethodEstimate
    least_squares: MethodEstimate
    step_v: float
    step_time_s: float
    omega0_rad_s: float
    noise_ratio: float

    @property
    def tau_s(self) -> float:
        return self.least_squares.tau_s

    @property
    def gain_rad_s_v(self) -> float:
        return self.least_squares.gain_rad_s_v


@dataclass(frozen=True)
class JointIdentification:
    """Result of :func:`identify_joint`: the mean of the + and - step results (least squares and
    two-index separately). joint: 0-based index."""

    joint: int
    a_1_s: float
    b_rad_s2_v: float
    two_index_a_1_s: float
    two_index_b_rad_s2_v: float
    positive: StepIdentification
    negative: StepIdentification


def _fail(message: str):
    raise IdentificationError(message)


def _as_array(name: str, values) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        _fail(f"{name} must be numbers, not {type(values).__name__}")
    if arr.ndim != 1:
        _fail(f"{name} must be one-dimensional, not of shape {arr.shape}")
    bad = np.nonzero(~np.isfinite(arr))[0]
    if bad.size:
        _fail(f"{name}[{bad[0]}] must be finite, not {arr[bad[0]]}")
    return arr


def _position_model(t, tau, c0, c1, c2):
    return c0 + c1 * t + c2 * -np.expm1(-t / tau)


def _linear_fit(t, theta, tau):
    basis = np.column_stack([np.ones_like(t), t, -np.expm1(-t / tau)])
    coef, *_ = np.linalg.lstsq(basis, theta, rcond=None)
    resid = theta - basis @ coef
    return coef, float(resid @ resid)


def _fit_tau(t, theta, tau_lo, tau_hi):
    from scipy.optimize import minimize_scalar

    grid = np.geomspace(tau_lo, tau_hi, 80)
    sse = [_linear_fit(t, theta, tau)[1] for tau in grid]
    i = int(np.argmin(sse))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    if hi > lo:
        res = minimize_scalar(
            lambda lt: _linear_fit(t, theta, math.exp(lt))[1],
            bounds=(math.log(lo), math.log(hi)),
            method="bounded",
            options={"xatol": 1e-6},
        )
        tau = math.exp(res.x) if res.fun <= sse[i] else grid[i]
    else:
        tau = grid[i]
    return tau, i in (0, grid.size - 1)


def _quality(t_post, theta_post, theta_model):
    """Velocity R² and RMS (interval velocities) and position RMS of a model on the post-step data."""
    dt = np.diff(t_post)
    w_meas = np.diff(theta_post) / dt
    w_model = np.diff(theta_model) / dt
    res_w = w_meas - w_model
    ss_tot = float(np.sum((w_meas - w_meas.mean()) ** 2))
    r2 = 1.0 - float(res_w @ res_w) / ss_tot if ss_tot > 0.0 else float("nan")
    rms_w = math.sqrt(float(np.mean(res_w**2)))
    rms_th = math.sqrt(float(np.mean((theta_post - theta_model) ** 2)))
    return r2, rms_w, rms_th


def identify_step(
    t_s,
    u_v,
    counts,
    counts_per_rad: float,
    *,
    max_noise_ratio: float = 0.2,
    min_settled_taus: float = 5.0,
    u_limit_v: float | None = None,
) -> StepIdentification:
    """Identify a, b from one voltage step record.

    t_s [s] strictly increasing; u_v [V] one step (constant before and after); counts: encoder
    counts at t_s; counts_per_rad > 0. max_noise_ratio: largest accepted RMS position residual
    relative to |K·ΔU·τ| (default 0.2). min_settled_taus: the record must run this many τ after
    the step (default 5). u_limit_v: amplifier limit [V]; a command at or beyond it is rejected.
    Raises :class:`IdentificationError`.
    """
    t = _as_array("t_s", t_s)
    u = _as_array("u_v", u_v)
    c = _as_array("counts", counts)
    if not (t.size == u.size == c.size):
        _fail(f"t_s, u_v and counts must have equal lengths, not {t.size}, {u.size}, {c.size}")
    if not (
        isinstance(counts_per_rad, (int, float)) and math.isfinite(counts_per_rad) and counts_per_rad > 0
    ):
        _fail(f"counts_per_rad must be > 0, not {counts_per_rad!r}")
    if t.size < MIN_SAMPLES:
        _fail(f"record too short: {t.size} samples (need >= {MIN_SAMPLES})")
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        k = int(np.argmax(dt <= 0.0)) + 1
        _fail(f"t_s must increase strictly, not {t[k]:g} s after {t[k - 1]:g} s (sample {k})")

    du = np.diff(u)
    big = float(np.max(np.abs(du)))
    if big <= 1e-9 * max(1.0, float(np.max(np.abs(u)))):
        _fail(f"no voltage step in the command: it stays at {u[0]:g} V")
    changes = np.nonzero(np.abs(du) > 1e-6 * big)[0]
    if changes.size > 1:
        times = ", ".join(f"{t[i + 1]:g}" for i in changes[:3])
        _fail(
            f"command must hold one step, not {changes.size} changes "
            f"(at t = {times}{', ...' if changes.size > 3 else ''} s)"
        )
    k0 = int(changes[0]) + 1
    u0, u1 = float(u[k0 - 1]), float(u[k0])
    step_v = u1 - u0
    if u_limit_v is not None and max(abs(u0), abs(u1)) >= u_limit_v:
        _fail(
            f"command {max(abs(u0), abs(u1)):g} V reaches the amplifier limit ±{u_limit_v:g} V: "
            "the applied voltage is unknown"
        )
    n_post = t.size - k0
    if n_post < MIN_SAMPLES:
        _fail(f"record too short: {n_post} samples after the step at t = {t[k0]:g} s (need >= {MIN_SAMPLES})")

    # Encoder sanity: a counter that wraps jumps by far more than the motion can; one that
    # saturates stops although the command still drives it.
    dc = np.abs(np.diff(c))
    post_dc = dc[k0:]
    typical = float(np.median(post_dc[post_dc.size // 2 :]))
    if typical == 0.0 and float(np.max(post_dc)) == 0.0:
        _fail(f"no motion after the step: encoder_counts stay at {c[k0]:.0f}")
    tail = c[t.size - max(n_post // 4, 3) :]
    if np.all(tail == tail[0]) and np.any(post_dc > 0):
        first = int(np.nonzero(c[k0:] == tail[0])[0][0]) + k0
        _fail(
            f"encoder_counts stuck at {tail[0]:.0f} from t = {t[first]:g} s while driven (counter saturated?)"
        )
    jump = int(np.argmax(dc))
    if dc[jump] > 10.0 * typical + 100.0:
        _fail(f"encoder_counts jump by {dc[jump]:.0f} counts at t = {t[jump + 1]:g} s (counter wrapped?)")

    theta = c / counts_per_rad
    w = np.diff(theta) / dt  # interval velocities; interval j carries u[j]
    pre = w[max(k0 - 20, 0) : k0]
    omega0 = float(pre.mean())

    # Least squares on position after the step.
    tp = t[k0:] - t[k0]
    thp = theta[k0:]
    span = float(tp[-1])
    tau_ls, at_bound = _fit_tau(tp, thp, 0.2 * float(np.median(dt)), 2.0 * span)
    coef, _ = _linear_fit(tp, thp, tau_ls)
    gain_ls = float(-coef[2] / (tau_ls * step_v))
    if gain_ls <= 0.0:
        _fail(
            f"the joint moved against the step (gain {gain_ls:.3g} rad/(s·V)): "
            "check the signs of command and encoder"
        )
    if at_bound or span < min_settled_taus * tau_ls:
        _fail(
            f"record too short: {span:g} s after the step is less than {min_settled_taus:g} tau "
            f"= {min_settled_taus * tau_ls:.3g} s"
        )
    model_ls = _position_model(tp, tau_ls, *coef)
    q_ls = _quality(tp, thp, model_ls)
    noise_ratio = float(q_ls[2] / abs(gain_ls * step_v * tau_ls))
    if noise_ratio > max_noise_ratio:
        _fail(
            f"too noisy: position residual {q_ls[2]:.3g} rad is {100 * noise_ratio:.0f} % of the step's lag "
            f"{abs(gain_ls * step_v * tau_ls):.3g} rad (max {100 * max_noise_ratio:.0f} %)"
        )
    least_squares = MethodEstimate(1.0 / tau_ls, gain_ls / tau_ls, tau_ls, gain_ls, *q_ls)

    # Two-index method on the interval velocities.
    wp = w[k0:] - omega0
    tm = 0.5 * (t[k0:-1] + t[k0 + 1 :]) - t[k0]
    n_ss = max(int(_SS_FRACTION * wp.size), 3)
    d_omega = float(wp[-n_ss:].mean())
    gain_2i = d_omega / step_v
    if gain_2i <= 0.0:
        _fail(
            f"the joint moved against the step (gain {gain_2i:.3g} rad/(s·V)): "
            "check the signs of command and encoder"
        )
    smooth = np.convolve(wp, np.ones(5) / 5.0, mode="same") if wp.size >= 5 else wp
    smooth[:2] = wp[:2]  # the centred mean must not reach back before the step
    level = 0.632 * d_omega
    above = np.nonzero(smooth / np.sign(d_omega) >= abs(level))[0]
    j = int(above[0])
    if j == 0:
        tau_2i = float(tm[0])
    else:
        y0, y1 = smooth[j - 1], smooth[j]
        tau_2i = float(tm[j - 1] + (level - y0) / (y1 - y0) * (tm[j] - tm[j - 1]))
    model_2i = thp[0] + omega0 * tp + gain_2i * step_v * (tp + tau_2i * np.expm1(-tp / tau_2i))
    two_index = MethodEstimate(1.0 / tau_2i, gain_2i / tau_2i, tau_2i, gain_2i, *_quality(tp, thp, model_2i))

    return StepIdentification(
        least_squares.a_1_s,
        least_squares.b_rad_s2_v,
        two_index,
        least_squares,
        step_v,
        float(t[k0]),
        omega0,
        noise_ratio,
    )


def load_step_csv(path) -> StepData:
    """Read a step record from CSV with a header naming ``time_s,command_v,encoder_counts`` (any
    order, extra columns ignored; UTF-8 with or without a byte-order mark, LF or CRLF lines).
    Raises :class:`IdentificationError` naming the file and line
    for a missing header or column, a short row or a non-numeric cell; OSError if unreadable."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")  # "CSV UTF-8" of spreadsheets starts with a BOM
    except UnicodeDecodeError:
        _fail(f"{path}: not UTF-8 text")
    rows = list(csv.reader(text.splitlines()))
    if not rows or not any(cell.strip() for cell in rows[0]):
        _fail(f"{path}: empty file, expected a header {','.join(CSV_COLUMNS)}")
    header = [cell.strip() for cell in rows[0]]
    missing = [name for name in CSV_COLUMNS if name not in header]
    if missing:
        _fail(f"{path} line 1: missing column {missing[0]!r} (header: {','.join(header)})")
    index = [header.index(name) for name in CSV_COLUMNS]
    columns = ([], [], [])
    for line_no, row in enumerate(rows[1:], start=2):
        if not row or not any(cell.strip() for cell in row):
            continue
        if len(row) < len(header):
            _fail(f"{path} line {line_no}: {len(row)} cells, the header has {len(header)}")
        for col, i, name in zip(columns, index, CSV_COLUMNS):
            cell = row[i].strip()
            try:
                value = float(cell)
            except ValueError:
                _fail(f"{path} line {line_no}: {name} {cell!r} is not a number")
            if not math.isfinite(value):
                _fail(f"{path} line {line_no}: {name} {cell!r} is not finite")
            col.append(value)
    if not columns[0]:
        _fail(f"{path}: no data rows after the header")
    return StepData(*(np.array(col) for col in columns))


def _holding_pid(params):
    from deltaservo.dsp import pid
    from deltaservo.sim.dynamics import joint_first_order_model

    a, b = joint_first_order_model(params)
    return pid.tuned_params(
        float(np.mean(a)),
        float(np.mean(b)),
        bandwidth_rad_s=60.0,
        h_s=params.control_period_s,
        u_limit_v=params.drive.command_limit_v,
        feedforward=False,
    )


def simulate_step(
    params,
    theta0_rad,
    step_v: float,
    duration_s: float,
    *,
    joint: int = 0,
    settle_s: float = 0.1,
    pre_step_s: float = 0.01,
) -> StepData:
    """Record an open-loop step of ``joint`` (0-2) on the simulated robot, at the control rate.

    All joints start at rest at ``theta0_rad`` (three angles [rad]) and are held there by a stiff
    PID for ``settle_s`` [s]; then the tested joint's command is frozen at its last value u_hold
    (≈ the gravity-balancing voltage) for ``pre_step_s`` and stepped to u_hold + step_v [V] for
    ``duration_s`` [s], while the other two stay under PID. Returns the tested joint's record,
    starting at the freeze.
    """
    from deltaservo.dsp import pid
    from deltaservo.dsp.control import Reference
    from deltaservo.dsp.measure import BackDiff
    from deltaservo.sim.plant import DeltaPlant
    from deltaservo.sim.skeleton import FloatBackend

    if joint not in (0, 1, 2):
        raise IdentificationError(f"joint must be 0, 1 or 2, not {joint!r}")
    for name, value in (("duration_s", duration_s), ("settle_s", settle_s), ("pre_step_s", pre_step_s)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise IdentificationError(f"{name} must be > 0, not {value!r}")
    if not (isinstance(step_v, (int, float)) and math.isfinite(step_v) and step_v != 0):
        raise IdentificationError(f"step_v must be a non-zero number of volts, not {step_v!r}")
    theta0 = tuple(float(x) for x in theta0_rad)
    hold = _holding_pid(params)
    cpr = params.counts_per_rad
    h = params.control_period_s
    est = BackDiff(h)
    states = [pid.initial_state(hold) for i in range(3)]
    est_states = [est.initial_state(theta0[i]) for i in range(3)]
    refs = [Reference(theta0[i]) for i in range(3)]
    n_settle = max(int(round(settle_s / h)), 1)
    n_pre = max(int(round(pre_step_s / h)), 1)
    n_step = max(int(round(duration_s / h)), 1)
    u_hold = u_prev_joint = 0.0

    def control(k, counts):
        nonlocal u_hold, u_prev_joint
        u = [0.0, 0.0, 0.0]
        for i in range(3):
            est_states[i], meas = est.step(est_states[i], counts[i] / cpr)
            states[i], u[i] = pid.step(hold, states[i], meas, refs[i])
        if k >= n_settle:
            if k == n_settle:
                u_hold = u_prev_joint  # the PID's last output: balances gravity at theta0
            u[joint] = u_hold + (step_v if k >= n_settle + n_pre else 0.0)
        u_prev_joint = u[joint]
        return u

    backend = FloatBackend(DeltaPlant(params, theta0_rad=theta0), params.timing.plant_steps_per_control)
    log = backend.run(n_settle + n_pre + n_step, control)
    return StepData(
        log.time_s[n_settle:], log.u_v[n_settle:, joint], log.counts[n_settle:, joint].astype(float)
    )


def identify_joint(
    params,
    *,
    joint: int = 0,
    step_v: float = 2.0,
    duration_s: float = 0.15,
    theta0_rad=(0.0, 0.0, 0.0),
    **identify_kwargs,
) -> JointIdentification:
    """Identify ``joint`` (0-2) of the simulated robot from a +step_v and a -step_v step [V] of
    ``duration_s`` [s] each, from the held pose ``theta0_rad``; averages the two results."""
    if not (isinstance(step_v, (int, float)) and math.isfinite(step_v) and step_v > 0):
        raise IdentificationError(f"step_v must be > 0 V, not {step_v!r}")
    results = []
    for sign in (1.0, -1.0):
        data = simulate_step(params, theta0_rad, sign * step_v, duration_s, joint=joint)
        results.append(
            identify_step(
                *data, params.counts_per_rad, u_limit_v=params.drive.command_limit_v, **identify_kwargs
            )
        )
    pos, neg = results
    return JointIdentification(
        joint=joint,
        a_1_s=0.5 * (pos.a_1_s + neg.a_1_s),
        b_rad_s2_v=0.5 * (pos.b_rad_s2_v + neg.b_rad_s2_v),
        two_index_a_1_s=0.5 * (pos.two_index.a_1_s + neg.two_index.a_1_s),
        two_index_b_rad_s2_v=0.5 * (pos.two_index.b_rad_s2_v + neg.two_index.b_rad_s2_v),
        positive=pos,
        negative=neg,
    )
