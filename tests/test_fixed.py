"""deltaservo.dsp.fixed against apytypes 0.5.1 (test-only oracle, signed formats), an exact
Fraction model (unsigned formats) and hand-derived IQmath examples."""

from __future__ import annotations

import io
import itertools
import math
import random
from fractions import Fraction

import apytypes as apy
import pytest

from deltaservo.dsp import fixed as fx
from deltaservo.dsp.fixed import (
    CONVERGENT,
    FLOOR,
    HALF_UP,
    SATURATE,
    SQ,
    TOWARD_ZERO,
    UQ,
    WRAP,
    FixedPointError,
    Instrument,
    Probe,
)
from deltaservo.dsp.target import C28X_150MHZ, CycleCounter

SEED = 20240611
ROUNDINGS = [FLOOR, TOWARD_ZERO, HALF_UP, CONVERGENT]
OVERFLOWS = [WRAP, SATURATE]
MODES = list(itertools.product(ROUNDINGS, OVERFLOWS))
MODE_IDS = [f"{r.value}-{o.value}" for r, o in MODES]

APY_Q = {
    FLOOR: apy.QuantizationMode.TO_NEG,
    TOWARD_ZERO: apy.QuantizationMode.TO_ZERO,
    HALF_UP: apy.QuantizationMode.TIES_POS,
    CONVERGENT: apy.QuantizationMode.TIES_EVEN,
}
APY_O = {WRAP: apy.OverflowMode.WRAP, SATURATE: apy.OverflowMode.SAT}

Q15, Q31, IQ24 = SQ(1, 15), SQ(1, 31), SQ(8, 24)


# --- oracle helpers -------------------------------------------------------------------------------


def to_apy(raw: int, f: fx.QFormat) -> apy.APyFixed:
    assert f.signed
    return apy.APyFixed(raw & ((1 << f.word_bits) - 1), int_bits=f.int_bits, frac_bits=f.frac_bits)


def from_apy(v: apy.APyFixed) -> int:
    bits = int(v.to_bits())
    return bits - (1 << v.bits) if bits >> (v.bits - 1) else bits


def apy_cast(v: apy.APyFixed, out: fx.QFormat, r: fx.Rounding, o: fx.Overflow) -> int:
    # Widen losslessly by one integer bit first: apytypes 0.5.1 loses the rounding carry out of a
    # 64-bit source word (see test_apytypes_051_loses_the_rounding_carry_of_a_64_bit_word).
    v = v.cast(int_bits=v.int_bits + 1, frac_bits=v.frac_bits)
    return from_apy(
        v.cast(int_bits=out.int_bits, frac_bits=out.frac_bits, quantization=APY_Q[r], overflow=APY_O[o])
    )


def edges(f: fx.QFormat) -> list[int]:
    """Range ends, small values and values around the half-LSB tie of a 1-LSB product."""
    half = 1 << max(f.frac_bits - 1, 0)
    vals = {
        f.min_raw,
        f.min_raw + 1,
        -3,
        -2,
        -1,
        0,
        1,
        2,
        3,
        half - 1,
        half,
        half + 1,
        -half - 1,
        -half,
        -half + 1,
        f.max_raw - 1,
        f.max_raw,
    }
    return sorted(v for v in vals if f.min_raw <= v <= f.max_raw)


def randoms(f: fx.QFormat, n: int, rng: random.Random) -> list[int]:
    return [rng.randint(f.min_raw, f.max_raw) for _ in range(n)]


# (fa, fb, out): Q15 and Q31 sizes, a widening and a narrowing case, products up to 64 bits
MUL_CASES = [(Q15, Q15, Q15), (Q31, Q31, Q31), (Q31, IQ24, IQ24), (Q15, Q15, SQ(2, 30)), (IQ24, IQ24, Q15)]
MUL_IDS = ["q15", "q31", "q31xiq24", "q15-wide", "iq24-to-q15"]


# --- formats --------------------------------------------------------------------------------------


def test_sq_int_bits_include_the_sign_bit():
    assert (Q15.word_bits, Q15.min_raw, Q15.max_raw, Q15.lsb) == (16, -32768, 32767, 2.0**-15)
    assert (Q15.name, repr(Q15), str(IQ24)) == ("SQ1.15", "SQ(1, 15)", "SQ8.24")
    assert (Q15.min_value, Q15.max_value) == (-1.0, 1.0 - 2.0**-15)
    assert (IQ24.word_bits, IQ24.min_value) == (32, -128.0)


def test_uq_range_is_zero_to_two_pow_int_bits():
    u = UQ(0, 16)
    assert (u.word_bits, u.min_raw, u.max_raw, u.name) == (16, 0, 65535, "UQ0.16")
    assert UQ(4, 4).max_value == 16 - 1 / 16


def test_negative_int_bits_are_allowed_for_small_coefficients():
    f = SQ(-2, 18)
    assert (f.word_bits, f.name, f.max_value) == (16, "SQ-2.18", 0.125 - 2.0**-18)


def test_format_with_no_bits_is_rejected_with_its_values():
    with pytest.raises(
        FixedPointError,
        match=r"^word_bits = int_bits \+ frac_bits must be >= 1, "
        r"not 0 \(int_bits=1, frac_bits=-1\)$",
    ):
        SQ(1, -1)


def test_format_with_non_int_bits_is_rejected():
    with pytest.raises(FixedPointError, match=r"^frac_bits must be an int, not 15\.0$"):
        SQ(1, 15.0)
    with pytest.raises(FixedPointError, match=r"^signed must be a bool, not 1$"):
        fx.QFormat(1, 1, 15)


def test_formats_compare_by_value_and_hash():
    assert SQ(1, 15) == fx.QFormat(True, 1, 15) and len({SQ(1, 15), SQ(1, 15), UQ(1, 15)}) == 2


# --- bit-exact against apytypes (signed) ----------------------------------------------------------


@pytest.mark.parametrize(("r", "o"), MODES, ids=MODE_IDS)
@pytest.mark.parametrize(("fa", "fb", "out"), MUL_CASES, ids=MUL_IDS)
def test_mul_matches_apytypes_on_edges_and_random_operands(fa, fb, out, r, o):
    rng = random.Random(SEED)
    pairs = list(itertools.product(edges(fa), edges(fb)))
    pairs += list(zip(randoms(fa, 300, rng), randoms(fb, 300, rng)))
    site = fx.mul_op(fa, fb, out, r, o)
    for a, b in pairs:
        want = apy_cast(to_apy(a, fa) * to_apy(b, fb), out, r, o)
        assert fx.mul(a, fa, b, fb, out, r, o) == want, (a, b)
        assert site(a, b) == want, (a, b)


@pytest.mark.parametrize(("r", "o"), MODES, ids=MODE_IDS)
@pytest.mark.parametrize(
    ("fa", "fb", "out"),
    [(Q15, Q15, Q15), (Q31, Q31, Q31), (Q31, IQ24, IQ24), (IQ24, Q15, Q15)],
    ids=["q15", "q31", "q31+iq24", "iq24+q15"],
)
def test_add_and_sub_match_apytypes(fa, fb, out, r, o):
    rng = random.Random(SEED + 1)
    pairs = list(itertools.product(edges(fa), edges(fb)))
    pairs += list(zip(randoms(fa, 200, rng), randoms(fb, 200, rng)))
    add_site, sub_site = fx.add_op(fa, fb, out, r, o), fx.sub_op(fa, fb, out, r, o)
    for a, b in pairs:
        want_add = apy_cast(to_apy(a, fa) + to_apy(b, fb), out, r, o)
        want_sub = apy_cast(to_apy(a, fa) - to_apy(b, fb), out, r, o)
        assert fx.add(a, fa, b, fb, out, r, o) == want_add == add_site(a, b), (a, b)
        assert fx.sub(a, fa, b, fb, out, r, o) == want_sub == sub_site(a, b), (a, b)


@pytest.mark.parametrize(("r", "o"), MODES, ids=MODE_IDS)
@pytest.mark.parametrize(
    ("src", "dst"),
    [(Q31, Q15), (Q15, Q31), (IQ24, Q15), (SQ(2, 62), Q31), (Q15, SQ(4, 12))],
    ids=["q31-q15", "q15-q31", "iq24-q15", "q63-q31", "q15-sq4.12"],
)
def test_cast_matches_apytypes(src, dst, r, o):
    rng = random.Random(SEED + 2)
    site = fx.cast_op(src, dst, r, o)
    for a in edges(src) + randoms(src, 400, rng):
        want = apy_cast(to_apy(a, src), dst, r, o)
        assert fx.cast(a, src, dst, r, o) == want == site(a), a


@pytest.mark.parametrize(("r", "o"), MODES, ids=MODE_IDS)
@pytest.mark.parametrize("n", [-17, -3, -1, 1, 4])
@pytest.mark.parametrize("f", [Q15, Q31], ids=["q15", "q31"])
def test_shift_matches_apytypes_reinterpretation(f, n, r, o):
    # raw * 2**n is the same bit pattern with the binary point moved n places right
    rng = random.Random(SEED + 3)
    site = fx.shift_op(n, f, r, o)
    for a in edges(f) + randoms(f, 100, rng):
        moved = apy.APyFixed(a & ((1 << f.word_bits) - 1), int_bits=f.int_bits + n, frac_bits=f.frac_bits - n)
        want = apy_cast(moved, f, r, o)
        assert fx.shift(a, n, f, r, o) == want == site(a), a


@pytest.mark.parametrize(("r", "o"), MODES, ids=MODE_IDS)
def test_mac_matches_apytypes_exact_sum_of_products_then_one_cast(r, o):
    rng = random.Random(SEED + 9)
    prods = [(IQ24, IQ24), (IQ24, Q15), (Q31, Q31)]
    adds = [IQ24, Q15]
    site = fx.mac_op(prods, Q15, r, o, addends=adds)
    fmts = [f for pair in prods for f in pair] + adds
    cases = [[rng.choice(edges(f)) for f in fmts] for _ in range(200)]
    cases += [[rng.randint(f.min_raw, f.max_raw) for f in fmts] for _ in range(200)]
    for vals in cases:
        x = [to_apy(v, f) for v, f in zip(vals, fmts)]
        acc = x[0] * x[1] + x[2] * x[3] + x[4] * x[5] + x[6] + x[7]
        assert site(*vals) == apy_cast(acc, Q15, r, o), vals


def test_mac_op_charges_each_product_and_sum_and_rejects_no_terms():
    c = CycleCounter(C28X_150MHZ)
    fx.mac_op([(IQ24, IQ24)] * 3, Q15, overflow=SATURATE, addends=[IQ24], counter=c)(1, 2, 3, 4, 5, 6, 7)
    assert c.cycles == 3 * 5 + 3 * 1 + 1 + 7  # 3 _IQmpy, 3 adds, the shift, _IQsat
    with pytest.raises(FixedPointError, match=r"^mac_op needs at least one product or addend, not none$"):
        fx.mac_op([], Q15)


def test_apytypes_051_loses_the_rounding_carry_of_a_64_bit_word():
    # 2 - 2**-61 in SQ2.62 rounds (half up) to 2.0, which saturates to SQ1.31's max; apytypes'
    # direct cast wraps the carry and returns the minimum instead. Our result is the exact one.
    a, src = (1 << 63) - 2, SQ(2, 62)
    exact = fraction_model(Fraction(a, 1 << 62), Q31, HALF_UP, SATURATE)
    assert exact == Q31.max_raw == fx.cast(a, src, Q31, HALF_UP, SATURATE)
    direct = to_apy(a, src).cast(
        int_bits=1, frac_bits=31, quantization=APY_Q[HALF_UP], overflow=APY_O[SATURATE]
    )
    assert from_apy(direct) == Q31.min_raw


def test_q31_product_beyond_53_bits_is_exact_where_float_is_wrong():
    # a*b = k * 2**31 - 1 exactly: floor gives k - 1; the float product rounds up to k * 2**31.
    a = (1 << 31) - 3
    b = (-pow(a, -1, 1 << 31)) % (1 << 31)
    assert (a * b) % (1 << 31) == (1 << 31) - 1 and (a * b).bit_length() > 53
    via_float = math.floor(float(a) * float(b) / 2.0**31)
    exact = fx.mul(a, Q31, b, Q31, SQ(32, 31))
    assert exact == apy_cast(to_apy(a, Q31) * to_apy(b, Q31), SQ(32, 31), FLOOR, WRAP)
    assert exact == (a * b) // (1 << 31) and via_float == exact + 1


def test_most_negative_times_most_negative_wraps_or_saturates():
    assert fx.mul(-32768, Q15, -32768, Q15, Q15) == -32768  # +1.0 wraps to -1.0
    assert fx.mul(-32768, Q15, -32768, Q15, Q15, overflow=SATURATE) == 32767
    assert fx.mul(Q31.min_raw, Q31, Q31.min_raw, Q31, Q31, HALF_UP, SATURATE) == Q31.max_raw


def test_ties_round_per_mode_by_hand():
    # 1 LSB x 0.5 = half an LSB; 3 LSB x 0.5 = 1.5 LSB; negatives mirror
    half = 1 << 14
    cases = {  # (a, mode): result, a * 0.5 in Q15 LSBs
        (1, FLOOR): 0,
        (1, TOWARD_ZERO): 0,
        (1, HALF_UP): 1,
        (1, CONVERGENT): 0,
        (3, FLOOR): 1,
        (3, TOWARD_ZERO): 1,
        (3, HALF_UP): 2,
        (3, CONVERGENT): 2,
        (-1, FLOOR): -1,
        (-1, TOWARD_ZERO): 0,
        (-1, HALF_UP): 0,
        (-1, CONVERGENT): 0,
        (-3, FLOOR): -2,
        (-3, TOWARD_ZERO): -1,
        (-3, HALF_UP): -1,
        (-3, CONVERGENT): -2,
    }
    for (a, r), want in cases.items():
        assert fx.mul(a, Q15, half, Q15, Q15, r) == want, (a, r)
        assert fx.mul_op(Q15, Q15, Q15, r)(a, half) == want, (a, r)


# --- unsigned formats against an exact Fraction model ---------------------------------------------


def fraction_model(value: Fraction, out: fx.QFormat, r: fx.Rounding, o: fx.Overflow) -> int:
    scaled = value * (Fraction(2) ** out.frac_bits)
    fl = math.floor(scaled)
    rem = scaled - fl
    if r is FLOOR:
        q = fl
    elif r is TOWARD_ZERO:
        q = math.trunc(scaled)
    elif r is HALF_UP:
        q = fl + (rem >= Fraction(1, 2))
    else:
        q = fl + (rem > Fraction(1, 2) or (rem == Fraction(1, 2) and fl % 2 == 1))
    if o is SATURATE:
        return min(max(q, out.min_raw), out.max_raw)
    return (q - out.min_raw) % (1 << out.word_bits) + out.min_raw


@pytest.mark.parametrize(("r", "o"), MODES, ids=MODE_IDS)
def test_unsigned_mul_add_sub_cast_match_exact_fraction_model(r, o):
    rng = random.Random(SEED + 4)
    fa, fb, out = UQ(0, 16), UQ(4, 12), UQ(2, 14)
    ops = [(fx.mul, lambda x, y: x * y), (fx.add, lambda x, y: x + y), (fx.sub, lambda x, y: x - y)]
    pairs = list(itertools.product(edges(fa), edges(fb)))
    pairs += list(zip(randoms(fa, 200, rng), randoms(fb, 200, rng)))
    for a, b in pairs:
        va, vb = Fraction(a, 1 << fa.frac_bits), Fraction(b, 1 << fb.frac_bits)
        for op, real in ops:
            assert op(a, fa, b, fb, out, r, o) == fraction_model(real(va, vb), out, r, o), (op, a, b)
        assert fx.cast(a, fa, out, r, o) == fraction_model(va, out, r, o)
    assert fx.mul_op(fa, fb, out, r, o)(65535, 4095) == fraction_model(
        Fraction(65535, 1 << 16) * Fraction(4095, 1 << 12), out, r, o
    )


def test_saturate_and_wrap_helpers():
    assert [fx.saturate(v, Q15) for v in (40000, -40000, 5)] == [32767, -32768, 5]
    assert [fx.wrap(v, Q15) for v in (32768, -32769, 65536 + 7)] == [-32768, 32767, 7]
    assert fx.wrap(-1, UQ(0, 8)) == 255 and fx.saturate(-1, UQ(0, 8)) == 0


# --- quantize -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("r", "o"), MODES, ids=MODE_IDS)
def test_quantize_matches_exact_rational_of_the_float(r, o):
    rng = random.Random(SEED + 5)
    xs = [rng.uniform(-1.5, 1.5) for _ in range(300)]
    xs += [0.5 * 2.0**-15 * k for k in range(-7, 8)]  # exact ties at Q15
    xs += [-1.0, 1.0, 0.0, 1.0 - 2.0**-15]
    for x in xs:
        assert Q15.quantize(x, r, o) == fraction_model(Fraction(x), Q15, r, o), x
    assert SQ(4, 28).quantize(math.pi, HALF_UP) == round(math.pi * 2**28)


def test_quantize_rejects_nan_and_infinity():
    with pytest.raises(FixedPointError, match=r"^cannot quantize nan to SQ1\.15$"):
        Q15.quantize(math.nan)
    with pytest.raises(FixedPointError, match=r"^cannot quantize inf to SQ1\.15$"):
        Q15.quantize(math.inf)
    with pytest.raises(FixedPointError, match=r"^cannot quantize '0\.5' to SQ1\.15: not a real number$"):
        Q15.quantize("0.5")


def test_unknown_mode_is_rejected_naming_it():
    with pytest.raises(FixedPointError, match=r"^rounding must be a Rounding member, not 'floor'$"):
        fx.mul(3, Q15, 3, Q15, SQ(1, 14), "floor")
    with pytest.raises(FixedPointError, match=r"^overflow must be an Overflow member, not 'sat'$"):
        fx.mul_op(Q15, Q15, Q15, FLOOR, "sat")


# --- IQmath helpers, hand-derived -----------------------------------------------------------------


def test_iq_mpy_floors_and_wraps_like_iqmpy():
    assert fx.iq_mpy(0x01800000, 0x02000000, 24) == 0x03000000  # 1.5 * 2.0 = 3.0 in _iq24
    assert fx.iq_mpy(-1, 1, 1) == -1  # -0.5 * 0.5 = -0.25 floors to -0.5
    # (2**31-1)**2 >> 30 = 2**32 - 4 exactly, whose low 32 bits read as -4
    assert fx.iq_mpy(0x7FFFFFFF, 0x7FFFFFFF, 30) == -4
    assert fx.iq_mpy(-(1 << 31), -(1 << 31), 30) == 0  # 2**32 wraps to 0


def test_iq_rmpy_adds_half_then_floors_and_still_wraps():
    assert fx.iq_rmpy(1, 1, 1) == 1  # +0.25 at q=1 is half an LSB: rounds up to 0.5
    assert fx.iq_rmpy(-1, 1, 1) == 0  # -0.25: ties go toward +inf
    assert fx.iq_rmpy(3, 1, 1) == 2  # 0.75 = 1.5 LSB -> 2 LSB
    # (2**31-1)**2 + 2**29 >> 30 = 2**32 - 4 (the rounding bit does not carry): wraps to -4
    assert fx.iq_rmpy(0x7FFFFFFF, 0x7FFFFFFF, 30) == -4


def test_iq_rsmpy_rounds_and_saturates_to_int32():
    assert fx.iq_rsmpy(0x7FFFFFFF, 0x7FFFFFFF, 30) == 0x7FFFFFFF
    assert fx.iq_rsmpy(-(1 << 31), 0x7FFFFFFF, 30) == -(1 << 31)
    assert fx.iq_rsmpy(-1, 1, 1) == 0 and fx.iq_rsmpy(3, 1, 1) == 2


def test_iq_helpers_equal_the_generic_ops_in_the_matching_format():
    rng = random.Random(SEED + 6)
    for q in (1, 15, 24, 30):
        f = SQ(32 - q, q)
        for a, b in zip(randoms(f, 200, rng), randoms(f, 200, rng)):
            assert fx.iq_mpy(a, b, q) == fx.mul(a, f, b, f, f, FLOOR, WRAP)
            assert fx.iq_rmpy(a, b, q) == fx.mul(a, f, b, f, f, HALF_UP, WRAP)
            assert fx.iq_rsmpy(a, b, q) == fx.mul(a, f, b, f, f, HALF_UP, SATURATE)


def test_iq_sat_clamps_to_pos_and_neg():
    assert [fx.iq_sat(x, 300, -200) for x in (500, -500, 7)] == [300, -200, 7]
    with pytest.raises(FixedPointError, match=r"^iq_sat: neg limit 5 is above pos limit 3$"):
        fx.iq_sat(0, 3, 5)


def test_iq_helpers_reject_bad_q_and_non_int32_operands():
    with pytest.raises(FixedPointError, match=r"^iq_mpy: q must be in 1\.\.30 \(IQmath GLOBAL_Q\), not 31$"):
        fx.iq_mpy(1, 1, 31)
    with pytest.raises(FixedPointError, match=r"^iq_rsmpy: operand 2147483648 is not a 32-bit _iq value$"):
        fx.iq_rsmpy(1 << 31, 1, 24)


# --- instrumentation ------------------------------------------------------------------------------


def test_probe_counts_saturations_and_logs_pre_overflow_extremes():
    p = Probe("k*e")
    site = fx.mul_op(Q15, Q15, Q15, FLOOR, SATURATE, probe=p)
    outs = [site(a, b) for a, b in [(-32768, -32768), (16384, 16384), (-32768, 16384)]]
    assert outs == [32767, 8192, -16384]
    assert (p.saturations, p.wraps) == (1, 0)
    assert Probe("never").min_raw == math.inf and not Probe("never").seen
    assert (p.min_raw, p.max_raw) == (-16384, 32768)  # +1.0 was seen, then clamped


def test_probe_counts_wraps_in_generic_and_compiled_paths_alike():
    pg, pc = Probe("g"), Probe("c")
    site = fx.add_op(Q15, Q15, Q15, probe=pc)
    for a, b in [(30000, 30000), (-30000, -30000), (1, 2)]:
        assert fx.add(a, Q15, b, Q15, Q15, probe=pg) == site(a, b)
    for p in (pg, pc):
        assert (p.wraps, p.saturations, p.min_raw, p.max_raw) == (2, 0, -60000, 60000)


def test_instrumented_site_gives_the_same_results_as_the_plain_one():
    rng = random.Random(SEED + 7)
    plain = fx.mul_op(Q31, IQ24, IQ24, CONVERGENT, SATURATE)
    inst = fx.mul_op(
        Q31, IQ24, IQ24, CONVERGENT, SATURATE, probe=Probe("x"), counter=CycleCounter(C28X_150MHZ)
    )
    for a, b in zip(randoms(Q31, 500, rng), randoms(IQ24, 500, rng)):
        assert plain(a, b) == inst(a, b)


@pytest.mark.parametrize("o", OVERFLOWS, ids=[o.value for o in OVERFLOWS])
def test_probed_site_logs_exact_extremes_and_every_overflow_in_any_order(o):
    # the compiled probe only range-checks new extremes: check it against a brute-force log
    rng = random.Random(SEED + 8)
    out = SQ(1, 7)
    for trial in range(60):
        p = Probe("s")
        site = fx.add_op(Q15, Q15, out, FLOOR, o, probe=p)
        ideal = []
        lo, hi = rng.choice([(-32768, 32767), (-3000, 3000), (20000, 32767), (-32768, -20000)])
        for _ in range(rng.randint(1, 40)):
            a, b = rng.randint(lo, hi), rng.randint(lo, hi)
            ideal.append((a + b) >> 8)
            assert site(a, b) == fx.add(a, Q15, b, Q15, out, FLOOR, o)
        n_over = sum(not out.min_raw <= x <= out.max_raw for x in ideal)
        assert (p.min_raw, p.max_raw) == (min(ideal), max(ideal)), trial
        assert (p.wraps if o is WRAP else p.saturations) == n_over, trial


def test_probe_refuses_a_second_format():
    p = Probe("shared")
    fx.cast_op(Q31, Q15, probe=p)
    with pytest.raises(
        FixedPointError, match=r"^probe 'shared' is bound to SQ1\.15, cannot log a SQ1\.31 result$"
    ):
        fx.cast_op(Q15, Q31, probe=p)


def test_range_report_proposes_needed_int_bits_plus_margin_in_the_same_word():
    inst = Instrument()
    p = inst.probe("integrator")
    assert inst.probe("integrator") is p
    for v in (-3.2, 2.5, 0.1):  # needs [-4, 4): 3 integer bits with the sign
        p.record(IQ24.quantize(v), IQ24)
    rows = inst.range_rows(margin_bits=2)
    assert len(rows) == 1
    row = rows[0]
    assert (row.needed_int_bits, row.proposed) == (3, SQ(5, 27))
    assert row.min_value == pytest.approx(-3.2, abs=2**-24)
    buf = io.StringIO()
    text = inst.range_report(margin_bits=1, file=buf)
    assert buf.getvalue() == text + "\n"
    assert "integrator" in text and "SQ4.28" in text and "OVERFLOWS" not in text


def test_range_report_flags_a_site_that_overflowed():
    inst = Instrument()
    site = fx.mul_op(Q15, Q15, Q15, overflow=SATURATE, probe=inst.probe("p"))
    site(-32768, -32768)  # +1.0 needs 2 integer bits
    (row,) = inst.range_rows(0)
    assert (row.needed_int_bits, row.saturations, row.proposed) == (2, 1, SQ(2, 14))
    assert "OVERFLOWS" in inst.range_report()
    assert inst.total_overflows() == 1
    inst.reset()
    assert inst.total_overflows() == 0 and inst.range_rows() == []


def test_range_report_rejects_negative_margin():
    with pytest.raises(FixedPointError, match=r"^margin_bits must be an int >= 0, not -1$"):
        fx.range_rows([], -1)


def test_compiled_site_charges_the_target_cost_of_its_variant():
    c = CycleCounter(C28X_150MHZ)
    fx.mul_op(Q31, Q31, Q31, counter=c)(5, 7)
    assert c.cycles == 5  # _IQmpy
    fx.mul_op(Q31, Q31, Q31, HALF_UP, counter=c)(5, 7)
    assert c.cycles == 5 + 22  # _IQrmpy
    fx.mul_op(Q31, Q31, Q31, HALF_UP, SATURATE, counter=c)(5, 7)
    assert c.cycles == 5 + 22 + 30  # _IQrsmpy
    fx.add_op(Q31, Q31, Q31, overflow=SATURATE, counter=c)(5, 7)
    assert c.cycles == 57 + 1 + 7  # ADDL then _IQsat
    fx.cast_op(Q31, Q31, charge=["load", "store"], counter=c)(1)
    assert c.cycles == 65 + 2


# --- coefficients ---------------------------------------------------------------------------------


def test_quantize_coefficient_rounds_to_nearest_and_reports_errors():
    k = fx.quantize_coefficient("kp", 0.3, Q15)
    assert k.raw == 9830  # 0.3 * 32768 = 9830.4
    assert k.represented == 9830 / 32768
    assert k.error_abs == 9830 / 32768 - 0.3
    assert k.error_rel == pytest.approx(-0.4 / 9830.4, rel=1e-9)
    assert fx.quantize_coefficient("z", 0.0, Q15).error_rel == 0.0
    assert fx.quantize_coefficient("m", -1.0, Q15).raw == -32768


def test_coefficient_that_does_not_fit_names_itself_value_and_range():
    with pytest.raises(
        FixedPointError,
        match=r"^coefficient ki = 1\.0 does not fit SQ1\.15 "
        r"\(range -1\.0 \.\. 0\.999969482421875\)$",
    ):
        fx.quantize_coefficient("ki", 1.0, Q15)
    with pytest.raises(FixedPointError, match=r"^coefficient kd = 0\.99999 does not fit"):
        fx.quantize_coefficient("kd", 0.99999, Q15)  # rounds up to 2**15
    assert fx.quantize_coefficient("kd", 0.99999, Q15, FLOOR).raw == 32767
