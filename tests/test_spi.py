"""SPI bridge, checked in the Amaranth simulator against an independent bit-level SPI master model
and a Python Wishbone slave that follows the bank's documented timing (request n, ack n + 2)."""

import random

import pytest
from amaranth import Module
from amaranth.lib import wiring
from amaranth.sim import Simulator
from spi_master import Frame, decode, master_waveform
from spi_master import run_bridge as run

from deltaservo.hdl import spi
from deltaservo.hdl.bank import RegisterBank
from deltaservo.hdl.regmap import UNMAPPED_READ_VALUE, build_register_map


def random_mem(seed, n=64):
    rng = random.Random(seed)
    return {a: rng.getrandbits(32) for a in range(n)}


STATUS_OK = spi.STATUS_SYNC << 24
FRAME_ERROR = STATUS_OK | (1 << spi.STATUS_FRAME_ERROR_BIT)


# --- tests -------------------------------------------------------------------------------------
def test_burst_read_returns_the_status_word_then_consecutive_registers():
    mem = random_mem(1)
    words, requests, _, _ = run([Frame([spi.command_word(True, 24, 24)] + [0] * 24)], dict(mem))
    assert words[0][0] == STATUS_OK
    assert words[0][1:] == [mem[a] for a in range(24, 48)]
    assert [(we, adr) for _, we, adr, _ in requests] == [(0, a) for a in range(24, 48)]


def test_burst_write_writes_each_word_once_at_auto_incremented_addresses():
    mem = random_mem(2)
    data = [random.Random(3).getrandbits(32) for _ in range(5)]
    words, requests, errors, _ = run([Frame([spi.command_word(False, 7, 5)] + data)], mem)
    assert [(we, adr, d) for _, we, adr, d in requests] == [(1, 7 + i, v) for i, v in enumerate(data)]
    assert [mem[7 + i] for i in range(5)] == data
    assert words[0] == [STATUS_OK] + [0] * 5  # MISO 0 during write data words
    assert not any(errors)


@pytest.mark.parametrize("read", [True, False])
def test_request_cycles_follow_the_documented_latency(read):
    n = 4
    _, requests, _, w = run([Frame([spi.command_word(read, 3, n)] + [0x1234] * n)], random_mem(4))
    r = w.rises[0]
    expect = [r[spi.request_rise_index(read, i)] + spi.REQUEST_LATENCY_CYCLES for i in range(1, n + 1)]
    assert [c for c, *_ in requests] == expect


def test_cs_rising_mid_word_drops_the_partial_word_and_the_next_status_reports_it():
    mem = random_mem(5)
    first = Frame([spi.command_word(False, 2, 2), 0x11111111, 0x22222222], cut_bits=5)
    words, requests, errors, _ = run(
        [first, Frame([spi.command_word(True, 0, 0)]), Frame([spi.command_word(True, 0, 0)])], mem
    )
    assert [(adr, d) for _, _, adr, d in requests] == [(2, 0x11111111)]  # second word never written
    assert mem[3] != 0x22222222
    assert words[1] == [FRAME_ERROR]  # reported once ...
    assert words[2] == [STATUS_OK]  # ... then cleared
    assert any(errors)


@pytest.mark.parametrize(
    "frame",
    [
        Frame([spi.command_word(True, 0, 3), 0, 0]),  # CS̄ high before the 3rd data word
        Frame([spi.command_word(False, 0, 1), 5, 6]),  # a data word beyond N
    ],
)
def test_short_frames_and_extra_words_are_frame_errors(frame):
    mem = random_mem(6)
    words, requests, _, _ = run([frame, Frame([spi.command_word(True, 0, 0)])], mem)
    assert words[1] == [FRAME_ERROR]
    assert len(requests) <= 3 and all(adr < 3 for _, _, adr, _ in requests)


def test_an_address_beyond_the_bank_is_a_frame_error_and_no_access_is_made():
    mem = random_mem(7)
    words, requests, _, _ = run(
        [Frame([spi.command_word(False, 0x40, 1), 9]), Frame([spi.command_word(True, 0, 0)])],
        mem,
        addr_width=6,
    )
    assert requests == [] and words[1] == [FRAME_ERROR]


def test_back_to_back_frames_at_the_minimum_cs_high_time_each_answer_correctly():
    mem = random_mem(8)
    frames = []
    expect = []
    rng = random.Random(9)
    for _ in range(6):
        a, n = rng.randrange(0, 56), rng.randrange(1, 8)
        frames.append(Frame([spi.command_word(True, a, n)] + [0] * n))
        expect.append([STATUS_OK] + [mem[a + i] for i in range(n)])
    words, _, errors, _ = run(frames, dict(mem), gap=spi.CS_HIGH_MIN_CYCLES, lag=1)
    assert words == expect and not any(errors)


@pytest.mark.parametrize(
    "high", [spi.SCLK_MIN_LEVEL_CYCLES, spi.SCLK_MIN_PERIOD_CYCLES - spi.SCLK_MIN_LEVEL_CYCLES]
)
def test_max_sclk_with_a_late_synchroniser_leaves_the_master_half_a_period(high):
    """At clk / 8 with every input one cycle late (the metastable worst case) the master may sample
    MISO 4 cycles (80 ns at 50 MHz) before its rising edge and still reads every bit."""
    mem = random_mem(10)
    frame = Frame([spi.command_word(True, 8, 6)] + [0] * 6)
    words, _, _, _ = run(
        [frame],
        dict(mem),
        period=spi.SCLK_MIN_PERIOD_CYCLES,
        high=high,
        input_delay=1,
        lead=spi.CS_LEAD_MIN_CYCLES,
        sample_lead=spi.SCLK_MIN_PERIOD_CYCLES - spi.MISO_VALID_CYCLES,
    )
    assert words[0] == [STATUS_OK] + [mem[8 + i] for i in range(6)]


def test_one_cycle_faster_than_max_sclk_breaks_that_budget():
    """The same budget at a 7-cycle period fails: clk / 8 is the limit, not a loose bound."""
    mem = random_mem(10)
    frame = Frame([spi.command_word(True, 8, 6)] + [0] * 6)
    words, _, _, _ = run(
        [frame],
        dict(mem),
        period=spi.SCLK_MIN_PERIOD_CYCLES - 1,
        input_delay=1,
        lead=spi.CS_LEAD_MIN_CYCLES,
        sample_lead=spi.SCLK_MIN_PERIOD_CYCLES - spi.MISO_VALID_CYCLES,
    )
    assert words[0] != [STATUS_OK] + [mem[8 + i] for i in range(6)]


def test_max_sclk_is_clk_over_8_and_faster_rates_are_named_in_one_line():
    assert spi.max_sclk_hz(50_000_000) == 6_250_000
    spi.check_sclk(50_000_000, 6_250_000)
    with pytest.raises(
        spi.SpiFrameError,
        match=r"^sclk_hz must be in \(0, 6.25e\+06\] \(clk_hz / 8\) "
        r"at clk_hz=5e\+07, not 7000000$",
    ):
        spi.check_sclk(50_000_000, 7_000_000)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"address": 256, "count": 1}, "address must be an integer in 0..255, not 256"),
        ({"address": 0, "count": 256}, "count must be an integer in 0..255, not 256"),
    ],
)
def test_command_word_rejects_fields_that_do_not_fit(kwargs, message):
    with pytest.raises(spi.SpiFrameError, match=message):
        spi.command_word(True, **kwargs)


def test_bridge_rejects_an_address_width_beyond_the_command_field():
    with pytest.raises(spi.SpiFrameError, match=r"addr_width must be an integer in 1\.\.8, not 9"):
        spi.SpiBridge(9)


def test_command_word_layout_is_the_documented_one():
    assert spi.command_word(True, 0x2A, 3) == 0x80032A00
    assert spi.command_word(False, 1, 255) == 0x00FF0100


# --- with the real bank ----------------------------------------------------------------------
class _BridgeAndBank(wiring.Component):
    def __init__(self, rm):
        self.rm = rm
        super().__init__(
            {"sclk": wiring.In(1), "mosi": wiring.In(1), "cs_n": wiring.In(1, init=1), "miso": wiring.Out(1)}
        )

    def elaborate(self, platform):
        m = Module()
        m.submodules.bridge = br = spi.SpiBridge(self.rm.addr_width)
        m.submodules.bank = bank = RegisterBank(self.rm)
        wiring.connect(m, br.bus, bank.bus)
        m.d.comb += [
            br.sclk.eq(self.sclk),
            br.mosi.eq(self.mosi),
            br.cs_n.eq(self.cs_n),
            self.miso.eq(br.miso),
            br.bus_error.eq(bank.bus_error.any()),
        ]
        return m


def test_with_the_bank_a_read_only_write_shows_as_bus_error_and_unmapped_reads_as_the_map_says():
    rm = build_register_map(3)
    dut = _BridgeAndBank(rm)
    unmapped = max(p.address for p in rm.registers) + 1
    frames = [
        Frame([spi.command_word(False, rm.address("ID"), 1), 0]),
        Frame([spi.command_word(True, rm.address("ID"), 1), 0]),
        Frame([spi.command_word(True, unmapped, 1), 0]),
    ]
    w = master_waveform(frames)
    sampled = [[] for _ in frames]
    sample_at = dict(w.samples)

    async def tb(ctx):
        for t, (cs_n, sclk, mosi) in enumerate(w.pins):
            ctx.set(dut.cs_n, cs_n), ctx.set(dut.sclk, sclk), ctx.set(dut.mosi, mosi)
            if t in sample_at:
                sampled[sample_at[t]].append(ctx.get(dut.miso))
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    words = decode(sampled)
    bus_error = STATUS_OK | (1 << spi.STATUS_BUS_ERROR_BIT)
    assert words[0] == [STATUS_OK, 0]
    assert words[1] == [bus_error, rm.definition("ID").reset]
    assert words[2] == [bus_error, UNMAPPED_READ_VALUE]
