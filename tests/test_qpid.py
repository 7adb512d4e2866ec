"""Bit-true PID: every option (for backdiff's measurement formats and for finer ones) against a
slow generic-function reference, the paper and tuned PIDs against the float law on both
experiments within a bound derived from the formats, probes and the cycle census."""

import dataclasses
import math
import random

import pytest

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp import pid, qpid
from deltaservo.dsp.control import Reference
from deltaservo.dsp.measure import BackDiff, MeasurementFormats, QBackDiff, QMeasurement
from deltaservo.dsp.mt import MT_FORMATS
from deltaservo.dsp.target import C28X_150MHZ, CORTEX_M4_168MHZ, CycleCounter

CMD = fx.SQ(1, 15)
FS = 10.0
CPR = 400_000 / (2 * math.pi)
CA, PU = F.COUNTS_ACC, F.PU_ACC
LP = 2.0**-PU.frac_bits
X = fx.SQ(120, 62)  # holds every exact intermediate of the slow reference
Z = fx.SQ(120, 71)
BACKDIFF = QBackDiff.formats
FINE = MeasurementFormats(fx.SQ(32, 8), fx.SQ(16, 16))  # sub-count position, fractional velocity

TUNED = pid.tuned_params(53.5, 50.8)
VARIANTS = {
    "tuned": TUNED,
    "paper": pid.paper_params(1),
    "clamp-filter-weight": dataclasses.replace(
        TUNED, anti_windup="clamp", derivative_filter_s=0.002, setpoint_weight=0.4
    ),
    "none-error": dataclasses.replace(
        TUNED, anti_windup="none", derivative_on="error", kff_vel_v_s_rad=-0.3, kff_acc_v_s2_rad=0.0
    ),
}


def slow_step(co, state, meas, ref):
    """Independent reference from fx's generic functions (exact wide sums, one cast each)."""
    p, raw, lim, mf = co.params, co.raw, co.limit_raw, co.meas_formats
    ep, integ, dprev, primed = state
    e = fx.sub(ref.position, F.REF_POSITION, meas.position, mf.position, F.POS_ERROR)
    if p.derivative_on == "measurement":
        r = fx.sub(ref.velocity, F.REF_VELOCITY, meas.velocity, mf.velocity, CA)
    else:
        r = fx.sub(e, F.POS_ERROR, ep, F.POS_ERROR, CA) if primed else 0
    d = fx.mul(raw["kd"], F.COEF_KD, r, CA, PU, fx.FLOOR, fx.SATURATE)
    if co.filtered:
        dd = fx.sub(d, PU, dprev, PU, PU, fx.FLOOR, fx.SATURATE)
        t = fx.add(fx.mul(raw["d_filter"], F.COEF_FRACTION, dd, PU, Z), Z, dprev, PU, Z)
        d = fx.cast(t, Z, PU, fx.FLOOR, fx.SATURATE)
    t = fx.mul(raw["kp"], F.COEF_KP, e, F.POS_ERROR, X)
    if co.weighted:
        t = fx.sub(t, X, fx.mul(raw["kp_ref"], F.COEF_KP, ref.position, F.REF_POSITION, X), X, X)
    t = fx.add(t, X, fx.mul(raw["kff_vel"], F.COEF_KFF_VEL, ref.velocity, F.REF_VELOCITY, X), X, X)
    t = fx.add(t, X, fx.mul(raw["kff_acc"], F.COEF_KFF_ACC, ref.acceleration, F.REF_ACCELERATION, X), X, X)
    t = fx.add(fx.add(t, X, integ, PU, X), X, d, PU, X)
    v = fx.cast(t, X, PU, fx.FLOOR, fx.SATURATE)
    uv = fx.iq_sat(v, lim, -lim)
    cmd = fx.cast(uv, PU, co.cmd_fmt, fx.HALF_UP, fx.SATURATE)
    if raw["ki"]:
        inc = fx.mul(raw["ki"], F.COEF_KI, e, F.POS_ERROR, PU)
        if p.anti_windup == "none":
            integ = fx.add(integ, PU, inc, PU, PU, fx.FLOOR, fx.SATURATE)
        elif p.anti_windup == "clamp":
            if not ((v > lim and inc > 0) or (v < -lim and inc < 0)):
                integ = fx.add(integ, PU, inc, PU, PU, fx.FLOOR, fx.SATURATE)
        else:
            w = fx.sub(uv, PU, v, PU, PU, fx.FLOOR, fx.SATURATE)
            t = fx.add(fx.add(fx.mul(raw["kt"], F.COEF_FRACTION, w, PU, Z), Z, integ, PU, Z), Z, inc, PU, Z)
            integ = fx.cast(t, Z, PU, fx.FLOOR, fx.SATURATE)
    return qpid.QPidState(e, integ, d, True), cmd


@pytest.mark.parametrize(
    "mf", [BACKDIFF, FINE, MT_FORMATS], ids=["backdiff-formats", "fine-formats", "mt-formats"]
)
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_fast_step_is_bit_identical_to_generic_reference_and_instrumented_on_random_inputs(variant, mf):
    rng = random.Random(7 + len(variant))
    co = qpid.coefficients(VARIANTS[variant], CPR, CMD, FS, mf)
    ico = co.instrumented()
    fp, fv = mf.position, mf.velocity
    for _ in range(2000):
        mp = rng.choice([rng.randint(fp.min_raw, fp.max_raw), rng.randint(-100_000, 100_000) << fp.frac_bits])
        mv = rng.choice([rng.randint(-500, 500) << fv.frac_bits, rng.randint(fv.min_raw, fv.max_raw)])
        meas = QMeasurement(mp, mv)
        pos = fx.wrap(
            rng.choice(
                [
                    (mp << (24 - fp.frac_bits)) + rng.randint(-(2**40), 2**40),
                    rng.randint(F.REF_POSITION.min_raw, F.REF_POSITION.max_raw),
                ]
            ),
            F.REF_POSITION,
        )
        ref = F.QReference(
            pos,
            rng.randint(F.REF_VELOCITY.min_raw, F.REF_VELOCITY.max_raw),
            rng.randint(F.REF_ACCELERATION.min_raw, F.REF_ACCELERATION.max_raw),
        )
        big = rng.choice([2**38, 2**44, PU.max_raw])
        state = qpid.QPidState(
            fx.wrap(rng.randint(-(2**50), 2**50), F.POS_ERROR),
            rng.randint(-big, big),
            rng.randint(-big, big),
            rng.random() < 0.8,
        )
        want = slow_step(co, state, meas, ref)
        assert co.step(state, meas, ref) == want, (state, meas, ref)
        assert ico.step(state, meas, ref) == want


def test_axes_step_is_bit_identical_to_one_step_per_joint():
    co = [
        qpid.coefficients(VARIANTS[v], CPR, CMD, FS) for v in ("tuned", "clamp-filter-weight", "none-error")
    ]
    f = qpid.axes_step(co)
    states = tuple(c.initial_state() for c in co)
    one = list(states)
    for k in range(300):
        meass = (QMeasurement(100 + 3 * k, 3), QMeasurement(100 - k, -1), QMeasurement(100 + (k % 7), 1))
        refs = tuple(c.reference(0.02 * (k > 10), 0.1, 0.5) for c in co)
        states, cmds = f(states, meass, refs)
        for j in range(3):
            one[j], cmd = co[j].step(one[j], meass[j], refs[j])
            assert cmd == cmds[j] and one[j] == states[j]


def bound_lsb(co, samples):
    """Per-sample bound |command - float command| in LSB, derived from the formats.

    ``samples``: per sample (e, r, pos, vel, acc in counts units; float v in pu, float increment
    in pu, float d_raw and d_prev in pu). Each product's floor costs one PU LSB, each coefficient
    its error times its operand; I accumulates; back-calculation contracts I's error by (1 - kt)
    when both laws saturate and may add 2·kt·err(v) when only one might.
    """
    cf = {c.name: c for c in co.coefficients}
    de = {n: abs(c.error_abs) for n, c in cf.items()}
    lim, dlim = cf["u_limit"].value, de["u_limit"]
    p = co.params
    lam = cf["d_filter"].represented if "d_filter" in cf else 1.0
    kt = cf["kt"].represented if "kt" in cf else 0.0
    e_i = e_d = 0.0
    out = []
    for e, r, pos, vel, acc, v, inc, d_raw, d_prev in samples:
        ed_raw = de["kd"] * abs(r) + LP
        e_d = (
            (1 - lam) * e_d + lam * ed_raw + de.get("d_filter", 0.0) * abs(d_raw - d_prev) + LP
            if co.filtered
            else ed_raw
        )
        ev_other = (
            de["kp"] * abs(e)
            + de.get("kp_ref", 0.0) * abs(pos)
            + de["kff_vel"] * abs(vel)
            + de["kff_acc"] * abs(acc)
            + e_d
            + LP
        )
        ev = e_i + ev_other
        out.append(0.5 + 2**15 * (ev + dlim) + 1e-6)
        if not co.raw["ki"]:
            continue
        einc = de["ki"] * abs(e) + LP
        both_in, both_out = abs(v) < lim - ev - dlim, abs(v) > lim + ev + dlim
        if p.anti_windup == "none":
            e_i += einc
        elif p.anti_windup == "clamp":
            e_i += einc + (0.0 if both_in or both_out else abs(inc))
        elif both_in:
            e_i += einc + LP
        elif both_out:
            w = abs(math.copysign(lim, v) - v)
            e_i = (1 - kt) * e_i + kt * (ev_other + dlim) + einc + de["kt"] * w + LP
        else:
            e_i += 2 * kt * (ev + dlim) + einc + de["kt"] * abs(v) + LP
    return out


@pytest.fixture(scope="module")
def runs():
    from deltaservo.sim import controllers, loop
    from deltaservo.sim.experiments import EXPERIMENTS, reference_track
    from deltaservo.sim.params import RobotParams

    p = RobotParams()
    out = {}
    for exp in ("step", "trajectory"):
        ref = reference_track(EXPERIMENTS[exp], p)
        for name in ("pid-paper", "pid-tuned"):
            run = loop.run_float(EXPERIMENTS[exp], name, p)
            out[exp, name] = (p, ref, run, controllers.build(name, EXPERIMENTS[exp], p, ref.theta0_rad))
    return out


@pytest.mark.parametrize("exp", ["step", "trajectory"])
@pytest.mark.parametrize("name", ["pid-paper", "pid-tuned"])
@pytest.mark.parametrize("variant", ["as-built", "clamp-filter-weight"])
def test_fixed_command_agrees_with_float_law_within_derived_bound_on_paper_experiments(
    runs, exp, name, variant
):
    p, ref, run, laws = runs[exp, name]
    cpr = p.counts_per_rad
    worst_diff = worst_bound = 0.0
    for j in range(3):
        fp = laws[j].params
        if variant != "as-built":
            fp = dataclasses.replace(fp, anti_windup="clamp", derivative_filter_s=0.002, setpoint_weight=0.4)
        h = fp.h_s
        co = qpid.coefficients(fp, cpr, CMD, FS)
        counts = [int(c) for c in run.counts[:, j]]
        qest, fest = QBackDiff(velocity=co.uses_velocity), BackDiff(h)
        qs, fs_ = co.initial_state(), pid.initial_state(fp)
        qes, fes = qest.initial_state(counts[0]), fest.initial_state(counts[0] / cpr)
        inst = fx.Instrument()
        iest, ico = qest.instrumented(inst, prefix="pid"), co.instrumented(inst)
        iqs, iqes = qs, qes
        cmds, u_v, samples = [], [], []
        for k, c in enumerate(counts):
            qr = co.reference(ref.theta_rad[k, j], ref.omega_rad_s[k, j], ref.alpha_rad_s2[k, j])
            fr = Reference(
                qr.position * 2.0**-24 / cpr,
                qr.velocity * 2.0**-20 / (cpr * h),
                qr.acceleration * 2.0**-24 / (cpr * h * h),
            )
            e = qr.position * 2.0**-24 - c
            if fp.derivative_on == "measurement":
                r = qr.velocity * 2.0**-20 - (c - qes)
            else:
                r = (e - qs.e_prev * 2.0**-24) if qs.primed else 0.0
            qes, qm = qest.step(qes, c)
            qs, cmd = co.step(qs, qm, qr)
            iqes, iqm = iest.step(iqes, c)
            iqs, icmd = ico.step(iqs, iqm, qr)
            assert icmd == cmd
            i_prev, d_prev = fs_.integral_v, fs_.derivative_v
            fes, fm = fest.step(fes, c / cpr)
            fs_, u = pid.step(fp, fs_, fm, fr)
            prop = fp.kp_v_rad * (fp.setpoint_weight * fr.theta_rad - c / cpr)
            ff = fp.kff_vel_v_s_rad * fr.omega_rad_s + fp.kff_acc_v_s2_rad * fr.alpha_rad_s2
            v = (prop + i_prev + fs_.derivative_v + ff) / FS
            d_raw = fp.kd_v_s_rad * r / (h * cpr) / FS
            samples.append(
                (
                    e,
                    r,
                    qr.position * 2.0**-24,
                    qr.velocity * 2.0**-20,
                    qr.acceleration * 2.0**-24,
                    v,
                    h * fp.ki_v_rad_s * e / cpr / FS,
                    d_raw,
                    d_prev / FS,
                )
            )
            cmds.append(cmd)
            u_v.append(u)
        bound = bound_lsb(co, samples)
        for k, (c, u, bd) in enumerate(zip(cmds, u_v, bound)):
            want = min(max(u / FS * 2**15, CMD.min_raw), CMD.max_raw)
            assert abs(c - want) <= bd, (j, k, c, want, bd)
            worst_diff = max(worst_diff, abs(c - want))
        worst_bound = max(worst_bound, *bound)
        for pr in inst.probes:
            expected = qpid.EXPECTED_OVERFLOW_SITES + QBackDiff.EXPECTED_OVERFLOW_SITES
            if pr.name.split(".", 1)[1] not in expected:
                assert pr.wraps == pr.saturations == 0, pr
    print(f"{exp} {name} {variant}: worst |diff| {worst_diff:.4f} LSB, worst bound {worst_bound:.4f} LSB")
    assert worst_bound < 0.6
    assert worst_diff <= 0.52


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("target", [C28X_150MHZ, CORTEX_M4_168MHZ], ids=lambda t: t.name)
def test_static_step_cycles_equal_what_an_instrumented_run_charges(variant, target):
    co = qpid.coefficients(VARIANTS[variant], CPR, CMD, FS)
    cc = CycleCounter(target)
    ico = co.instrumented(counter=cc)
    st = co.initial_state()
    st, _ = ico.step(st, QMeasurement(0, 0), co.reference(0.0))
    assert cc.cycles == co.step_cycles(target, primed=False)
    for k in range(40):
        cc.reset()
        theta = -1.0 if k < 20 else 1e-5  # saturated, then inside the limit
        st, _cmd = ico.step(st, QMeasurement(k, 1), co.reference(theta))
        if co.params.anti_windup == "clamp":  # the held integral skips its add
            assert cc.cycles == co.step_cycles(target, integrating=k >= 20)
        else:
            assert cc.cycles == co.step_cycles(target)


def test_clamp_anti_windup_holds_the_integral_while_saturated():
    fp = dataclasses.replace(TUNED, anti_windup="clamp")
    co = qpid.coefficients(fp, CPR, CMD, FS)
    st = co.initial_state()
    for _ in range(100):
        st, cmd = co.step(st, QMeasurement(0, 0), co.reference(-1.0))
    assert cmd == CMD.min_raw and st.integral == 0
    co_none = qpid.coefficients(dataclasses.replace(TUNED, anti_windup="none"), CPR, CMD, FS)
    st = co_none.initial_state()
    for _ in range(100):
        st, _ = co_none.step(st, QMeasurement(0, 0), co_none.reference(-1.0))
    # 100 samples of h·ki·e = 1e-3 · 1260 · (-1) V, in pu
    assert PU.to_float(st.integral) == pytest.approx(-100 * 1e-3 * TUNED.ki_v_rad_s / FS, rel=1e-6)


def test_gain_out_of_its_format_raises_one_line_error():
    with pytest.raises(ValueError, match=r"^coefficient kp = ") as err:
        qpid.coefficients(TUNED, 50.0, CMD, FS)
    assert "UQ-6.38" in str(err.value)
