"""mt and mtdiff in the generated C firmware (dsp/mtstep.py, dsp/cgen.py, firmware_model/firmware_c.py):
the compiled C step against the Python bit-true step, word for word, and both against the
hand-written instrumented step, on register sequences that take every rule (edges, the low-speed
rule, reversals, a saturated edge age, the speed clamp, counter wraps) and on random words."""

from __future__ import annotations

import random
import shutil
from types import SimpleNamespace

import numpy as np
import pytest
from mt_motion import AGE_SAT, synthesise

from deltaservo.dsp import cgen, qpid
from deltaservo.dsp import formats as F
from deltaservo.dsp.fixed import SQ, Instrument
from deltaservo.dsp.mt import MT_FORMATS, QMT, EdgeTiming, min_edge_cycles
from deltaservo.dsp.mtdiff import QMTDiff
from deltaservo.dsp.pid import PidParams
from deltaservo.firmware_model import firmware_c
from deltaservo.hdl import export
from deltaservo.hdl.regmap import build_register_map
from deltaservo.sim.encoder import EncoderModel, LastEdge
from deltaservo.sim.sil import SilFirmware, compile_library

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a host C compiler (cc)")

CLK, RATE = 50_000_000, 1000
TS = CLK // RATE
RM = build_register_map(3, sample_rate_hz=float(RATE))
DIR_LSB = RM.definition("ENC_STATUS").field("direction").lsb
TIMING = EdgeTiming(TS, min_edge_cycles(3), DIR_LSB)
CONFIG = firmware_c.FirmwareConfig(TS, 2500, 10, 3, 10)
Y0 = 1000.3

ESTIMATORS = {
    "mt": lambda: QMT(TIMING),
    "mt-position-only": lambda: QMT(TIMING, velocity=False),
    "mtdiff": lambda: QMTDiff(TIMING),
    "mtdiff-position-only": lambda: QMTDiff(TIMING, velocity=False),
}


def _words(reg):
    """Per strobe the words the firmware passes: homed count, EDGE_AGE_CYCLES, ENC_STATUS."""
    return [(int(n), int(a), int(u) << DIR_LSB) for n, a, u in zip(reg.counts, reg.age_cycles, reg.up)]


def _scenario(name):
    if name == "slowing down (low-speed rule)":  # 0.3 counts/sample to rest at 0.25 s
        return _words(synthesise(lambda t: Y0 + np.where(t < 0.25, 300.0 * t - 600.0 * t * t, 37.5), 0.4))
    if name == "reversals":  # ±40 counts at 2 Hz
        return _words(synthesise(lambda t: Y0 + 40.0 * np.sin(2 * np.pi * 2.0 * t), 0.6))
    if name == "stop, then a saturated age":  # at rest from 0.1 s; the age saturates at 0.15 s
        reg = synthesise(lambda t: Y0 + np.where(t < 0.1, 2000.0 * t, 200.0), 0.2)
        words = _words(reg)
        return [(n, AGE_SAT if k >= 150 else a, s) for k, (n, a, s) in enumerate(words)]
    if name == "imperfect encoder (line calibration)":  # 10°, 5 %: mtdiff learns its line offsets
        return _imperfect_words(0.5)
    rng = random.Random(name)  # random words over the registers' ranges, extremes often
    out = []
    n = rng.randint(-(2**31), 2**31 - 1)
    for _ in range(3000):
        r = rng.random()
        n = n + rng.randint(-3, 3) if r < 0.5 else rng.randint(-(2**31), 2**31 - 1)
        n = ((n + 2**31) % 2**32) - 2**31  # the homed count wraps like the counter
        age = rng.choice([0, 1, TS - 1, TS, TS + 1, AGE_SAT, AGE_SAT - 1, 2**30, 2**30 + 1])
        if rng.random() < 0.5:
            age = rng.randint(0, AGE_SAT)
        out.append((n, age, rng.randint(0, 2**32 - 1)))
    return out


def _imperfect_words(duration_s):
    """LastEdge's latches (sim/encoder.py) along 2.5-3.5 counts/sample with φ = 10°, δ = 5 %."""
    cpr, step_s = 63662.0, 1e-4
    enc = EncoderModel(cpr, 8000, 0, 10.0, 0.05)
    y = lambda t: (Y0 + 2500.0 * t + 1000.0 * t * t) / cpr  # noqa: E731
    w = lambda t: (2500.0 + 2000.0 * t) / cpr  # noqa: E731
    le = LastEdge(enc, y(0.0), step_s)
    out = []
    for k in range(round(duration_s * RATE)):
        for i in range(10):
            t0, t1 = (10 * k + i) * step_s, (10 * k + i + 1) * step_s
            le.step(y(t0), w(t0), y(t1), w(t1))
        n, age_s, up = le.read()
        out.append((n, AGE_SAT if age_s == float("inf") else min(round(age_s * CLK), AGE_SAT), up << DIR_LSB))
    return out


SCENARIOS = [
    "slowing down (low-speed rule)",
    "reversals",
    "stop, then a saturated age",
    "random words",
    "imperfect encoder (line calibration)",
]


def test_the_imperfect_scenario_moves_mtdiffs_line_offsets():
    est = QMTDiff(TIMING)
    words = _scenario("imperfect encoder (line calibration)")
    st = est.initial_state(words[0][0])
    for w in words:
        st, _ = est.step(st, *w)
    assert max(abs(x) for x in st[6:]) > 0.1 * 2**16  # 0.16 count in the encoder model


@pytest.fixture(scope="module")
def firmwares(tmp_path_factory):
    """One compiled firmware per estimator case (three axes, a PID law reading mt's formats)."""
    import os

    os.environ.setdefault("DELTASERVO_SIL_CACHE", str(tmp_path_factory.mktemp("sil")))
    law = qpid.coefficients(PidParams(kp_v_rad=60.0, kd_v_s_rad=1.0), 63661.977, SQ(1, 15), 10.0, MT_FORMATS)
    out = {}
    for case, make in ESTIMATORS.items():
        axes = [SimpleNamespace(law=law, estimator=make()) for _ in range(3)]
        files = firmware_c.generate(axes, RM, CONFIG)
        files["deltaservo_regs.h"] = export.c_header(RM)
        out[case] = (files, axes)
    return out


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("case", list(ESTIMATORS))
def test_c_mt_step_equals_the_python_bit_true_step_word_for_word(firmwares, case, scenario):
    files, axes = firmwares[case]
    words = _scenario(scenario)
    est = axes[0].estimator
    homes = [words[0][0], 0, -(2**31)]
    sil = SilFirmware(compile_library(files), homes)
    st = est.initial_state(homes[0])
    inst_est = est.instrumented(Instrument())
    st_i = inst_est.initial_state(homes[0])
    for k, w in enumerate(words):
        st, m = est.step(st, *w)
        st_i, m_i = inst_est.step(st_i, *w)
        assert m_i == m and st_i == st, (k, w)  # the generated Python step = the hand-written one
        assert sil.estimate(0, w) == m, (k, w, m)


def test_the_scenarios_take_the_rules_they_are_named_for():
    est = QMT(TIMING)
    limit = (1 << 30) // TIMING.min_edge_cycles
    for scenario, check in [
        (
            "slowing down (low-speed rule)",
            lambda w, st, prev: w[1] >= TS and 0 < abs(st.rate) < abs(prev.rate),
        ),
        ("reversals", lambda w, st, prev: st.up != prev.up and w[1] < TS),
        (
            "stop, then a saturated age",
            lambda w, st, prev: w[1] == AGE_SAT and prev.rate != 0 and st.rate == 0,
        ),
        ("random words", lambda w, st, prev: abs(st.rate) == limit),
    ]:
        words = _scenario(scenario)
        st = est.initial_state(words[0][0])
        hits = 0
        for w in words:
            prev = st
            st, _ = est.step(st, *w)
            hits += bool(check(w, st, prev))
        assert hits > 0, scenario


def test_c_mt_velocity_stays_inside_the_physical_bound_on_random_words(firmwares):
    files, _ = firmwares["mtdiff"]
    sil = SilFirmware(compile_library(files), [0, 0, 0])
    bound = TIMING.velocity_limit_raw
    for w in _scenario("random words"):
        assert abs(sil.estimate(1, w).velocity) <= bound


def test_a_reset_state_other_than_the_c_ds_init_is_refused():
    law = qpid.coefficients(PidParams(kp_v_rad=60.0), 63661.977, SQ(1, 15), 10.0, MT_FORMATS)
    good = QMT(TIMING)
    assert "    fw->axis0.est.age = INT64_C(4294967295);" in firmware_c._init_lines(0, law, good)
    bad = QMT(TIMING)
    object.__setattr__(bad, "initial_state", lambda c: good.initial_state(c)._replace(age=0))
    with pytest.raises(cgen.CGenError, match="reset state"):
        firmware_c._init_lines(0, law, bad)


def test_the_translator_refuses_a_floor_division_it_cannot_prove_non_negative():
    args = [cgen.Arg("x", (cgen.Field("in_x", F.POSITION),))]
    outs = [cgen.Out(return_fmt=F.POSITION)]
    with pytest.raises(cgen.CGenError, match=r"// needs a numerator >= 0"):
        cgen.translate("def f(x):\n    return (x // 3,)\n", args, outs)
    body = cgen.translate(
        "def f(x):\n    z = x\n    y = z if z > 0 else 0\n    return (y // 3,)\n", args, outs
    )
    assert any("ds_div64(y, INT64_C(3))" in line for line in body.lines)


def test_a_generator_rounding_toward_zero_is_caught_by_the_reversals(firmwares, monkeypatch):
    """C's own ``/`` (toward zero) instead of the floor shift: the negative rates of a reversal
    make the comparison fail, so it can fail."""
    floor = cgen.floor_shift_src
    monkeypatch.setattr(
        cgen,
        "floor_shift_src",
        lambda a, n, wide, nonneg: (
            floor(a, n, wide, nonneg) if wide or nonneg else f"({a} / INT64_C({1 << n}))"
        ),
    )
    _, axes = firmwares["mtdiff"]
    files = firmware_c.generate(axes, RM, CONFIG)
    files["deltaservo_regs.h"] = export.c_header(RM)
    with pytest.raises(AssertionError):
        test_c_mt_step_equals_the_python_bit_true_step_word_for_word(
            {"mtdiff": (files, axes)}, "mtdiff", "reversals"
        )


def test_the_runtime_division_is_the_floor_quotient_over_the_64_bit_range(tmp_path):
    import ctypes
    import subprocess

    src = tmp_path / "div.c"
    src.write_text(
        "#include <stdint.h>\n"
        + cgen.RUNTIME
        + "\nint64_t div(int64_t n, int64_t d) { return ds_div64(n, d); }\n"
    )
    lib = tmp_path / "libdiv.so"
    strict = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion"]
    subprocess.run(
        ["cc", *strict, "-Wno-unused-function", "-fPIC", "-shared", "-o", str(lib), str(src)], check=True
    )
    div = ctypes.CDLL(str(lib)).div
    div.argtypes, div.restype = [ctypes.c_int64, ctypes.c_int64], ctypes.c_int64
    rng = random.Random(7)
    top = 2**63 - 1
    cases = [(0, 1), (top, 1), (top, top), (top, 2), (top - 1, top), (2**32, 2**32 - 1), (2**61, 3)]
    cases += [(2**63 - 2**32, 2**32 - 1), ((2**31 - 1) << 32, 2**32 - 1), (2**32, 1), (2**48 + 1, 65537)]
    for _ in range(20000):  # every path: both 32-bit, a 32-bit divisor with a 32-bit quotient, the rest
        n = rng.randint(0, top) >> rng.randint(0, 62)
        cases.append((n, max(1, rng.randint(1, top) >> rng.randint(0, 62))))
    for _ in range(20000):  # the M/T division: |ΔX|·2**30 over ΔT (1 .. 2**31 - 1)
        cases.append((rng.randint(0, 2**31) << 30, max(1, rng.randint(1, 2**31 - 1) >> rng.randint(0, 30))))
    for n, d in cases:
        assert div(n, d) == n // d, (n, d)
