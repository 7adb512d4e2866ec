"""hdl/model/ (event-driven ServoCore model) against the Amaranth simulation of ServoCore.

Both get the same stimulus: raw encoder and e-stop pin levels at given cycles, and Wishbone
requests at given cycles. The simulation side records every bus read (data at the ack) and every
change of the DAC, PWM, drive_enable and irq pins; the model side gives the same records from its
reads and output lists. They must be identical.
"""

import random

import pytest
from amaranth.sim import Simulator

from deltaservo.hdl.model import ServoCoreModel
from deltaservo.hdl.quadrature import FILTER_COPY_CYCLES, INDEX_LATCH_CYCLES
from deltaservo.hdl.regmap import BUS_ACCESS_CYCLES, WRITE_EFFECT_CYCLES, Access
from deltaservo.hdl.safety import WATCHDOG_STROBES_LATENCY_CYCLES
from deltaservo.hdl.top import ServoCore

CLK_PERIOD_S = 20e-9
QUAD_UP = [(0, 0), (1, 0), (1, 1), (0, 1)]  # A leads B: counts up


# ------------------------------------------------------------------------------ stimulus


class Stimulus:
    """A cycle-stamped list of pin and bus actions, addresses by name through the register map."""

    def __init__(self, regmap):
        self.rm = regmap
        self.pins = []  # (cycle, kind, axis, value...)
        self.bus = []  # (cycle, "r"|"w", addr, value, sel)
        self._bus_free = 1

    def encoder(self, cycle, axis, a, b, index=0):
        self.pins.append((cycle, "enc", axis, a, b, index))

    def estop(self, cycle, level):
        self.pins.append((cycle, "estop", 0, level))

    def _bus_at(self, cycle):
        cycle = max(cycle, self._bus_free)
        self._bus_free = cycle + BUS_ACCESS_CYCLES  # Wishbone classic: wait for the ack first
        return cycle

    def read(self, cycle, name=None, axis=None, *, addr=None):
        c = self._bus_at(cycle)
        self.bus.append((c, "r", self.rm.address(name, axis) if addr is None else addr, 0, 0xF))
        return c

    def write(self, cycle, name, value, axis=None, *, addr=None, sel=0xF):
        c = self._bus_at(cycle)
        self.bus.append(
            (c, "w", self.rm.address(name, axis) if addr is None else addr, value & 0xFFFFFFFF, sel)
        )
        return c

    def pulse(self, cycle, *fields, index_arm=0):
        trig = self.rm.definition("TRIGGER")
        value = sum(trig.field(f).mask for f in fields) | index_arm << trig.field("index_arm").lsb
        return self.write(cycle, "TRIGGER", value)

    def sweep(self, cycle):
        """Read every mapped register once; returns the cycle after the last request."""
        c = cycle
        for p in self.rm.registers:
            c = self.read(c, addr=p.address) + 2
        return c


def run_sim(core, stim, end):
    """Amaranth simulation: (reads, pin change records) for cycles 0 .. end - 1."""
    reads = []
    changes = {}
    period_fs = round(CLK_PERIOD_S * 1e15)
    actions = {}
    for act in stim.pins:
        actions.setdefault(act[0], []).append(act)
    for act in stim.bus:
        actions.setdefault(act[0], []).append(act)
        ack = act[0] + BUS_ACCESS_CYCLES - 1
        actions.setdefault(ack, []).append((ack, "ack", act[1], act[2]))
    n = core.n_axes
    watched = ["drive_enable_n", "irq"]
    if core.regmap.has_dac:
        watched += ["dac_sclk", "dac_sdin", "dac_sync_n", "dac_ldac_n"]
    if core.regmap.has_pwm:
        watched += ["pwm_h", "pwm_l", "pwm_dir"]
    sigs = [getattr(core, w) for w in watched]

    def cycle_now(ctx):
        # add_clock puts the first rising edge half a period in; edge k ends cycle k - 1
        now = ctx._engine.now
        return 0 if now < period_fs // 2 else (now - period_fs // 2) // period_fs + 1

    def monitor(name, sig):
        async def mon(ctx):
            rec = changes.setdefault(name, [(0, ctx.get(sig))])
            async for (v,) in ctx.changed(sig):
                c = cycle_now(ctx)
                if rec[-1][0] == c:  # a second change in the same clock: keep the settled value
                    rec.pop()
                    if rec and rec[-1][1] == v:
                        continue
                rec.append((c, v))

        return mon

    async def driver(ctx):
        bus = core.bus
        a = [0] * n
        b = [0] * n
        x = [0] * n
        cur = 0
        for cycle in sorted(actions):
            if cycle >= end:
                break
            if cycle > cur:
                await ctx.tick().repeat(cycle - cur)
                cur = cycle
            for act in sorted(actions[cycle], key=lambda e: e[1] != "ack"):
                kind = act[1]
                if kind == "ack":
                    assert ctx.get(bus.ack) == 1
                    if act[2] == "r":
                        reads.append((cycle - (BUS_ACCESS_CYCLES - 1), act[3], ctx.get(bus.dat_r)))
                    ctx.set(bus.cyc, 0), ctx.set(bus.stb, 0), ctx.set(bus.we, 0)
                elif kind in ("r", "w"):
                    _, _, adr, value, sel = act
                    ctx.set(bus.adr, adr), ctx.set(bus.we, kind == "w"), ctx.set(bus.dat_w, value)
                    ctx.set(bus.sel, sel), ctx.set(bus.cyc, 1), ctx.set(bus.stb, 1)
                elif kind == "enc":
                    _, _, axis, va, vb, vx = act
                    a[axis], b[axis], x[axis] = va, vb, vx
                    ctx.set(core.enc_a, sum(v << i for i, v in enumerate(a)))
                    ctx.set(core.enc_b, sum(v << i for i, v in enumerate(b)))
                    ctx.set(core.enc_index, sum(v << i for i, v in enumerate(x)))
                else:
                    ctx.set(core.estop_n, act[3])
        if end > cur:
            await ctx.tick().repeat(end - cur)

    sim = Simulator(core)
    sim.add_clock(CLK_PERIOD_S)
    sim.add_testbench(driver)
    for name, sig in zip(watched, sigs):
        sim.add_testbench(monitor(name, sig), background=True)
    sim.run()
    # the model logs the drive enable level (1 = on); the pin is active low
    changes["drive_enable"] = [(c, 1 - v) for c, v in changes.pop("drive_enable_n")]
    return reads, changes


def run_model(model, stim, end):
    """The model under the same stimulus: reads in the order they were issued."""
    events = [(act[0], 0, act) for act in stim.pins] + [(act[0], 1, act) for act in stim.bus]
    reads = []
    for cycle, _, act in sorted(events, key=lambda e: (e[0], e[1])):
        if cycle >= end:
            break
        kind = act[1]
        if kind == "enc":
            model.set_encoder(act[2], cycle, *act[3:])
        elif kind == "estop":
            model.set_estop(cycle, act[3])
        elif kind == "r":
            value = model.read(cycle, act[2])
            if cycle + BUS_ACCESS_CYCLES - 1 < end:  # the simulation records a read at its ack
                reads.append((cycle, act[2], value))
        else:
            model.write(cycle, act[2], act[3], act[4])
    model.advance(end)
    return reads


def dac_records_from_pins(changes, end, j=0):
    """Frames (sync fall cycle, 24-bit word) and LDAC fall cycles decoded from DAC j's pins."""
    levels = {}
    for k in ("sclk", "sdin", "sync_n", "ldac_n"):
        bit = []  # changes of bit j only (the pins of the other DACs share the vector)
        for c, v in changes["dac_" + k]:
            if not bit or bit[-1][1] != v >> j & 1:
                bit.append((c, v >> j & 1))
        levels[k] = bit

    def at(kind, cycle):
        v = None
        for c, lv in levels[kind]:
            if c > cycle:
                break
            v = lv
        return v

    frames, ldacs = [], []
    prev = 1
    for c, v in levels["sync_n"]:
        if prev == 1 and v == 0:
            start = c
        if prev == 0 and v == 1:
            falls = [fc for i, (fc, fv) in enumerate(levels["sclk"]) if fv == 0 and start <= fc < c]
            assert len(falls) == 24, (start, falls)
            word = 0
            for fc in falls:
                word = word << 1 | at("sdin", fc)
            frames.append((start, word))
        prev = v
    prev = 1
    for c, v in levels["ldac_n"]:
        if prev == 1 and v == 0:
            ldacs.append(c)
        prev = v
    return frames, ldacs


def compare(core, model, stim, end):
    sim_reads, changes = run_sim(core, stim, end)
    model_reads = run_model(model, stim, end)
    assert len(sim_reads) == len(model_reads)
    by_addr = core.regmap.by_address()
    for s, m in zip(sim_reads, model_reads):
        name = by_addr[s[1]].label if s[1] in by_addr else hex(s[1])
        assert s == m, f"read of {name} in cycle {s[0]}: sim {s[2]:#x}, model {m[2]:#x}"
    assert changes["drive_enable"] == model.drive_enable_changes
    assert changes["irq"] == model.irq_changes
    if core.regmap.has_dac:
        for j in range(model.n_dacs):
            frames, ldacs = dac_records_from_pins(changes, end, j)
            done = [f for f in model.dac_frames if f.dac == j and f.sync_cycle + 48 * 256 < end]
            assert frames[: len(done)] == [(f.sync_cycle, f.word) for f in done]
            assert ldacs == [u.ldac_cycle for u in model.dac_updates if u.dac == j and u.ldac_cycle < end]
    if core.regmap.has_pwm:
        pins = model.pwm_pins(end)
        sim_pins = merge_pwm(changes)
        assert sim_pins == pins
    return sim_reads, changes


def merge_pwm(changes):
    """(cycle, pwm_h, pwm_l, dir) at every cycle any of the three changes."""
    cycles = sorted({c for k in ("pwm_h", "pwm_l", "pwm_dir") for c, _ in changes[k]})
    out, vals = [], {}
    idx = dict.fromkeys(("pwm_h", "pwm_l", "pwm_dir"), 0)
    for c in cycles:
        for k in idx:
            lst = changes[k]
            while idx[k] < len(lst) and lst[idx[k]][0] <= c:
                vals[k] = lst[idx[k]][1]
                idx[k] += 1
        rec = (c, vals["pwm_h"], vals["pwm_l"], vals["pwm_dir"])
        if not out or out[-1][1:] != rec[1:]:
            out.append(rec)
    return out


# ------------------------------------------------------------------------------- tests


def test_reset_values_and_a_strobe_snapshot_match_the_simulation():
    core, model = ServoCore(n_axes=3), ServoCoreModel(n_axes=3)
    st = Stimulus(core.regmap)
    c = st.sweep(1)
    st.write(c, "SAMPLE_PERIOD_CYCLES", 200)
    st.write(c, "CONTROL", 1)
    for k in range(30):  # axis 1 counts up every 7 clocks
        st.encoder(300 + 7 * k, 1, *QUAD_UP[(k + 1) % 4])
    st.sweep(700)
    compare(core, model, st, 1200)


def encoder_stream(st, rng, axis, start, end, filter_cycles):
    """Random walk at up to the fastest rate the filter passes (edges n = max(filter, 1) apart),
    with glitches (levels held 1 .. n - 1 clocks), illegal double changes and index pulses of
    both accepted and rejected widths."""
    n = max(filter_cycles, 1)
    phase, t, up, index = 0, start, True, 0
    while True:
        r = rng.random()
        t += rng.randint(n, 3 * n + 4) if r < 0.8 else rng.randint(n, 200)
        if t >= end:
            return
        if rng.random() < 0.15:
            up = not up
        kind = rng.random()
        if kind < 0.06 and n > 1:  # glitch on A or B: out and back before the filter accepts
            a, b = QUAD_UP[phase]
            width = rng.randint(1, n - 1)
            if rng.random() < 0.5:
                st.encoder(t, axis, 1 - a, b, index)
            else:
                st.encoder(t, axis, a, 1 - b, index)
            t += width
            st.encoder(t, axis, a, b, index)
            continue
        if kind < 0.09:  # both phases at once: illegal
            phase = (phase + 2) % 4
        elif kind < 0.14:  # index pin toggles (pulses of random width)
            index ^= 1
        else:
            phase = (phase + (1 if up else -1)) % 4
        st.encoder(t, axis, *QUAD_UP[phase], index)


def random_traffic(st, rng, n_axes, end, period):
    """Firmware-like bus traffic once per sample period at random phases, plus bad accesses,
    config changes, irq acks, commits (some late, some skipped), clears and index arms."""
    rm = st.rm
    free = [a for a in range(1 << rm.addr_width) if a not in rm.by_address()]
    ro = [p for p in rm.registers if p.register.access is Access.RO]
    c = st.write(1, "SAMPLE_PERIOD_CYCLES", period)
    c = st.write(c, "APPLY_DELAY_CYCLES", rng.choice([0, rng.randint(1, period // 2), period - 3]))
    c = st.write(c, "WATCHDOG_STROBES", rng.choice([0, 3, 4]))
    if rm.has_dac:
        c = st.write(c, "DAC_SCLK_DIV", rng.randint(0, 1))
    if rm.has_pwm:
        c = st.write(c, "PWM_TOP_CYCLES", rng.randint(60, 140))
        c = st.write(c, "PWM_CONFIG", rng.randint(0, 1) | rng.randint(0, 4) << 8)
    c = st.write(c, "CONTROL", 1)
    while c < end - 200:
        c += rng.randint(period // 3, period)
        if rng.random() < 0.5:
            c = st.sweep(c)
        else:
            for name in ("SEQ", "STATUS", "APPLIED_SEQ"):
                c = st.read(c, name) + 2
            for axis in range(n_axes):
                c = st.read(c, "POSITION", axis) + 2
        for axis in range(n_axes):
            if rng.random() < 0.9:
                sel = 0xF if rng.random() < 0.85 else rng.randint(0, 15)
                c = st.write(c, "COMMAND", rng.randint(-32768, 32767), axis, sel=sel) + 2
        fields = [
            f
            for f, p in (
                ("irq_ack", 0.8),
                ("commit", 0.8),
                ("clear_faults", 0.15),
                ("clear_enc_errors", 0.08),
            )
            if rng.random() < p
        ]
        arm = rng.randint(0, (1 << n_axes) - 1) if rng.random() < 0.15 else 0
        c = st.pulse(c + rng.randint(0, 40), *fields, index_arm=arm) + 2
        x = rng.random()
        if x < 0.05:
            c = st.read(c, addr=rng.choice(free)) + 2
        elif x < 0.10:
            c = st.write(c, None, rng.getrandbits(32), addr=rng.choice(free)) + 2
        elif x < 0.15:
            c = st.write(c, None, rng.getrandbits(32), addr=rng.choice(ro).address) + 2
        elif x < 0.20:
            c = st.write(c, "BUS_ERROR", rng.randint(0, 7)) + 2
        elif x < 0.24:
            c = st.write(c, "APPLY_DELAY_CYCLES", rng.choice([0, rng.randint(1, period - 10)])) + 2
        elif x < 0.27:
            c = st.write(c, "SAMPLE_PERIOD_CYCLES", rng.randint(period - 100, period + 100)) + 2
        elif x < 0.30:
            c = st.write(c, "WATCHDOG_STROBES", rng.choice([0, 1, 2, 5])) + 2
        elif x < 0.33:
            c = st.write(c, "FILTER_CYCLES", rng.randint(0, 6), rng.randrange(n_axes)) + 2
        elif x < 0.35:
            c = st.write(c, "CONTROL", 0)
            c = st.write(c + rng.randint(0, 300), "CONTROL", 1) + 2
        elif x < 0.38 and rm.has_pwm:
            c = st.write(c, "PWM_TOP_CYCLES", rng.choice([0, rng.randint(30, 150)])) + 2
        elif x < 0.41 and rm.has_pwm:
            c = st.write(c, "PWM_CONFIG", rng.randint(0, 1) | rng.randint(0, 6) << 8) + 2
        elif x < 0.43 and rm.has_dac:
            c = st.write(c, "DAC_SCLK_DIV", rng.randint(0, 2)) + 2


def random_stimulus(core, seed, end, period):
    rng = random.Random(seed)
    st = Stimulus(core.regmap)
    n = core.n_axes
    for axis in range(n):
        a, b = QUAD_UP[rng.randrange(4)]
        st.encoder(0, axis, a, b, rng.randint(0, 1))
    for axis in range(n):
        # the default filter (3) holds until the traffic changes it; streams use 1..3 clocks
        encoder_stream(st, rng, axis, rng.randint(1, 50), end, rng.randint(1, 3))
    for _ in range(rng.randint(0, 2)):
        t0 = rng.randint(100, end - 100)
        st.estop(t0, 0)
        st.estop(t0 + rng.choice([1, 2, 5, rng.randint(10, 2000)]), 1)
    random_traffic(st, rng, n, end, period)
    return st


@pytest.mark.parametrize("seed", range(3))
def test_seeded_random_stimulus_gives_identical_reads_and_pins(seed):
    core, model = ServoCore(n_axes=3), ServoCoreModel(n_axes=3)
    st = random_stimulus(core, seed, 10000, period=random.Random(seed).randint(400, 700))
    compare(core, model, st, 10000)


@pytest.mark.parametrize("n_axes, output, seed", [(5, "dac", 10), (2, "pwm", 11)])
def test_other_builds_two_dacs_or_pwm_only_match_under_random_stimulus(n_axes, output, seed):
    core, model = ServoCore(n_axes=n_axes, output=output), ServoCoreModel(n_axes=n_axes, output=output)
    st = random_stimulus(core, seed, 5000, period=450)
    compare(core, model, st, 5000)


def test_a_new_apply_delay_is_in_force_one_clock_after_it_reads_back():
    """A commit is pending when APPLY_DELAY_CYCLES drops from 150 to 60, the register holding 60
    from phase 59 (lead 1) or phase 60 (lead 0) of the period: the core uses a new delay from
    APPLY_DELAY_LATENCY_CYCLES = 1 clock later, so with lead 0 phase 60 is missed and the set is
    applied one period later. The model must follow clock for clock."""
    applied_seq = {}
    for lead in (1, 0):
        core, model = ServoCore(n_axes=3), ServoCoreModel(n_axes=3)
        st = Stimulus(core.regmap)
        c = st.write(1, "SAMPLE_PERIOD_CYCLES", 200)
        c = st.write(c, "APPLY_DELAY_CYCLES", 150)
        c = st.write(c, "WATCHDOG_STROBES", 0)
        w = st.write(c, "CONTROL", 1)
        strobe = w + WRITE_EFFECT_CYCLES + 200  # the second strobe
        st.pulse(strobe + 10, "commit")
        st.write(strobe + 60 - lead - WRITE_EFFECT_CYCLES, "APPLY_DELAY_CYCLES", 60)
        st.read(strobe + 400, "APPLIED_SEQ")
        reads, _ = compare(core, model, st, strobe + 500)
        applied_seq[lead] = reads[-1][2]
    assert applied_seq[0] == applied_seq[1] + 1


def test_a_lowered_watchdog_limit_trips_one_clock_after_it_reads_back():
    """No commit ever: 5 empty periods have ended when WATCHDOG_STROBES drops from 50 to 3. The
    register holds 3 from write + WRITE_EFFECT_CYCLES, the watchdog uses it
    WATCHDOG_STROBES_LATENCY_CYCLES later, and STATUS.safe rises in that cycle (fault_watchdog
    one cycle later, so a read there shows safe without the flag). The model must follow clock
    for clock. The drive enable stays off throughout: nothing armed it."""
    core, model = ServoCore(n_axes=3), ServoCoreModel(n_axes=3)
    st = Stimulus(core.regmap)
    c = st.write(1, "SAMPLE_PERIOD_CYCLES", 100)
    c = st.write(c, "WATCHDOG_STROBES", 50)
    w = st.write(c, "CONTROL", 1)
    lowered = w + 650
    st.read(lowered - BUS_ACCESS_CYCLES, "STATUS")
    st.write(lowered, "WATCHDOG_STROBES", 3)
    trip = lowered + WRITE_EFFECT_CYCLES + WATCHDOG_STROBES_LATENCY_CYCLES
    st.read(trip, "STATUS")
    reads, _ = compare(core, model, st, lowered + 100)
    fs = core.regmap.definition("STATUS")
    bits = [
        tuple((v & fs.field(f).mask) >> fs.field(f).lsb for f in ("safe", "fault_watchdog"))
        for _, _, v in reads[-2:]
    ]
    assert bits == [(0, 0), (1, 0)]
    assert model.drive_enable_changes == [(0, 0)]


def test_index_rise_in_the_arm_pulse_clock_is_not_latched_but_one_clock_later_is():
    """Default filter 3: a raw index rise in cycle r reaches the latch logic in cycle r + 5
    (2 synchroniser + 3 filter clocks, then the decode register). The TRIGGER write in cycle w
    pulses index_arm in p = w + WRITE_EFFECT_CYCLES. Rises at p - 6, p - 5, p - 4 on axes 0, 1, 2:
    before the arm (not armed yet), in the arm clock (arm wins, not latched), after it (latched)."""
    core, model = ServoCore(n_axes=3), ServoCoreModel(n_axes=3)
    st = Stimulus(core.regmap)
    c = st.write(1, "SAMPLE_PERIOD_CYCLES", 150)
    c = st.write(c, "WATCHDOG_STROBES", 0)
    c = st.write(c, "CONTROL", 1)
    w = 400
    for axis in range(3):
        st.encoder(w + WRITE_EFFECT_CYCLES - 6 + axis, axis, 0, 0, 1)
    st.pulse(w, index_arm=0b111)
    c = w + 200
    for axis in range(3):
        c = st.read(c, "ENC_STATUS", axis) + 2
    reads, _ = compare(core, model, st, 800)
    f = core.regmap.definition("ENC_STATUS")
    latched = [(v & f.field("index_latched").mask) >> f.field("index_latched").lsb for _, _, v in reads]
    assert latched == [0, 0, 1]


def test_a_strobe_between_disarm_and_latch_snapshots_neither_flag():
    """Default filter 3: a raw index rise in cycle r disarms from r + 6 and shows index_latched
    from r + 6 + INDEX_LATCH_CYCLES. Rises at s - 7, s - 6, s - 5 before a strobe in cycle s
    (axes 0, 1, 2): the snapshot shows (armed, latched) = (0, 1), (0, 0), (1, 0)."""
    core, model = ServoCore(n_axes=3), ServoCoreModel(n_axes=3)
    st = Stimulus(core.regmap)
    c = st.write(1, "SAMPLE_PERIOD_CYCLES", 300)
    c = st.write(c, "WATCHDOG_STROBES", 0)
    c = st.pulse(c, index_arm=0b111)
    w = st.write(c, "CONTROL", 1)
    strobe = w + WRITE_EFFECT_CYCLES + 300  # the second strobe
    for axis in range(3):
        st.encoder(strobe - 7 + axis, axis, 0, 0, 1)
    c = strobe + 20
    for axis in range(3):
        c = st.read(c, "ENC_STATUS", axis) + 2
    reads, _ = compare(core, model, st, c + 10)
    f = core.regmap.definition("ENC_STATUS")
    bits = [
        tuple((v & f.field(n).mask) >> f.field(n).lsb for n in ("index_armed", "index_latched"))
        for _, _, v in reads
    ]
    assert INDEX_LATCH_CYCLES == 1
    assert bits == [(0, 1), (0, 0), (1, 0)]


def test_lowering_the_filter_accepts_a_pending_level_when_the_new_value_takes_effect():
    """A with filter 200 is pending for ~100 clocks when FILTER_CYCLES drops to 2: the level is
    accepted in the first clock the filter uses the new value (the run is already longer): the
    register holds it from write + WRITE_EFFECT_CYCLES, the filter from FILTER_COPY_CYCLES later,
    so the level's age at the next strobe (CONTROL write + WRITE_EFFECT_CYCLES) is
    strobe - (write + WRITE_EFFECT_CYCLES + FILTER_COPY_CYCLES) - 2."""
    core, model = ServoCore(n_axes=3), ServoCoreModel(n_axes=3)
    st = Stimulus(core.regmap)
    c = st.write(1, "SAMPLE_PERIOD_CYCLES", 600)
    c = st.write(c, "WATCHDOG_STROBES", 0)
    c = st.write(c, "FILTER_CYCLES", 200, 0)
    st.encoder(100, 0, 1, 0)
    w = st.write(200, "FILTER_CYCLES", 2, 0)
    c = st.write(w + 20, "CONTROL", 1)  # strobe in cycle c + WRITE_EFFECT_CYCLES
    st.read(c + 50, "POSITION", 0)
    st.read(c + 52, "EDGE_AGE_CYCLES", 0)
    reads, _ = compare(core, model, st, c + 100)
    strobe = c + WRITE_EFFECT_CYCLES
    assert [v for _, _, v in reads] == [1, strobe - (w + WRITE_EFFECT_CYCLES + FILTER_COPY_CYCLES) - 2]


def glitchy_events(rng, n_events):
    t, out, phase = 10, [], 0  # after the config writes
    for _ in range(n_events):
        t += rng.choice([1, 1, 2, 3, 4, 6, 9, 30])
        r = rng.random()
        phase = (phase + (2 if r < 0.1 else 1 if r < 0.6 else -1)) % 4
        out.append((t, *QUAD_UP[phase], int(rng.random() < 0.3)))
    return out


def test_array_input_and_single_events_give_identical_snapshots():
    """The array path (clean-edge prefix sums) and event-by-event input agree, on streams mixing
    clean edges, glitches, illegal steps and index changes, across filter changes."""
    rng = random.Random(5)
    models = [ServoCoreModel(n_axes=3) for _ in range(2)]
    streams = [glitchy_events(rng, 3000) for _ in range(3)]
    rm = models[0].regmap
    for m in models:
        m.write(1, rm.address("SAMPLE_PERIOD_CYCLES"), 97)
        m.write(1 + BUS_ACCESS_CYCLES, rm.address("WATCHDOG_STROBES"), 0)
        m.write(1 + 2 * BUS_ACCESS_CYCLES, rm.address("CONTROL"), 1)
    snaps = [[], []]
    end = max(ev[-1][0] for ev in streams) + 50
    filters = {c: (c // 1000 % 3, rng.randint(0, 8)) for c in range(1000, end, 1000)}
    for k, m in enumerate(models):
        for start in range(0, end, 200):  # feed 200 clocks of input, then read in them
            for axis, ev in enumerate(streams):
                part = [e for e in ev if start <= e[0] < start + 200]
                if k == 0:
                    for e in part:
                        m.set_encoder(axis, *e)
                elif part:
                    m.add_encoder_arrays(axis, *zip(*part))
            snaps[k].append(
                [m.read(start + 30 + BUS_ACCESS_CYCLES * i, p.address) for i, p in enumerate(rm.registers)]
            )
            if start in filters:
                axis, value = filters[start]
                m.write(start + 190, rm.address("FILTER_CYCLES", axis), value)
    assert snaps[0] == snaps[1]
    assert any(s[rm.registers.index(rm.get("ENC_ERRORS", 0))] for s in snaps[0])


@pytest.mark.parametrize(
    "call, message",
    [
        (
            lambda m: m.write(10, 0, 0) or m.read(11, 0),
            f"bus request cycle must be an integer >= {10 + BUS_ACCESS_CYCLES}, not 11",
        ),
        (
            lambda m: m.advance(50) or m.set_encoder(0, 49, 1, 0),
            "encoder event cycle must be an integer >= 50, not 49",
        ),
        (
            lambda m: m.add_encoder_arrays(1, [5, 5], [1, 0], [0, 0]),
            "encoder event cycles must increase from 6 on, not 5",
        ),
        (lambda m: m.set_encoder(3, 10, 1, 0), "axis must be in 0..2, not 3"),
        (lambda m: m.advance(20) or m.set_estop(19, 0), "estop cycle must be an integer >= 20, not 19"),
    ],
)
def test_inputs_out_of_time_order_raise_one_line_value_errors(call, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        call(ServoCoreModel(n_axes=3))
