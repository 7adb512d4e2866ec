"""Build configuration of the co-simulation: naive and PGO variants (no simulator needed)."""

import dataclasses
import hashlib
import json
import re

import pytest

from deltaservo.hdl.regmap import build_register_map
from deltaservo.sim.cosim.build import VERILATOR_CONTROL, BuildConfig
from deltaservo.sim.cosim.tb_top import render_tb_top


def _digest_without(cfg, *names):
    fields = dataclasses.asdict(cfg)
    for n in names:
        del fields[n]
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:10]


def test_default_builds_keep_their_cache_folder_names_from_before_naive_and_pgo():
    cfg = BuildConfig(output="dac", simulator="verilator", sample_rate_hz=1000.0)
    assert cfg.folder_name() == f"verilator-3ax-dac-{_digest_without(cfg, 'naive', 'pgo')}"


def test_naive_and_no_pgo_builds_get_their_own_folders():
    names = {
        BuildConfig(simulator="verilator", **kw).folder_name() for kw in ({}, {"naive": True}, {"pgo": False})
    }
    assert len(names) == 3


@pytest.mark.parametrize("field", ["naive", "pgo"])
def test_non_bool_flag_is_rejected_naming_the_value(field):
    with pytest.raises(ValueError, match=f"^{field} must be True or False, not 'yes'$"):
        BuildConfig(**{field: "yes"})


@pytest.mark.parametrize(
    "kw, expected",
    [
        ({"simulator": "verilator"}, True),
        ({"simulator": "verilator", "pgo": False}, False),
        ({"simulator": "verilator", "waves": True}, False),
        ({"simulator": "verilator", "naive": True}, False),
        ({"simulator": "icarus"}, False),
    ],
)
def test_pgo_applies_to_plain_verilator_builds_only(kw, expected):
    assert BuildConfig(**kw).uses_pgo is expected


def _render(naive):
    rm = build_register_map(3, 50_000_000, "dac", sample_rate_hz=1000.0)
    return render_tb_top(3, 50_000_000, rm.has_dac, rm.has_pwm, rm.addr_width, naive=naive)


def test_naive_testbench_takes_clock_and_encoder_pins_from_python_and_has_no_emulator():
    v = _render(True)
    assert re.search(r"input\s+wire clk,", v) and "always #" not in v
    assert "input  wire [2:0] enc_a_in," in v and "assign enc_a = enc_a_in;" in v
    assert "enc_target_0" not in v and "inj_first_0" not in v and "enc_load" not in v
    # the DAC receiver stays in HDL
    assert "dac_ldac_count_0" in v


def test_usual_testbench_keeps_hdl_clock_and_emulator():
    v = _render(False)
    assert "always #(10.000) clk = ~clk;" in v and "enc_a_in" not in v
    assert "input  wire signed [31:0] enc_target_0," in v


def test_every_port_python_writes_is_public_rw_and_what_it_reads_public():
    rw = re.findall(r'public_flat_rw -module "cosim_tb" -var "([^"]+)"', VERILATOR_CONTROL)
    rd = re.findall(r'public_flat_rd -module "cosim_tb" -var "([^"]+)"', VERILATOR_CONTROL)
    pats = [re.compile(p.replace("*", ".*") + "$") for p in rw]
    for naive in (False, True):
        inputs = re.findall(r"^\s*input\s+wire(?: signed)?(?: \[[^\]]+\])?\s+(\w+),", _render(naive), re.M)
        assert inputs and all(any(p.match(n) for p in pats) for n in inputs), inputs
    for name in ("irq", "bus_ack", "bus_dat_r", "drive_enable", "dac_code", "enc_cur_*", "pwm_acc_*"):
        assert name in rd
