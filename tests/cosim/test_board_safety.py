"""Board safety on the generated Verilog, judged from the pins (Icarus through cocotb; bodies in
tb_board_safety.py): the drive enable after reset with no firmware, the clock watchdog with the
firmware stopped from reset, 0 V on every DAC channel after a reset, every AD5754R Table 4 minimum
at every DAC_SCLK_DIV the register map allows (an independent SPI monitor), and no output after
``clear_faults`` until an arm and a fresh commit.

Expectations come from the data sheet (:data:`~deltaservo.hdl.dac.TABLE4_MIN_NS`), the register
map and the documented contracts, not from a previous run.
"""

import pytest

from deltaservo.hdl.dac import TABLE4_MIN_NS, init_cycles, start_to_ldac_cycles
from deltaservo.hdl.formats import command_to_volts
from deltaservo.hdl.regmap import build_register_map
from deltaservo.sim.cosim.build import BuildConfig, build

pytestmark = [pytest.mark.cosim, pytest.mark.xdist_group("cosim-faults")]

RM = build_register_map(3, 50_000_000, "dac")


def _field(rm, name, word, field):
    f = rm.definition(name).field(field)
    return (word & f.mask) >> f.lsb


@pytest.fixture(scope="module")
def icarus_dac(cosim_cache):
    return build(BuildConfig(output="dac", simulator="icarus"), cosim_cache)


def test_drive_enable_stays_low_after_reset_with_no_firmware_and_the_clock_watchdog_trips(
    icarus_dac, tmp_path
):
    timeout = RM.definition("WATCHDOG_TIMEOUT_CYCLES").reset  # counted from reset: 1e6 clocks
    res = icarus_dac.run(
        "tb_board_safety", tmp_path, {"timeout_cycles": timeout}, testcase="no_firmware_from_reset"
    )
    assert res["during_reset"] == res["at_cycle_0"] == res["initial"] == "0"
    assert res["changes"] == []  # never high, through and after reset
    before, at, after = res["status"]
    assert _field(RM, "STATUS", before, "safe") == 0
    assert _field(RM, "STATUS", at, "safe") == 1 and _field(RM, "STATUS", at, "fault_watchdog") == 0
    assert _field(RM, "STATUS", after, "fault_watchdog") == 1
    assert res["dac"] == [0, 0, 0]  # the init's 0 V update, nothing after it
    assert res["stats"]["ldac_count"] == 1 and res["stats"]["bad_frames"] == 0


def test_every_dac_channel_is_back_at_0_v_after_a_core_reset(icarus_dac, tmp_path):
    code = round(6.0 / 10.0 * 32768)  # +6 V
    res = icarus_dac.run(
        "tb_board_safety",
        tmp_path,
        {"code": code, "init_cycles": init_cycles(3, 0) + 10, "settle_cycles": 400},
        testcase="dac_zero_after_reset",
    )
    assert res["before"]["dac"] == [code] * 3 and res["before"]["enable"] == 1
    assert command_to_volts(code) == pytest.approx(6.0, abs=1e-3)
    assert res["enable_after_reset"] == 0
    assert res["after"]["dac"] == [0, 0, 0] and res["after"]["enable"] == 0
    assert res["after"]["stats"]["ldac_count"] == res["before"]["stats"]["ldac_count"] + 1
    assert res["after"]["stats"]["bad_frames"] == 0


def test_every_table_4_minimum_is_met_at_every_dac_sclk_div_the_map_allows(icarus_dac, tmp_path):
    width = RM.definition("DAC_SCLK_DIV").width
    divs = list(range(1 << width))  # the register takes every 8-bit value
    res = icarus_dac.run(
        "tb_board_safety",
        tmp_path,
        {
            "divs": divs,
            "init_cycles": init_cycles(3, 0) + 10,
            "update_cycles": [start_to_ldac_cycles(3, d) + 2 * (d + 1) + 40 for d in divs],
        },
        testcase="dac_timing_sweep",
    )
    assert res["divs_done"] == divs  # one LDAC per DAC_SCLK_DIV value
    assert res["bad_frames"] == 0 and set(res["bits"]) == {24}
    assert len(res["bits"]) == 5 + 3 * len(divs)  # init (2 + 3 frames) and every update
    for key, (need_ns, what) in TABLE4_MIN_NS.items():
        got_ps, label = res["min_ps"][key]
        assert got_ps >= 1000 * need_ns, f"{key} ({what}): {got_ps} ps at DAC_SCLK_DIV={label}"


def test_no_output_returns_after_clear_faults_until_an_arm_and_a_fresh_commit(cosim_cache, tmp_path):
    b = build(BuildConfig(output="both", simulator="icarus"), cosim_cache)
    top = build_register_map(3, 50_000_000, "both").definition("PWM_TOP_CYCLES").reset
    a, bb, c = [12000, -9000, 3000], [20000, 20000, -20000], [-4000, 5000, 16000]
    res = b.run(
        "tb_board_safety",
        tmp_path,
        {
            "a": a,
            "b": bb,
            "c": c,
            "init_cycles": init_cycles(3, 0) + 10,
            "settle_cycles": 3 * top + 400,
            "window_cycles": 4 * top,
        },
        testcase="no_output_after_clear",
    )
    s = res["snaps"]
    assert s["armed_a"]["enable"] == 1 and s["armed_a"]["dac"] == a and all(s["armed_a"]["pwm"])
    for name in ("estop", "cleared", "commit_without_arm"):
        assert s[name]["enable"] == 0, name
        assert s[name]["dac"] == [0, 0, 0], name
        assert s[name]["pwm"] == [0, 0, 0], name
    rm = build_register_map(3, 50_000_000, "both")
    st = res["status_after_clear"]
    assert _field(rm, "STATUS", st, "fault_estop") == 0 and _field(rm, "STATUS", st, "armed") == 0
    assert s["armed_c"]["enable"] == 1 and s["armed_c"]["dac"] == c and all(s["armed_c"]["pwm"])
