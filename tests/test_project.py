"""The project file: one TOML for every command (sim/project.py, deltaservo init, --project).

The oracles: the register map of hdl/regmap.py built directly for the same parameters, the PWM
pins of the FPGA model (``ServoCoreModel.pwm_pins``, clock by clock) for the PWM-only plant
voltage, and the identified values written by ``identify --write``.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib

import numpy as np
import pytest

from deltaservo.hdl import export
from deltaservo.hdl.regmap import build_register_map
from deltaservo.sim import cli
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.params import RobotParams
from deltaservo.sim.project import (
    LIBRARY_BUILD,
    Project,
    as_tables,
    build_of,
    changed_values,
    load_project,
    project_from_data,
    project_record,
)

#: the issue's build: 2 axes, 100 MHz, PWM only
SMALL_BUILD = '[build]\naxes = 2\nclk_hz = 100000000\noutput = "pwm"\n'
#: the same for the closed loop (one axis per joint of the delta)
PWM_BUILD = '[build]\nclk_hz = 100000000\noutput = "pwm"\n'


def _main(argv, capsys):
    try:
        status = cli.main(argv)
    except SystemExit as exc:
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


# --- the file ------------------------------------------------------------------------------------
def test_init_writes_every_default_with_a_comment_and_it_loads_as_the_default_project(tmp_path, capsys):
    path = tmp_path / "p.toml"
    assert _main(["init", str(path)], capsys)[0] == 0
    text = path.read_text()
    loaded = load_project(path)
    assert loaded == Project() and project_record(loaded)["sha256"] == project_record(Project())["sha256"]
    data = tomllib.loads(text)
    for table, values in as_tables(Project()).items():
        keys = values if isinstance(values, dict) else {table: values}
        for key in keys:  # every value present, each line commented
            line = next(ln for ln in text.splitlines() if ln.startswith(f"{key} = "))
            assert "#" in line, line
            assert (data[table][key] if isinstance(values, dict) else data[key]) == keys[key]


def test_init_refuses_to_replace_a_file_without_force(tmp_path, capsys):
    path = tmp_path / "p.toml"
    path.write_text("# mine\n")
    status, _, err = _main(["init", str(path)], capsys)
    assert status == 2 and "--force" in err and path.read_text() == "# mine\n"
    assert _main(["init", str(path), "--force"], capsys)[0] == 0
    assert load_project(path) == Project()


@pytest.mark.parametrize(
    "text, named",
    [
        ("[build]\naxes = 9\n", "build.axes"),
        ("[build]\naxs = 2\n", "build.axs"),
        ('[build]\noutput = "can"\n', "build.output"),
        ("[build]\nclk_hz = 100\n", "build.clk_hz"),
        ("[design]\nc1_1_s = 1000\n", "design.c1_1_s"),
        ("[design]\nb_bar_margin = 0.5\n", "design.b_bar_margin"),
        ("[design]\na_1_s = 40\n", "design.a_1_s"),
        ("[design]\na_1_s = [1, 2]\nb_rad_s2_v = 3\n", "design.a_1_s"),
        ("[fpga]\naxes = 2\n", "'fpga'"),
        ("[timing]\ncontrol_rate_hz = -1\n", "timing.control_rate_hz"),
    ],
)
def test_a_bad_key_is_one_line_naming_it_as_written_and_nothing_is_written(text, named, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    status, _, err = _main(["export-coeffs", "--project", str(path), "-o", str(out)], capsys)
    assert status == 2 and err.count("\n") == 1 and named in err and "bad.toml" in err, err
    assert not out.exists()


def test_project_and_config_together_are_refused(tmp_path, capsys):
    (tmp_path / "p.toml").write_text("")
    argv = ["export-coeffs", "--project", str(tmp_path / "p.toml"), "--config", str(tmp_path / "p.toml")]
    status, _, err = _main([*argv, "-o", str(tmp_path / "o")], capsys)
    assert status == 2 and "--project or --config, not both" in err


def test_a_robot_file_given_by_config_keeps_the_default_build_and_design(tmp_path):
    from deltaservo.sim.project import project_from_args

    (tmp_path / "r.toml").write_text("[masses]\npayload_kg = 0.2\n")
    p = project_from_args(type("A", (), {"config": str(tmp_path / "r.toml"), "project": None})())
    assert p.masses.payload_kg == 0.2 and p.build == Project().build and p.design == Project().design
    assert changed_values(p) == [("masses.payload_kg", 0.2, 0.0)]


def test_a_plain_robot_keeps_the_library_build_of_the_bit_true_loops():
    assert build_of(RobotParams()) == LIBRARY_BUILD and LIBRARY_BUILD.output == "dac"


# --- one build for every command ---------------------------------------------------------------------
def test_one_project_gives_hdl_generate_and_export_coeffs_the_same_register_header(tmp_path, capsys):
    """The issue's 2-axis, 100 MHz, PWM-only build: both headers equal the map's own export."""
    proj = tmp_path / "small.toml"
    proj.write_text(SMALL_BUILD)
    assert _main(["hdl", "generate", "--project", str(proj), "-o", str(tmp_path / "hdl")], capsys)[0] == 0
    assert _main(["export-coeffs", "--project", str(proj), "-o", str(tmp_path / "fw")], capsys)[0] == 0
    oracle = export.c_header(build_register_map(2, 100_000_000, "pwm", sample_rate_hz=1000.0))
    assert (tmp_path / "hdl" / "deltaservo_regs.h").read_text() == oracle
    assert (tmp_path / "fw" / "deltaservo_regs.h").read_text() == oracle
    assert oracle != export.c_header(build_register_map())  # not the default build's addresses
    status, out, _ = _main(["hdl", "regmap", "--project", str(proj), "--format", "c"], capsys)
    assert status == 0 and out == oracle
    # the float backend runs the robot whatever the build; the bit-true loops refuse 2 axes, naming the key
    status, out, _ = _main(
        ["experiment", "step", "--project", str(proj), "--controller", "mdds", "--out", str(tmp_path / "x")]
        + ["--no-plots"],
        capsys,
    )
    assert status == 0 and "project: " in out
    summary = json.loads((tmp_path / "x" / "step" / "summary_float.json").read_text())
    assert summary["project"]["values"]["build"] == {
        "axes": 2,
        "clk_hz": 100_000_000,
        "output": "pwm",
        "pwm_hz": 20000,
        "bus": "wishbone",
    }
    status, _, err = _main(["experiment", "step", "--project", str(proj), "--backend", "model"], capsys)
    assert status == 2 and "build.axes must be 3" in err


def test_the_model_backend_simulates_the_projects_build_and_its_header(tmp_path, capsys):
    from deltaservo.sim.model_loop import build_loop

    proj = tmp_path / "pwm.toml"
    proj.write_text(PWM_BUILD)
    assert _main(["export-coeffs", "--project", str(proj), "-o", str(tmp_path / "fw")], capsys)[0] == 0
    loop = build_loop(EXPERIMENTS["step"], "mdds", load_project(proj))
    assert loop.regmap.clk_hz == 100_000_000 and not loop.regmap.has_dac and loop.regmap.has_pwm
    assert export.c_header(loop.regmap) == (tmp_path / "fw" / "deltaservo_regs.h").read_text()


def test_pwm_only_plant_voltage_counts_the_pins_of_the_fpga_model():
    """The accumulator of sim/pwm_drive.py against the model's clock-by-clock PWM pins, and the
    PWM-only loop close to the DAC loop of the same project (mean bridge voltage vs DAC)."""
    from deltaservo.sim import model_loop
    from deltaservo.sim.pwm_drive import PwmAccumulator, high_cycles_before

    p = project_from_data({"build": {"clk_hz": 100_000_000, "output": "pwm"}})
    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=0.005)
    ports = []

    def port(rm, pins):
        ports.append(model_loop.HdlModelPort(rm, pins, 1000, p.build.pwm_hz))
        return ports[-1]

    r = model_loop.run_model_with(exp, "mdds", p, fpga_factory=port)
    m = ports[0].model
    pins = m.pwm_pins(m.now)
    acc = PwmAccumulator(m.pwm_loads, 3)
    cycles = [0, 1, 77_777, m.now // 3, m.now // 2, m.now - 1]
    got = [acc(c) for c in cycles]
    assert got == [[high_cycles_before(pins, c, a) for a in range(3)] for c in cycles]
    assert any(g != [0, 0, 0] for g in got)
    dac = model_loop.run_model(
        exp, "mdds", dataclasses.replace(p, build=dataclasses.replace(p.build, output="dac"))
    )
    assert np.abs(r.u_v).max() > 0.1 and np.abs(r.counts - dac.counts).max() <= 5


# --- the design ------------------------------------------------------------------------------------
def test_identify_write_loads_as_a_project_whose_design_has_the_identified_a_and_b(tmp_path, capsys):
    from deltaservo.sim import controllers
    from deltaservo.sim.report import design_record

    frag = tmp_path / "motor.toml"
    status, out, _ = _main(["identify", "--simulate", "--write", str(frag)], capsys)
    assert status == 0 and "recommended: least squares" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("mean (least squares)"))
    a_printed, b_printed = float(line.split("a = ")[1].split()[0]), float(line.split("b = ")[1].split()[0])
    p = load_project(frag)
    design = design_record(p, ["mdds", "pid-tuned"], "step")
    for joint in design["mdds"] + design["pid-tuned"]:
        assert joint["a_1_s"] == pytest.approx(a_printed, abs=5e-4)
        assert joint["b_rad_s2_v"] == pytest.approx(b_printed, abs=5e-4)
    mdds = controllers.build("mdds", EXPERIMENTS["step"], p)[0].params
    default = controllers.build("mdds", EXPERIMENTS["step"], Project())[0].params  # the same margin |b̄|/b
    b_linear = design_record(Project(), ["mdds"], "step")["mdds"][0]["b_rad_s2_v"]
    assert mdds.a_1_s == design["mdds"][0]["a_1_s"]
    assert mdds.b_bar / b_printed == pytest.approx(default.b_bar / b_linear, rel=1e-4)


def test_design_keys_change_the_laws_and_the_summary_records_them(tmp_path, capsys):
    proj = tmp_path / "d.toml"
    proj.write_text("[design]\nc1_1_s = 15\nb_bar_margin = 2.5\npid_bandwidth_rad_s = 30\n")
    argv = ["experiment", "step", "--project", str(proj), "--controller", "mdds,pid-tuned"]
    status, out, _ = _main([*argv, "--out", str(tmp_path / "o"), "--no-plots"], capsys)
    assert status == 0
    assert "design.c1_1_s = 15.0 (20.0)" in out and "c1_1_s = 15" in out
    s = json.loads((tmp_path / "o" / "step" / "summary_float.json").read_text())
    m, pid = s["design"]["mdds"][0], s["design"]["pid-tuned"][0]
    assert m["c1_1_s"] == 15.0 and m["b_bar"] == pytest.approx(-2.5 * m["b_rad_s2_v"])
    w, a, b = 30.0, pid["a_1_s"], pid["b_rad_s2_v"]  # pole placement (s + w)^3 (dsp/pid.py)
    assert pid["kp_v_rad"] == pytest.approx(3 * w * w / b) and pid["kd_v_s_rad"] == pytest.approx(
        (3 * w - a) / b
    )
    assert s["project"]["values"]["design"]["c1_1_s"] == 15.0 and len(s["project"]["sha256"]) == 64


@pytest.mark.cosim
def test_cosim_of_the_pwm_only_100mhz_build_is_bit_exact_with_its_model_backend(tmp_path):
    """The project's build on Icarus (a short window: 100 MHz costs Icarus two cycles of work per
    microsecond) against the model backend of the same project: counts, commands and the PWM's
    mean bridge voltage at every plant boundary."""
    pytest.importorskip("cocotb")
    from deltaservo.sim.cosim.closed_loop import run_cosim
    from deltaservo.sim.model_loop import run_model

    p = project_from_data(tomllib.loads(PWM_BUILD))
    window_s = 0.001  # one sample: its command reaches the pins and the plant within it
    r = run_cosim("trajectory", "mdds", simulator="icarus", duration_s=window_s, project=p, out_dir=tmp_path)
    m = run_model(dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=window_s), "mdds", p)
    assert r.meta.clk_hz == 100_000_000
    assert np.count_nonzero(m.meta.plant_voltage_v) >= 6  # the PWM drove the plant
    assert np.array_equal(m.counts, r.counts) and np.array_equal(m.u_v, r.u_v)
    assert np.array_equal(m.meta.plant_voltage_v, r.meta.plant_voltage_v)
