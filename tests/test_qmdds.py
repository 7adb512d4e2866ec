"""Bit-true MDDS: the generated step (for backdiff's measurement formats and for finer ones)
against a slow reference built from fixed.py's generic functions, against the float law on both
paper experiments within a bound derived from the formats, its probes, its cycle census, wrap
safety and its one-line errors."""

import math
import random
import re

import pytest

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp import mdds, qmdds
from deltaservo.dsp.control import Reference
from deltaservo.dsp.measure import BackDiff, MeasurementFormats, QBackDiff, QMeasurement
from deltaservo.dsp.mt import MT_FORMATS
from deltaservo.dsp.target import C28X_150MHZ, CORTEX_M4_168MHZ, CycleCounter

CMD = fx.SQ(1, 15)
FS = 10.0
CPR = 400_000 / (2 * math.pi)
CA, PU = F.COUNTS_ACC, F.PU_ACC
LC, LP = 2.0**-F.COUNTS_ACC.frac_bits, 2.0**-F.PU_ACC.frac_bits
X = fx.SQ(100, 55)  # wide enough to hold every exact intermediate of the slow reference
Y = fx.SQ(110, 54)
BACKDIFF = QBackDiff.formats
#: finer measurement formats (sub-count position, fractional velocity), as an edge-timing
#: estimator would give: the law must generate a correct step for them too
FINE = MeasurementFormats(fx.SQ(32, 8), fx.SQ(16, 16))


def params(anti_windup=True, **kw):
    base = dict(c1_1_s=20.0, b_bar=-101.6, a_1_s=53.5, h_s=1e-3, u_limit_v=10.0)
    base.update(kw)
    return mdds.MddsParams(anti_windup=anti_windup, **base)


def slow_step(co, state, meas, ref):
    """Independent reference: generic fx functions, exact wide sums, one explicit cast each."""
    x2s, aw, ues, primed = state
    mf = co.meas_formats
    e1 = fx.sub(ref.position, F.REF_POSITION, meas.position, mf.position, F.POS_ERROR)
    e2 = fx.sub(ref.velocity, F.REF_VELOCITY, meas.velocity, mf.velocity, CA)
    s = fx.add(e1, F.POS_ERROR, e2, CA, CA)
    sl = fx.mul(co.c1h, F.COEF_C1H, s, CA, CA)
    t = fx.mul(co.ah, F.COEF_AH, meas.velocity, mf.velocity, X)
    for v, f in ((ref.acceleration, F.REF_ACCELERATION), (sl, CA), (e2, CA)):
        t = fx.add(t, X, v, f, X)
    b = fx.cast(t, X, CA)
    if primed:
        t = fx.mul(co.g, F.COEF_G, fx.sub(e2, CA, x2s, CA, CA), CA, Y)
        t = fx.add(fx.add(t, Y, ues, PU, Y), Y, aw, PU, Y)
        ues = fx.cast(t, Y, PU, fx.FLOOR, fx.SATURATE)
    u = fx.cast(fx.add(fx.mul(co.g, F.COEF_G, b, CA, Y), Y, ues, PU, Y), Y, PU, fx.FLOOR, fx.SATURATE)
    uv = fx.iq_sat(u, co.limit_raw, -co.limit_raw)
    cmd = fx.cast(uv, PU, co.cmd_fmt, fx.HALF_UP, fx.SATURATE)
    w = fx.sub(uv, PU, u, PU, PU, fx.FLOOR, fx.SATURATE) if co.anti_windup else 0
    return qmdds.QMddsState(fx.sub(0, CA, sl, CA, CA), w, ues, True), cmd


def random_measurement(rng, mf):
    """A measurement in ``mf``: near a random position, or anywhere, including the format ends."""
    fp, fv = mf.position, mf.velocity
    pos = rng.choice(
        [
            rng.randint(fp.min_raw, fp.max_raw),
            rng.randint(-200_000, 200_000) << fp.frac_bits,
            rng.choice([fp.max_raw, fp.min_raw]),
        ]
    )
    vel = rng.choice(
        [
            rng.randint(-600, 600) << fv.frac_bits,
            rng.randint(fv.min_raw, fv.max_raw),
            rng.choice([fv.max_raw, fv.min_raw]),
        ]
    )
    return QMeasurement(pos, vel)


def random_case(rng, mf=BACKDIFF):
    meas = random_measurement(rng, mf)
    near = (meas.position << (24 - mf.position.frac_bits)) + rng.randint(-(2**41), 2**41)
    pos = rng.choice([near, rng.randint(F.REF_POSITION.min_raw, F.REF_POSITION.max_raw)])
    pos = fx.wrap(pos, F.REF_POSITION)
    ref = F.QReference(
        pos,
        rng.randint(F.REF_VELOCITY.min_raw, F.REF_VELOCITY.max_raw),
        rng.randint(F.REF_ACCELERATION.min_raw, F.REF_ACCELERATION.max_raw),
    )
    big = rng.choice([2**40, 2**50, PU.max_raw])
    state = qmdds.QMddsState(
        rng.randint(-(2**45), 2**45), rng.randint(-big, big), rng.randint(-big, big), rng.random() < 0.8
    )
    return state, meas, ref


@pytest.mark.parametrize(
    "mf", [BACKDIFF, FINE, MT_FORMATS], ids=["backdiff-formats", "fine-formats", "mt-formats"]
)
@pytest.mark.parametrize("anti_windup", [True, False])
def test_fast_step_is_bit_identical_to_generic_reference_and_instrumented_on_random_inputs(anti_windup, mf):
    rng = random.Random(20240601 + anti_windup)
    co = qmdds.coefficients(params(anti_windup), CPR, CMD, FS, mf)
    inst = co.instrumented()
    for _ in range(3000):
        state, meas, ref = random_case(rng, mf)
        want = slow_step(co, state, meas, ref)
        assert co.step(state, meas, ref) == want, (state, meas, ref)
        assert inst.step(state, meas, ref) == want


def test_axes_step_is_bit_identical_to_one_step_per_joint():
    rng = random.Random(99)
    co = [
        qmdds.coefficients(params(aw, c1_1_s=c1), CPR, CMD, FS)
        for aw, c1 in ((True, 20.0), (False, 35.0), (True, 5.0))
    ]
    f = qmdds.axes_step(co)
    for _ in range(500):
        cases = [random_case(rng) for _ in range(3)]
        states, meass, refs = (tuple(c[i] for c in cases) for i in range(3))
        want = [c.step(*case) for c, case in zip(co, cases)]
        assert f(states, meass, refs) == (tuple(w[0] for w in want), tuple(w[1] for w in want))


def test_counter_wrap_gives_the_same_commands_as_the_same_motion_away_from_the_wrap():
    co, est = qmdds.coefficients(params(), CPR, CMD, FS), QBackDiff()
    offset = 2**31 - 300  # the motion below crosses +2**31 -> -2**31
    outs = []
    for base in (0, offset):
        st, es = co.initial_state(), est.initial_state(fx.wrap(base, F.POSITION))
        cmds = []
        for k in range(600):
            counts = fx.wrap(base + k, F.POSITION)
            ref = F.QReference(fx.wrap((base + 2 * k) << 24, F.REF_POSITION), 2 << 20, 0)
            es, meas = est.step(es, counts)
            st, c = co.step(st, meas, ref)
            cmds.append(c)
        outs.append(cmds)
    assert outs[0] == outs[1]
    assert len(set(outs[0])) > 10


def bound_lsb(co, counts, refs, u_pre_float, primed_flags):
    """Per-sample bound |command - float command| in LSB, derived from the formats.

    Local errors (pu): floor of each product (one LSB of its output format) and the coefficient
    errors times the signal they multiply; u_es accumulates them. With anti-windup, a sample
    saturated in both laws resets the u_es error (u_es + aw = u_v - g·B exactly), an unsaturated
    one leaves it, an ambiguous one (float u within the error of the limit) may add 2·err(g·B).
    """
    g, dg = co.coefficient("g").represented, abs(co.coefficient("g").error_abs)
    c1h, dc = co.coefficient("c1h").represented, abs(co.coefficient("c1h").error_abs)
    dah = abs(co.coefficient("ah").error_abs)
    dlim = abs(co.coefficient("u_limit").error_abs)
    lim = co.coefficient("u_limit").value
    # The *_prev values are read only once primed (never at k = 0).
    out, e_es, esl_prev, egb_prev, s_prev, u_prev, eu_prev = [], 0.0, 0.0, 0.0, 0.0, None, 0.0
    prev = counts[0]
    for k, (c, r) in enumerate(zip(counts, refs)):
        dp = c - prev if k else 0
        prev = c
        e1 = r.position * 2.0**-24 - c
        e2 = r.velocity * 2.0**-20 - dp
        s = e1 + e2
        b = r.acceleration * 2.0**-24 + co.coefficient("ah").value * dp + c1h * s + e2
        esl = dc * abs(s) + LC
        egb = dg * abs(b) + g * (dah * abs(dp) + LC + esl) + LP
        if primed_flags[k]:
            d = e2 + c1h * s_prev
            egd = dg * abs(d) + g * esl_prev + LP
            if not co.anti_windup or abs(u_prev) < lim - eu_prev:
                e_es += egd
            elif abs(u_prev) > lim + eu_prev:
                e_es = egb_prev + egd + dlim
            else:
                e_es += 2 * egb_prev + egd + dlim
        eu = e_es + egb
        out.append(0.5 + 2**15 * (eu + dlim) + 1e-6)
        esl_prev, egb_prev, s_prev, u_prev, eu_prev = esl, egb, s, u_pre_float[k], eu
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
        for name in ("mdds", "mdds-literal"):
            run = loop.run_float(EXPERIMENTS[exp], name, p, estimator="backdiff")
            laws = controllers.build(name, EXPERIMENTS[exp], p, ref.theta0_rad, estimator="backdiff")
            out[exp, name] = (p, ref, run, laws)
    return out


def shadow(co, fparams, counts, track_j, cpr):
    """Run the fixed and the float law, each behind its backdiff estimator, on the same counts
    and the same (quantised) reference."""
    h = fparams.h_s
    qest, fest = QBackDiff(), BackDiff(h)
    qs, fs_ = co.initial_state(), mdds.initial_state(fparams)
    qes, fes = qest.initial_state(counts[0]), fest.initial_state(counts[0] / cpr)
    cmds, u_v, u_pre, refs, primed = [], [], [], [], []
    inst = fx.Instrument()
    iest, ico = qest.instrumented(inst, prefix="mdds"), co.instrumented(inst)
    iqs, iqes = qs, qes
    for k, c in enumerate(counts):
        th, om, al = track_j(k)
        qr = co.reference(th, om, al)
        fr = Reference(
            qr.position * 2.0**-24 / cpr,
            qr.velocity * 2.0**-20 / (cpr * h),
            qr.acceleration * 2.0**-24 / (cpr * h * h),
        )
        primed.append(qs.primed)
        qes, qm = qest.step(qes, c)
        qs, cmd = co.step(qs, qm, qr)
        iqes, iqm = iest.step(iqes, c)
        iqs, icmd = ico.step(iqs, iqm, qr)
        assert icmd == cmd
        fes, fm = fest.step(fes, c / cpr)
        fs_, u = mdds.step(fparams, fs_, fm, fr)
        # the float law's pre-limit command (pu), from its own state and eq 36
        om_m = fm.omega_rad_s
        x1, x2 = fr.theta_rad - c / cpr, fr.omega_rad_s - om_m
        f = fr.alpha_rad_s2 + fparams.a_1_s * om_m
        pre = (
            -f / fparams.b_bar - (fparams.c1_1_s * (x1 + h * x2) + x2) / (fparams.b_bar * h) + fs_.u_es_v
        ) / FS
        cmds.append(cmd)
        u_v.append(u)
        u_pre.append(pre)
        refs.append(qr)
    return cmds, u_v, u_pre, refs, primed, inst


@pytest.mark.parametrize("exp", ["step", "trajectory"])
@pytest.mark.parametrize("name", ["mdds", "mdds-literal"])
def test_fixed_command_agrees_with_float_law_within_derived_bound_on_paper_experiments(runs, exp, name):
    p, ref, run, laws = runs[exp, name]
    cpr = p.counts_per_rad
    worst_diff = worst_bound = 0.0
    for j in range(3):
        fparams = laws[j].params
        co = qmdds.coefficients(fparams, cpr, CMD, FS)
        counts = [int(c) for c in run.counts[:, j]]

        def track(k, j=j):  # binds this axis j, not the loop's last
            return ref.theta_rad[k, j], ref.omega_rad_s[k, j], ref.alpha_rad_s2[k, j]

        cmds, u_v, u_pre, refs, primed, inst = shadow(co, fparams, counts, track, cpr)
        bound = bound_lsb(co, counts, refs, u_pre, primed)
        for k, (c, u, bd) in enumerate(zip(cmds, u_v, bound)):
            want = min(max(u / FS * 2**15, CMD.min_raw), CMD.max_raw)
            assert abs(c - want) <= bd, (j, k, c, want, bd)
            worst_diff = max(worst_diff, abs(c - want))
        worst_bound = max(worst_bound, *bound)
        for pr in inst.probes:
            site = pr.name.split(".", 1)[1]
            if site not in qmdds.EXPECTED_OVERFLOW_SITES + QBackDiff.EXPECTED_OVERFLOW_SITES:
                assert pr.wraps == pr.saturations == 0, pr
        assert inst.probe("mdds.dpos").wraps == inst.probe("mdds.e1").wraps == 0
    # With anti-windup the derived bound stays within 0.6 LSB on the paper's runs. The literal
    # law's wound-up u_es (hundreds of pu) multiplies the error of g in the bound (in fact the
    # errors of g·B and u_es cancel), so its bound is looser; the measured worst stays near 0.5.
    print(f"{exp} {name}: worst |diff| {worst_diff:.4f} LSB, worst bound {worst_bound:.4f} LSB")
    assert worst_bound < (0.6 if name == "mdds" else 4.0)
    assert worst_diff <= 0.55


@pytest.mark.parametrize("anti_windup", [True, False])
@pytest.mark.parametrize("target", [C28X_150MHZ, CORTEX_M4_168MHZ], ids=lambda t: t.name)
def test_static_step_cycles_equal_what_an_instrumented_run_charges(anti_windup, target):
    co = qmdds.coefficients(params(anti_windup), CPR, CMD, FS)
    cc = CycleCounter(target)
    ico = co.instrumented(counter=cc)
    st = co.initial_state()
    st, _ = ico.step(st, QMeasurement(5, 5), co.reference(-1.0))
    assert cc.cycles == co.step_cycles(target, primed=False)
    for k in range(50):  # saturated and unsaturated samples cost the same
        cc.reset()
        st, _ = ico.step(st, QMeasurement(5 + 3 * k, 3), co.reference(-1.0 if k < 25 else 8e-5 * k))
        assert cc.cycles == co.step_cycles(target)
    assert co.step_cycles(target) > co.step_cycles(target, primed=False)


def test_literal_law_winds_up_and_anti_windup_does_not_on_a_held_saturated_step():
    ends = {}
    for aw in (True, False):
        co = qmdds.coefficients(params(aw), CPR, CMD, FS)
        st = co.initial_state()
        for _ in range(200):  # the joint does not move: every sample is saturated
            st, cmd = co.step(st, QMeasurement(0, 0), co.reference(-1.0))
        assert cmd == CMD.min_raw
        ends[aw] = PU.to_float(st.u_es)
    assert ends[False] < -100.0  # winds up by about -c1·x1/(b̄h) per sample
    assert abs(ends[True]) < 25.0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(counts_per_rad=0.0), "counts_per_rad must be > 0, not 0.0"),
        (dict(full_scale_v=-1.0), "full_scale_v must be > 0 V, not -1.0"),
        (dict(cmd_fmt=fx.UQ(1, 15)), "cmd_fmt must be a signed QFormat"),
        (dict(counts_per_rad=5.0), "coefficient g = "),
        (
            dict(meas_formats=MeasurementFormats(fx.SQ(32, 0), fx.SQ(8, 28))),
            "measurement velocity format must be signed with at most 32 integer and 24 fraction bits",
        ),
    ],
)
def test_bad_design_values_raise_one_line_value_errors(kwargs, message):
    args = dict(counts_per_rad=CPR, cmd_fmt=CMD, full_scale_v=FS)
    args.update(kwargs)
    with pytest.raises(ValueError, match=f"^{re.escape(message)}") as err:
        qmdds.coefficients(params(), **args)
    assert "\n" not in str(err.value)


def test_reference_out_of_format_raises_naming_the_value():
    co = qmdds.coefficients(params(), CPR, CMD, FS)
    with pytest.raises(ValueError, match=r"^omega_rad_s = 40.0 is outside the reference format SQ12.20"):
        co.reference(0.0, 40.0)
    r = co.reference(1.0, 0.5, 2.0)
    assert r.position == round(CPR * 2**24)
    assert r.velocity == round(0.5 * CPR * 1e-3 * 2**20)
    assert r.acceleration == round(2.0 * CPR * 1e-6 * 2**24)
