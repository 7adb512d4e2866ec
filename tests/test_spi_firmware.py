"""Firmware model over the SPI bridge: frame time per word count, the Wishbone request cycles the
bridge raises (checked against the HDL in simulation), read grouping, and an honest ISR."""

import pytest
from spi_master import Frame, master_waveform, run_bridge

from deltaservo.dsp.control import Reference
from deltaservo.dsp.measure import QBackDiff
from deltaservo.dsp.target import C28X_150MHZ, CycleCounter
from deltaservo.firmware_model.bus import Bus, BusError, SpiLink, drive, plan_frames
from deltaservo.firmware_model.interrupt import AxisController, ServoFirmware
from deltaservo.firmware_model.reference import StoredReference
from deltaservo.firmware_model.timebase import TimeBase
from deltaservo.hdl import spi
from deltaservo.hdl.model import ServoCoreModel
from deltaservo.hdl.regmap import build_register_map

RM = build_register_map(3, output="dac")


@pytest.mark.parametrize("words", [1, 2, 25])
def test_frame_cycles_equal_the_reference_master_waveform_of_the_same_timing(words):
    link = SpiLink()
    w = master_waveform(
        [Frame([0] * words)],
        period=link.sclk_period_cycles,
        lead=link.cs_lead_cycles,
        lag=link.sclk_period_cycles - link.sclk_high_cycles,
        gap=link.cs_high_cycles,
        idle=0,
    )
    assert link.frame_cycles(words) == len(w.pins)


def test_a_one_word_access_at_max_sclk_takes_10_5_us_at_50_mhz():
    # command + data = 64 bits of 160 ns, plus 8 clocks CS lead and 4 clocks CS high
    link = SpiLink.at_sclk_hz(50_000_000, 6_250_000)
    assert link.frame_s(2, 50_000_000) == pytest.approx((64 * 160 + 240) * 1e-9)


def test_link_rejects_sclk_beyond_the_bridge_limit_in_one_line():
    with pytest.raises(ValueError, match=r"^sclk_hz must be in \(0, 6.25e\+06\]"):
        SpiLink.at_sclk_hz(50_000_000, 10e6)
    with pytest.raises(BusError, match=r"^sclk_period_cycles must be an integer >= 8, not 6$"):
        SpiLink(sclk_period_cycles=6)


def test_bus_request_cycles_are_the_ones_the_bridge_raises_in_simulation():
    link = SpiLink(sclk_period_cycles=10)
    bus = Bus(RM, TimeBase(), CycleCounter(C28X_150MHZ), 100, link=link)
    txs = bus.read_burst("POSITION", 6, axis=1)
    txs.append(bus.write("COMMAND", 77, axis=2))
    txs.append(bus.write("APPLY_DELAY_CYCLES", 1234))
    frames, starts = [], []
    for tx in txs:
        if tx.frame_cycle in starts:
            continue
        group = [t for t in txs if t.frame_cycle == tx.frame_cycle]
        read = tx.kind == "read"
        frames.append(Frame([spi.command_word(read, tx.address, len(group))] + [t.value or 0 for t in group]))
        starts.append(tx.frame_cycle)
    _, requests, errors, _ = run_bridge(
        frames,
        {},
        addr_width=RM.addr_width,
        starts=starts,
        period=link.sclk_period_cycles,
        lead=link.cs_lead_cycles,
    )
    assert [(c, adr) for c, _, adr, _ in requests] == [(t.fpga_cycle, t.address) for t in txs]
    assert not any(errors)


@pytest.mark.parametrize("target", [C28X_150MHZ, C28X_150MHZ.with_costs(spi_frame=0, spi_word=0)])
def test_next_frame_starts_after_the_dsp_set_up_and_the_cs_high_gap(target):
    link = SpiLink()
    tb = TimeBase()
    counter = CycleCounter(target)
    bus = Bus(RM, tb, counter, 0, link=link)
    a = bus.read("SEQ")
    end = link.end_cycle(a.frame_cycle, 2)
    assert counter.cycles == tb.fpga_to_dsp_cycle(0, end)  # the DSP waited for CS high
    set_up = target.cost("spi_frame") + 2 * target.cost("spi_word")
    b = bus.read("STATUS")
    assert b.frame_cycle == max(
        end + link.cs_high_cycles, tb.dsp_to_fpga_cycle(0, tb.fpga_to_dsp_cycle(0, end) + set_up)
    )


def test_read_burst_needs_a_link_and_mapped_addresses():
    with pytest.raises(BusError, match=r"^read_burst needs an SPI link"):
        Bus(RM, TimeBase(), CycleCounter(C28X_150MHZ), 0).read_burst("POSITION", 2, axis=0)
    bus = Bus(RM, TimeBase(), CycleCounter(C28X_150MHZ), 0, link=SpiLink())
    top = max(p.address for p in RM.registers)
    last = RM.by_address()[top]
    with pytest.raises(BusError, match="reaches unmapped address"):
        bus.read_burst(last.name, 2, axis=last.axis)


def test_plan_merges_runs_and_small_gaps_but_not_the_isr_reads_of_this_map():
    link = SpiLink()
    assert plan_frames([3, 4, 5, 9], link) == [(3, 3), (9, 1)]
    assert plan_frames([3, 5], link) == [(3, 3)]  # a 1-word gap is cheaper than a new frame
    isr = [RM.address("SEQ"), RM.address("STATUS")] + [RM.address("POSITION", i) for i in range(3)]
    assert plan_frames(isr, link) == sorted((a, 1) for a in isr)


# --- the interrupt over SPI, against the bit-true model -----------------------------------------
class ConstLaw:
    """A stand-in law (the fixed-point law interface): always the same command, ``cycles`` per step."""

    uses_velocity = False

    def __init__(self, command=100, cycles=400):
        self.command, self.cycles = command, cycles

    def initial_state(self):
        return None

    def step(self, state, meas, ref):
        return state, self.command

    def step_cycles(self, target):
        return self.cycles

    def reference(self, theta_rad, omega_rad_s=0.0, alpha_rad_s2=0.0):
        return Reference(theta_rad, omega_rad_s, alpha_rad_s2)


def _run(link, apply_delay_cycles, n=3, rm=RM, output="dac", timebase=None):
    axes = [AxisController.at_rest(ConstLaw(), QBackDiff(), 0, step_cycles=400) for _ in range(3)]
    fw = ServoFirmware(
        rm,
        timebase or TimeBase(),
        C28X_150MHZ,
        axes,
        StoredReference([(Reference(0.0),) * 3] * 20),
        apply_delay_cycles=apply_delay_cycles,
        link=link,
    )
    model = ServoCoreModel(3, rm.clk_hz, output)
    log = []

    def access(tx):
        if tx.kind == "read":
            value = model.read(tx.fpga_cycle, tx.address)
        else:
            value = model.write(tx.fpga_cycle, tx.address, tx.value)
        log.append((tx, value))
        return value

    enable = drive(fw.configure(0), access)
    model.advance(enable + 1)
    fw.timebase = fw.timebase.with_t0(model.next_strobe_cycle())
    return [drive(fw.interrupt(k), access) for k in range(n)], log


def test_isr_over_spi_costs_a_frame_per_access_and_misses_the_50_us_apply_point():
    link = SpiLink()
    results, _ = _run(link, 2500)
    k1 = results[1]  # no ENC_ERRORS reads: SEQ, STATUS, 3 POSITION, 3 COMMAND, TRIGGER
    assert len(k1.transactions) == 9 and len({t.frame_cycle for t in k1.transactions}) == 9
    wire_fpga_cycles = 9 * link.frame_cycles(2) - link.cs_high_cycles
    # 3 DSP cycles per FPGA cycle at 150 / 50 MHz; the 3 axis steps (400 each) are extra
    assert k1.dsp_cycles >= wire_fpga_cycles * 3 + 3 * 400
    assert {m.kind for m in k1.misses} == {"late_commit"}
    assert all(not r.misses for r in _run(link, 10_000)[0])
    parallel, _ = _run(None, 2500)
    assert not parallel[1].misses and parallel[1].dsp_cycles < wire_fpga_cycles
    assert [r.seq for r in results] == [1, 2, 3]
