"""Wishbone register bank, checked against a small pure-Python model of the map's bus semantics."""

import random

import pytest
from amaranth.sim import Simulator

from deltaservo.hdl.bank import (
    BUS_ACCESS_CYCLES,
    WRITE_EFFECT_CYCLES,
    RegisterBank,
    port_name,
    wishbone_signature,
)
from deltaservo.hdl.regmap import UNMAPPED_READ_VALUE, Access, build_register_map


# --- bus-functional helper -------------------------------------------------------------------
async def wb_write(ctx, bus, adr, value, sel=0xF):
    ctx.set(bus.adr, adr), ctx.set(bus.dat_w, value), ctx.set(bus.sel, sel)
    ctx.set(bus.we, 1), ctx.set(bus.cyc, 1), ctx.set(bus.stb, 1)
    for _ in range(8):
        await ctx.tick()
        if ctx.get(bus.ack):
            break
    else:
        raise AssertionError("no ack")
    ctx.set(bus.cyc, 0), ctx.set(bus.stb, 0), ctx.set(bus.we, 0)


async def wb_read(ctx, bus, adr):
    ctx.set(bus.adr, adr), ctx.set(bus.we, 0), ctx.set(bus.cyc, 1), ctx.set(bus.stb, 1)
    for _ in range(8):
        await ctx.tick()
        if ctx.get(bus.ack):
            break
    else:
        raise AssertionError("no ack")
    value = ctx.get(bus.dat_r)
    ctx.set(bus.cyc, 0), ctx.set(bus.stb, 0)
    return value


# --- reference model ---------------------------------------------------------------------------
class BankModel:
    """What the map's docstring promises, written from the docstring, not from the HDL."""

    def __init__(self, regmap):
        self.rm = regmap
        self.by_addr = regmap.by_address()
        self.store = {p.address: p.register.reset for p in regmap.registers if p.register.access is Access.RW}
        self.ro_inputs = {}
        self.bus_error = 0

    def _flag(self, name):
        self.bus_error |= 1 << self.rm.definition("BUS_ERROR").field(name).lsb

    def write(self, adr, value, sel=0xF):
        mask = sum(0xFF << (8 * i) for i in range(4) if sel >> i & 1)
        p = self.by_addr.get(adr)
        if p is None:
            self._flag("unmapped_write")
            return
        w = (1 << p.register.width) - 1
        if p.register.access is Access.RO:
            self._flag("ro_write")
        elif p.register.access is Access.RW:
            self.store[adr] = ((self.store[adr] & ~mask) | (value & mask)) & w
        elif p.register.access is Access.W1C and p.name == "BUS_ERROR":
            self.bus_error &= ~(value & mask)

    def read(self, adr):
        p = self.by_addr.get(adr)
        if p is None:
            self._flag("unmapped_read")
            return UNMAPPED_READ_VALUE
        reg = p.register
        if reg.access is Access.RW:
            return self.store[adr]
        if reg.access is Access.WO:
            return 0
        if reg.name == "BUS_ERROR":
            return self.bus_error
        if reg.constant:
            return reg.reset
        return self.ro_inputs.get(adr, 0) & ((1 << reg.width) - 1)


def _ro_port(bank, placed):
    port = getattr(bank, port_name(placed.name))
    return port[placed.axis] if placed.axis is not None else port


def _run(bank, testbench):
    sim = Simulator(bank)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()


@pytest.fixture(scope="module")
def regmap():
    return build_register_map(n_axes=3, output="both")


def test_every_register_reads_its_map_reset_value_after_reset(regmap):
    bank = RegisterBank(regmap)
    model = BankModel(regmap)

    async def tb(ctx):
        for p in regmap.registers:
            assert await wb_read(ctx, bank.bus, p.address) == model.read(p.address), p.label

    _run(bank, tb)


def test_ack_comes_after_one_wait_state_with_the_word_as_it_was_in_the_request_clock(regmap):
    bank = RegisterBank(regmap)

    async def tb(ctx):
        bus = bank.bus
        ctx.set(bank.seq, 111)
        ctx.set(bus.adr, regmap.address("SEQ")), ctx.set(bus.cyc, 1), ctx.set(bus.stb, 1)
        assert ctx.get(bus.ack) == 0  # no combinational ack
        await ctx.tick()
        ctx.set(bank.seq, 222)  # changes during the wait state: not what is read
        assert ctx.get(bus.ack) == 0
        await ctx.tick()
        assert ctx.get(bus.ack) == 1 and ctx.get(bus.dat_r) == 111
        # a new address while ack is high does not change dat_r combinationally
        ctx.set(bus.adr, regmap.address("CLK_HZ"))
        assert ctx.get(bus.dat_r) == 111
        ctx.set(bus.cyc, 0), ctx.set(bus.stb, 0)
        await ctx.tick()
        assert ctx.get(bus.ack) == 0

    _run(bank, tb)


def test_back_to_back_requests_take_bus_access_cycles_each(regmap):
    bank = RegisterBank(regmap)
    acks = []

    async def tb(ctx):
        bus = bank.bus
        ctx.set(bus.adr, regmap.address("ID")), ctx.set(bus.cyc, 1), ctx.set(bus.stb, 1)
        for _ in range(4 * BUS_ACCESS_CYCLES):  # the master keeps stb high: one access per ack
            await ctx.tick()
            acks.append(ctx.get(bus.ack))

    _run(bank, tb)
    # request in clock 0, ack in clock BUS_ACCESS_CYCLES - 1, the next request in the clock after
    assert acks == [
        int((k + 1) % BUS_ACCESS_CYCLES == BUS_ACCESS_CYCLES - 1) for k in range(4 * BUS_ACCESS_CYCLES)
    ]


def test_write_is_in_its_register_write_effect_cycles_after_the_request(regmap):
    bank = RegisterBank(regmap)
    seen = []

    async def tb(ctx):
        bus = bank.bus
        ctx.set(bus.adr, regmap.address("APPLY_DELAY_CYCLES")), ctx.set(bus.dat_w, 777)
        ctx.set(bus.sel, 0xF), ctx.set(bus.we, 1), ctx.set(bus.cyc, 1), ctx.set(bus.stb, 1)
        for _ in range(4):
            await ctx.tick()
            seen.append(ctx.get(bank.apply_delay_cycles))
            ctx.set(bus.cyc, 0), ctx.set(bus.stb, 0)

    _run(bank, tb)
    reset = regmap.definition("APPLY_DELAY_CYCLES").reset
    assert seen == [reset] * (WRITE_EFFECT_CYCLES - 1) + [777] * (5 - WRITE_EFFECT_CYCLES)


def test_rw_write_honours_byte_enables_and_reads_back(regmap):
    bank = RegisterBank(regmap)
    adr = regmap.address("APPLY_DELAY_CYCLES")

    async def tb(ctx):
        await wb_write(ctx, bank.bus, adr, 0x11223344)
        await wb_write(ctx, bank.bus, adr, 0xAABBCCDD, sel=0b0101)
        assert await wb_read(ctx, bank.bus, adr) == 0x11BB33DD
        assert ctx.get(bank.apply_delay_cycles) == 0x11BB33DD

    _run(bank, tb)


def test_rw_write_strobe_pulses_once_when_the_new_value_is_stored(regmap):
    bank = RegisterBank(regmap)
    adr = regmap.address("COMMAND", axis=2)

    async def tb(ctx):
        bus = bank.bus
        ctx.set(bus.adr, adr), ctx.set(bus.dat_w, 0x8001), ctx.set(bus.sel, 0xF)
        ctx.set(bus.we, 1), ctx.set(bus.cyc, 1), ctx.set(bus.stb, 1)
        await ctx.tick()
        ctx.set(bus.cyc, 0), ctx.set(bus.stb, 0)
        for _ in range(WRITE_EFFECT_CYCLES - 1):
            assert ctx.get(bank.command_wstb) == 0
            await ctx.tick()
        assert ctx.get(bank.command_wstb) == 0b100
        assert ctx.get(bank.command[2]) == 0x8001
        ctx.set(bus.cyc, 0), ctx.set(bus.stb, 0)
        await ctx.tick()
        assert ctx.get(bank.command_wstb) == 0

    _run(bank, tb)


def test_unmapped_read_returns_documented_value_and_sets_sticky_flag_until_w1c(regmap):
    bank = RegisterBank(regmap)
    be = regmap.definition("BUS_ERROR")
    unmapped = (1 << regmap.addr_width) - 1
    assert unmapped not in regmap.by_address()

    async def tb(ctx):
        assert await wb_read(ctx, bank.bus, unmapped) == UNMAPPED_READ_VALUE
        flags = await wb_read(ctx, bank.bus, regmap.address("BUS_ERROR"))
        assert flags == be.field("unmapped_read").mask
        assert await wb_read(ctx, bank.bus, regmap.address("BUS_ERROR")) == flags  # sticky
        await wb_write(ctx, bank.bus, regmap.address("BUS_ERROR"), be.field("unmapped_read").mask)
        assert await wb_read(ctx, bank.bus, regmap.address("BUS_ERROR")) == 0

    _run(bank, tb)


def test_write_to_read_only_register_is_ignored_and_flagged(regmap):
    bank = RegisterBank(regmap)
    be = regmap.definition("BUS_ERROR")

    async def tb(ctx):
        ctx.set(bank.seq, 1234)
        for name in ("SEQ", "ID"):
            before = await wb_read(ctx, bank.bus, regmap.address(name))
            await wb_write(ctx, bank.bus, regmap.address(name), 0x5555AAAA)
            assert await wb_read(ctx, bank.bus, regmap.address(name)) == before
        assert await wb_read(ctx, bank.bus, regmap.address("BUS_ERROR")) == be.field("ro_write").mask

    _run(bank, tb)


@pytest.mark.parametrize("n_axes, output", [(3, "both"), (5, "dac")])
def test_every_address_raises_exactly_the_error_flag_the_map_implies(n_axes, output):
    # Each address of the span on its own: a read, then a write (all byte lanes) of zero, each
    # followed by a read of BUS_ERROR and its clear; the expected flag comes from the map alone.
    regmap = build_register_map(n_axes=n_axes, output=output)
    bank = RegisterBank(regmap)
    be = regmap.definition("BUS_ERROR")
    be_addr = regmap.address("BUS_ERROR")
    placed = regmap.by_address()
    mask = {name: be.field(name).mask for name in ("unmapped_read", "unmapped_write", "ro_write")}

    async def tb(ctx):
        for adr in range(1 << regmap.addr_width):
            if adr == be_addr:
                continue
            p = placed.get(adr)
            await wb_read(ctx, bank.bus, adr)
            assert await wb_read(ctx, bank.bus, be_addr) == (0 if p else mask["unmapped_read"]), hex(adr)
            await wb_write(ctx, bank.bus, be_addr, 0xFFFFFFFF)
            if p is not None and p.register.access is Access.WO:
                continue  # a write would pulse TRIGGER bits; its flag is the same as RW's (none)
            await wb_write(ctx, bank.bus, adr, 0, 0xF)
            want = (
                mask["unmapped_write"]
                if p is None
                else mask["ro_write"]
                if p.register.access is Access.RO
                else 0
            )
            assert await wb_read(ctx, bank.bus, be_addr) == want, hex(adr)
            await wb_write(ctx, bank.bus, be_addr, 0xFFFFFFFF)

    _run(bank, tb)


def test_wo_register_pulses_written_bits_for_one_clock_and_reads_zero(regmap):
    bank = RegisterBank(regmap)
    trig = regmap.definition("TRIGGER")
    value = trig.field("commit").mask | (0b101 << trig.field("index_arm").lsb)
    seen = []

    async def tb(ctx):
        bus = bank.bus
        ctx.set(bus.adr, regmap.address("TRIGGER")), ctx.set(bus.dat_w, value), ctx.set(bus.sel, 0xF)
        ctx.set(bus.we, 1), ctx.set(bus.cyc, 1), ctx.set(bus.stb, 1)
        for _ in range(4):
            await ctx.tick()
            seen.append(ctx.get(bank.trigger))
            ctx.set(bus.cyc, 0), ctx.set(bus.stb, 0)
        assert await wb_read(ctx, bank.bus, regmap.address("TRIGGER")) == 0

    _run(bank, tb)
    assert seen == [0] * (WRITE_EFFECT_CYCLES - 1) + [value] + [0] * (4 - WRITE_EFFECT_CYCLES)


def test_w1c_set_input_raises_bits_that_only_a_write_of_one_clears(regmap):
    bank = RegisterBank(regmap)
    adr = regmap.address("BUS_ERROR")

    async def tb(ctx):
        ctx.set(bank.bus_error_set, 0b100)
        await ctx.tick()
        ctx.set(bank.bus_error_set, 0)
        await wb_write(ctx, bank.bus, adr, 0b011)  # clears other bits only
        assert await wb_read(ctx, bank.bus, adr) == 0b100
        await wb_write(ctx, bank.bus, adr, 0b100)
        assert await wb_read(ctx, bank.bus, adr) == 0

    _run(bank, tb)


@pytest.mark.parametrize("output", ["dac", "pwm"])
def test_random_bus_traffic_matches_the_reference_model(output):
    rng = random.Random(20240611)
    regmap = build_register_map(n_axes=2, output=output)
    bank = RegisterBank(regmap)
    model = BankModel(regmap)
    ro = [p for p in regmap.registers if p.register.access is Access.RO and not p.register.constant]
    span = 1 << regmap.addr_width

    async def tb(ctx):
        for p in ro:
            v = rng.getrandbits(p.register.width)
            ctx.set(_ro_port(bank, p), v)
            model.ro_inputs[p.address] = v
        for _ in range(150):
            adr = rng.randrange(span)
            if rng.random() < 0.5:
                value, sel = rng.getrandbits(32), rng.randrange(16)
                await wb_write(ctx, bank.bus, adr, value, sel)
                model.write(adr, value, sel)
            else:
                assert await wb_read(ctx, bank.bus, adr) == model.read(adr), hex(adr)

    _run(bank, tb)


def test_bank_rejects_something_that_is_not_a_register_map():
    with pytest.raises(TypeError, match="regmap must be a RegisterMap, not 3"):
        RegisterBank(3)


def test_wishbone_signature_rejects_zero_address_width():
    with pytest.raises(ValueError, match="addr_width must be a positive integer, not 0"):
        wishbone_signature(0)


def _random_bus_inputs(ctx, bus, rng, addresses):
    """Drive one clock of random master signals (address from ``addresses``; cyc/stb random, so
    requests start whenever the bank is free)."""
    ctx.set(bus.adr, rng.choice(addresses)), ctx.set(bus.dat_w, rng.getrandbits(32))
    ctx.set(bus.sel, rng.randrange(16)), ctx.set(bus.we, rng.randrange(2))
    active = rng.randrange(2)
    ctx.set(bus.cyc, active), ctx.set(bus.stb, active)


def test_lookahead_port_shows_the_value_the_register_holds_in_the_next_cycle(regmap):
    rng = random.Random(5)
    bank = RegisterBank(regmap, lookahead=("APPLY_DELAY_CYCLES", "FILTER_CYCLES"))
    delay_adr = next(p.address for p in regmap.registers if p.name == "APPLY_DELAY_CYCLES")
    filter_adr = {p.axis: p.address for p in regmap.registers if p.name == "FILTER_CYCLES"}
    pairs = []

    async def tb(ctx):
        for _ in range(300):
            _random_bus_inputs(ctx, bank.bus, rng, [delay_adr, filter_adr[1], rng.randrange(64)])
            before = (ctx.get(bank.apply_delay_cycles_next), ctx.get(bank.filter_cycles_next[1]))
            await ctx.tick()
            pairs.append((before, (ctx.get(bank.apply_delay_cycles), ctx.get(bank.filter_cycles[1]))))

    _run(bank, tb)
    assert all(nxt == now for nxt, now in pairs)
    assert len({now[0] for _, now in pairs}) > 10  # the register did change, often


def test_lookahead_write_lanes_and_data_merged_into_the_register_give_the_next_value(regmap):
    rng = random.Random(6)
    bank = RegisterBank(regmap, lookahead=("APPLY_DELAY_CYCLES", "FILTER_CYCLES"))
    delay_adr = next(p.address for p in regmap.registers if p.name == "APPLY_DELAY_CYCLES")
    filter_adr = {p.axis: p.address for p in regmap.registers if p.name == "FILTER_CYCLES"}
    checks = []

    def merge(lanes, written, stored, n_lanes):
        mask = sum(0xFF << 8 * k for k in range(n_lanes) if lanes >> k & 1)
        return (written & mask) | (stored & ~mask)

    async def tb(ctx):
        for _ in range(300):
            _random_bus_inputs(ctx, bank.bus, rng, [delay_adr, filter_adr[1], rng.randrange(64)])
            delay = merge(
                ctx.get(bank.apply_delay_cycles_write_lanes),
                ctx.get(bank.apply_delay_cycles_write_data),
                ctx.get(bank.apply_delay_cycles),
                4,
            )
            filt = (
                merge(
                    ctx.get(bank.filter_cycles_write_lanes[1]),
                    ctx.get(bank.filter_cycles_write_data),
                    ctx.get(bank.filter_cycles[1]),
                    1,
                )
                & 0xFF
            )
            lanes_seen = ctx.get(bank.apply_delay_cycles_write_lanes)
            await ctx.tick()
            checks.append(
                (
                    (delay, filt),
                    (ctx.get(bank.apply_delay_cycles), ctx.get(bank.filter_cycles[1])),
                    lanes_seen,
                )
            )

    _run(bank, tb)
    assert all(merged == now for merged, now, _ in checks)
    assert len({lanes for *_, lanes in checks}) > 8  # many lane patterns were written


@pytest.mark.parametrize("name", ["STATUS", "TRIGGER", "NO_SUCH_REGISTER"])
def test_lookahead_of_a_register_that_is_not_rw_is_a_one_line_error(regmap, name):
    with pytest.raises(ValueError, match=rf"^lookahead needs RW register names, not '{name}'$"):
        RegisterBank(regmap, lookahead=(name,))


def test_lockable_registers_ignore_writes_and_flag_ro_write_while_lock_is_high(regmap):
    bank = RegisterBank(regmap)
    be = regmap.definition("BUS_ERROR")
    lockable = [r.name for r in regmap.definitions() if r.lockable]
    assert lockable == ["WATCHDOG_STROBES"]

    async def tb(ctx):
        for name in lockable:  # unlocked: an ordinary RW register
            await wb_write(ctx, bank.bus, regmap.address(name), 123)
            assert await wb_read(ctx, bank.bus, regmap.address(name)) == 123
        assert await wb_read(ctx, bank.bus, regmap.address("BUS_ERROR")) == 0
        ctx.set(bank.lock, 1)
        for name in lockable:
            await wb_write(ctx, bank.bus, regmap.address(name), 0)
            assert await wb_read(ctx, bank.bus, regmap.address(name)) == 123
        assert await wb_read(ctx, bank.bus, regmap.address("BUS_ERROR")) == be.field("ro_write").mask
        # other RW registers stay writable
        await wb_write(ctx, bank.bus, regmap.address("APPLY_DELAY_CYCLES"), 77)
        assert await wb_read(ctx, bank.bus, regmap.address("APPLY_DELAY_CYCLES")) == 77

    _run(bank, tb)
