# ruff: noqa: B023 (the plant's stage function is called inside the loop step that defines it)
"""The batch float backend: B robot variants stepped together, the plant vectorised over a
leading variant axis (numpy arrays of shape (B,)), so that numpy's per-call cost is shared.

:class:`BatchPlant` is :class:`~deltaservo.sim.plant.DeltaPlant`'s default integrator
("midpoint-rk4") written on arrays, expression for expression in the same order: +, -, ×, ÷ and
√ are correctly rounded in both, and numpy's cos and sin agree with the math module's on this
machine (checked in tests/test_batch.py); its tanh (the Coulomb law) differs from math.tanh in
the last bit for about a quarter of the arguments. So a batch run is the single run up to
last-bit differences in the friction torque: the encoder counts of a PID run come out the same;
the one-step laws (MDDS, TDC), whose quantisation dither amplifies a count flipped by such a
difference, agree in their metrics (tests: within 1 %).

:func:`run_batch` runs one experiment and one controller on B variants that share the time base
(``timing``) and ideal encoders; the laws (designed per variant, usually on one nominal robot)
are the float laws of :mod:`deltaservo.sim.controllers`, stepped per variant
(:func:`deltaservo.sim.loop.float_control`). A variant that leaves the workspace or blows up is
frozen where it failed and reported in :attr:`BatchResult.errors`, the others go on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from deltaservo.sim.dynamics import arm_gravity_lever_kg_m, joint_inertia_kg_m2, platform_mass_kg
from deltaservo.sim.kinematics import PSI_RAD
from deltaservo.sim.params import RobotParams

__all__ = ["BatchPlant", "BatchResult", "run_batch", "check_batch"]


def _column(values: Sequence[float]) -> np.ndarray:
    return np.asarray(values, dtype=float)


def check_batch(params: Sequence[RobotParams]) -> None:
    """ValueError unless the variants can share one batch: at least one, one time base, ideal
    encoders (the imperfect encoder's edge model is per variant and not vectorised)."""
    if not params:
        raise ValueError("a batch needs at least one variant")
    if len({p.timing for p in params}) != 1:
        raise ValueError("the variants of a batch must share timing (plant and control rates)")
    for p in params:
        e = p.encoder
        if e.phase_error_deg or e.duty_error or e.once_per_rev_error_counts:
            raise ValueError(
                "the batch backend models ideal encoders only (no phase, duty or once-per-rev error)"
            )


class BatchPlant:
    """B delta robots (``params``, one per variant, one timing) at rest at ``theta0_rad`` (B, 3).

    ``advance(u_v, n_steps)``: commands (B, 3) [V], clamped per variant, held ``n_steps`` plant
    steps. ``theta_rad``, ``omega_rad_s``: (B, 3) arrays (copies). ``failed``: (B,) bool, a
    variant that left the workspace or went non-finite (frozen from then on); ``reason``: its
    first failure (one line) per variant, "" otherwise."""

    def __init__(self, params: Sequence[RobotParams], theta0_rad: np.ndarray) -> None:
        check_batch(params)
        self.n = len(params)
        geo = [p.geometry for p in params]
        drv = [p.drive for p in params]
        self.La = _column([g.La_m for g in geo])
        self.Lb2 = _column([g.Lb_m**2 for g in geo])
        self.r0 = _column([g.Lh_m - g.Lr_m for g in geo])
        self.inv_Ib = _column([1.0 / joint_inertia_kg_m2(p) for p in params])
        self.m = _column([platform_mass_kg(p) for p in params])
        self.g = _column([p.gravity_m_s2 for p in params])
        self.g_arm = _column([p.gravity_m_s2 * arm_gravity_lever_kg_m(p) for p in params])
        self.kd = _column([d.damping_nm_s_rad for d in drv])
        self.coul = _column([d.coulomb_nm for d in drv])
        self.inv_ws = _column([1.0 / d.coulomb_smoothing_rad_s for d in drv])
        self.limit = _column([d.command_limit_v for d in drv])[:, None]
        self.kv = _column([d.torque_per_volt_nm_v for d in drv])[:, None]
        self.cpr = _column([p.counts_per_rad for p in params])[:, None]
        self.h = params[0].plant_step_s
        th = np.array(theta0_rad, dtype=float).reshape(self.n, 3)
        self.state = [th[:, 0].copy(), th[:, 1].copy(), th[:, 2].copy()] + [
            np.zeros(self.n) for _ in range(3)
        ]
        self.failed = np.zeros(self.n, dtype=bool)
        self.reason = [""] * self.n

    @property
    def theta_rad(self) -> np.ndarray:
        return np.stack(self.state[:3], axis=1)

    @property
    def omega_rad_s(self) -> np.ndarray:
        return np.stack(self.state[3:], axis=1)

    def encoder_counts(self) -> np.ndarray:
        """floor(θ·counts_per_rad) per variant and joint, (B, 3) int64 (ideal encoders, offset
        0; a failed variant reads 0)."""
        th = np.where(self.failed[:, None], 0.0, self.theta_rad)
        return np.floor(th * self.cpr).astype(np.int64)

    def _fail(self, mask: np.ndarray, why: str) -> None:
        for i in np.flatnonzero(mask & ~self.failed):
            self.reason[i] = why
        self.failed |= mask

    def advance(self, u_v: np.ndarray, n_steps: int) -> None:
        """Advance ``n_steps`` plant steps with commands ``u_v`` (B, 3) [V] held."""
        u = np.asarray(u_v, dtype=float)
        bad = ~np.all(np.isfinite(u), axis=1)
        if bad.any():
            self._fail(bad, "ValueError: u_v must be finite (the law blew up)")
        u = np.where(self.failed[:, None], 0.0, u)
        u = np.minimum(np.maximum(u, -self.limit), self.limit)
        drive = self.kv * u
        before = [s.copy() for s in self.state]
        self.state = self._run(self.state, (drive[:, 0], drive[:, 1], drive[:, 2]), n_steps)
        gone = ~np.all(np.isfinite(np.stack(self.state)), axis=0)
        if gone.any():
            self._fail(gone, "FloatingPointError: the plant blew up (non-finite joint angles)")
        if self.failed.any():  # frozen where they failed
            self.state = [np.where(self.failed, b, s) for b, s in zip(before, self.state)]

    def _run(self, state, drive_nm, n_steps):
        # DeltaPlant's _make_split_stepper on (3, B) arrays (one row per joint): the same
        # expressions in the same order per element. Joint 1 has ψ = 0, where the scalar code
        # drops the factors cos ψ = 1 and sin ψ = 0: x·1.0, x + 0.0 and x - 0.0 are exact, so
        # keeping them changes no value.
        La, Lb2, r0, inv_Ib, m, g, g_arm = self.La, self.Lb2, self.r0, self.inv_Ib, self.m, self.g, self.g_arm
        kd, coul, inv_ws, h = self.kd, self.coul, self.inv_ws, self.h
        cpsi = np.array([[1.0], [math.cos(PSI_RAD[1])], [math.cos(PSI_RAD[2])]])
        spsi = np.array([[0.0], [math.sin(PSI_RAD[1])], [math.sin(PSI_RAD[2])]])
        hh, h6 = 0.5 * h, h / 6.0
        cos, sin, sqrt, tanh, stack = np.cos, np.sin, np.sqrt, np.tanh, np.stack
        T, W, F = stack(state[:3]), stack(state[3:]), stack(drive_nm)
        nLa = -La
        for _ in range(n_steps):
            M = T + hh * W
            C, S = cos(M), sin(M)
            R = r0 + La * C
            EX, EY, EZ = R * cpsi, R * spsi, nLa * S
            e1x, e2x, e3x = EX
            e1z, e2z, e3z = EZ
            e2y, e3y = EY[1], EY[2]
            ux, uy, uz = e2x - e1x, e2y, e2z - e1z
            vx, vy, vz = e3x - e1x, e3y, e3z - e1z
            nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
            uu = ux * ux + uy * uy + uz * uz
            vv = vx * vx + vy * vy + vz * vz
            uv = ux * vx + uy * vy + uz * vz
            k = 0.5 / (uu * vv - uv * uv)
            al, be = k * vv * (uu - uv), k * uu * (vv - uv)
            qx, qy, qz = al * ux + be * vx, al * uy + be * vy, al * uz + be * vz
            disc = (Lb2 - (qx * qx + qy * qy + qz * qz)) / (nx * nx + ny * ny + nz * nz)
            out = disc < 0.0
            if out.any():
                self._fail(out, "WorkspaceError: the joint angles left the workspace")
                disc = np.where(out, 0.0, disc)
            sq = sqrt(disc)
            tt = np.where(nz > 0.0, -sq, sq)
            px, py, pz = e1x + qx + tt * nx, qy + tt * ny, e1z + qz + tt * nz
            AX, AY, AZ = px - EX, py - EY, pz - EZ
            a1x, a2x, a3x = AX
            a1y, a2y, a3y = AY
            a1z, a2z, a3z = AZ
            H = AX * cpsi + AY * spsi
            D = nLa * (S * H + C * AZ)
            KA = La * (S * AZ - C * H)
            BX, BY, BZ = nLa * S * cpsi, nLa * S * spsi, nLa * C
            x1, y1, z1 = a2y * a3z - a2z * a3y, a2z * a3x - a2x * a3z, a2x * a3y - a2y * a3x
            x2, y2, z2 = a3y * a1z - a3z * a1y, a3z * a1x - a3x * a1z, a3x * a1y - a3y * a1x
            x3, y3, z3 = a1y * a2z - a1z * a2y, a1z * a2x - a1x * a2z, a1x * a2y - a1y * a2x
            FV = D * (1.0 / (a1x * x1 + a1y * y1 + a1z * z1))
            JX, JY, JZ = stack((x1, x2, x3)) * FV, stack((y1, y2, y3)) * FV, stack((z1, z2, z3)) * FV
            E = D * inv_Ib
            k11, k22, k33 = Lb2 + m * D * E
            k12 = a1x * a2x + a1y * a2y + a1z * a2z
            k13 = a1x * a3x + a1y * a3y + a1z * a3z
            k23 = a2x * a3x + a2y * a3y + a2z * a3z
            A11, A12, A13 = k22 * k33 - k23 * k23, k13 * k23 - k12 * k33, k12 * k23 - k13 * k22
            A22, A23, A33 = k11 * k33 - k13 * k13, k12 * k13 - k11 * k23, k11 * k22 - k12 * k12
            inv_k = m / (k11 * A11 + k12 * A12 + k13 * A13)
            A11, A12, A13, A22, A23, A33 = (
                A11 * inv_k,
                A12 * inv_k,
                A13 * inv_k,
                A22 * inv_k,
                A23 * inv_k,
                A33 * inv_k,
            )
            G = F + g_arm * C
            GZ = g * AZ

            def accel(wv):
                Q = G - kd * wv - coul * tanh(wv * inv_ws)
                P = JX * wv
                vpx = P[0] + P[1] + P[2]
                P = JY * wv
                vpy = P[0] + P[1] + P[2]
                P = JZ * wv
                vpz = P[0] + P[1] + P[2]
                DX, DY, DZ = vpx - BX * wv, vpy - BY * wv, vpz - BZ * wv
                r1, r2, r3 = E * Q + KA * wv * wv - (DX * DX + DY * DY + DZ * DZ) + GZ
                AR = stack(
                    (
                        A11 * r1 + A12 * r2 + A13 * r3,
                        A12 * r1 + A22 * r2 + A23 * r3,
                        A13 * r1 + A23 * r2 + A33 * r3,
                    )
                )
                return Q * inv_Ib - E * AR

            A1 = accel(W)
            P1 = W + hh * A1
            B1 = accel(P1)
            Q1 = W + hh * B1
            C1 = accel(Q1)
            R1 = W + h * C1
            D1 = accel(R1)
            T = T + h6 * (W + 2.0 * (P1 + Q1) + R1)
            W = W + h6 * (A1 + 2.0 * (B1 + C1) + D1)
        return [T[0], T[1], T[2], W[0], W[1], W[2]]


# --- the float laws on (B, 3) arrays: each the scalar step's expressions in the same order ------


def _fields(laws, names: Sequence[str]) -> list[np.ndarray]:
    return [np.array([[float(getattr(law.params, n)) for law in row] for row in laws]) for n in names]


def _uniform(laws, name: str):
    values = {getattr(law.params, name) for row in laws for law in row}
    if len(values) != 1:
        raise _NotVector(name)
    return values.pop()


class _NotVector(Exception):
    """The laws of a batch cannot be stepped as one set of arrays (the caller steps them one by one)."""


def _clamp(x: np.ndarray, lim: np.ndarray) -> np.ndarray:
    # control.clamp: lim if x > lim, -lim if x < -lim, else x (NaN passes through, as there)
    return np.where(x > lim, lim, np.where(x < -lim, -lim, x))


def _mdds_step(laws):
    h, c1, b_bar, a, lim = _fields(laws, ("h_s", "c1_1_s", "b_bar", "a_1_s", "u_limit_v"))
    aw = _uniform(laws, "anti_windup")
    bh = b_bar * h
    st = {"x2s": np.zeros_like(h), "ues": np.zeros_like(h), "primed": False}

    def step(th, om, rth, rom, ral):
        x1 = rth - th
        x2 = rom - om
        ues = st["ues"]
        if st["primed"]:
            ues = ues - (x2 - st["x2s"]) / bh
        f = ral + a * om
        sliding = c1 * (x1 + h * x2)
        u = -f / b_bar - (sliding + x2) / bh + ues
        uv = _clamp(u, lim)
        nxt = -sliding
        if aw:
            nxt = nxt + bh * (uv - u)
        st.update(x2s=nxt, ues=ues, primed=True)
        return uv

    return step


def _tdc_step(laws):
    h, g, a, kd, kp, lim = _fields(laws, ("h_s", "g_bar_rad_s2_v", "a_1_s", "kd_1_s", "kp_1_s2", "u_limit_v"))
    applied = _uniform(laws, "use_applied_u")
    st = {"om": np.zeros_like(h), "u": np.zeros_like(h), "primed": False}

    def step(th, om, rth, rom, ral):
        h_hat = 0.0
        if st["primed"]:
            alpha = (om - st["om"]) / h
            h_hat = alpha + a * st["om"] - g * st["u"]
        e = rth - th
        e_dot = rom - om
        u = (ral + a * om - h_hat + kd * e_dot + kp * e) / g
        uv = _clamp(u, lim)
        st.update(om=om, u=uv if applied else u, primed=True)
        return uv

    return step


def _pid_step(laws):
    names = ("h_s", "kp_v_rad", "ki_v_rad_s", "kd_v_s_rad", "u_limit_v", "derivative_filter_s")
    h, kp, ki, kd, lim, tf = _fields(laws, names)
    beta, kfv, kfa = _fields(laws, ("setpoint_weight", "kff_vel_v_s_rad", "kff_acc_v_s2_rad"))
    tt = np.array([[law.params.effective_tracking_time_s for law in row] for row in laws])
    mode, on = _uniform(laws, "anti_windup"), _uniform(laws, "derivative_on")
    filtered = bool(np.all(tf > 0.0))
    if not filtered and np.any(tf > 0.0):
        raise _NotVector("derivative_filter_s")
    st = {"e": np.zeros_like(h), "i": np.zeros_like(h), "d": np.zeros_like(h), "primed": False}

    def step(th, om, rth, rom, ral):
        e = rth - th
        if on == "measurement":
            e_dot = rom - om
        else:
            e_dot = (e - st["e"]) / h if st["primed"] else np.zeros_like(e)
        d_raw = kd * e_dot
        d = st["d"] + h / (tf + h) * (d_raw - st["d"]) if filtered else d_raw
        prop = kp * (beta * rth - th)
        ff = kfv * rom + kfa * ral
        v = prop + st["i"] + d + ff
        u = _clamp(v, lim)
        integral = st["i"]
        inc = h * ki * e
        if mode == "none":
            integral = integral + inc
        elif mode == "clamp":
            hold = ((v > lim) & (inc > 0.0)) | ((v < -lim) & (inc < 0.0))
            integral = np.where(hold, integral, integral + inc)
        else:
            integral = integral + (inc + h / tt * (u - v))
        st.update(e=e, i=integral, d=d, primed=True)
        return u

    return step


def _adrc_step(laws):
    from deltaservo.dsp.adrc import observer_gains

    h, b0, w, lim = _fields(laws, ("h_s", "b0_rad_s2_v", "wc_rad_s", "u_limit_v"))
    gains = np.array([[observer_gains(law.params) for law in row] for row in laws])
    l1, l2, l3 = gains[..., 0], gains[..., 1], gains[..., 2]
    st: dict = {"z": None}

    def step(th, om, rth, rom, ral):
        z1, z2, z3 = st["z"] if st["z"] is not None else (th, np.zeros_like(th), np.zeros_like(th))
        e = th - z1
        z1 = z1 + l1 * e
        z2 = z2 + l2 * e
        z3 = z3 + l3 * e
        u = (ral + w * w * (rth - z1) + 2.0 * w * (rom - z2) - z3) / b0
        uv = _clamp(u, lim)
        bu = b0 * uv
        st["z"] = (z1 + h * z2 + 0.5 * h * h * (z3 + bu), z2 + h * (z3 + bu), z3)
        return uv

    return step


def _vector_control(laws, refs, cprs: np.ndarray):
    """``control(k, counts (B, 3)) -> u (B, 3)`` stepping every variant's laws as arrays, or
    :class:`_NotVector` when they are not all one vectorised law fed by ``backdiff``."""
    from deltaservo.dsp import adrc, mdds, pid, tdc

    makers = {mdds.step: _mdds_step, tdc.step: _tdc_step, pid.step: _pid_step, adrc.step: _adrc_step}
    steps = {law.step for row in laws for law in row}
    names = {law.estimator.name for row in laws for law in row}
    if len(steps) != 1 or names != {"backdiff"}:
        raise _NotVector("law or estimator")
    step = makers.get(steps.pop())
    if step is None:
        raise _NotVector("law")
    law_step = step(laws)
    h = _fields(laws, ("h_s",))[0]
    rth = np.stack([r.theta_rad for r in refs])  # (B, N, 3)
    rom = np.stack([r.omega_rad_s for r in refs])
    ral = np.stack([r.alpha_rad_s2 for r in refs])
    prev = {"th": rth[:, 0, :].copy()}

    def control(k: int, counts: np.ndarray) -> np.ndarray:
        th = counts / cprs
        om = (th - prev["th"]) / h  # BackDiff: (θ(k) - θ(k-1)) / h
        prev["th"] = th
        return law_step(th, om, rth[:, k], rom[:, k], ral[:, k])

    return control


@dataclass(frozen=True)
class BatchResult:
    """Per variant (axis 0): ``counts`` (B, N, 3) int64 at t_k, ``u_v`` (B, N, 3) [V];
    ``errors``: per variant "" or the one-line reason it failed."""

    counts: np.ndarray
    u_v: np.ndarray
    errors: list[str]


def run_batch(
    exp,
    controller: str,
    params: Sequence[RobotParams],
    designs: Sequence[RobotParams] | None = None,
    estimator: str = "backdiff",
    vectorise: bool = True,
) -> BatchResult:
    """Run ``exp`` with ``controller`` on every robot of ``params`` at once (one timing, ideal
    encoders), the laws of variant i designed on ``designs[i]`` (default: ``params[i]``), fed by
    the float estimator ``estimator``. The laws are stepped as arrays when they can be (PID,
    MDDS, TDC, ADRC with ``backdiff``); otherwise, or with ``vectorise=False``, one variant at a
    time. Each variant follows its own reference (from its own geometry and timing)."""
    from deltaservo.sim import controllers
    from deltaservo.sim.experiments import reference_track
    from deltaservo.sim.loop import float_control

    params = list(params)
    check_batch(params)
    designs = list(designs) if designs is not None else params
    # the reference depends on the geometry and the timing only, a design on its robot: each
    # distinct one is built once (a study's variants usually share both)
    ref_of: dict = {}
    law_of: dict = {}
    refs, laws = [], []
    for p, d in zip(params, designs):
        key = (p.geometry, p.timing)
        if key not in ref_of:
            ref_of[key] = reference_track(exp, p)
        r = ref_of[key]
        if (d, r.theta0_rad) not in law_of:
            law_of[(d, r.theta0_rad)] = controllers.build(
                controller, exp, d, r.theta0_rad, estimator=estimator
            )
        refs.append(r)
        laws.append(law_of[(d, r.theta0_rad)])
    theta0 = np.array([r.theta0_rad for r in refs])
    plant = BatchPlant(params, theta0)
    n = refs[0].t_s.size
    try:
        vector = _vector_control(laws, refs, plant.cpr) if vectorise else None
    except _NotVector:
        vector = None
    controls = (
        []
        if vector is not None
        else [float_control(row, r, p.counts_per_rad) for row, r, p in zip(laws, refs, params)]
    )
    n_sub = params[0].timing.plant_steps_per_control
    b = len(params)
    counts = np.empty((b, n, 3), dtype=np.int64)
    u_log = np.zeros((b, n, 3))
    for k in range(n):
        c = plant.encoder_counts()
        counts[:, k] = c
        if vector is not None:
            u = vector(k, c)
            u_log[:, k] = u
            plant.advance(u, n_sub)
            continue
        rows = c.tolist()
        u = np.zeros((b, 3))
        for i, ctl in enumerate(controls):
            if not plant.failed[i]:
                try:
                    u[i] = ctl(k, rows[i])
                except (ValueError, ArithmeticError) as exc:
                    plant._fail(np.arange(b) == i, f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
        u_log[:, k] = u
        plant.advance(u, n_sub)
    return BatchResult(counts, u_log, list(plant.reason))
