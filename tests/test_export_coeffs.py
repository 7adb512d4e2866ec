"""``deltaservo export-coeffs``: files written, values equal the design's quantised words, the
register header beside them, and a bad configuration refused with one line and nothing written."""

import json
import shutil
import subprocess

import pytest

from deltaservo.sim.cli import main


def test_c_export_writes_the_coefficient_and_register_headers_which_compile_together(tmp_path, capsys):
    assert main(["export-coeffs", "-o", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deltaservo_coeffs.h", "deltaservo_regs.h"]
    text = (tmp_path / "deltaservo_coeffs.h").read_text()
    for j in range(3):
        assert f"#define DS_MDDS_J{j}_G ((uint32_t)0x" in text and f"#define DS_PID_J{j}_KP " in text
    assert "g " in capsys.readouterr().out
    if shutil.which("cc"):
        (tmp_path / "m.c").write_text(
            '#include "deltaservo_coeffs.h"\n#include "deltaservo_regs.h"\n'
            "int main(void) { return (int)(DS_MDDS_J0_C1H_FRAC_BITS - 32); }\n"
        )
        subprocess.run(
            ["cc", "-std=c99", "-Wall", "-Werror", "-o", str(tmp_path / "m"), "m.c"], check=True, cwd=tmp_path
        )
        assert subprocess.run([str(tmp_path / "m")]).returncode == 0


def test_json_export_matches_the_design_quantised_in_python(tmp_path):
    from deltaservo.dsp import qmdds
    from deltaservo.dsp.fixed import SQ
    from deltaservo.sim import controllers
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.params import RobotParams

    assert main(["export-coeffs", "--controller", "mdds", "--format", "json", "-o", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "deltaservo_coeffs.json").read_text())
    assert json.loads((tmp_path / "regmap.json").read_text())["format"] == "deltaservo-regmap-1"
    p = RobotParams()
    laws = controllers.build("mdds", EXPERIMENTS["step"], p)
    assert [s["controller"] for s in data["sets"]] == ["mdds"] * 3
    for s, law in zip(data["sets"], laws):
        q = qmdds.coefficients(law.params, p.counts_per_rad, SQ(1, 15), 10.0)
        assert [c["raw"] for c in s["coefficients"]] == [c.raw for c in q.coefficients]
        assert s["flags"] == {"anti_windup": 1}


@pytest.mark.parametrize(
    "toml, extra, message",
    [
        ("[encoder]\nlines_per_rev = 1\nquadrature = 1\n", [], "coefficient g = "),
        ("[timing]\ncontrol_rate_hz = 0\n", [], "control_rate_hz"),
        ("", ["--c1", "0"], "--c1 must be a number in (0, 1000), not 0.0"),
        ("", ["--c1", "-3"], "--c1 must be a number in (0, 1000), not -3.0"),
        ("", ["--c1", "1000"], "--c1 must be a number in (0, 1000), not 1000.0"),
    ],
)
def test_bad_configuration_is_refused_with_one_line_and_nothing_is_written(
    tmp_path, capsys, toml, extra, message
):
    cfg = tmp_path / "robot.toml"
    cfg.write_text(toml)
    out = tmp_path / "out"
    assert main(["export-coeffs", "--config", str(cfg), *extra, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("deltaservo export-coeffs: error: ") and message in err and "\n" not in err
    assert not out.exists()


def test_rewrite_replaces_files_and_leaves_no_temporaries(tmp_path):
    assert main(["export-coeffs", "--controller", "pid", "-o", str(tmp_path)]) == 0
    first = (tmp_path / "deltaservo_coeffs.h").read_text()
    assert main(["export-coeffs", "--controller", "pid", "-o", str(tmp_path)]) == 0
    assert (tmp_path / "deltaservo_coeffs.h").read_text() == first
    assert "DS_MDDS" not in first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deltaservo_coeffs.h", "deltaservo_regs.h"]


# --- the velocity estimator's constants (--velocity) ----------------------------------------------


def _mt_words_at_full_speed(timing):
    """A QMT step fed an edge ``min_edge`` clocks after the previous one with 2**20 counts in
    between: faster than the decoder can count, so the rate and velocity clamps apply."""
    from deltaservo.dsp.mt import QMT

    est = QMT(timing)
    st = est.initial_state(0)._replace(seen=1, age=timing.sample_period_cycles - 1)
    status = 1 << timing.direction_lsb
    st, meas = est.step(st, 1 << 20, timing.sample_period_cycles - timing.min_edge_cycles, status)
    return st.rate, meas.velocity


@pytest.mark.skipif(not shutil.which("cc"), reason="needs a C compiler")
@pytest.mark.parametrize("velocity", ["mt", "mtdiff"])
def test_velocity_header_compiles_and_carries_the_estimators_formats_clamps_and_scales(tmp_path, velocity):
    from deltaservo.dsp import formats as F
    from deltaservo.dsp.measure import fixed_estimator
    from deltaservo.hdl.regmap import DEFAULT_CLK_HZ, DEFAULT_FILTER_CYCLES
    from deltaservo.sim.model_loop import default_edge_timing
    from deltaservo.sim.params import RobotParams

    assert main(["export-coeffs", "--velocity", velocity, "-o", str(tmp_path)]) == 0
    names = {
        "SAMPLE_PERIOD_CYCLES": "%u",
        "MIN_EDGE_CYCLES": "%u",
        "DIRECTION_LSB": "%u",
        "RATE_LIMIT": "%ld",
        "VELOCITY_LIMIT": "%ld",
        "VELOCITY_SHIFT": "%u",
        "OFFSET_SHIFT": "%u",
        "RATE_LIMIT_FRAC_BITS": "%d",
        "RAD_S_PER_VELOCITY_LSB": "%.17g",
        "RAD_S_PER_RATE_LSB": "%.17g",
    }
    body = "".join(
        f'  printf("{n} {f}\\n", {"(long)" if f == "%ld" else ""}DS_EST_{n});\n' for n, f in names.items()
    )
    body += '  printf("MEAS %d %d %d %d\\n", DS_FMT_MEAS_POSITION_INT_BITS, DS_FMT_MEAS_POSITION_FRAC_BITS, '
    body += "DS_FMT_MEAS_VELOCITY_INT_BITS, DS_FMT_MEAS_VELOCITY_FRAC_BITS);\n"
    body += f'  printf("FLAG %d %s\\n", DS_EST_{velocity.upper()}, DS_EST_NAME);\n'
    (tmp_path / "m.c").write_text(
        '#include <stdio.h>\n#include "deltaservo_coeffs.h"\n#include "deltaservo_regs.h"\n'
        f"int main(void) {{\n{body}  return 0;\n}}\n"
    )
    subprocess.run(
        ["cc", "-std=c99", "-Wall", "-Werror", "-o", str(tmp_path / "m"), "m.c"], check=True, cwd=tmp_path
    )
    lines = subprocess.run([str(tmp_path / "m")], check=True, capture_output=True, text=True).stdout
    got = {line.split(" ", 1)[0]: line.split(" ", 1)[1] for line in lines.splitlines()}

    p = RobotParams()
    timing = default_edge_timing(p)
    # the build's timing, from its definitions: 50 MHz / control rate, FILTER_CYCLES' reset value
    assert int(got["SAMPLE_PERIOD_CYCLES"]) == DEFAULT_CLK_HZ // p.timing.control_rate_hz
    assert int(got["MIN_EDGE_CYCLES"]) == max(1, -(-DEFAULT_FILTER_CYCLES // 2))
    assert int(got["DIRECTION_LSB"]) == timing.direction_lsb
    # the clamps are what the bit-true estimator clamps to
    rate, v = _mt_words_at_full_speed(timing)
    assert int(got["RATE_LIMIT"]) == rate and int(got["VELOCITY_LIMIT"]) == v == timing.velocity_limit_raw
    assert int(got["RATE_LIMIT_FRAC_BITS"]) == F.MT_RATE.frac_bits
    assert int(got["VELOCITY_SHIFT"]) == F.MT_RATE.frac_bits - F.MT_VELOCITY.frac_bits
    assert int(got["OFFSET_SHIFT"]) == F.MT_RATE.frac_bits - F.MT_POSITION.frac_bits
    # the output formats are the estimator's; the scales turn its words into SI units
    fmts = fixed_estimator(velocity, timing=timing).formats
    assert [int(x) for x in got["MEAS"].split()] == [
        fmts.position.int_bits,
        fmts.position.frac_bits,
        fmts.velocity.int_bits,
        fmts.velocity.frac_bits,
    ]
    h, cpr = p.control_period_s, p.counts_per_rad
    assert float(got["RAD_S_PER_VELOCITY_LSB"]) == pytest.approx(2**-16 / (h * cpr), rel=1e-15)
    assert float(got["RAD_S_PER_RATE_LSB"]) == pytest.approx(DEFAULT_CLK_HZ * 2**-30 / cpr, rel=1e-15)
    assert got["FLAG"] == f"1 {velocity}"


def test_velocity_json_and_coefficients_are_those_the_model_backend_runs_with(tmp_path):
    from deltaservo.sim.controllers import DEFAULT_ESTIMATOR
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.model_loop import build_axis_controllers
    from deltaservo.sim.params import RobotParams

    assert main(["export-coeffs", "--format", "json", "--velocity", "mtdiff", "-o", str(tmp_path / "m")]) == 0
    assert main(["export-coeffs", "--format", "json", "-o", str(tmp_path / "d")]) == 0
    mt = json.loads((tmp_path / "m" / "deltaservo_coeffs.json").read_text())
    default = json.loads((tmp_path / "d" / "deltaservo_coeffs.json").read_text())
    assert mt["estimator"]["name"] == "mtdiff" and default["estimator"]["name"] == DEFAULT_ESTIMATOR
    assert mt["estimator"]["registers"] == ["POSITION", "EDGE_AGE_CYCLES", "ENC_STATUS"]
    assert mt["estimator"]["formats"]["position"]["name"] == "SQ32.16"
    # the MDDS words are those of the bit-true laws the model backend builds for mtdiff
    p = RobotParams()
    axes, _ = build_axis_controllers("mdds", EXPERIMENTS["step"], p, [0, 0, 0], estimator="mtdiff")
    got = [[c["raw"] for c in s["coefficients"]] for s in mt["sets"] if s["controller"] == "mdds"]
    assert got == [[c.raw for c in a.law.coefficients] for a in axes]


def test_unknown_velocity_is_refused_in_one_line_naming_the_option(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["export-coeffs", "--velocity", "nosuch", "-o", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "--velocity" in err and "nosuch" in err and "\n" not in err
    assert not (tmp_path / "out").exists()


def test_backdiff_section_names_the_counts_formats_and_no_edge_timing_constants(tmp_path):
    from deltaservo.dsp import formats as F

    assert main(["export-coeffs", "--velocity", "backdiff", "-o", str(tmp_path)]) == 0
    text = (tmp_path / "deltaservo_coeffs.h").read_text()
    assert "#define DS_EST_BACKDIFF 1\n" in text and "#define DS_EST_REGISTER_COUNT 1\n" in text
    assert f"#define DS_FMT_MEAS_VELOCITY_FRAC_BITS {F.DPOS.frac_bits}\n" in text
    assert "DS_EST_RATE_LIMIT" not in text and "DS_EST_SAMPLE_PERIOD_CYCLES" not in text
