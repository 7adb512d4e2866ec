"""The simulated robot: three voltage-driven joints of the delta, integrated at a fixed step.

:class:`DeltaPlant` integrates the model of :mod:`deltaservo.sim.dynamics` with classical RK4 at
``params.timing.plant_rate_hz`` (10 kHz by default), the command held constant over each plant
step (zero-order hold). The derivative is written in scalar Python (``math``), because numpy's
per-call overhead on 3-vectors would dominate; it avoids J and M altogether:

* forward kinematics gives the forearm vectors s_i = C_i - B_i and d_i = s_iᵀ·∂B_i/∂θ_i;
* with λ the forearm forces (platform force F = m_nt·(p̈ + g·ẑ) = Σ λ_j·s_j), the joint and closure
  equations  I_b·θ̈_i = τ'_i - d_i·λ_i  and  s_iᵀ·p̈ = d_i·θ̈_i + c_i  give one symmetric 3×3 system
  (S·Sᵀ + m_nt·diag(d²)/I_b)·λ = m_nt·(d∘τ'/I_b + c + g·s_z),
  identical to M(θ)·θ̈ = τ' - m_nt·Jᵀ·(J̇·θ̇ + g·ẑ) with M = I_b·𝟙 + m_nt·JᵀJ.
"""

from __future__ import annotations

import math

import numpy as np

from deltaservo.common.numbers import is_int
from deltaservo.sim.dynamics import arm_gravity_lever_kg_m, joint_inertia_kg_m2, platform_mass_kg
from deltaservo.sim.kinematics import PSI_RAD, WorkspaceError, forward_kinematics
from deltaservo.sim.params import RobotParams

__all__ = ["DeltaPlant"]


def _make_acceleration(params: RobotParams):
    """Return ``accel(t1, t2, t3, w1, w2, w3, q1, q2, q3) -> (a1, a2, a3)``: θ̈ (rad/s²) for
    angles t (rad), speeds w (rad/s) and net drive torques q (N·m) = motor + disturbance, before
    friction. All constants are bound as locals of the closure."""
    geo, drv = params.geometry, params.drive
    La, Lb2 = geo.La_m, geo.Lb_m**2
    r0 = geo.Lh_m - geo.Lr_m
    c1, c2, c3 = (math.cos(x) for x in PSI_RAD)
    s1, s2, s3 = (math.sin(x) for x in PSI_RAD)
    Ib = joint_inertia_kg_m2(params)
    inv_Ib = 1.0 / Ib
    m = platform_mass_kg(params)
    g = params.gravity_m_s2
    g_arm = g * arm_gravity_lever_kg_m(params)
    visc = drv.viscous_nm_s_rad
    coul = drv.coulomb_nm
    inv_ws = 1.0 / drv.coulomb_smoothing_rad_s
    cos, sin, sqrt, tanh = math.cos, math.sin, math.sqrt, math.tanh

    def accel(t1, t2, t3, w1, w2, w3, q1, q2, q3):
        ca, sa = cos(t1), sin(t1)
        cb, sb = cos(t2), sin(t2)
        cc, sc = cos(t3), sin(t3)
        # sphere centres E_i = B_i - R_i·[Lr, 0, 0]
        ra, rb, rc = r0 + La * ca, r0 + La * cb, r0 + La * cc
        e1x, e1y, e1z = ra * c1, ra * s1, -La * sa
        e2x, e2y, e2z = rb * c2, rb * s2, -La * sb
        e3x, e3y, e3z = rc * c3, rc * s3, -La * sc
        # FK: P = E_1 + α·u + β·v + t·(u × v), lower root
        ux, uy, uz = e2x - e1x, e2y - e1y, e2z - e1z
        vx, vy, vz = e3x - e1x, e3y - e1y, e3z - e1z
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        uu = ux * ux + uy * uy + uz * uz
        vv = vx * vx + vy * vy + vz * vz
        uv = ux * vx + uy * vy + uz * vz
        k = 0.5 / (uu * vv - uv * uv)
        al = k * vv * (uu - uv)
        be = k * uu * (vv - uv)
        qx, qy, qz = al * ux + be * vx, al * uy + be * vy, al * uz + be * vz
        disc = (Lb2 - (qx * qx + qy * qy + qz * qz)) / (nx * nx + ny * ny + nz * nz)
        if disc < 0.0:
            raise WorkspaceError(
                f"joint angles ({t1:.4f}, {t2:.4f}, {t3:.4f}) rad are outside "
                "the workspace: the forearms cannot reach a common platform point"
            )
        tt = sqrt(disc)
        if nz > 0.0:
            tt = -tt
        px, py, pz = e1x + qx + tt * nx, e1y + qy + tt * ny, e1z + qz + tt * nz
        # forearm vectors s_i = P - E_i, and b_i = ∂E_i/∂θ_i = -La·(sin θ cψ, sin θ sψ, cos θ)
        a1x, a1y, a1z = px - e1x, py - e1y, pz - e1z
        a2x, a2y, a2z = px - e2x, py - e2y, pz - e2z
        a3x, a3y, a3z = px - e3x, py - e3y, pz - e3z
        h1 = a1x * c1 + a1y * s1
        h2 = a2x * c2 + a2y * s2
        h3 = a3x * c3 + a3y * s3
        d1 = -La * (sa * h1 + ca * a1z)
        d2 = -La * (sb * h2 + cb * a2z)
        d3 = -La * (sc * h3 + cc * a3z)
        # ṗ = S⁻¹·(d∘ω) via the adjugate (columns s_j × s_k / det)
        x1, y1, z1 = a2y * a3z - a2z * a3y, a2z * a3x - a2x * a3z, a2x * a3y - a2y * a3x
        x2, y2, z2 = a3y * a1z - a3z * a1y, a3z * a1x - a3x * a1z, a3x * a1y - a3y * a1x
        x3, y3, z3 = a1y * a2z - a1z * a2y, a1z * a2x - a1x * a2z, a1x * a2y - a1y * a2x
        inv_det = 1.0 / (a1x * x1 + a1y * y1 + a1z * z1)
        f1, f2, f3 = d1 * w1 * inv_det, d2 * w2 * inv_det, d3 * w3 * inv_det
        vpx = f1 * x1 + f2 * x2 + f3 * x3
        vpy = f1 * y1 + f2 * y2 + f3 * y3
        vpz = f1 * z1 + f2 * z2 + f3 * z3
        # c_i = s_i·b'_i·ω_i² - |ṡ_i|², ṡ_i = ṗ - b_i·ω_i, b'_i = -La·(cos θ cψ, cos θ sψ, -sin θ)
        La_w = La * w1
        dx, dy, dz = vpx + La_w * sa * c1, vpy + La_w * sa * s1, vpz + La_w * ca
        cc1 = La * (sa * a1z - ca * h1) * w1 * w1 - (dx * dx + dy * dy + dz * dz)
        La_w = La * w2
        dx, dy, dz = vpx + La_w * sb * c2, vpy + La_w * sb * s2, vpz + La_w * cb
        cc2 = La * (sb * a2z - cb * h2) * w2 * w2 - (dx * dx + dy * dy + dz * dz)
        La_w = La * w3
        dx, dy, dz = vpx + La_w * sc * c3, vpy + La_w * sc * s3, vpz + La_w * cc
        cc3 = La * (sc * a3z - cc * h3) * w3 * w3 - (dx * dx + dy * dy + dz * dz)
        # τ' = drive - friction - arm gravity  (arm gravity torque is -g_arm·cos θ)
        q1 = q1 - visc * w1 - coul * tanh(w1 * inv_ws) + g_arm * ca
        q2 = q2 - visc * w2 - coul * tanh(w2 * inv_ws) + g_arm * cb
        q3 = q3 - visc * w3 - coul * tanh(w3 * inv_ws) + g_arm * cc
        # (S·Sᵀ + m·diag(d²)/I_b)·λ = m·(d∘τ'/I_b + c + g·s_z), solved by the adjugate
        k11 = Lb2 + m * d1 * d1 * inv_Ib
        k22 = Lb2 + m * d2 * d2 * inv_Ib
        k33 = Lb2 + m * d3 * d3 * inv_Ib
        k12 = a1x * a2x + a1y * a2y + a1z * a2z
        k13 = a1x * a3x + a1y * a3y + a1z * a3z
        k23 = a2x * a3x + a2y * a3y + a2z * a3z
        r1 = m * (d1 * q1 * inv_Ib + cc1 + g * a1z)
        r2 = m * (d2 * q2 * inv_Ib + cc2 + g * a2z)
        r3 = m * (d3 * q3 * inv_Ib + cc3 + g * a3z)
        A11 = k22 * k33 - k23 * k23
        A12 = k13 * k23 - k12 * k33
        A13 = k12 * k23 - k13 * k22
        A22 = k11 * k33 - k13 * k13
        A23 = k12 * k13 - k11 * k23
        A33 = k11 * k22 - k12 * k12
        inv_k = 1.0 / (k11 * A11 + k12 * A12 + k13 * A13)
        l1 = (A11 * r1 + A12 * r2 + A13 * r3) * inv_k
        l2 = (A12 * r1 + A22 * r2 + A23 * r3) * inv_k
        l3 = (A13 * r1 + A23 * r2 + A33 * r3) * inv_k
        return (q1 - d1 * l1) * inv_Ib, (q2 - d2 * l2) * inv_Ib, (q3 - d3 * l3) * inv_Ib

    return accel


def _make_split_stepper(params: RobotParams):
    """Return ``run(state, drive_nm, n_steps) -> state`` for the default integrator.

    RK4 in which the configuration-dependent terms (kinematics, inertia, gravity) are evaluated
    once per step at the midpoint θ + (h/2)·ω and held for the four stages, while the
    velocity-dependent terms (back-EMF, friction, Coriolis) are evaluated at every stage. In θ this
    is the midpoint rule (second order, with an error constant set by how fast M(θ) and G(θ) vary,
    which is slowly); it costs about half of a full RK4 step. ``state`` is
    ``(t1, t2, t3, w1, w2, w3)``, ``drive_nm`` the constant joint torques k_u·u + τ_d (N·m).
    """
    geo, drv = params.geometry, params.drive
    La, Lb2 = geo.La_m, geo.Lb_m**2
    r0 = geo.Lh_m - geo.Lr_m
    c2, s2 = math.cos(PSI_RAD[1]), math.sin(PSI_RAD[1])  # limb 1 has ψ = 0: cos 1, sin 0
    c3, s3 = math.cos(PSI_RAD[2]), math.sin(PSI_RAD[2])
    inv_Ib = 1.0 / joint_inertia_kg_m2(params)
    m = platform_mass_kg(params)
    g = params.gravity_m_s2
    g_arm = g * arm_gravity_lever_kg_m(params)
    kd = drv.damping_nm_s_rad  # back-EMF + viscous (N·m·s/rad)
    coul = drv.coulomb_nm
    inv_ws = 1.0 / drv.coulomb_smoothing_rad_s
    h = params.plant_step_s
    hh, h6 = 0.5 * h, h / 6.0
    cos, sin, sqrt, tanh = math.cos, math.sin, math.sqrt, math.tanh

    def run(state, drive_nm, n_steps):
        t1, t2, t3, w1, w2, w3 = state
        F1, F2, F3 = drive_nm

        def accel(w1, w2, w3):
            # velocity-dependent part, configuration held (see the loop below)
            q1 = G1 - kd * w1 - coul * tanh(w1 * inv_ws)
            q2 = G2 - kd * w2 - coul * tanh(w2 * inv_ws)
            q3 = G3 - kd * w3 - coul * tanh(w3 * inv_ws)
            vpx = j11 * w1 + j12 * w2 + j13 * w3
            vpy = j21 * w1 + j22 * w2 + j23 * w3
            vpz = j31 * w1 + j32 * w2 + j33 * w3
            dx, dz = vpx - b1x * w1, vpz - b1z * w1
            r1 = e1 * q1 + ka1 * w1 * w1 - (dx * dx + vpy * vpy + dz * dz) + gz1
            dx, dy, dz = vpx - b2x * w2, vpy - b2y * w2, vpz - b2z * w2
            r2 = e2 * q2 + ka2 * w2 * w2 - (dx * dx + dy * dy + dz * dz) + gz2
            dx, dy, dz = vpx - b3x * w3, vpy - b3y * w3, vpz - b3z * w3
            r3 = e3 * q3 + ka3 * w3 * w3 - (dx * dx + dy * dy + dz * dz) + gz3
            return (
                q1 * inv_Ib - e1 * (A11 * r1 + A12 * r2 + A13 * r3),
                q2 * inv_Ib - e2 * (A12 * r1 + A22 * r2 + A23 * r3),
                q3 * inv_Ib - e3 * (A13 * r1 + A23 * r2 + A33 * r3),
            )

        for _ in range(n_steps):
            # ---- configuration terms at the predicted midpoint ----
            m1, m2, m3 = t1 + hh * w1, t2 + hh * w2, t3 + hh * w3
            ca, sa = cos(m1), sin(m1)
            cb, sb = cos(m2), sin(m2)
            cc, sc = cos(m3), sin(m3)
            # sphere centres E_i, forward kinematics (lower intersection)
            ra, rb, rc = r0 + La * ca, r0 + La * cb, r0 + La * cc
            e1x, e1z = ra, -La * sa
            e2x, e2y, e2z = rb * c2, rb * s2, -La * sb
            e3x, e3y, e3z = rc * c3, rc * s3, -La * sc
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
            if disc < 0.0:
                raise WorkspaceError(
                    f"joint angles ({m1:.4f}, {m2:.4f}, {m3:.4f}) rad are outside "
                    "the workspace: the forearms cannot reach a common platform point"
                )
            tt = -sqrt(disc) if nz > 0.0 else sqrt(disc)
            px, py, pz = e1x + qx + tt * nx, qy + tt * ny, e1z + qz + tt * nz
            # forearm vectors s_i = P - E_i; d_i = s_i·b_i; κ_i = s_i·∂b_i/∂θ_i
            a1x, a1y, a1z = px - e1x, py, pz - e1z
            a2x, a2y, a2z = px - e2x, py - e2y, pz - e2z
            a3x, a3y, a3z = px - e3x, py - e3y, pz - e3z
            h2 = a2x * c2 + a2y * s2
            h3 = a3x * c3 + a3y * s3
            d1 = -La * (sa * a1x + ca * a1z)
            d2 = -La * (sb * h2 + cb * a2z)
            d3 = -La * (sc * h3 + cc * a3z)
            ka1 = La * (sa * a1z - ca * a1x)
            ka2 = La * (sb * a2z - cb * h2)
            ka3 = La * (sc * a3z - cc * h3)
            b1x, b1z = -La * sa, -La * ca
            b2x, b2y, b2z = -La * sb * c2, -La * sb * s2, -La * cb
            b3x, b3y, b3z = -La * sc * c3, -La * sc * s3, -La * cc
            # J = S⁻¹·diag(d) through the adjugate of S (rows s_i)
            x1, y1, z1 = a2y * a3z - a2z * a3y, a2z * a3x - a2x * a3z, a2x * a3y - a2y * a3x
            x2, y2, z2 = a3y * a1z - a3z * a1y, a3z * a1x - a3x * a1z, a3x * a1y - a3y * a1x
            x3, y3, z3 = a1y * a2z - a1z * a2y, a1z * a2x - a1x * a2z, a1x * a2y - a1y * a2x
            inv_det = 1.0 / (a1x * x1 + a1y * y1 + a1z * z1)
            f1, f2, f3 = d1 * inv_det, d2 * inv_det, d3 * inv_det
            j11, j12, j13 = x1 * f1, x2 * f2, x3 * f3
            j21, j22, j23 = y1 * f1, y2 * f2, y3 * f3
            j31, j32, j33 = z1 * f1, z2 * f2, z3 * f3
            # m·K⁻¹ with K = S·Sᵀ + m·diag(d²)/I_b (symmetric adjugate)
            e1, e2, e3 = d1 * inv_Ib, d2 * inv_Ib, d3 * inv_Ib
            k11, k22, k33 = Lb2 + m * d1 * e1, Lb2 + m * d2 * e2, Lb2 + m * d3 * e3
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
            G1, G2, G3 = F1 + g_arm * ca, F2 + g_arm * cb, F3 + g_arm * cc
            gz1, gz2, gz3 = g * a1z, g * a2z, g * a3z
            # ---- RK4 stages in ω (θ̇ = ω exactly; θ̈ from accel) ----
            a1, a2, a3 = accel(w1, w2, w3)
            p1, p2, p3 = w1 + hh * a1, w2 + hh * a2, w3 + hh * a3
            b1, b2, b3 = accel(p1, p2, p3)
            q1, q2, q3 = w1 + hh * b1, w2 + hh * b2, w3 + hh * b3
            c1, c2_, c3_ = accel(q1, q2, q3)
            r1, r2, r3 = w1 + h * c1, w2 + h * c2_, w3 + h * c3_
            d1_, d2_, d3_ = accel(r1, r2, r3)
            t1 += h6 * (w1 + 2.0 * (p1 + q1) + r1)
            t2 += h6 * (w2 + 2.0 * (p2 + q2) + r2)
            t3 += h6 * (w3 + 2.0 * (p3 + q3) + r3)
            w1 += h6 * (a1 + 2.0 * (b1 + c1) + d1_)
            w2 += h6 * (a2 + 2.0 * (b2 + c2_) + d2_)
            w3 += h6 * (a3 + 2.0 * (b3 + c3_) + d3_)
        return t1, t2, t3, w1, w2, w3

    return run


def _make_rk4_stepper(params: RobotParams):
    """Return ``run(state, drive_nm, n_steps) -> state`` for classical RK4 on the full
    derivative (four evaluations of everything per step): the slower reference integrator."""
    accel = _make_acceleration(params)
    ke = params.drive.damping_nm_s_rad - params.drive.viscous_nm_s_rad  # back-EMF only
    h = params.plant_step_s
    hh, h6 = 0.5 * h, h / 6.0

    def run(state, drive_nm, n_steps):
        t1, t2, t3, w1, w2, w3 = state
        f1, f2, f3 = drive_nm
        for _ in range(n_steps):
            a1, a2, a3 = accel(t1, t2, t3, w1, w2, w3, f1 - ke * w1, f2 - ke * w2, f3 - ke * w3)
            p1, p2, p3 = w1 + hh * a1, w2 + hh * a2, w3 + hh * a3
            b1, b2, b3 = accel(
                t1 + hh * w1, t2 + hh * w2, t3 + hh * w3, p1, p2, p3, f1 - ke * p1, f2 - ke * p2, f3 - ke * p3
            )
            q1, q2, q3 = w1 + hh * b1, w2 + hh * b2, w3 + hh * b3
            c1, c2, c3 = accel(
                t1 + hh * p1, t2 + hh * p2, t3 + hh * p3, q1, q2, q3, f1 - ke * q1, f2 - ke * q2, f3 - ke * q3
            )
            r1, r2, r3 = w1 + h * c1, w2 + h * c2, w3 + h * c3
            d1, d2, d3 = accel(
                t1 + h * q1, t2 + h * q2, t3 + h * q3, r1, r2, r3, f1 - ke * r1, f2 - ke * r2, f3 - ke * r3
            )
            t1 += h6 * (w1 + 2.0 * (p1 + q1) + r1)
            t2 += h6 * (w2 + 2.0 * (p2 + q2) + r2)
            t3 += h6 * (w3 + 2.0 * (p3 + q3) + r3)
            w1 += h6 * (a1 + 2.0 * (b1 + c1) + d1)
            w2 += h6 * (a2 + 2.0 * (b2 + c2) + d2)
            w3 += h6 * (a3 + 2.0 * (b3 + c3) + d3)
        return t1, t2, t3, w1, w2, w3

    return run


_STEPPERS = {"midpoint-rk4": _make_split_stepper, "rk4": _make_rk4_stepper}


class DeltaPlant:
    """The three joints of the delta robot with their drives, in SI units.

    * :meth:`step` / :meth:`advance` apply a command of three volts, each clamped to
      ±``params.drive.command_limit_v`` and held for one or ``n_steps`` plant steps of
      ``params.plant_step_s`` (100 µs by default): zero-order hold.
    * :attr:`theta_rad`, :attr:`omega_rad_s`: joint angles (positive downward) and speeds,
      float64 arrays of shape (3,) (copies); :attr:`time_s` since construction (starts at 0).
    * :meth:`encoder_counts`: ``floor(θ·counts_per_rad) + offset`` as Python ints: an ideal
      incremental encoder on the motor shaft that read ``offset`` at θ = 0.
    * :attr:`disturbance_nm`: an external joint torque (N·m, three floats, added to the motor
      torque), zero by default; set it between calls.

    ``integrator``: ``"midpoint-rk4"`` (default: RK4 with the configuration terms held at the
    step's midpoint, see :func:`_make_split_stepper`) or ``"rk4"`` (classical RK4 on the full
    derivative, about twice the cost); speeds in docs/performance.md.

    Raises :class:`~deltaservo.sim.kinematics.WorkspaceError` if the start pose or a later state
    leaves the workspace, ``ValueError`` for inputs that are not three finite numbers.
    """

    def __init__(
        self,
        params: RobotParams,
        theta0_rad=(0.0, 0.0, 0.0),
        omega0_rad_s=(0.0, 0.0, 0.0),
        encoder_offset_counts=(0, 0, 0),
        integrator: str = "midpoint-rk4",
    ) -> None:
        if not isinstance(params, RobotParams):
            raise ValueError(f"params must be a RobotParams, not {params!r}")
        if integrator not in _STEPPERS:
            raise ValueError(f"integrator must be one of {', '.join(_STEPPERS)}, not {integrator!r}")
        offsets = tuple(encoder_offset_counts)
        if len(offsets) != 3 or not all(is_int(o) for o in offsets):
            raise ValueError(f"encoder_offset_counts must be three ints, not {encoder_offset_counts!r}")
        # RK4 is stable for h·λ < 2.78; the stiffest mode is the Coulomb layer (slope τ_c/ω_s)
        # plus damping acting on the smallest inertia I_b (M(θ) >= I_b·𝟙).
        d = params.drive
        stiffness = (
            (d.coulomb_nm / d.coulomb_smoothing_rad_s + d.damping_nm_s_rad)
            * params.plant_step_s
            / joint_inertia_kg_m2(params)
        )
        if stiffness > 2.5:
            raise ValueError(
                f"timing.plant_rate_hz = {params.timing.plant_rate_hz} is too low for "
                f"drive.coulomb_smoothing_rad_s = {d.coulomb_smoothing_rad_s:g} "
                f"(h·λ = {stiffness:.2f} > 2.5, RK4 would be unstable)"
            )
        self.params = params
        self.integrator = integrator
        self._state = _three_floats("theta0_rad", theta0_rad) + _three_floats("omega0_rad_s", omega0_rad_s)
        forward_kinematics(params.geometry, self._state[:3])  # reject an unreachable start now
        self._offsets = offsets
        self._steps = 0
        self._h = params.plant_step_s
        self._limit = params.drive.command_limit_v
        self._volt_to_nm = params.drive.torque_per_volt_nm_v
        self._counts_per_rad = params.counts_per_rad
        self._run = _STEPPERS[integrator](params)
        self.disturbance_nm = (0.0, 0.0, 0.0)

    @property
    def theta_rad(self) -> np.ndarray:
        return np.array(self._state[:3])

    @property
    def omega_rad_s(self) -> np.ndarray:
        return np.array(self._state[3:])

    @property
    def time_s(self) -> float:
        return self._steps * self._h

    @property
    def platform_position_m(self) -> np.ndarray:
        """P (m) in the base frame, by forward kinematics."""
        return forward_kinematics(self.params.geometry, self._state[:3])

    def encoder_counts(self) -> tuple[int, int, int]:
        cpr = self._counts_per_rad
        t1, t2, t3 = self._state[:3]
        o1, o2, o3 = self._offsets
        return math.floor(t1 * cpr) + o1, math.floor(t2 * cpr) + o2, math.floor(t3 * cpr) + o3

    def step(self, u_v) -> None:
        """Advance one plant step with the command ``u_v`` (three volts, clamped)."""
        self.advance(u_v, 1)

    def advance(self, u_v, n_steps: int) -> None:
        """Advance ``n_steps`` >= 0 plant steps with the command ``u_v`` (three volts, clamped)
        held constant."""
        if not is_int(n_steps) or n_steps < 0:
            raise ValueError(f"n_steps must be a non-negative int, not {n_steps!r}")
        lim, kv = self._limit, self._volt_to_nm
        u1, u2, u3 = (min(max(u, -lim), lim) for u in _three_floats("u_v", u_v))
        e1, e2, e3 = _three_floats("disturbance_nm", self.disturbance_nm)
        self._state = self._run(self._state, (kv * u1 + e1, kv * u2 + e2, kv * u3 + e3), n_steps)
        self._steps += n_steps


def _three_floats(name: str, values) -> tuple[float, float, float]:
    try:
        a, b, c = (float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be three numbers, not {values!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        raise ValueError(f"{name} must be finite, not {values!r}")
    return a, b, c
