"""Faults in closed loop on the generated Verilog, compared with the model backend under the same
fault (``faults.ScenarioModelPort`` / ``isr_extra_dsp_cycles``) sample for sample, and judged
against the cores' documented contracts: what the FPGA reports on the bus and what the plant got.

Cycles of scenario actions count from t0 (the first strobe); ``P`` is the strobe period.
"""

import dataclasses

import numpy as np
import pytest
from bit_exact import assert_same_loop

from deltaservo.hdl.formats import command_to_volts
from deltaservo.hdl.regmap import (
    BUS_ACCESS_CYCLES,
    MAGIC,
    UNMAPPED_READ_VALUE,
    build_register_map,
)
from deltaservo.hdl.safety import ESTOP_RESPONSE_CYCLES
from deltaservo.sim.cosim.closed_loop import run_cosim
from deltaservo.sim.cosim.faults import ScenarioModelPort
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import HdlModelPort, run_model_with
from deltaservo.sim.params import RobotParams

pytestmark = [pytest.mark.cosim]  # simulator and xdist group: tests/cosim/conftest.py

WINDOW_S = 0.02
RM = build_register_map(3, 50_000_000, "dac", sample_rate_hz=1000.0)
P = 50_000  # strobe period (cycles)
PER = 10  # plant steps per strobe
STEP = P // PER  # cycles per plant step
A = RM.address


def _field(name, word, field):
    f = RM.definition(name).field(field)
    return (word >> f.lsb) & ((1 << f.width) - 1)


def _trigger(**fields):
    reg = RM.definition("TRIGGER")
    return sum(v << reg.field(n).lsb for n, v in fields.items())


def _model(duration_s, actions=None, sink=None, **kw):
    params = RobotParams()
    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=duration_s)
    rate = params.timing.control_rate_hz
    factory = (
        (lambda rm, pins: HdlModelPort(rm, pins, rate))
        if actions is None
        else ScenarioModelPort.factory(rate, actions, sink)
    )
    return run_model_with(exp, "mdds", params, fpga_factory=factory, **kw)


def _cosim(sim, tmp_path, cache, actions=None, **kw):
    fault = {"kind": "scenario", "actions": actions} if actions is not None else None
    return run_cosim(
        "trajectory",
        "mdds",
        simulator=sim,
        duration_s=WINDOW_S,
        out_dir=tmp_path,
        cache_dir=cache,
        pgo=False,
        fault=fault,
        **kw,
    )


def _assert_identical(cos, mod):
    assert_same_loop(cos, mod)
    fc, fm = cos.meta.fpga_faults, mod.meta.fpga_faults
    for key in (
        "fault_seq",
        "late_commit_count",
        "irq_overrun_count",
        "bus_error",
        "enc_errors",
        "fault_watchdog",
        "fault_estop",
        "safe",
    ):
        assert getattr(fc, key) == getattr(fm, key), key


def _scenario_on_both(sim, tmp_path, cache, actions):
    """The scenario on the Verilog and on the model, required identical (every scenario read too);
    returns the co-simulated run and the model's port."""
    sink = []
    cos = _cosim(sim, tmp_path, cache, actions)
    _assert_identical(cos, _model(WINDOW_S, actions, sink))
    assert cos.meta.fault_record["scenario_reads"] == sink[0].reads
    return cos, sink[0]


@pytest.fixture(scope="module")
def fault_free():
    return _model(WINDOW_S)


def test_dsp_deadline_misses_are_reported_by_firmware_and_fpga_and_the_late_set_is_not_applied(
    cosim_sim, tmp_path, cosim_cache
):
    # strobe 5: +9000 DSP cycles = +3000 FPGA cycles, so the commit lands after the 2500-cycle
    # apply point; strobe 12: +160000 DSP cycles (> 1 period): overrun, its commit lands in
    # period 13 after the apply point, and the interrupt of 13 (started when 12 returns) is late too
    extra = {5: 9000, 12: 160_000}
    cos = _cosim(cosim_sim, tmp_path, cosim_cache, isr_extra_dsp_cycles=extra)
    mod = _model(WINDOW_S, isr_extra_dsp_cycles=extra)
    _assert_identical(cos, mod)
    kinds = sorted(
        (int(m.split(":")[0].split()[1]), m.split(":")[1].strip()) for m in cos.meta.missed_deadlines
    )
    assert kinds == [(5, "late_commit"), (12, "late_commit"), (12, "overrun"), (13, "late_commit")]
    f = cos.meta.fpga_faults
    # the FPGA counts what the firmware model reports: commits after the apply point, and strobes
    # that found the interrupt still pending
    assert f.late_commit_count == sum(k == "late_commit" for _, k in kinds) == 3
    assert f.irq_overrun_count == sum(k == "overrun" for _, k in kinds) == 1
    assert f.fault_watchdog == 0 and f.safe == 0  # at most 2 empty periods < WATCHDOG_STROBES
    # interrupt 12 acknowledged the irq of strobe 13 with its late TRIGGER: 13 found the pin low
    assert cos.meta.cosim.irq_low_at_isr == [13]
    pv, cmds = cos.meta.plant_voltage_v, cos.meta.isr_commands
    # a normal period: its set reaches the plant from boundary k·PER + 1 (latency 1 plant step)
    assert pv[4 * PER + 1].tolist() == [command_to_volts(c) for c in cmds[4]]
    # period 5 applies nothing (the set of 4 is held); period 6's own commit supersedes the late set
    assert np.all(pv[5 * PER + 1 : 6 * PER + 1] == pv[5 * PER])
    assert pv[6 * PER + 1].tolist() == [command_to_volts(c) for c in cmds[6]]
    assert cmds[5] != cmds[4]  # so the hold is visible
    # periods 12 and 13 apply nothing; 14's commit is in time
    assert np.all(pv[12 * PER + 1 : 14 * PER + 1] == pv[12 * PER])
    assert pv[14 * PER + 1].tolist() == [command_to_volts(c) for c in cmds[14]]


def test_estop_goes_safe_in_2_clocks_records_fault_seq_refuses_clear_while_pressed_and_needs_a_rearm(
    cosim_sim, tmp_path, cosim_cache
):
    e = 5 * P + 20_000  # pressed mid-period 5
    clear1 = 8 * P + 25_000  # still pressed: refused
    release = 10 * P + 25_000
    clear2 = 12 * P + 25_000  # accepted
    rearm = 12 * P + 40_000  # the drives need a new arm and a fresh applied set
    st = A("STATUS")
    acts = [
        {"op": "estop", "cycle": e, "pressed": True},
        {"op": "read", "cycle": e + 1, "address": st},
        {"op": "probe", "cycle": e + ESTOP_RESPONSE_CYCLES - 1},
        {"op": "probe", "cycle": e + ESTOP_RESPONSE_CYCLES},
        {"op": "read", "cycle": e + 1 + BUS_ACCESS_CYCLES, "address": st},
        {"op": "write", "cycle": clear1, "address": A("TRIGGER"), "value": _trigger(clear_faults=1)},
        {"op": "read", "cycle": clear1 + BUS_ACCESS_CYCLES, "address": st},
        {"op": "estop", "cycle": release, "pressed": False},
        {"op": "read", "cycle": release + 10, "address": st},
        {"op": "write", "cycle": clear2, "address": A("TRIGGER"), "value": _trigger(clear_faults=1)},
        {"op": "read", "cycle": clear2 + BUS_ACCESS_CYCLES, "address": st},
        {"op": "read", "cycle": clear2 + 2 * BUS_ACCESS_CYCLES, "address": A("FAULT_SEQ")},
        {"op": "read", "cycle": clear2 + 3 * BUS_ACCESS_CYCLES, "address": A("APPLY_DELAY_CYCLES")},
        {"op": "write", "cycle": rearm, "address": A("TRIGGER"), "value": _trigger(arm=1)},
    ]
    cos, port = _scenario_on_both(cosim_sim, tmp_path, cosim_cache, acts)
    assert cos.meta.fault_record["scenario_probes"] == port.probes() == [[e + 1, 1], [e + 2, 0]]
    r = {c: v for c, _, v in cos.meta.fault_record["scenario_reads"]}

    def flags(c):
        return tuple(_field("STATUS", r[c], f) for f in ("safe", "drive_enable", "fault_estop"))

    assert flags(e + 1) == (0, 1, 0)
    assert flags(e + 1 + BUS_ACCESS_CYCLES) == (1, 0, 1)
    assert flags(clear1 + BUS_ACCESS_CYCLES) == (1, 0, 1)  # cause still present: clear refused
    assert flags(release + 10) == (1, 0, 1)  # sticky after the release
    assert flags(clear2 + BUS_ACCESS_CYCLES) == (0, 0, 0)  # cleared once the pin is high; drive off
    assert r[clear2 + 2 * BUS_ACCESS_CYCLES] == e // P + 1  # SEQ of the period the e-stop hit
    # plant: 0 V from the first boundary after the trip; the clear alone (and the commit of the
    # period after it) brings nothing back; the drive is on again from 2 clocks after the apply
    # point of period 13, the first set applied after the re-arm (applied in phase d + 1)
    d = r[clear2 + 3 * BUS_ACCESS_CYCLES]
    en, pv = cos.meta.drive_enable, cos.meta.plant_voltage_v
    off, on = -(-(e + 2) // STEP), -(-(13 * P + d + 2) // STEP)
    assert en[0] == 0 and np.all(en[1:off] == 1) and np.all(en[off:on] == 0) and np.all(en[on:] == 1)
    assert np.all(pv[off:on] == 0.0)
    assert np.any(pv[on:] != 0.0) and np.any(pv[:off] != 0.0)
    assert cos.meta.fpga_faults.fault_watchdog == 0  # commits went on while safe


def test_encoder_glitch_bursts_and_illegal_steps_are_counted_and_positions_stay_exact(
    cosim_sim, tmp_path, cosim_cache, fault_free
):
    # filter 3 clocks: 2-clock pulses on A and 1-clock pulses on A and B are rejected glitches
    # (one per pin and pulse); 40-clock pulses on A and B together are 2 illegal steps each (on and off)
    acts = [
        {
            "op": "inject",
            "axis": 0,
            "cycle": 2 * P + 1000,
            "length_cycles": 2,
            "mask": 1,
            "count": 20,
            "period_cycles": 97,
        },
        {
            "op": "inject",
            "axis": 1,
            "cycle": 3 * P + 7000,
            "length_cycles": 1,
            "mask": 3,
            "count": 15,
            "period_cycles": 201,
        },
        {
            "op": "inject",
            "axis": 2,
            "cycle": 4 * P + 11_000,
            "length_cycles": 40,
            "mask": 3,
            "count": 5,
            "period_cycles": 300,
        },
    ]
    acts += [
        {"op": "read", "cycle": 6 * P + 30_000 + BUS_ACCESS_CYCLES * i, "address": A("ENC_ERRORS", i)}
        for i in range(3)
    ]
    cos, _ = _scenario_on_both(cosim_sim, tmp_path, cosim_cache, acts)
    errs = [v for _, _, v in cos.meta.fault_record["scenario_reads"]]
    got = [(_field("ENC_ERRORS", w, "glitch_count"), _field("ENC_ERRORS", w, "illegal_count")) for w in errs]
    assert got == [(20, 0), (30, 0), (0, 10)]
    assert cos.meta.fpga_faults.enc_errors == errs  # counters hold (no clear) to the end
    # every strobe latched the plant's count: the whole loop equals the fault-free one
    np.testing.assert_array_equal(cos.counts, fault_free.counts)
    np.testing.assert_array_equal(cos.meta.plant_voltage_v, fault_free.meta.plant_voltage_v)


def test_unmapped_and_read_only_accesses_set_bus_error_and_disturb_nothing(
    cosim_sim, tmp_path, cosim_cache, fault_free
):
    used = set(RM.by_address())
    gap = [a for a in range(1 << RM.addr_width) if a not in used]
    c = 3 * P + 20_000
    be = A("BUS_ERROR")
    ops = [
        ("read", gap[0], None),
        ("read", be, None),
        ("write", gap[1], 0x12345678),
        ("read", be, None),
        ("write", A("ID"), 0),
        ("write", A("SEQ"), 77),
        ("write", A("POSITION", 1), 1234),
        ("read", be, None),
        ("read", A("STATUS"), None),
        ("read", A("ID"), None),
        ("read", A("SEQ"), None),
        ("write", be, 0b111),
        ("read", be, None),
        ("read", A("STATUS"), None),
    ]
    acts = [
        {
            "op": op,
            "cycle": c + BUS_ACCESS_CYCLES * i,
            "address": adr,
            **({"value": v} if op == "write" else {}),
        }
        for i, (op, adr, v) in enumerate(ops)
    ]
    cos, _ = _scenario_on_both(cosim_sim, tmp_path, cosim_cache, acts)
    vals = [v for _, _, v in cos.meta.fault_record["scenario_reads"]]
    unmapped, be1, be2, be3, status, ident, seq, be4, status2 = vals
    assert unmapped == UNMAPPED_READ_VALUE
    bits = [
        tuple(_field("BUS_ERROR", w, f) for f in ("unmapped_read", "unmapped_write", "ro_write"))
        for w in (be1, be2, be3, be4)
    ]
    assert bits == [(1, 0, 0), (1, 1, 0), (1, 1, 1), (0, 0, 0)]
    assert _field("STATUS", status, "bus_error") == 1 and _field("STATUS", status2, "bus_error") == 0
    assert ident == MAGIC and seq == c // P + 1  # the RO writes were ignored
    # the loop itself (positions read, commands applied) is the fault-free one
    np.testing.assert_array_equal(cos.counts, fault_free.counts)
    np.testing.assert_array_equal(cos.meta.plant_voltage_v, fault_free.meta.plant_voltage_v)
    assert cos.meta.fpga_faults.bus_error == 0
