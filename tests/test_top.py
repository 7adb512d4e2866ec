"""ServoCore through its Wishbone bus and pins (Amaranth simulator), against hand derivations."""

import pytest
from amaranth.sim import Simulator

from deltaservo.hdl.dac import REG_DAC
from deltaservo.hdl.formats import dac_code
from deltaservo.hdl.regmap import UNMAPPED_READ_VALUE, Access
from deltaservo.hdl.top import ServoCore

QUAD_UP = [(0, 0), (1, 0), (1, 1), (0, 1)]  # A leads B: counts up


class Bus:
    """Wishbone B4 classic bus-functional helper addressing registers by name through the map."""

    def __init__(self, core):
        self.bus, self.rm = core.bus, core.regmap

    async def _cycle(self, ctx, adr, we, value=0):
        bus = self.bus
        ctx.set(bus.adr, adr), ctx.set(bus.we, we), ctx.set(bus.dat_w, value), ctx.set(bus.sel, 0xF)
        ctx.set(bus.cyc, 1), ctx.set(bus.stb, 1)
        for _ in range(8):
            await ctx.tick()
            if ctx.get(bus.ack):
                break
        else:
            raise AssertionError("no ack")
        out = ctx.get(bus.dat_r)
        ctx.set(bus.cyc, 0), ctx.set(bus.stb, 0), ctx.set(bus.we, 0)
        return out

    async def write(self, ctx, name, value, axis=None):
        await self._cycle(ctx, self.rm.address(name, axis), 1, value & 0xFFFFFFFF)

    async def read(self, ctx, name, axis=None, signed=False):
        v = await self._cycle(ctx, self.rm.address(name, axis), 0)
        return v - (1 << 32) if signed and v >> 31 else v

    async def read_adr(self, ctx, adr):
        return await self._cycle(ctx, adr, 0)

    async def field(self, ctx, name, field, axis=None):
        f = self.rm.definition(name).field(field)
        return (await self.read(ctx, name, axis) & f.mask) >> f.lsb

    async def pulse(self, ctx, *fields):
        trig = self.rm.definition("TRIGGER")
        await self.write(ctx, "TRIGGER", sum(trig.field(f).mask for f in fields))

    async def wait_field(self, ctx, name, field, value, limit=5000):
        for _ in range(limit):
            if await self.field(ctx, name, field) == value:
                return
        raise AssertionError(f"{name}.{field} never became {value}")


def dac_monitor(core, updates, j=0):
    """Decode AD5754R frames from the pins: each LDAC appends {channel: 16-bit code} of the DAC
    register frames shifted since the previous LDAC (data sampled on the falling SCLK edge)."""

    async def mon(ctx):
        prev = dict(sclk=1, sync_n=1, ldac_n=1)
        bits, frames = [], {}
        while True:
            await ctx.tick()
            now = {
                k: ctx.get(getattr(core, "dac_" + k)) >> j & 1 for k in ("sclk", "sdin", "sync_n", "ldac_n")
            }
            if not now["sync_n"] and prev["sclk"] and not now["sclk"]:
                bits.append(now["sdin"])
            if now["sync_n"] and not prev["sync_n"]:
                assert len(bits) == 24, bits
                word = int("".join(map(str, bits)), 2)
                bits = []
                if word >> 19 & 0b111 == REG_DAC:
                    frames[word >> 16 & 0b111] = word & 0xFFFF
            if prev["ldac_n"] and not now["ldac_n"]:
                updates.append(frames)
                frames = {}
            prev = now

    return mon


def run(core, *testbenches, background=()):
    sim = Simulator(core)
    sim.add_clock(20e-9)
    for tb in testbenches:
        sim.add_testbench(tb)
    for tb in background:
        sim.add_testbench(tb, background=True)
    sim.run()


@pytest.fixture
def core():
    return ServoCore(n_axes=3, output="both")


def test_reset_values_read_through_the_bus_match_the_map(core):
    rm = core.regmap
    bus = Bus(core)

    async def tb(ctx):
        for p in rm.registers:
            reg = p.register
            if reg.constant or reg.access is Access.RW or reg.snapshot:
                assert await bus.read(ctx, p.name, p.axis) == reg.reset, p.label
        assert await bus.field(ctx, "STATUS", "drive_enable") == 0  # off until armed
        assert await bus.field(ctx, "STATUS", "safe") == 0
        assert ctx.get(core.drive_enable_n) == 1

    run(core, tb)


def test_unmapped_read_returns_deadbeef_and_shows_in_status(core):
    bus = Bus(core)
    free = next(a for a in range(1 << core.regmap.addr_width) if a not in core.regmap.by_address())

    async def tb(ctx):
        assert await bus.field(ctx, "STATUS", "bus_error") == 0
        assert await bus.read_adr(ctx, free) == UNMAPPED_READ_VALUE
        assert await bus.field(ctx, "STATUS", "bus_error") == 1
        assert await bus.field(ctx, "BUS_ERROR", "unmapped_read") == 1

    run(core, tb)


def test_every_axis_is_latched_on_the_same_strobe_edge(core):
    """All axes step on the same clocks (0 and 2 up, 1 down, one edge every 4 clocks), so any
    snapshot taken on one edge reads p0 == -p1 == p2, 200-clock periods add 50 counts each, and
    the latched edge period is 4 clocks on every axis."""
    bus = Bus(core)
    period, step = 200, 4
    snaps = []

    async def encoders(ctx):
        for _ in range(40):  # let the decoders settle on the resting levels first
            await ctx.tick()
        k = 0
        while True:
            a0, b0 = QUAD_UP[k % 4]
            a1, b1 = QUAD_UP[-k % 4]
            ctx.set(core.enc_a, a0 | a1 << 1 | a0 << 2)
            ctx.set(core.enc_b, b0 | b1 << 1 | b0 << 2)
            k += 1
            for _ in range(step):
                await ctx.tick()

    async def tb(ctx):
        await bus.write(ctx, "WATCHDOG_STROBES", 0)
        await bus.write(ctx, "SAMPLE_PERIOD_CYCLES", period)
        for _ in range(60):
            await ctx.tick()
        await bus.write(ctx, "CONTROL", 1)
        for _ in range(4):
            while not ctx.get(core.irq):
                await ctx.tick()
            await bus.pulse(ctx, "irq_ack")
            snap = [await bus.read(ctx, "SEQ")]
            snap += [await bus.read(ctx, "POSITION", a, signed=True) for a in range(3)]
            snap += [await bus.read(ctx, "EDGE_PERIOD_CYCLES", a) for a in range(3)]
            snaps.append(snap)

    run(core, tb, background=[encoders])
    for _seq, p0, p1, p2, *edge in snaps[1:]:
        assert p0 == -p1 == p2 != 0
        assert edge == [step] * 3
    for before, after in zip(snaps[1:], snaps[2:]):
        assert after[0] == before[0] + 1
        assert after[1] - before[1] == period // step


def test_commit_through_the_bus_updates_every_dac_channel_in_one_ldac(core):
    bus = Bus(core)
    updates = []
    first = {0: 1000, 1: -2000, 2: 32767}
    second = {0: -1, 1: 12345, 2: -32768}
    seen = {}

    async def tb(ctx):
        await bus.write(ctx, "WATCHDOG_STROBES", 0)
        await bus.write(ctx, "SAMPLE_PERIOD_CYCLES", 1000)
        await bus.write(ctx, "APPLY_DELAY_CYCLES", 300)
        await bus.write(ctx, "CONTROL", 1)
        await bus.pulse(ctx, "arm")  # or every DAC update sends 0 V
        for a, v in first.items():
            await bus.write(ctx, "COMMAND", v, a)
        await bus.pulse(ctx, "commit")
        seen["pending"] = await bus.field(ctx, "STATUS", "commit_pending")
        await bus.wait_field(ctx, "STATUS", "commit_pending", 0)
        seen["applied_seq"] = await bus.read(ctx, "APPLIED_SEQ")
        for a, v in second.items():  # shadows only: no DAC update without a commit
            await bus.write(ctx, "COMMAND", v, a)
        for _ in range(2600):  # > one PWM period (2 * 1250 clocks): compares and DIR loaded
            await ctx.tick()
        seen["updates_before_second_commit"] = len(updates)
        seen["dir"] = ctx.get(core.pwm_dir)
        await bus.pulse(ctx, "commit")
        await bus.wait_field(ctx, "STATUS", "commit_pending", 0)
        await bus.wait_field(ctx, "STATUS", "dac_busy", 0)
        for _ in range(10):
            await ctx.tick()

    run(core, tb, background=[dac_monitor(core, updates)])
    assert seen["pending"] == 1
    assert seen["applied_seq"] == 1  # applied at phase 300 of the first period (strobe 1)
    # the init's 0 V update after reset, then one per commit
    assert seen["updates_before_second_commit"] == 2
    assert updates == [
        dict.fromkeys(range(3), 0),
        {a: dac_code(v) for a, v in first.items()},
        {a: dac_code(v) for a, v in second.items()},
    ]
    assert seen["dir"] == 0b010  # sign of the active commands on the DIR pins


def test_estop_forces_pwm_low_drive_off_and_dac_to_zero_volts(core):
    bus = Bus(core)
    updates = []
    seen = {}

    async def tb(ctx):
        await bus.write(ctx, "WATCHDOG_STROBES", 0)
        await bus.pulse(ctx, "arm")
        for a in range(3):
            await bus.write(ctx, "COMMAND", 16384, a)
        await bus.pulse(ctx, "commit")  # APPLY_DELAY 0: immediate
        await bus.wait_field(ctx, "STATUS", "dac_busy", 0)
        for _ in range(5200):  # > two PWM periods (2 * 1250 clocks): one full period at the new duty
            await ctx.tick()
            seen["pwm_seen_high"] = seen.get("pwm_seen_high", 0) | ctx.get(core.pwm_h)
        ctx.set(core.estop_n, 0)
        for _ in range(8):
            await ctx.tick()
        seen["during"] = (ctx.get(core.drive_enable_n), ctx.get(core.pwm_h), ctx.get(core.pwm_l))
        await bus.wait_field(ctx, "STATUS", "dac_busy", 1)
        await bus.wait_field(ctx, "STATUS", "dac_busy", 0)
        seen["fault"] = await bus.field(ctx, "STATUS", "fault_estop")
        ctx.set(core.estop_n, 1)
        for _ in range(4):
            await ctx.tick()
        await bus.pulse(ctx, "clear_faults")
        seen["after_clear"] = (await bus.field(ctx, "STATUS", "fault_estop"), ctx.get(core.drive_enable_n))
        for _ in range(5200):  # two PWM periods: nothing comes back by itself
            await ctx.tick()
            seen["pwm_after_clear"] = seen.get("pwm_after_clear", 0) | ctx.get(core.pwm_h)
        await bus.pulse(ctx, "commit")  # a commit alone: applied, but not armed
        await bus.wait_field(ctx, "STATUS", "dac_busy", 1)
        await bus.wait_field(ctx, "STATUS", "dac_busy", 0)
        seen["commit_alone"] = ctx.get(core.drive_enable_n)
        await bus.pulse(ctx, "arm")
        for a in range(3):
            await bus.write(ctx, "COMMAND", -8192, a)
        await bus.pulse(ctx, "commit")
        await bus.wait_field(ctx, "STATUS", "dac_busy", 1)
        await bus.wait_field(ctx, "STATUS", "dac_busy", 0)
        seen["armed_commit"] = ctx.get(core.drive_enable_n)

    run(core, tb, background=[dac_monitor(core, updates)])
    assert seen["pwm_seen_high"] == 0b111
    assert seen["during"] == (1, 0, 0)
    assert seen["fault"] == 1
    assert seen["after_clear"] == (0, 1)  # fault cleared, drive still off
    assert seen["pwm_after_clear"] == 0
    assert seen["commit_alone"] == 1 and seen["armed_commit"] == 0
    # the shadows still hold 16384 at the lone commit, but it is sent as 0 V (drive off)
    assert updates == [
        dict.fromkeys(range(3), 0),  # the init's 0 V update after reset
        {a: dac_code(16384) for a in range(3)},
        dict.fromkeys(range(3), 0),
        dict.fromkeys(range(3), 0),
        {a: dac_code(-8192) for a in range(3)},
    ]


def test_watchdog_trips_when_no_commit_is_applied_and_records_the_strobe(core):
    bus = Bus(core)
    seen = {}

    async def tb(ctx):
        await bus.write(ctx, "WATCHDOG_STROBES", 3)
        await bus.write(ctx, "SAMPLE_PERIOD_CYCLES", 100)
        await bus.write(ctx, "CONTROL", 1)
        await bus.wait_field(ctx, "STATUS", "fault_watchdog", 1)
        seen["fault_seq"] = await bus.read(ctx, "FAULT_SEQ")
        seen["drive_enable_n"] = ctx.get(core.drive_enable_n)

    run(core, tb)
    # SafetyMonitor: the period that ends at strobe 1 (enable) is never counted as empty, so 3
    # empty periods are those ending at strobes 2, 3, 4: the trip records strobe 4
    assert seen == {"fault_seq": 3 + 1, "drive_enable_n": 1}


def test_irq_pin_follows_strobe_and_bus_ack(core):
    bus = Bus(core)
    seen = []

    async def tb(ctx):
        await bus.write(ctx, "WATCHDOG_STROBES", 0)
        await bus.write(ctx, "SAMPLE_PERIOD_CYCLES", 400)
        seen.append(ctx.get(core.irq))
        await bus.write(ctx, "CONTROL", 1)
        await ctx.tick()
        seen.append(ctx.get(core.irq))
        seen.append(await bus.field(ctx, "STATUS", "irq_pending"))
        await bus.pulse(ctx, "irq_ack")
        await ctx.tick()
        seen.append(ctx.get(core.irq))

    run(core, tb)
    assert seen == [0, 1, 1, 0]


def test_index_arm_bit_arms_only_its_own_axis(core):
    bus = Bus(core)
    seen = []

    async def tb(ctx):
        await bus.write(ctx, "WATCHDOG_STROBES", 0)
        await bus.write(ctx, "SAMPLE_PERIOD_CYCLES", 50)
        trig = core.regmap.definition("TRIGGER").field("index_arm")
        await bus.write(ctx, "TRIGGER", 0b010 << trig.lsb)
        await bus.write(ctx, "CONTROL", 1)
        for _ in range(60):
            await ctx.tick()
        seen.extend([await bus.field(ctx, "ENC_STATUS", "index_armed", a) for a in range(3)])

    run(core, tb)
    assert seen == [0, 1, 0]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_axes": 0}, "n_axes must be an integer in 1..8, not 0"),
        ({"output": "spi"}, "output must be one of dac, pwm, both, not 'spi'"),
    ],
)
def test_bad_parameters_raise_one_line_value_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ServoCore(**kwargs)


@pytest.mark.parametrize("n_axes, output, n_dacs", [(5, "dac", 2), (2, "pwm", 0), (4, "both", 1)])
def test_pins_follow_the_build_parameters(n_axes, output, n_dacs):
    core = ServoCore(n_axes=n_axes, output=output)
    names = set(core.signature.members)
    assert len(core.enc_a) == n_axes
    assert ("dac_sclk" in names) == (n_dacs > 0) and ("pwm_h" in names) == (output != "dac")
    if n_dacs:
        assert len(core.dac_sclk) == n_dacs
    core._MustUse__silence = True
