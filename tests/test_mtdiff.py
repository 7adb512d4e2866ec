"""The ``mtdiff`` estimator (dsp/mtdiff.py): mt's interpolated position and its backward
difference. Oracles: analytic motions (tests/mt_motion.py), the float estimator against the
bit-true one, the physical speed bound, and MDDS's closed loop against backdiff and mt."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
from mt_motion import AGE_SAT, synthesise

from deltaservo.dsp import formats as F
from deltaservo.dsp.measure import fixed_estimator, float_estimator
from deltaservo.dsp.mt import MT, EdgeTiming, min_edge_cycles
from deltaservo.dsp.mtdiff import MTDiff, QMTDiff
from deltaservo.dsp.target import C28X_150MHZ
from deltaservo.hdl.regmap import build_register_map

CLK = 50_000_000
H = 1e-3
TS = CLK // 1000
CPR = 63662.0
DMIN = min_edge_cycles(3)
DIR_LSB = build_register_map(3, output="dac").definition("ENC_STATUS").field("direction").lsb
TIMING = EdgeTiming(TS, DMIN, DIR_LSB)
V_LSB = 2.0**-F.MT_VELOCITY.frac_bits

# constant acceleration from 0.5 to 3.7 counts/sample: a few edges per sample, the low speeds of
# Experiment 2, where mt's mean edge age is a large fraction of a sample
V0, ACC, Y0 = 500.0, 8000.0, 1000.3  # counts/s, counts/s², counts


def _y(t):
    return Y0 + V0 * t + 0.5 * ACC * t * t


def _float_run(est, reg):
    st = est.initial_state(0.0)
    out = []
    for n, a, u in zip(reg.counts.tolist(), reg.age_cycles.tolist(), reg.up.tolist()):
        st, m = est.step(st, n, a / CLK, u)
        out.append((m.theta_rad * CPR, m.omega_rad_s * CPR * H))  # counts, counts/sample
    return np.array(out)


def test_mtdiff_velocity_lags_half_a_sample_where_mt_lags_half_a_sample_plus_the_mean_edge_age():
    reg = synthesise(_y, 0.4)
    t = reg.t_s
    # true speed at t_k - h/2, counts/sample; under constant acceleration an estimator's extra
    # lag beyond h/2 is -(error)/(ACC·h²) samples
    truth = (V0 + ACC * (t - H / 2)) * H
    k = slice(20, None)
    mt = _float_run(MT(H, CPR, DMIN / CLK, AGE_SAT / CLK), reg)
    md = _float_run(MTDiff(H, CPR, DMIN / CLK, AGE_SAT / CLK), reg)
    lag_mt = -np.mean(mt[k, 1] - truth[k]) / (ACC * H * H)
    lag_md = -np.mean(md[k, 1] - truth[k]) / (ACC * H * H)
    # mt: the middle of [τ_{k-1}, τ_k] is (a_k + a_{k-1})/2 further back than t_k - h/2
    age_s = reg.age_cycles / CLK
    expected_mt = np.mean((age_s[1:] + age_s[:-1])[19:] / 2) / H
    assert expected_mt > 0.1
    assert lag_mt == pytest.approx(expected_mt, rel=0.2)
    assert abs(lag_md) < 0.02
    # and the positions are the same (mtdiff reuses mt's)
    np.testing.assert_array_equal(md[:, 0], mt[:, 0])


def test_bit_true_mtdiff_equals_the_float_one_on_the_same_edges_within_its_rounding():
    reg = synthesise(_y, 0.4)
    fl = _float_run(MTDiff(H, CPR, DMIN / CLK, AGE_SAT / CLK), reg)
    est = QMTDiff(TIMING)
    st = est.initial_state(math.floor(Y0))
    worst = 0.0
    for k, (n, a, u) in enumerate(zip(reg.counts.tolist(), reg.age_cycles.tolist(), reg.up.tolist())):
        st, m = est.step(st, n, a, u << DIR_LSB)
        if k:
            worst = max(worst, abs(m.velocity * V_LSB - fl[k, 1]))
    # each position floors its offset (< 1 LSB of SQ32.16, plus the rate's own floor times the
    # age, < 1 LSB more): a difference of two is within 4 LSB
    assert worst <= 4 * V_LSB


def test_bit_true_mtdiff_never_gives_a_speed_beyond_the_decoder_bound_for_any_register_words():
    rnd = random.Random(12)
    est = QMTDiff(TIMING)
    lim = TIMING.velocity_limit_raw
    st = est.initial_state(0)
    specials = [0, 1, TS - 1, TS, AGE_SAT, AGE_SAT - 1]
    for _ in range(20_000):
        n = rnd.choice([rnd.randrange(-(2**31), 2**31), rnd.randrange(-3, 4), 2**31 - 1, -(2**31)])
        a = rnd.choice(specials + [rnd.randrange(0, 2**32)])
        st, m = est.step(st, n, a, rnd.getrandbits(32))
        assert -lim <= m.velocity <= lim


def test_bit_true_mtdiff_is_wrap_safe_across_the_counter_wrap():
    est = QMTDiff(TIMING)
    st = est.initial_state(2**31 - 3)
    v = []
    for k in range(8):  # 2 counts per sample, edges mid-sample
        n = ((2**31 - 3 + 2 * (k + 1) + 2**31) % 2**32) - 2**31
        st, m = est.step(st, n, TS // 4, 1 << DIR_LSB)
        v.append(m.velocity * V_LSB)
    assert all(x == pytest.approx(2.0, abs=1e-3) for x in v[2:])


def test_mtdiff_is_registered_costs_mt_without_its_multiply_plus_its_difference():
    assert float_estimator("mtdiff", H, counts_per_rad=CPR).name == "mtdiff"
    est = fixed_estimator("mtdiff", timing=TIMING)
    assert est.registers == ("POSITION", "EDGE_AGE_CYCLES", "ENC_STATUS")
    mt = fixed_estimator("mt", velocity=False, timing=TIMING)
    extra = sum(C28X_150MHZ.cost(op) * n for op, n in {"load": 2, "store": 2, "sub": 4, "branch": 2}.items())
    assert est.step_cycles(C28X_150MHZ) == mt.step_cycles(C28X_150MHZ) + extra


def _tv_and_rms(r, j):
    u = r.u_v[:, j]
    e = r.theta_ref_rad[:, j] - r.theta_rad[:, j]
    return float(np.abs(np.diff(u)).sum()), float(np.sqrt(np.mean(e**2)) * 1e3)


def test_mdds_with_mtdiff_moves_its_command_several_times_less_than_with_backdiff_or_mt_on_experiment2(
    monkeypatch,
):
    """Experiment 2 on the bit-true model backend (edges at their physical times), the first
    0.5 s: MDDS with mtdiff has under a third of backdiff's TV(u) on every joint at an error no
    worse than 1.2× backdiff's; with mt it is rougher than backdiff (the lag of the edge age).
    All three at backdiff's margin |b̄| = 3b (the comparison of the estimators alone)."""
    from deltaservo.sim import controllers

    for v in ("mt", "mtdiff"):
        monkeypatch.setitem(controllers.B_BAR_MARGIN, v, controllers.B_BAR_MARGIN["backdiff"])
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.model_loop import run_model
    from deltaservo.sim.params import RobotParams

    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=0.5)
    runs = {v: run_model(exp, "mdds", RobotParams(), estimator=v) for v in ("backdiff", "mt", "mtdiff")}
    for j in range(3):
        tv_bd, rms_bd = _tv_and_rms(runs["backdiff"], j)
        tv_mt, _ = _tv_and_rms(runs["mt"], j)
        tv_md, rms_md = _tv_and_rms(runs["mtdiff"], j)
        assert tv_md < tv_bd / 3
        assert rms_md <= 1.2 * rms_bd
        assert tv_mt > tv_bd
