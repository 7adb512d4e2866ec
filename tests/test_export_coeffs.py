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
