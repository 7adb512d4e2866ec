"""The C firmware generated from the bit-true model (dsp/cgen.py, firmware_model/firmware_c.py,
``deltaservo export-firmware``): strict-flag compilation, what the C may use, and each law's and
estimator's C step against its Python step on random inputs over the full ranges of their formats."""

from __future__ import annotations

import dataclasses
import random
import shutil
import subprocess
from types import SimpleNamespace

import pytest

from deltaservo.dsp import cgen, qmdds, qpid
from deltaservo.dsp import formats as F
from deltaservo.dsp.fixed import SQ
from deltaservo.dsp.mdds import MddsParams
from deltaservo.dsp.measure import QBackDiff
from deltaservo.dsp.pid import PidParams
from deltaservo.firmware_model import firmware_c
from deltaservo.hdl import export
from deltaservo.hdl.regmap import build_register_map
from deltaservo.sim import cli, controllers
from deltaservo.sim.sil import SilFirmware, compile_library

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a host C compiler (cc)")

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion"]
CMD_FMT = SQ(1, 15)
CPR = 63661.977236758  # counts/rad of the default robot (any positive value would do)
CONFIG = firmware_c.FirmwareConfig(50000, 2500, 10, 3, 10)


def _export(tmp_path, controller):
    out = tmp_path / controller
    assert cli.main(["export-firmware", "--controller", controller, "-o", str(out)]) == 0
    return out


@pytest.mark.parametrize("controller", ["mdds", "mdds-literal", "pid-tuned", "pid-paper"])
@pytest.mark.parametrize("opt", ["-O0", "-O2"])
def test_exported_firmware_compiles_clean_with_strict_c99_flags(tmp_path, controller, opt):
    out = _export(tmp_path, controller)
    proc = subprocess.run(
        ["cc", *STRICT, opt, "-c", "deltaservo_control.c", "-o", "fw.o"],
        cwd=out,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def test_exported_firmware_uses_stdint_only_no_float_and_calls_only_the_integrators_functions(tmp_path):
    out = _export(tmp_path, "pid-tuned")
    for name in ("deltaservo_control.c", "deltaservo_control.h"):
        text = (out / name).read_text()
        includes = {line.split()[1] for line in text.splitlines() if line.startswith("#include")}
        assert includes <= {
            "<stdint.h>",
            '"deltaservo_control.h"',
            '"deltaservo_coeffs.h"',
            '"deltaservo_regs.h"',
        }
        for word in ("float", "double", "malloc", "free(", "__int128"):
            assert word not in text, (name, word)
    subprocess.run(["cc", *STRICT, "-O2", "-c", "deltaservo_control.c", "-o", "fw.o"], cwd=out, check=True)
    undefined = subprocess.run(
        ["nm", "-u", "fw.o"], cwd=out, capture_output=True, text=True, check=True
    ).stdout.split()
    assert {s for s in undefined if s != "U"} == {"ds_read", "ds_write", "ds_reference"}


def test_export_firmware_refuses_an_unknown_or_inexpressible_controller_and_writes_nothing(tmp_path, capsys):
    for name in ("nope", "tdc"):
        out = tmp_path / name
        assert cli.main(["export-firmware", "--controller", name, "-o", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and name in err
        assert not out.exists()


def test_export_firmware_refuses_a_coefficient_out_of_its_format_and_writes_nothing(
    tmp_path, capsys, monkeypatch
):
    # a valid PID design whose kp (1e9 V/rad) is far beyond its coefficient format's range
    tuned = controllers.pid.tuned_params
    monkeypatch.setattr(
        controllers.pid, "tuned_params", lambda *a, **k: dataclasses.replace(tuned(*a, **k), kp_v_rad=1e9)
    )
    out = tmp_path / "out"
    assert cli.main(["export-firmware", "--controller", "pid-tuned", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "--controller pid-tuned" in err and "coefficient kp" in err
    assert f"does not fit {F.COEF_KP.name}" in err
    assert not out.exists()


# --- every C step against its Python step ---------------------------------------------------------


def _pid(**kw):
    return qpid.coefficients(PidParams(kp_v_rad=60.0, **kw), CPR, CMD_FMT, 10.0)


LAW_CASES = {
    "mdds-aw": lambda: qmdds.coefficients(
        MddsParams(a_1_s=30.0, b_bar=-900.0, c1_1_s=20.0, h_s=1e-3), CPR, CMD_FMT, 10.0
    ),
    "mdds-literal": lambda: qmdds.coefficients(
        MddsParams(a_1_s=30.0, b_bar=-900.0, c1_1_s=20.0, h_s=1e-3, anti_windup=False), CPR, CMD_FMT, 10.0
    ),
    "pid-clamp-filter": lambda: _pid(ki_v_rad_s=400.0, kd_v_s_rad=2.0, derivative_filter_s=0.002),
    "pid-backcalc-ff": lambda: _pid(
        ki_v_rad_s=400.0,
        kd_v_s_rad=2.0,
        anti_windup="back_calculation",
        kff_vel_v_s_rad=0.5,
        kff_acc_v_s2_rad=-0.01,
    ),
    "pid-error-d-weighted": lambda: _pid(
        ki_v_rad_s=300.0, kd_v_s_rad=1.0, anti_windup="none", derivative_on="error", setpoint_weight=0.5
    ),
}


def _draw(rng, fmt):
    # extremes and zero often (they reach the saturations), else uniform over the format
    r = rng.random()
    if r < 0.1:
        return fmt.max_raw
    if r < 0.2:
        return fmt.min_raw
    if r < 0.3:
        return 0
    if r < 0.6:
        return rng.randint(-1000, 1000) << max(fmt.frac_bits - 4, 0)
    return rng.randint(fmt.min_raw, fmt.max_raw)


@pytest.mark.parametrize("case", list(LAW_CASES))
def test_c_steps_equal_the_python_steps_on_random_full_range_inputs(tmp_path, monkeypatch, case):
    monkeypatch.setenv("DELTASERVO_SIL_CACHE", str(tmp_path))
    law = LAW_CASES[case]()
    axes = [SimpleNamespace(law=law, estimator=QBackDiff(velocity=law.uses_velocity)) for _ in range(3)]
    rm = build_register_map(3, sample_rate_hz=1000.0)
    files = firmware_c.generate(axes, rm, CONFIG)
    files["deltaservo_regs.h"] = export.c_header(rm)
    home = [0, -5, 2**31 - 1]
    sil = SilFirmware(compile_library(files), home)
    rng = random.Random(case)
    states = [(a.estimator.initial_state(h), law.initial_state()) for a, h in zip(axes, home)]
    for k in range(3000):
        for j, a in enumerate(axes):
            counts = _draw(rng, F.POSITION)
            ref = F.QReference(
                _draw(rng, F.REF_POSITION), _draw(rng, F.REF_VELOCITY), _draw(rng, F.REF_ACCELERATION)
            )
            es, ls = states[j]
            es, meas = a.estimator.step(es, counts)
            ls, cmd = law.step(ls, meas, ref)
            states[j] = (es, ls)
            assert sil.estimate(j, (counts,)) == meas, (k, j)
            assert sil.law(j, meas, ref) == cmd, (k, j, meas, ref)


# --- the translator's refusals ---------------------------------------------------------------------

_ARGS = [cgen.Arg("x", (cgen.Field("in_x", F.POSITION),))]
_OUTS = [cgen.Out(return_fmt=F.POSITION)]


@pytest.mark.parametrize(
    "src, words",
    [
        ("def f(x):\n    return (x / 2,)\n", "unsupported expression"),
        ("def f(x):\n    for i in x:\n        pass\n    return (x,)\n", "unsupported statement"),
        ("def f(x):\n    return (x + 1,)\n", "outside"),
        ("def f(x):\n    y = ((x << 100) * x) * x\n    return (0,)\n", "128 bits"),
    ],
)
def test_translator_refuses_what_c_cannot_express_with_one_line(src, words):
    with pytest.raises(cgen.CGenError, match=words) as info:
        cgen.translate(src, _ARGS, _OUTS)
    assert "\n" not in str(info.value)


def test_translator_keeps_a_saturated_value_in_64_bits_and_widens_only_the_exact_sum():
    src = (
        "def f(x):\n    y = x * 4294967296 * 4294967296\n    if y > 100:\n        y = 100\n"
        "    elif y < -100:\n        y = -100\n    return (y,)\n"
    )
    body = "\n".join(cgen.translate(src, _ARGS, _OUTS).lines)
    assert "ds_i128 y" in body and "ds_mul(" in body  # 2**95 needs the wide pair
    assert "return (int32_t)(ds_to64(y));" in body  # the clamp proves the range of the store
