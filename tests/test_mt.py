"""The ``mt`` estimator (dsp/mt.py): float against the true speed of analytic motions, bit-true
against float, robustness of the bit-true one, its cycle census, and the ISR with it."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
from mt_motion import AGE_SAT, synthesise

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp.control import ControlParamError
from deltaservo.dsp.measure import fixed_estimator, float_estimator
from deltaservo.dsp.mt import MT, QMT, EdgeTiming, min_edge_cycles
from deltaservo.dsp.target import C28X_150MHZ, CORTEX_M4_168MHZ, CycleCounter
from deltaservo.hdl.regmap import build_register_map

CLK = 50_000_000
RATE = 1000
TS = CLK // RATE
H = 1.0 / RATE
CPR = 63662.0
FILTER = 3
DMIN = min_edge_cycles(FILTER)
DIR_LSB = build_register_map(3, output="dac").definition("ENC_STATUS").field("direction").lsb
TIMING = EdgeTiming(TS, DMIN, DIR_LSB)
VLIM = TIMING.velocity_limit_raw  # SQ16.16 raw, counts/sample
V_LSB = 2.0**-F.MT_VELOCITY.frac_bits
P_LSB = 2.0**-F.MT_POSITION.frac_bits
R_LSB = 2.0**-F.MT_RATE.frac_bits

# analytic motions y(t) in counts (start at a non-integer count, like a real joint)
Y0 = 1000.3
MOTIONS = {
    # 0.37 counts/sample: several samples without an edge (the low-speed rule)
    "slow constant speed": (lambda t: Y0 + 370.0 * t, lambda t: 370.0 + 0 * t, 0.0),
    "constant speed": (lambda t: Y0 + 12_700.0 * t, lambda t: 12_700.0 + 0 * t, 0.0),
    "acceleration": (
        lambda t: Y0 + 200.0 * t + 0.5 * 60_000.0 * t * t,
        lambda t: 200.0 + 60_000.0 * t,
        60_000.0,
    ),
    # ±40 counts at 2 Hz: reversals every 0.25 s
    "reversal": (
        lambda t: Y0 + 40.0 * np.sin(2 * np.pi * 2.0 * t),
        lambda t: 40.0 * 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t),
        40.0 * (2 * np.pi * 2.0) ** 2,
    ),
    # decelerates to rest at t = 0.2 s, then stays
    "stop": (
        lambda t: Y0 + np.where(t < 0.2, 5000.0 * t - 12_500.0 * t * t, 500.0),
        lambda t: np.where(t < 0.2, 5000.0 - 25_000.0 * t, 0.0),
        25_000.0,
    ),
}


def _float_mt() -> MT:
    return MT(H, CPR, min_edge_s=DMIN / CLK, age_max_s=AGE_SAT / CLK)


def _run_float(reg, est=None):
    est = est or _float_mt()
    st = est.initial_state((math.floor(Y0) + 0.5) / CPR)
    out = []
    for n, a, u in zip(reg.counts.tolist(), reg.age_cycles.tolist(), reg.up.tolist()):
        st, m = est.step(st, n, a / CLK, u)
        out.append((m.theta_rad * CPR, m.omega_rad_s * CPR * H))  # counts, counts/sample
    return np.array(out)


def _run_fixed(reg, est=None):
    est = est or QMT(TIMING)
    st = est.initial_state(math.floor(Y0))
    out = []
    for n, a, u in zip(reg.counts.tolist(), reg.age_cycles.tolist(), reg.up.tolist()):
        st, m = est.step(st, n, a, u << DIR_LSB)
        out.append((m.position, m.velocity))
    return out


def _edge_times(reg):
    """Per strobe the last edge's cycle and the previous strobe's last edge's cycle."""
    last = reg.strobe_cycles - reg.age_cycles
    prev = np.concatenate(([last[0]], last[:-1]))
    return last, prev


@pytest.mark.parametrize("name", ["constant speed", "slow constant speed"])
def test_float_mt_velocity_at_constant_speed_is_exact_to_the_clock_quantisation(name):
    y, w, _ = MOTIONS[name]
    reg = synthesise(y, 0.3)
    out = _run_float(reg)
    true = w(reg.t_s) * H
    last, _ = _edge_times(reg)
    edge = reg.age_cycles < TS
    # after the first two edges: a sample with an edge measures ΔX/ΔT, each end of ΔT quantised
    # by < 1 clock, so |error| < v / (ΔT - 1); without an edge it holds the last one
    first = np.nonzero(edge)[0][1]
    for k in range(first + 1, reg.t_s.size):
        if edge[k]:
            dt = last[k] - last[k - 1]
            assert abs(out[k, 1] - true[k]) <= true[k] / (dt - 1) + 1e-9, k
    # backdiff on the same counts: one count per sample of quantisation
    bd = np.diff(reg.counts.astype(float))
    e_mt = np.sqrt(np.mean((out[first + 1 :, 1] - true[first + 1 :]) ** 2))
    e_bd = np.sqrt(np.mean((bd[first:] - true[first + 1 :]) ** 2))
    assert e_mt < e_bd / 20


def test_float_mt_velocity_under_acceleration_is_the_true_speed_at_the_middle_of_its_edge_interval():
    y, w, alpha = MOTIONS["acceleration"]
    reg = synthesise(y, 0.3)
    out = _run_float(reg)
    last, _ = _edge_times(reg)
    for k in range(20, reg.t_s.size):
        # consecutive strobes both with edges (above 1 count/sample: from 13 ms on)
        assert reg.age_cycles[k] < TS and reg.age_cycles[k - 1] < TS
        t_mid = (last[k] + last[k - 1]) / 2 / CLK
        dt = last[k] - last[k - 1]
        v_mid = w(t_mid) * H
        assert abs(out[k, 1] - v_mid) <= v_mid / (dt - 1) + 1e-9
        # against the speed at the strobe: the lag of that middle, alpha·(t_k - t_mid)
        lag_s = reg.t_s[k] - t_mid
        assert abs(out[k, 1] - w(reg.t_s[k]) * H) <= alpha * lag_s * H + v_mid / (dt - 1) + 1e-9


@pytest.mark.parametrize("name", list(MOTIONS))
def test_float_mt_position_is_inside_the_current_count_and_in_motion_closer_to_the_truth_than_the_count(name):
    """In motion the interpolation beats the count (backdiff's position). At rest it cannot: the
    low-speed bound puts the extrapolation on the count's far line (the "stop" motion only checks
    the position stays inside the count, like the count itself)."""
    y, _, _ = MOTIONS[name]
    reg = synthesise(y, 0.5)
    out = _run_float(reg)
    # (θ = count/counts_per_rad, so times counts_per_rad: within 1e-9 count of float rounding)
    assert np.all(out[:, 0] >= reg.counts - 1e-9) and np.all(out[:, 0] < reg.counts + 1)
    if name == "stop":
        return
    true = y(reg.t_s)
    e_mt = np.sqrt(np.mean((out[:, 0] - true) ** 2))
    e_count = np.sqrt(np.mean((reg.counts - true) ** 2))
    assert e_mt < e_count / 2


def test_float_mt_velocity_through_reversals_stays_within_the_acceleration_bound_of_the_truth():
    """With an edge, v is the mean speed over [τ(k-1), τ(k)] (the displacement of the two edge
    lines is exact, reversals included), so |v - ω(t_k)| <= α_max·(t_k - τ(k-1)) plus the clock
    quantisation. Without an edge for a_k, the joint stayed in one count: |ω(t_k)| <= 1/a_k +
    α_max·a_k and |v| <= 1/a_k."""
    y, w, alpha = MOTIONS["reversal"]
    reg = synthesise(y, 1.0)
    out = _run_float(reg)
    true = w(reg.t_s) * H  # counts/sample
    last, _ = _edge_times(reg)
    edge = reg.age_cycles < TS
    first = np.nonzero(edge)[0][1]
    for k in range(first + 1, reg.t_s.size):
        if edge[k]:
            span_s = (reg.t_s[k] * CLK - last[k - 1]) / CLK
            dt = last[k] - last[k - 1]
            bound = alpha * span_s * H + abs(out[k, 1]) / (dt - 1)
        else:
            a_s = reg.age_cycles[k] / CLK
            bound = 2 * H / a_s + alpha * a_s * H
        assert abs(out[k, 1] - true[k]) <= bound + 1e-9, k


def test_float_mt_velocity_of_a_stopped_axis_decays_as_one_count_over_the_age_then_is_zero():
    y, _, _ = MOTIONS["stop"]
    reg = synthesise(y, 0.6)
    out = _run_float(reg)
    still = reg.t_s > 0.25
    assert np.all(np.abs(out[still, 1]) <= TS / reg.age_cycles[still] + 1e-12)
    est = _float_mt()
    st = est.initial_state(0.0)
    st = st._replace(speed_counts_s=5000.0, seen=True, edge_age_s=0.001)
    st, m = est.step(st, 0, AGE_SAT / CLK, 1)
    assert m.omega_rad_s == 0.0


@pytest.mark.parametrize("name", list(MOTIONS))
def test_bit_true_mt_equals_float_mt_within_its_rounding_on_realistic_motion(name):
    """Tolerances from the formats: the rate is truncated to 2**-30 counts/clock (ΔX/ΔT or 1/a),
    so velocity = rate·Ts differs by < Ts·2**-30 + 2**-16 (its floor) counts/sample and the
    position offset rate·a by < a·2**-30 + 2**-16 counts."""
    y, _, _ = MOTIONS[name]
    reg = synthesise(y, 0.5)
    fl = _run_float(reg)
    fq = _run_fixed(reg)
    for k, (pos, vel) in enumerate(fq):
        a = int(reg.age_cycles[k])
        tol_v = TS * R_LSB + V_LSB + 1e-9
        # ΔT saturates at 2**31 - 1 clocks in the bit-true one (43 s: only after the initial
        # state's "long stopped" age here): its rate is then up to twice the float's
        a_prev = int(reg.age_cycles[k - 1]) if k else AGE_SAT
        if TS - a + a_prev > F.MT_INTERVAL.max_raw:
            tol_v += abs(vel) * V_LSB
        tol_p = a * R_LSB + P_LSB + 1e-9
        assert abs(vel * V_LSB - fl[k, 1]) <= tol_v, (k, vel * V_LSB, fl[k, 1])
        assert abs(pos * P_LSB - fl[k, 0]) <= tol_p, (k, pos * P_LSB, fl[k, 0])


# --- robustness of the bit-true estimator -------------------------------------------------------


def _check_bounded(st, m, counts):
    """|velocity| within the physically possible range; position inside the current count;
    every state word in its format."""
    assert abs(m.velocity) <= VLIM
    n = fx.wrap(counts, F.POSITION)
    off = m.position - (n << 16)
    assert 0 <= off < 1 << 16
    assert F.MT_POSITION.contains(m.position)
    assert F.POSITION.contains(st.counts) and 0 <= st.age <= AGE_SAT and st.up in (0, 1)
    assert abs(st.rate) <= (1 << 30) // DMIN and st.seen in (0, 1)


def test_velocity_limit_is_the_decoder_count_rate_over_a_sample():
    # filter 3: edges >= 2 clocks apart in a constant direction -> 25 000 counts/sample
    assert VLIM == 25_000 << 16
    assert EdgeTiming(TS, min_edge_cycles(0), DIR_LSB).velocity_limit_raw == F.MT_VELOCITY.max_raw
    assert [min_edge_cycles(f) for f in (0, 1, 2, 3, 4, 255)] == [1, 1, 1, 2, 2, 128]


def _moving(est, counts=5000, n=20, step=7):
    st = est.initial_state(counts)
    for _ in range(n):
        counts += step
        st, _ = est.step(st, counts, TS // 3, 1 << DIR_LSB)
    return st, counts


def test_glitch_burst_never_gives_a_velocity_outside_the_physical_range():
    est = QMT(TIMING)
    st, c = _moving(est)
    # a burst the filter let through: 40 000 counts within 1 000 clocks (impossible motion),
    # then the burst undone, then alternating ±1 toggles one clock apart
    for dc, age, up in [
        (40_000, 3, 1),
        (-40_000, 1, 0),
        (1, 0, 1),
        (-1, 0, 0),
        (1, 1, 1),
        (-(1 << 31) + 5, 0, 0),
        ((1 << 31) - 5, 0, 1),
    ]:
        c += dc
        st, m = est.step(st, c, age, up << DIR_LSB)
        _check_bounded(st, m, c)
    # a burst of 40 000 counts within 1.3 samples is clamped to the limit exactly
    st2, c2 = _moving(est)
    _, m = est.step(st2, c2 + 40_000, 3, 1 << DIR_LSB)
    assert m.velocity == VLIM


def test_illegal_transition_leaves_the_estimate_to_the_low_speed_rule_and_in_range():
    est = QMT(TIMING)
    st, c = _moving(est)
    # illegal transitions are not counted and do not touch the timers: the age keeps growing
    age = TS // 3
    for _ in range(5):
        age += TS
        st, m = est.step(st, c, age, 1 << DIR_LSB)
        _check_bounded(st, m, c)
        assert abs(m.velocity) <= ((1 << 30) // age * TS >> 14) + 1


def test_saturated_edge_age_gives_zero_velocity_and_the_next_edge_a_bounded_one():
    est = QMT(TIMING)
    st, c = _moving(est)
    st, m = est.step(st, c, AGE_SAT, 1 << DIR_LSB)  # stopped for > 2**32 clocks
    assert m.velocity == 0
    _check_bounded(st, m, c)
    st, m = est.step(st, c, AGE_SAT, 1 << DIR_LSB)
    assert m.velocity == 0
    # the first edge after it: ΔT = Ts - a + 2**32 - 1, saturated to 2**31 - 1 clocks
    st, m = est.step(st, c + 1, 10, 1 << DIR_LSB)
    _check_bounded(st, m, c + 1)
    assert 0 <= m.velocity <= (TS << 16) // ((1 << 31) - 1) + 1


def test_counter_wrap_gives_the_same_estimate_as_the_same_motion_away_from_the_wrap():
    est = QMT(TIMING)
    base, near = 1000, (1 << 31) - 50
    sa, sb = est.initial_state(base), est.initial_state(near)
    for k in range(1, 30):
        age = (k * 977) % TS
        ca, cb = base + 7 * k, near + 7 * k
        sa, ma = est.step(sa, ca, age, 1 << DIR_LSB)
        sb, mb = est.step(sb, cb, age, 1 << DIR_LSB)  # crosses 2**31 - 1 -> -2**31
        assert mb.velocity == ma.velocity
        assert fx.wrap((mb.position - ma.position) >> 16, F.POSITION) == fx.wrap(near - base, F.POSITION)
        assert (mb.position - ma.position) & 0xFFFF == 0
        _check_bounded(sb, mb, cb)


def test_reversal_inside_a_sample_across_one_line_gives_zero_velocity_not_a_phantom_count():
    est = QMT(TIMING)
    st, c = _moving(est, step=1)
    # the last edge (up, into c) is on line c; within the next sample the joint goes up through
    # line c + 1 and back down through it: ΔN = 0 but edges happened (age < Ts), the last edge
    # down on line c + 1 -> ΔX = 1 over ΔT
    st1, m1 = est.step(st, c, 1000, 0)
    dt = TS - 1000 + st.age
    assert m1.velocity == ((((1 << 30) // dt) * TS) >> 14)
    # from there: up through line c + 1 again and back down -> same line, ΔX = 0, velocity 0
    st2, m2 = est.step(st1, c, 2000, 0)
    assert m2.velocity == 0
    _check_bounded(st2, m2, c)
    # a sign change: down two counts (last edge down, on line c - 1)
    st3, m3 = est.step(st2, c - 2, 500, 0)
    assert m3.velocity < 0
    _check_bounded(st3, m3, c - 2)


def test_random_register_words_from_random_states_never_leave_the_physical_range():
    rng = random.Random(12)
    est = QMT(TIMING)
    special_ages = [0, 1, DMIN, TS - 1, TS, TS + 1, (1 << 30), (1 << 31), AGE_SAT - 1, AGE_SAT]
    st = est.initial_state(0)
    c = 0
    for _ in range(20_000):
        r = rng.random()
        if r < 0.3:
            c = c + rng.randint(-3, 3)
        elif r < 0.5:
            c = rng.randint(-(1 << 31), (1 << 31) - 1)
        else:
            c = c + rng.randint(-60_000, 60_000)
        age = rng.choice(special_ages) if rng.random() < 0.4 else rng.randint(0, AGE_SAT)
        status = rng.getrandbits(32)
        st, m = est.step(st, c, age, status)
        _check_bounded(st, m, c)


# --- registry, cycles, instrumented --------------------------------------------------------------


def test_registry_builds_mt_float_and_bit_true_and_refuses_missing_context_in_one_line():
    f = float_estimator("mt", H, counts_per_rad=CPR)
    assert isinstance(f, MT) and f.inputs == ("counts", "edge_age_s", "edge_up")
    q = fixed_estimator("mt", timing=TIMING)
    assert isinstance(q, QMT) and q.registers == ("POSITION", "EDGE_AGE_CYCLES", "ENC_STATUS")
    rm = build_register_map(3, output="dac")
    assert all(rm.get(r, 2).address >= 0 for r in q.registers)
    with pytest.raises(ControlParamError, match=r"^estimator 'mt' needs counts_per_rad$"):
        float_estimator("mt", H)
    with pytest.raises(ControlParamError, match=r"^estimator 'mt' needs the FPGA's edge timing"):
        fixed_estimator("mt")
    with pytest.raises(ControlParamError, match=r"^min_edge_cycles must be an integer in 1\.\.50000, not 0$"):
        EdgeTiming(TS, 0, DIR_LSB)


def _paths(est):
    """(state, words) reaching every branch: edge+division, edge+clamp, edge before any count
    change, low-speed kept, low-speed bound, saturated age, first count change."""
    st, c = _moving(est)
    return [
        (st, (c + 7, TS // 3, 1 << DIR_LSB)),  # edge, division (the worst path)
        (st, (c + 40_000, 3, 1 << DIR_LSB)),  # edge, clamp
        (est.initial_state(c), (c, 10, 0)),  # edge, nothing moved yet
        (st, (c, TS + 10, 1 << DIR_LSB)),  # no edge, rate kept
        (st, (c, 3 * TS, 1 << DIR_LSB)),  # no edge, bound 1/a (division)
        (st, (c, AGE_SAT, 1 << DIR_LSB)),  # stopped
        (est.initial_state(c), (c + 1, 10, 1 << DIR_LSB)),  # first count change
    ]


@pytest.mark.parametrize("velocity", [True, False])
@pytest.mark.parametrize("target", [C28X_150MHZ, CORTEX_M4_168MHZ], ids=lambda t: t.name)
def test_step_cycles_is_the_worst_path_the_instrumented_step_charges_and_no_path_costs_more(target, velocity):
    est = QMT(TIMING, velocity)
    worst = est.step_cycles(target)
    charged = []
    for st, words in _paths(est):
        c = CycleCounter(target)
        inst = est.instrumented(fx.Instrument(), c)
        s1, m1 = inst.step(st, *words)
        s0, m0 = est.step(st, *words)
        assert (s1, m1) == (s0, m0)  # bit-identical
        if not velocity:
            assert m0.velocity == 0 and m0.position == QMT(TIMING).step(st, *words)[1].position
        charged.append(c.cycles)
    assert charged[0] == worst
    assert max(charged) == worst


def test_c28x_cost_of_mt_uses_the_iqmath_division():
    ops = QMT(TIMING).step_ops()
    assert ops["div"] == 1
    assert C28X_150MHZ.cost("div") == 73 and "_IQdiv" in C28X_150MHZ.sources["div"]
    assert QMT(TIMING).step_cycles(C28X_150MHZ) == sum(C28X_150MHZ.cost(k) * n for k, n in ops.items())


# --- the whole ISR with mt (model backend) -----------------------------------------------------


@pytest.mark.parametrize("controller", ["mdds", "pid-tuned"])
def test_isr_with_mt_on_every_axis_stays_within_1000_c28x_cycles_and_its_deadlines(controller):
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.model_loop import run_model
    from deltaservo.sim.params import RobotParams

    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=0.1)
    r = run_model(exp, controller, RobotParams(), estimator="mt")
    cycles = r.meta.dsp_cycles.tolist()
    assert max(cycles) <= 1000
    assert r.meta.missed_deadlines == []
    # against backdiff: every interrupt pays three mt steps instead of backdiff's and six more
    # bus reads (EDGE_AGE_CYCLES, ENC_STATUS per axis), stalls on top
    r0 = run_model(exp, controller, RobotParams(), estimator="backdiff")
    extra = 3 * (
        QMT(TIMING).step_cycles(C28X_150MHZ) - (3 if controller == "mdds" else 2)
    ) + 6 * C28X_150MHZ.cost("xbus_read")
    assert min(c - c0 for c, c0 in zip(cycles, r0.meta.dsp_cycles.tolist())) >= extra


# --- the experiment's --velocity option ---------------------------------------------------------


def test_experiment_velocity_mt_runs_the_model_backend_on_mt_and_records_it(tmp_path):
    import csv
    import json

    from deltaservo.sim.params import RobotParams
    from deltaservo.sim.runner import run_experiment

    _, summaries = run_experiment(
        "trajectory",
        ["pid-paper"],
        RobotParams(),
        backend="model",
        out_dir=tmp_path,
        plots=False,
        progress=False,
        estimator="mt",
    )
    assert summaries[0]["velocity"] == "mt"
    data = json.loads((tmp_path / "trajectory" / "summary_model.json").read_text())
    assert [r["velocity"] for r in data["runs"]] == ["mt"]
    rows = list(csv.reader((tmp_path / "trajectory" / "pid-paper_model.csv").read_text().splitlines()))
    assert rows[0][-1] == "velocity" and {r[-1] for r in rows[1:]} == {"mt"}


def test_experiment_without_velocity_records_the_default_and_float_refuses_mt_in_one_line(tmp_path):
    import csv

    from deltaservo.sim.controllers import DEFAULT_ESTIMATOR
    from deltaservo.sim.params import RobotParams
    from deltaservo.sim.runner import run_experiment

    _, summaries = run_experiment(
        "step", ["pid-paper"], RobotParams(), out_dir=tmp_path, plots=False, progress=False
    )
    assert summaries[0]["velocity"] == DEFAULT_ESTIMATOR
    header = next(csv.reader((tmp_path / "step" / "pid-paper_float.csv").read_text().splitlines()))
    assert header[-2:] == ["counts_3", "velocity"]
    with pytest.raises(ValueError, match=r"^--velocity mt needs the model backend: "):
        run_experiment("step", ["pid-paper"], RobotParams(), out_dir=tmp_path / "x", estimator="mt")
    assert not (tmp_path / "x").exists()


# --- closed loop on exact edge times (one joint) ------------------------------------------------


def _single_joint(estimator: str, margin: float, duration_s: float = 1.8, substeps: int = 50):
    """MDDS (c1 = 20, b̄ = -margin·b, anti-windup) on one joint θ̈ = -a·θ̇ + b·u (a = 53.5,
    b = 50.8, exact ZOH), 400 000 counts/rev, 1 kHz, reference 0.05·(1 - cos 2πt) rad; the
    encoder's last edge found on ``substeps`` plant steps per sample (linear inside one) and
    rounded up to the 50 MHz clock. Returns (TV(u) [V], RMS error after 0.2 s [mrad])."""
    from zoh_servo import ZohServo

    from deltaservo.dsp import mdds
    from deltaservo.dsp.control import Reference
    from deltaservo.dsp.measure import BackDiff

    a, b, h, cpr = 53.5, 50.8, 1e-3, 400_000 / (2 * math.pi)
    p = mdds.MddsParams(c1_1_s=20.0, b_bar=-margin * b, a_1_s=a, h_s=h, u_limit_v=10.0, anti_windup=True)
    plant = ZohServo(a, b, h / substeps)
    st = mdds.initial_state(p)
    est = (
        BackDiff(h) if estimator == "backdiff" else MT(h, cpr, min_edge_s=DMIN / CLK, age_max_s=AGE_SAT / CLK)
    )
    es = est.initial_state(0.5 / cpr)
    last_edge_s, up, us, errs = -1e3, 0, [], []
    w = 2 * math.pi
    for k in range(int(round(duration_s / h))):
        t = k * h
        n = math.floor(plant.theta * cpr)
        if estimator == "backdiff":
            es, m = est.step(es, n / cpr)
        else:
            age_s = min(math.ceil((t - last_edge_s) * CLK - 1e-6), AGE_SAT) / CLK
            es, m = est.step(es, n, age_s, up)
        ref = Reference(
            0.05 * (1 - math.cos(w * t)), 0.05 * w * math.sin(w * t), 0.05 * w * w * math.cos(w * t)
        )
        st, u = mdds.step(p, st, m, ref)
        us.append(u)
        errs.append(ref.theta_rad - plant.theta)
        for i in range(substeps):
            y0 = plant.theta * cpr
            plant.step(u)
            y1 = plant.theta * cpr
            if math.floor(y1) != math.floor(y0):
                up = 1 if y1 > y0 else 0
                line = math.floor(y1) if up else math.floor(y1) + 1
                last_edge_s = t + (i + (line - y0) / (y1 - y0)) * h / substeps
    us_a, errs_a = np.array(us), np.array(errs)
    return float(np.abs(np.diff(us_a)).sum()), float(np.sqrt(np.mean(errs_a[200:] ** 2)) * 1e3)


def test_single_joint_mdds_with_mt_on_exact_edges_moves_its_command_far_less_than_with_backdiff():
    """The issue's single-joint probe (|b̄| = 3b): M/T velocity has no count quantisation, so
    MDDS's command moves several times less at a similar error."""
    tv_bd, rms_bd = _single_joint("backdiff", 3.0)
    tv_mt, rms_mt = _single_joint("mt", 3.0)
    assert tv_mt < tv_bd / 4
    assert rms_mt < 2 * rms_bd


def test_float_mt_takes_its_first_count_as_the_previous_one_whatever_theta0():
    est = _float_mt()
    for theta0 in (0.0, 999.9999999 / CPR, -5.0):
        st = est.initial_state(theta0)
        st, m = est.step(st, 1000, 10 / CLK, 1)  # an edge, but nothing moved yet
        assert m.omega_rad_s == 0.0 and m.theta_rad == pytest.approx(1000.5 / CPR)
        st, m = est.step(st, 1001, 10 / CLK, 1)  # first count change: one count over ΔT
        assert m.omega_rad_s * CPR == pytest.approx(1 / (H - 10 / CLK + 10 / CLK))
