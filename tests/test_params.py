"""Robot parameters: defaults of control.md, validation messages, TOML loading."""

import dataclasses
import math
import pathlib

import pytest

from deltaservo.sim.params import (
    Drive,
    Encoder,
    Geometry,
    Masses,
    ParamsError,
    RobotParams,
    Timing,
    load_params,
)

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "docs" / "examples" / "robot.toml"


def test_defaults_are_the_control_notes_set():
    p = RobotParams()
    assert (p.geometry.La_m, p.geometry.Lb_m, p.geometry.Lh_m, p.geometry.Lr_m) == (0.2, 0.45, 0.135, 0.035)
    assert dataclasses.astuple(p.masses) == (0.25, 0.03, 0.08, 0.15, 0.0)
    assert (p.drive.gear_ratio, p.drive.gear_efficiency, p.drive.resistance_ohm) == (50.0, 0.8, 2.5)
    assert (p.encoder.lines_per_rev, p.encoder.quadrature) == (2000, 4)
    assert p.timing.control_rate_hz == 1000 and 10_000 <= p.timing.plant_rate_hz <= 20_000
    assert p.gravity_m_s2 == 9.81


def test_counts_per_joint_revolution_are_lines_times_quadrature_times_gear():
    p = RobotParams()
    assert p.counts_per_rev == 2000 * 4 * 50
    assert p.counts_per_rad == pytest.approx(400_000 / (2 * math.pi), rel=1e-15)


def test_drive_lumped_gains_follow_the_motor_equations():
    d = Drive()
    # η·N·k_t·k_amp/R = 0.8·50·0.05·2.4/2.5 ;  η·N²·k_t·k_e/R + b_v = 0.8·2500·0.0025/2.5 + 0.02
    assert d.torque_per_volt_nm_v == pytest.approx(1.92, rel=1e-12)
    assert d.damping_nm_s_rad == pytest.approx(2.02, rel=1e-12)


def test_plant_steps_per_control_sample():
    assert Timing(plant_rate_hz=20_000, control_rate_hz=1_000).plant_steps_per_control == 20


def test_int_given_for_a_float_field_is_stored_as_float():
    assert isinstance(Drive(gear_ratio=50).gear_ratio, float)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Drive(gear_ratio=0), "drive.gear_ratio must be a number in (0, 1000], not 0"),
        (lambda: Drive(gear_ratio=-3.5), "drive.gear_ratio must be a number in (0, 1000], not -3.5"),
        (lambda: Drive(gear_efficiency=0.0), "drive.gear_efficiency must be a number in (0, 1], not 0.0"),
        (lambda: Drive(gear_efficiency=1.2), "drive.gear_efficiency must be a number in (0, 1], not 1.2"),
        (lambda: Drive(coulomb_nm=-0.1), "drive.coulomb_nm must be a number in [0, 100], not -0.1"),
        (lambda: Drive(resistance_ohm=True), "drive.resistance_ohm must be a number in (0, 1000], not True"),
        (
            lambda: Drive(resistance_ohm=math.nan),
            "drive.resistance_ohm must be a finite number in (0, 1000], not nan",
        ),
        (lambda: Masses(payload_kg=-0.5), "masses.payload_kg must be a number in [0, 100], not -0.5"),
        (
            lambda: Encoder(lines_per_rev=2000.5),
            "encoder.lines_per_rev must be an integer in 1..2147483648, not 2000.5",
        ),
        (
            lambda: Encoder(lines_per_rev=0),
            "encoder.lines_per_rev must be an integer in 1..2147483648, not 0",
        ),
        (lambda: Encoder(quadrature=3), "encoder.quadrature must be 1, 2 or 4, not 3"),
        (lambda: Geometry(La_m=0), "geometry.La_m must be a number in (0, 2], not 0"),
        (
            lambda: Geometry(Lb_m=0.25),
            "geometry.Lb_m must be > |Lh_m + La_m - Lr_m| = 0.3 (arms-horizontal pose reachable), not 0.25",
        ),
        (
            lambda: Timing(plant_rate_hz=15_500),
            "timing.plant_rate_hz must be a positive multiple of control_rate_hz = 1000, not 15500",
        ),
        (lambda: Timing(control_rate_hz=0), "timing.control_rate_hz must be an integer in 1..100000, not 0"),
        (lambda: RobotParams(gravity_m_s2=-9.81), "gravity_m_s2 must be a number in [0, 100], not -9.81"),
        # every key is bounded, and inf is refused as not finite (issue 15, kinds 3 and 6)
        (
            lambda: Drive(gear_ratio=math.inf),
            "drive.gear_ratio must be a finite number in (0, 1000], not inf",
        ),
        (lambda: Masses(payload_kg=1e30), "masses.payload_kg must be a number in [0, 100], not 1e+30"),
        (
            lambda: Timing(plant_rate_hz=100_000_000),
            "timing.plant_rate_hz must be an integer in 1..100000, not 100000000",
        ),
        (lambda: Drive(command_limit_v=12), "drive.command_limit_v must be a number in (0, 10], not 12"),
        (
            lambda: Encoder(lines_per_rev=10**20),
            "encoder.lines_per_rev must be an integer in 1..2147483648, not 100000000000000000000",
        ),
    ],
)
def test_bad_value_raises_params_error_naming_key_and_value(make, message):
    with pytest.raises(ParamsError) as info:
        make()
    assert str(info.value) == message
    assert isinstance(info.value, ValueError)


def test_with_overrides_replaces_only_the_named_keys():
    p = RobotParams().with_overrides({"masses": {"payload_kg": 0.5}, "gravity_m_s2": 0})
    assert p.masses.payload_kg == 0.5 and p.masses.platform_kg == 0.15
    assert p.gravity_m_s2 == 0.0 and p.drive == Drive()


def _write(tmp_path, text):
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def test_load_params_overrides_defaults_from_toml(tmp_path):
    path = _write(tmp_path, "gravity_m_s2 = 9.8\n[masses]\npayload_kg = 0.5\n[drive]\ngear_ratio = 100\n")
    p = load_params(path)
    assert p.masses.payload_kg == 0.5 and p.drive.gear_ratio == 100.0 and p.gravity_m_s2 == 9.8
    assert p.geometry == Geometry() and p.encoder == Encoder()


def test_example_config_lists_every_key_with_its_default():
    import tomllib

    data = tomllib.loads(EXAMPLE.read_text())
    defaults = RobotParams()
    for table in ("geometry", "masses", "drive", "encoder", "timing"):
        expected = dataclasses.asdict(getattr(defaults, table))
        assert data[table] == expected, table
    assert data["gravity_m_s2"] == defaults.gravity_m_s2
    assert load_params(EXAMPLE) == defaults


@pytest.mark.parametrize(
    "text, message",
    [
        ("[gemoetry]\nLa_m = 0.2\n", "unknown parameter table 'gemoetry'"),
        ("[drive]\ngear = 50\n", "unknown key drive.gear "),
        ("[drive]\ngear_ratio = 0\n", "drive.gear_ratio must be a number in (0, 1000], not 0"),
        ("[drive]\ngear_ratio = '50'\n", "drive.gear_ratio must be a number in (0, 1000], not '50'"),
        (
            "[encoder]\nlines_per_rev = 2000.0\n",
            "encoder.lines_per_rev must be an integer in 1..2147483648, not 2000.0",
        ),
        ("masses = 3\n", "masses must be a table, not 3"),
        ("[drive\ngear_ratio = 50\n", "is not valid TOML"),
    ],
)
def test_bad_toml_content_raises_one_line_params_error(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(ParamsError) as info:
        load_params(path)
    assert message in str(info.value) and str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_file_raises_params_error_naming_it(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ParamsError, match=r"params file '.*nope\.toml' cannot be read: No such file"):
        load_params(path)


def test_a_joint_turn_must_fit_the_32_bit_position_counter():
    # 2**31 counts per turn is the most: 2**23 lines x4 through a 64:1 gear is exactly at the limit
    drive = Drive(gear_ratio=64)
    assert RobotParams(drive=drive, encoder=Encoder(lines_per_rev=1 << 23)).counts_per_rev == 1 << 31
    with pytest.raises(
        ParamsError,
        match=r"^encoder.lines_per_rev = 8388609 gives 2\.14748e\+09 counts per "
        r"joint turn .* more than the 32-bit position counter holds \(2147483648\)$",
    ):
        RobotParams(drive=drive, encoder=Encoder(lines_per_rev=(1 << 23) + 1))


def test_drives_must_hold_the_robot_at_home_within_the_command_limit():
    # independent oracle: the stall torque eta N k_t k_amp V / R against the static torque at home,
    # (platform side) m_nt g |J_z| + (arm side) g La (m_arm/2 + m_elbow + 2/3 m_forearm)
    from deltaservo.sim.kinematics import jacobian

    base = RobotParams()
    stall_nm = 0.8 * 50 * 0.05 * 2.4 * 10 / 2.5
    jz = abs(float(jacobian(base.geometry, (0.0, 0.0, 0.0))[2, 0]))
    lever = 9.81 * 0.2 * (0.25 / 2 + 0.03 + 2 / 3 * 0.08)
    max_payload_kg = (stall_nm - lever) / (9.81 * jz) - (0.15 + 0.08)
    RobotParams(masses=Masses(payload_kg=0.99 * max_payload_kg))
    with pytest.raises(
        ParamsError, match=r"^masses and drive: holding the robot at the home pose needs .* N·m per joint"
    ):
        RobotParams(masses=Masses(payload_kg=1.01 * max_payload_kg))


def test_toml_with_byte_order_mark_and_crlf_lines_loads(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_bytes(b"\xef\xbb\xbf[masses]\r\npayload_kg = 0.5\r\n[drive]\r\ngear_ratio = 100\r\n")
    p = load_params(path)
    assert p.masses.payload_kg == 0.5 and p.drive.gear_ratio == 100.0
