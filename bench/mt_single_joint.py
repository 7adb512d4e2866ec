"""Single-joint probe of MDDS with measurement variants (docs/experiments.md, "MDDS with the M/T
estimator: what limits it").

tests/test_mt.py's ``_single_joint`` (a = 53.5, b = 50.8, exact ZOH on 50 sub-steps of 20 µs,
400 000 counts/rev, 1 kHz, MDDS c1 = 20, reference 0.05·(1 - cos 2πt) rad, 1.8 s, edges at
their crossing times rounded up to 50 MHz) plus a command latency of ``delay`` sub-steps (5 =
100 µs, the bit-true loop's one plant step) and these measurements:

backdiff          counts and their backward difference
mt                float mt (dsp/mt.py)
qmt               bit-true mt on the same edges
mt_vel_count_pos  mt velocity, position = count + 1/2 (no interpolation)
mt_vel_floor_pos  mt velocity, position = count (as backdiff)
bd_vel_mt_pos     backdiff velocity, mt's interpolated position
mt_posdiff        mt position, velocity its backward difference (= dsp/mtdiff.py)
mean_exact        exact θ and its (unquantised) backward difference: the lag alone
exact             exact θ and θ̇

Usage: python bench/mt_single_joint.py EST[,EST..] MARGIN[,..] DELAY_SUBSTEPS[,..]
Prints TV(u) [V] and RMS error after 0.2 s [mrad] (true angle).
"""

import math
import sys

import numpy as np

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "tests"))
from zoh_servo import ZohServo

from deltaservo.dsp import mdds
from deltaservo.dsp.control import Reference
from deltaservo.dsp.measure import BackDiff, Measurement
from deltaservo.dsp.mt import MT, QMT, EdgeTiming, min_edge_cycles
from deltaservo.hdl.regmap import build_register_map

DIR_LSB = build_register_map(3, output="dac").definition("ENC_STATUS").field("direction").lsb

CLK = 50_000_000
AGE_SAT = (1 << 32) - 1
DMIN = min_edge_cycles(3)


def run(estimator, margin, delay_sub=0, substeps=50, duration_s=1.8, log=None):
    a, b, h, cpr = 53.5, 50.8, 1e-3, 400_000 / (2 * math.pi)
    p = mdds.MddsParams(c1_1_s=20.0, b_bar=-margin * b, a_1_s=a, h_s=h, u_limit_v=10.0, anti_windup=True)
    plant = ZohServo(a, b, h / substeps)
    st = mdds.initial_state(p)
    bd = BackDiff(h)
    bds = bd.initial_state(0.5 / cpr)
    mt = MT(h, cpr, min_edge_s=DMIN / CLK, age_max_s=AGE_SAT / CLK)
    mts = mt.initial_state(0.5 / cpr)
    last_edge_s, up, us, errs = -1e3, 0, [], []
    qmt = QMT(EdgeTiming(50_000, DMIN, DIR_LSB))
    qs = qmt.initial_state(0)
    w = 2 * math.pi
    u_prev = 0.0
    th_prev, mp_prev = 0.0, 0.5 / cpr
    for k in range(int(round(duration_s / h))):
        t = k * h
        n = math.floor(plant.theta * cpr)
        bds, mb = bd.step(bds, n / cpr)
        age_s = min(math.ceil((t - last_edge_s) * CLK - 1e-6), AGE_SAT) / CLK
        mts, mm = mt.step(mts, n, age_s, up)
        age_c = min(math.ceil((t - last_edge_s) * CLK - 1e-6), AGE_SAT)
        qs, qm = qmt.step(qs, n, age_c, up << DIR_LSB)
        if estimator == "backdiff":
            m = mb
        elif estimator == "qmt":  # bit-true mt on the same edges
            m = Measurement(qm.position * 2.0**-16 / cpr, qm.velocity * 2.0**-16 / h / cpr)
        elif estimator == "mt":
            m = mm
        elif estimator == "mt_vel_count_pos":  # mt velocity, raw count (+1/2) as position
            m = Measurement((n + 0.5) / cpr, mm.omega_rad_s)
        elif estimator == "mt_vel_floor_pos":  # mt velocity, raw count as position (as backdiff)
            m = Measurement(n / cpr, mm.omega_rad_s)
        elif estimator == "bd_vel_mt_pos":
            m = Measurement(mm.theta_rad, mb.omega_rad_s)
        elif estimator == "mean_exact":  # unquantised backward difference, exact θ
            m = Measurement(plant.theta, (plant.theta - th_prev) / h)
        elif estimator == "mt_posdiff":  # backward difference of mt's interpolated position
            m = Measurement(mm.theta_rad, (mm.theta_rad - mp_prev) / h)
        elif estimator == "exact":
            m = Measurement(plant.theta, plant.omega)
        th_prev_new, mp_new = plant.theta, mm.theta_rad
        ref = Reference(
            0.05 * (1 - math.cos(w * t)), 0.05 * w * math.sin(w * t), 0.05 * w * w * math.cos(w * t)
        )
        st, u = mdds.step(p, st, m, ref)
        us.append(u)
        errs.append(ref.theta_rad - plant.theta)
        if log is not None:
            log.append((t, plant.theta, plant.omega, mm.theta_rad, mm.omega_rad_s, mb.omega_rad_s, u))
        for i in range(substeps):
            y0 = plant.theta * cpr
            plant.step(u_prev if i < delay_sub else u)
            y1 = plant.theta * cpr
            if math.floor(y1) != math.floor(y0):
                up = 1 if y1 > y0 else 0
                line = math.floor(y1) if up else math.floor(y1) + 1
                last_edge_s = t + (i + (line - y0) / (y1 - y0)) * h / substeps
        u_prev = u
        th_prev, mp_prev = th_prev_new, mp_new
    us_a, errs_a = np.array(us), np.array(errs)
    return float(np.abs(np.diff(us_a)).sum()), float(np.sqrt(np.mean(errs_a[200:] ** 2)) * 1e3)


if __name__ == "__main__":
    ests = sys.argv[1].split(",")
    margins = [float(x) for x in sys.argv[2].split(",")]
    delays = [int(x) for x in sys.argv[3].split(",")]
    for d in delays:
        for m in margins:
            for e in ests:
                tv, rms = run(e, m, d)
                print(
                    f"latency {d * 20} us  margin {m}  {e:18s} TV(u) {tv:9.1f} V  RMS {rms:.4f} mrad",
                    flush=True,
                )
