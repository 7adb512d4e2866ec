"""ServoCore built with ``bus="spi"``: the register bank reached through the SPI pins only, checked
against the register map (resets, constants) and the encoder counts driven on the pins."""

import pytest
from amaranth.sim import Simulator
from spi_master import Frame, drive

from deltaservo.firmware_model.bus import SpiLink
from deltaservo.firmware_model.timebase import pin_levels
from deltaservo.hdl import spi
from deltaservo.hdl.regmap import Access
from deltaservo.hdl.top import ServoCore


def _sim(core, testbench):
    sim = Simulator(core)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()


def _spi(ctx, core, frames):
    return drive(ctx, core.spi_cs_n, core.spi_sclk, core.spi_mosi, core.spi_miso, frames)


STATUS_OK = spi.STATUS_SYNC << 24


def test_spi_build_has_the_spi_pins_and_no_wishbone_port():
    core = ServoCore(bus="spi")
    core._MustUse__silence = True  # only its signature is looked at
    names = {path[0] for path, _, _ in core.signature.flatten(core)}
    assert {"spi_sclk", "spi_mosi", "spi_cs_n", "spi_miso"} <= names and "bus" not in names


def test_a_bad_bus_kind_is_named_in_one_line():
    with pytest.raises(ValueError, match=r"^bus must be one of wishbone, spi, not 'i2c'$"):
        ServoCore(bus="i2c")


def test_one_read_frame_returns_every_global_register_as_the_map_resets_it():
    core = ServoCore(bus="spi")
    rm = core.regmap
    globals_ = [p for p in rm.registers if p.axis is None]
    out = {}

    async def tb(ctx):
        frame = Frame([spi.command_word(True, 0, len(globals_))] + [0] * len(globals_))
        out["words"] = await _spi(ctx, core, [frame])

    _sim(core, tb)
    status, *words = out["words"][0]
    assert status == STATUS_OK
    for p, word in zip(globals_, words):
        reg = p.register
        if reg.constant or reg.access is Access.RW:
            assert word == reg.reset, p.label
        elif reg.access is Access.WO:
            assert word == 0, p.label


def test_one_burst_write_then_one_burst_read_round_trips_three_registers():
    core = ServoCore(bus="spi")
    rm = core.regmap
    first = rm.address("SAMPLE_PERIOD_CYCLES")
    assert [rm.address(n) for n in ("APPLY_DELAY_CYCLES", "WATCHDOG_STROBES")] == [first + 1, first + 2]
    values = [12345, 678, 9]
    out = {}

    async def tb(ctx):
        out["w"] = await _spi(
            ctx,
            core,
            [
                Frame([spi.command_word(False, first, 3)] + values),
                Frame([spi.command_word(True, first, 3), 0, 0, 0]),
            ],
        )

    _sim(core, tb)
    assert out["w"][1] == [STATUS_OK] + values


def test_one_frame_reads_the_snapshot_of_every_axis_with_the_counts_on_the_pins():
    core = ServoCore(bus="spi")
    rm = core.regmap
    n_words = rm.n_axes * rm.axis_stride
    counts = [5, -3, 12]
    period = 2000
    out = {}

    async def tb(ctx):
        cmd = spi.command_word(False, rm.address("SAMPLE_PERIOD_CYCLES"), 1)
        await _spi(ctx, core, [Frame([cmd, period])])
        for step in range(max(abs(c) for c in counts)):  # walk each axis one x4 count per 8 clocks
            for i, c in enumerate(counts):
                k = min(step + 1, abs(c)) * (1 if c > 0 else -1)
                a, b = pin_levels(k)
                ctx.set(core.enc_a[i], a), ctx.set(core.enc_b[i], b)
            await ctx.tick().repeat(8)
        await ctx.tick().repeat(20)
        enable = rm.definition("CONTROL").field("enable")
        await _spi(ctx, core, [Frame([spi.command_word(False, rm.address("CONTROL"), 1), 1 << enable.lsb])])
        while not ctx.get(core.irq):
            await ctx.tick()
        frame = Frame([spi.command_word(True, rm.axis_base, n_words)] + [0] * n_words)
        out["w"] = await _spi(ctx, core, [frame])

    _sim(core, tb)
    status, *words = out["w"][0]
    assert status == STATUS_OK
    for i, c in enumerate(counts):
        assert words[rm.address("POSITION", i) - rm.axis_base] == c & 0xFFFFFFFF
        assert words[rm.address("FILTER_CYCLES", i) - rm.axis_base] == rm.definition("FILTER_CYCLES").reset


def test_firmware_frames_played_on_the_spi_build_read_what_the_bit_true_model_reads():
    """configure() and two interrupts of the firmware model over an SpiLink: the model backend
    takes each word at its Transaction's request cycle; the same frames, played on the pins of the
    SPI build at their CS̄ cycles, return the same words (bit-exact over SPI, encoders at rest)."""
    from test_spi_firmware import _run

    from deltaservo.firmware_model.timebase import TimeBase

    core = ServoCore(bus="spi")
    rm = core.regmap
    isr, log = _run(SpiLink(), 8000, n=2, rm=rm, output="both", timebase=TimeBase(control_rate_hz=5_000))
    assert all(not r.misses for r in isr) and [r.seq for r in isr] == [1, 2]

    frames, starts, expect = [], [], []
    for tx, _ in log:
        if starts and starts[-1] == tx.frame_cycle:
            continue
        group = [(t, v) for t, v in log if t.frame_cycle == tx.frame_cycle]
        frames.append(
            Frame(
                [spi.command_word(tx.kind == "read", tx.address, len(group))]
                + [t.value or 0 for t, _ in group]
            )
        )
        starts.append(tx.frame_cycle)
        expect.append([v for t, v in group] if tx.kind == "read" else [0] * len(group))
    out = {}

    async def bench(ctx):
        out["w"] = await drive(
            ctx, core.spi_cs_n, core.spi_sclk, core.spi_mosi, core.spi_miso, frames, starts=starts, lag=4
        )  # CS̄ high one period after the last edge, as SpiLink

    _sim(core, bench)
    assert [w[1:] for w in out["w"]] == expect
    assert all(w[0] == STATUS_OK for w in out["w"])
