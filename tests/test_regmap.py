"""Register map rules, word formats, and the exports checked against the live map."""

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from deltaservo.hdl import export, formats
from deltaservo.hdl.regmap import (
    MAGIC,
    MAX_AXES,
    UNMAPPED_READ_VALUE,
    Access,
    RegisterMapError,
    build_register_map,
)

ROOT = Path(__file__).resolve().parents[1]

REQUIRED = [
    "ID",
    "VERSION",
    "CONFIG",
    "CLK_HZ",
    "CONTROL",
    "TRIGGER",
    "STATUS",
    "BUS_ERROR",
    "SAMPLE_PERIOD_CYCLES",
    "APPLY_DELAY_CYCLES",
    "WATCHDOG_STROBES",
    "SEQ",
    "APPLIED_SEQ",
    "FAULT_SEQ",
    "LATE_COMMIT_COUNT",
    "IRQ_OVERRUN_COUNT",
    "DAC_SCLK_DIV",
    "PWM_TOP_CYCLES",
    "PWM_CONFIG",
    "POSITION",
    "EDGE_PERIOD_CYCLES",
    "EDGE_AGE_CYCLES",
    "ENC_ERRORS",
    "ENC_STATUS",
    "INDEX_POSITION",
    "FILTER_CYCLES",
    "COMMAND",
]


@pytest.mark.parametrize("n_axes", [1, 3, MAX_AXES])
@pytest.mark.parametrize("output", ["dac", "pwm", "both"])
def test_addresses_are_unique_fit_the_address_width_and_follow_the_axis_stride(n_axes, output):
    rm = build_register_map(n_axes=n_axes, output=output)
    addrs = [p.address for p in rm.registers]
    assert len(set(addrs)) == len(addrs)
    assert max(addrs) < (1 << rm.addr_width) and max(addrs) >= (1 << (rm.addr_width - 1))
    assert rm.axis_stride & (rm.axis_stride - 1) == 0
    glob = [p for p in rm.registers if p.axis is None]
    assert [p.address for p in glob] == list(range(len(glob)))
    assert rm.axis_base >= len(glob)
    for reg in rm.definitions():
        if reg.per_axis:
            a0 = rm.address(reg.name, 0)
            assert a0 >= rm.axis_base
            for a in range(n_axes):
                assert rm.address(reg.name, a) == a0 + a * rm.axis_stride


def test_both_build_holds_every_required_register():
    rm = build_register_map()
    missing = [name for name in REQUIRED if name not in rm]
    assert not missing


@pytest.mark.parametrize("output, absent", [("dac", "PWM_TOP_CYCLES"), ("pwm", "DAC_SCLK_DIV")])
def test_outputs_not_built_have_no_registers(output, absent):
    assert absent not in build_register_map(output=output)


def test_reset_values_follow_the_build_parameters():
    rm = build_register_map(n_axes=5, clk_hz=48_000_000, output="both")
    assert rm.definition("SAMPLE_PERIOD_CYCLES").reset == 48_000  # 1 kHz
    assert rm.definition("PWM_TOP_CYCLES").reset == 1200  # 48 MHz / (2 * 20 kHz)
    assert rm.definition("DAC_SCLK_DIV").reset == 0  # 24 MHz SCLK <= 30 MHz
    assert build_register_map(clk_hz=100_000_000).definition("DAC_SCLK_DIV").reset == 1  # 25 MHz
    assert rm.definition("CLK_HZ").reset == 48_000_000
    cfg = rm.definition("CONFIG")
    assert cfg.reset & cfg.field("n_axes").mask == 5
    assert cfg.reset & cfg.field("has_dac").mask and cfg.reset & cfg.field("has_pwm").mask
    assert rm.definition("TRIGGER").field("index_arm").width == 5
    assert rm.definition("ID").reset == MAGIC == int.from_bytes(b"DSRV", "big")


def test_fields_lie_inside_their_register_and_do_not_overlap():
    for reg in build_register_map(n_axes=MAX_AXES).definitions():
        used = 0
        for f in reg.fields:
            assert f.msb < reg.width and not used & f.mask
            used |= f.mask


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_axes": 0}, "n_axes must be an integer in 1..8, not 0"),
        ({"n_axes": 9}, "n_axes must be an integer in 1..8, not 9"),
        ({"n_axes": 2.0}, "n_axes must be an integer in 1..8, not 2.0"),
        ({"output": "analog"}, "output must be one of dac, pwm, both, not 'analog'"),
        ({"clk_hz": 999_999}, "clk_hz must be an integer >= 1000000, not 999999"),
        ({"clk_hz": 5_000_000, "output": "pwm"}, "gives top=125 cycles, below 256"),
        ({"sample_rate_hz": 0.01}, "sample period of 5000000000 cycles"),
        ({"sample_rate_hz": 0}, "sample_rate_hz must be > 0, not 0"),
        ({"pwm_frequency_hz": 300}, "which does not fit the 16-bit PWM counter"),
    ],
)
def test_builder_rejects_bad_parameters_in_one_line_naming_the_value(kwargs, message):
    with pytest.raises(RegisterMapError) as info:
        build_register_map(**kwargs)
    assert message in str(info.value) and "\n" not in str(info.value)
    assert isinstance(info.value, ValueError)


def test_dac_only_build_accepts_a_clock_too_slow_for_pwm():
    assert "DAC_SCLK_DIV" in build_register_map(clk_hz=5_000_000, output="dac")


# --- formats -----------------------------------------------------------------------------------
def test_command_word_maps_full_scale_to_ten_volts_and_saturates():
    assert formats.volts_to_command(10.0) == 32767  # +1.0 is not representable
    assert formats.volts_to_command(-10.0) == -32768
    assert formats.volts_to_command(-12.0) == -32768
    assert formats.volts_to_command(5.0) == 16384
    assert formats.command_to_volts(-32768) == -10.0
    assert formats.command_to_volts(1) == pytest.approx(10 / 32768)
    with pytest.raises(formats.FormatError, match=r"volts must be within ±10 V, not 11\.0"):
        formats.volts_to_command(11.0, saturate=False)


def test_dac_code_is_the_two_complement_command_word():
    assert formats.dac_code(-1) == 0xFFFF and formats.dac_code(-32768) == 0x8000
    assert formats.dac_code(0) == 0 and formats.dac_code(32767) == 0x7FFF
    for c in (-32768, -1, 0, 1, 12345):
        assert formats.dac_code_to_command(formats.dac_code(c)) == c
    with pytest.raises(formats.FormatError, match="not 40000"):
        formats.dac_code(40000)


def test_pwm_duty_is_magnitude_over_2_pow_15_with_sign_on_dir():
    assert formats.pwm_duty_fraction(-16384) == (0.5, 1)
    assert formats.pwm_duty_fraction(32767) == (32767 / 32768, 0)
    assert formats.wrap_position(2**31) == -(2**31) and formats.wrap_position(-1) == -1


# --- exports against the live map ------------------------------------------------------------
def test_json_export_lists_every_placed_register_with_its_address_and_fields():
    rm = build_register_map(n_axes=2, output="pwm")
    d = json.loads(export.json_map(rm))
    assert d["format"] == export.JSON_FORMAT and d["unmapped_read_value"] == UNMAPPED_READ_VALUE
    assert [(r["label"], r["address"], r["access"], r["reset"]) for r in d["registers"]] == [
        (p.label, p.address, p.register.access.value, p.register.reset) for p in rm.registers
    ]
    trig = next(r for r in d["registers"] if r["name"] == "TRIGGER")
    assert {f["name"]: (f["lsb"], f["width"]) for f in trig["fields"]}["index_arm"] == (8, 2)


def _defines(text):
    return dict(re.findall(r"^#define (\w+) (0x[0-9A-F]+|\d+)u$", text, re.M))


def test_c_header_defines_match_the_live_map():
    rm = build_register_map(n_axes=3)
    text = export.c_header(rm)
    d = {k: int(v, 0) for k, v in _defines(text).items()}
    for p in rm.registers:
        key = f"DELTASERVO_{p.name}_ADDR" if p.axis is None else f"DELTASERVO_{p.name}_{p.axis}_ADDR"
        assert d.pop(key) == p.address, key
    for reg in rm.definitions():
        assert d.pop(f"DELTASERVO_{reg.name}_RESET") == reg.reset
        for f in reg.fields:
            assert d.pop(f"DELTASERVO_{reg.name}_{f.name.upper()}_SHIFT") == f.lsb
            assert d.pop(f"DELTASERVO_{reg.name}_{f.name.upper()}_MASK") == f.mask
    assert d.pop("DELTASERVO_UNMAPPED_READ_VALUE") == UNMAPPED_READ_VALUE
    assert set(d) <= {
        "DELTASERVO_" + k
        for k in (
            "MAGIC",
            "VERSION_MAJOR",
            "VERSION_MINOR",
            "N_AXES",
            "CLK_HZ",
            "HAS_DAC",
            "HAS_PWM",
            "ADDR_WIDTH",
            "AXIS_BASE",
            "AXIS_STRIDE",
        )
    }


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_c_header_compiles_and_its_axis_macro_gives_the_map_addresses(tmp_path):
    rm = build_register_map(n_axes=3)
    (tmp_path / "deltaservo_regs.h").write_text(export.c_header(rm))
    (tmp_path / "t.c").write_text(
        '#include <stdio.h>\n#include "deltaservo_regs.h"\n#include "deltaservo_regs.h"\n'
        "int main(void){for(unsigned a=0;a<DELTASERVO_N_AXES;a++)"
        'printf("%u %u\\n",DELTASERVO_POSITION_ADDR(a),DELTASERVO_COMMAND_ADDR(a));return 0;}\n'
    )
    subprocess.run(
        ["gcc", "-std=c99", "-Wall", "-Werror", "-o", str(tmp_path / "t"), str(tmp_path / "t.c")], check=True
    )
    out = subprocess.run([str(tmp_path / "t")], capture_output=True, text=True, check=True).stdout
    assert out.split("\n")[:-1] == [
        f"{rm.address('POSITION', a)} {rm.address('COMMAND', a)}" for a in range(3)
    ]


def test_markdown_page_has_a_row_for_every_register_and_field():
    rm = build_register_map()
    text = export.markdown(rm)
    for reg in rm.definitions():
        assert re.search(
            rf"^\| `0x{rm.get(reg.name, 0 if reg.per_axis else None).address:02X}`.*\| "
            rf"{reg.name}(_i)? \| {reg.access.value} \|",
            text,
            re.M,
        ), reg.name
        for f in reg.fields:
            assert f"| {f.name} |" in text


def test_committed_docs_registers_md_is_up_to_date():
    committed = (ROOT / "docs" / "registers.md").read_text()
    assert committed == export.markdown(build_register_map()), (
        "regenerate: deltaservo hdl regmap --format markdown -o docs/registers.md"
    )


def test_no_literal_register_address_outside_the_map():
    """Addresses live in regmap.py only: other hdl modules never compare against a number."""
    for path in (ROOT / "hdl").glob("*.py"):
        if path.name == "regmap.py":
            continue
        text = path.read_text()
        assert not re.search(r"\b(address|adr)\s*==\s*(0x)?\d", text), path.name
        assert not re.search(r"Case\(\s*(0x)?\d", text), path.name


def test_access_kinds_are_the_documented_four():
    assert {a.value for a in Access} == {"RO", "RW", "WO", "W1C"}
