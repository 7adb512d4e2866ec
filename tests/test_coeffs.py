"""Coefficient sets and their writers: values match the bit-true laws' words, the report and the
JSON carry every field, the C header compiles and prints the same raw values."""

import json
import math
import shutil
import subprocess

import pytest

from deltaservo.dsp import cheader, coeffs, mdds, pid, qmdds, qpid
from deltaservo.dsp import fixed as fx
from deltaservo.dsp.control import ControlParamError

CMD = fx.SQ(1, 15)
CPR = 400_000 / (2 * math.pi)
MDDS = mdds.MddsParams(c1_1_s=20.0, b_bar=-101.6, a_1_s=53.5, h_s=1e-3)
PID = pid.tuned_params(53.5, 50.8)


def sets():
    return [
        coeffs.mdds_set(MDDS, 0, CPR, CMD, 10.0),
        coeffs.pid_set(PID, 0, CPR, CMD, 10.0),
        coeffs.pid_set(pid.paper_params(2), 1, CPR, CMD, 10.0),
    ]


def test_mdds_set_holds_the_hand_derived_coefficients_and_the_laws_words():
    s = coeffs.mdds_set(MDDS, 2, CPR, CMD, 10.0)
    by = {c.name: c for c in s.coefficients}
    assert by["g"].value == pytest.approx(1 / (101.6 * 1e-6 * CPR * 10.0), rel=1e-15)
    assert by["c1h"].raw == round(0.02 * 2**32)
    assert by["ah"].raw == round(0.0535 * 2**31)
    assert by["u_limit"].raw == 2**31
    q = qmdds.coefficients(MDDS, CPR, CMD, 10.0)
    assert (q.g, q.c1h, q.ah) == (by["g"].raw, by["c1h"].raw, by["ah"].raw)
    for c in s.coefficients:
        assert abs(c.error_abs) <= c.fmt.lsb / 2 and c.represented == c.raw * c.fmt.lsb


def test_pid_set_lists_only_the_coefficients_its_options_use():
    names = [c.name for c in coeffs.pid_set(PID, 0, CPR, CMD, 10.0).coefficients]
    assert names == ["kp", "ki", "kd", "kff_vel", "kff_acc", "u_limit", "kt"]
    paper = coeffs.pid_set(pid.paper_params(1), 0, CPR, CMD, 10.0)
    assert dict(paper.flags) == {
        "anti_windup": 0,
        "derivative_on_error": 1,
        "derivative_filter": 0,
        "setpoint_weight": 0,
    }
    q = qpid.coefficients(PID, CPR, CMD, 10.0)
    assert {c.name: c.raw for c in coeffs.pid_set(PID, 0, CPR, CMD, 10.0).coefficients} == q.raw


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: mdds.MddsParams(20.0, 0.0, 53.5, 1e-3), "b_bar must be < 0 (error coordinates), not 0"),
        (lambda: mdds.MddsParams(20.0, -100.0, 53.5, 0.0), "h_s must be > 0, not 0"),
        (lambda: mdds.MddsParams(0.0, -100.0, 53.5, 1e-3), "c1_1_s must be > 0, not 0"),
        (lambda: coeffs.mdds_set(MDDS, 0, 5.0, CMD, 10.0), "coefficient g = "),
        (lambda: coeffs.mdds_set(MDDS, -1, CPR, CMD, 10.0), "joint must be an int >= 0, not -1"),
    ],
)
def test_bad_design_is_refused_with_one_line_value_error(make, message):
    with pytest.raises((ControlParamError, fx.FixedPointError)) as err:
        make()
    assert str(err.value).startswith(message) and "\n" not in str(err.value)
    assert isinstance(err.value, (ControlParamError, fx.FixedPointError))


def test_report_has_one_line_per_coefficient_with_raw_hex_and_error():
    s = sets()
    lines = coeffs.report(s).splitlines()
    assert len(lines) == 2 + sum(len(x.coefficients) for x in s)
    g = next(line for line in lines if " g " in line)
    c = s[0].coefficients[0]
    assert str(c.raw) in g and f"{c.raw:#x}" in g and "UQ2.30" in g


def test_json_carries_every_coefficient_field_and_round_trips():
    s = sets()
    data = json.loads(cheader.json_text(s))
    assert data["format"] == cheader.JSON_FORMAT
    assert data["signal_formats"]["PU_ACC"] == {
        "name": "SQ24.40",
        "signed": True,
        "int_bits": 24,
        "frac_bits": 40,
    }
    for js, cs in zip(data["sets"], s):
        assert [c["raw"] for c in js["coefficients"]] == [c.raw for c in cs.coefficients]
        for jc, c in zip(js["coefficients"], cs.coefficients):
            assert int(jc["hex"], 16) == c.raw and jc["represented"] == c.represented
            assert jc["error_abs"] == c.error_abs and jc["format"] == c.fmt.name


def test_duplicate_set_is_refused():
    s = sets()
    with pytest.raises(ValueError, match=r"^duplicate coefficient set mdds joint 0$"):
        cheader.c_header(s + s[:1])


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_c_header_compiles_and_a_c_program_prints_the_python_raw_values(tmp_path):
    s = sets()
    (tmp_path / "deltaservo_coeffs.h").write_text(cheader.c_header(s))
    names = cheader.macro_names(s)
    prog = [
        "#include <stdio.h>",
        "#include <inttypes.h>",
        '#include "deltaservo_coeffs.h"',
        '#include "deltaservo_coeffs.h"  /* the include guard makes a second include harmless */',
        "int main(void) {",
    ]
    for m, _ in names:
        prog.append(f'    printf("%s %" PRId64 " %d\\n", "{m}", (int64_t){m}, (int){m}_FRAC_BITS);')
    prog += ['    printf("PU %d\\n", DS_FMT_PU_ACC_FRAC_BITS);', "    return 0;", "}"]
    (tmp_path / "main.c").write_text("\n".join(prog) + "\n")
    subprocess.run(
        [
            "cc",
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-o",
            str(tmp_path / "main"),
            str(tmp_path / "main.c"),
        ],
        check=True,
        cwd=tmp_path,
    )
    out = subprocess.run([str(tmp_path / "main")], check=True, capture_output=True, text=True).stdout
    got = [line.split() for line in out.splitlines()]
    fracs = [c.fmt.frac_bits for x in s for c in x.coefficients]
    assert [(m, int(v), int(f)) for m, v, f in got[:-1]] == [(m, r, f) for (m, r), f in zip(names, fracs)]
    assert got[-1] == ["PU", "40"]


def test_docs_dsp_md_carries_the_generated_formats_table():
    from pathlib import Path

    from deltaservo.dsp import formats

    text = (Path(__file__).resolve().parent.parent / "docs" / "dsp.md").read_text()
    inner = text.split("<!-- formats-table:begin -->\n", 1)[1].split("\n<!-- formats-table:end -->", 1)[0]
    assert inner == formats.formats_table()
