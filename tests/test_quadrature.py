"""Amaranth-simulator tests of `hdl/quadrature.py`, checked against a pure-Python reference decoder."""

import math
import random

import pytest
from amaranth.hdl import Fragment
from amaranth.sim import Simulator

from deltaservo.hdl.quadrature import FILTER_COPY_CYCLES, INDEX_LATCH_CYCLES, SETTLE_CYCLES, QuadratureDecoder

INPUTS = ("a", "b", "index", "filter_cycles", "index_arm", "clear")
PULSES = ("index_arm", "clear")
OUTPUTS = (
    "position",
    "illegal_count",
    "glitch_count",
    "illegal_flag",
    "glitch_flag",
    "index_armed",
    "index_latched",
    "index_position",
    "edge_period_cycles",
    "edge_age_cycles",
    "direction",
)

# Gray-code phase of (A, B); A leading B walks 0 -> 1 -> 2 -> 3 -> 0 (counting up).
PHASE = {(0, 0): 0, (1, 0): 1, (1, 1): 2, (0, 1): 3}
STATE = {phase: ab for ab, phase in PHASE.items()}


def wrap_signed(value, width):
    value &= (1 << width) - 1
    return value - (1 << width) if value >> (width - 1) else value


class ReferenceDecoder:
    """Clock-by-clock behavioural model: `step()` takes the inputs present during one clock and
    returns the outputs as they read after that clock's rising edge."""

    def __init__(self, position_width=32, timer_width=32, error_count_width=16):
        self.pw, self.tw, self.cw = position_width, timer_width, error_count_width
        self.stage1 = (0, 0, 0)
        self.stage2 = (0, 0, 0)
        self.clocks = 0
        self.accepted = [0, 0, 0]
        self.run_length = [0, 0, 0]  # consecutive clocks a differing level has been seen
        self.count = 0  # unbounded; wrapped only on output
        self.illegal = self.glitches = 0
        self.illegal_flag = self.glitch_flag = 0
        self.armed = self.latched = 0
        self.index_count = 0
        self.capture = None  # count copied to index_position on the next clock
        self.last_edge_clock = 0  # clock at which the last counted edge was registered (or reset)
        self.edges = 0
        self.period = 0
        self.up = 0
        self.events = (0, 0, False)  # (phase delta, glitches, index rise) awaiting the decoder
        self.filter_inputs = [0] * FILTER_COPY_CYCLES  # the filter length inputs it has yet to use

    def step(self, a, b, index, filter_cycles, index_arm=0, clear=0):
        self.clocks += 1
        seen = self.stage2
        self.stage2, self.stage1 = self.stage1, (a, b, index)
        old = list(self.accepted)
        glitches = 0
        self.filter_inputs.append(filter_cycles)
        filter_cycles = self.filter_inputs.pop(0)  # as presented FILTER_COPY_CYCLES clocks ago
        if self.clocks <= SETTLE_CYCLES:  # load the pin levels, no events
            self.accepted = old = list(seen)
        else:
            for k in range(3):
                if seen[k] != self.accepted[k]:
                    self.run_length[k] += 1
                    if self.run_length[k] >= max(filter_cycles, 1):
                        self.accepted[k] = seen[k]
                        self.run_length[k] = 0
                else:
                    glitches += self.run_length[k] > 0
                    self.run_length[k] = 0
        new_events = (
            (PHASE[tuple(self.accepted[:2])] - PHASE[tuple(old[:2])]) % 4,
            glitches,
            old[2] == 0 and self.accepted[2] == 1,
        )
        # the hardware registers the filter's events and acts on them one clock later
        (delta, glitches, index_rise), self.events = self.events, new_events
        if delta in (1, 3):
            self.up = int(delta == 1)
            self.count += 1 if delta == 1 else -1
            if self.edges:
                self.period = self.clocks - self.last_edge_clock
            self.edges += 1
            self.last_edge_clock = self.clocks
        illegal = int(delta == 2)
        if clear:
            self.illegal = self.glitches = 0
            self.illegal_flag = self.glitch_flag = 0
        self.illegal = min(self.illegal + illegal, (1 << self.cw) - 1)
        self.glitches = min(self.glitches + glitches, (1 << self.cw) - 1)
        self.illegal_flag |= illegal
        self.glitch_flag |= glitches > 0
        # the accepted index edge disarms; the next clock copies the count and sets the flag,
        # unless an arm comes in that clock (it still wins over the flag)
        capture, self.capture = self.capture, None
        if capture is not None:
            self.index_count = capture
        if index_arm:
            self.armed, self.latched = 1, 0
        else:
            if capture is not None:
                self.latched = 1
            if self.armed and index_rise:
                self.armed, self.capture = 0, self.count
        return self.outputs()

    def outputs(self):
        timer_max = (1 << self.tw) - 1
        return {
            "position": wrap_signed(self.count, self.pw),
            "illegal_count": self.illegal,
            "glitch_count": self.glitches,
            "illegal_flag": self.illegal_flag,
            "glitch_flag": int(self.glitch_flag),
            "index_armed": self.armed,
            "index_latched": self.latched,
            "index_position": wrap_signed(self.index_count, self.pw),
            "edge_period_cycles": min(self.period, timer_max),
            "edge_age_cycles": min(self.clocks - self.last_edge_clock, timer_max),
            "direction": self.up,
        }


# --- stimulus helpers: a stimulus is a list of per-clock input dicts -------------------------------


def hold(cycles, a=0, b=0, index=0, filter_cycles=0, **pulses):
    """`cycles` clocks of constant pins; pulses (index_arm, clear) only on the first clock."""
    rows = []
    for i in range(cycles):
        row = dict(a=a, b=b, index=index, filter_cycles=filter_cycles, index_arm=0, clear=0)
        if i == 0:
            row.update(pulses)
        rows.append(row)
    return rows


def quadrature(steps, spacing_cycles, filter_cycles=0, phase=0, index=0):
    """Walk `steps` (+1/-1 each) from Gray phase `phase`, one edge every `spacing_cycles` clocks.
    Returns (rows, final phase)."""
    rows = []
    for direction in steps:
        phase = (phase + direction) % 4
        a, b = STATE[phase]
        rows += hold(spacing_cycles, a, b, index, filter_cycles)
    return rows, phase


def simulate(dut, stimulus):
    """Drive `stimulus` into `dut`; return the outputs read after every clock."""
    records = []

    async def testbench(ctx):
        for row in stimulus:
            for name in INPUTS:
                ctx.set(getattr(dut, name), row[name])
            await ctx.tick()
            records.append({name: ctx.get(getattr(dut, name)) for name in OUTPUTS})

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    return records


def reference(stimulus, **widths):
    model = ReferenceDecoder(**widths)
    return [model.step(**row) for row in stimulus]


def check_against_reference(stimulus, **widths):
    got = simulate(
        QuadratureDecoder(
            widths.get("position_width", 32), **{k: v for k, v in widths.items() if k != "position_width"}
        ),
        stimulus,
    )
    want = reference(stimulus, **widths)
    for clock, (g, w) in enumerate(zip(got, want)):
        assert g == w, f"clock {clock}: inputs {stimulus[clock]}, hardware {g}, model {w}"
    return got


START = hold(SETTLE_CYCLES + 2)  # reset settling plus the synchroniser, pins at rest (0, 0)


# --- construction ---------------------------------------------------------------------------------


def test_default_ports_have_the_contract_widths():
    dut = QuadratureDecoder()
    signed_32 = {"position", "index_position"}
    widths = {
        "a": 1,
        "b": 1,
        "index": 1,
        "filter_cycles": 8,
        "index_arm": 1,
        "clear": 1,
        "position": 32,
        "illegal_count": 16,
        "glitch_count": 16,
        "illegal_flag": 1,
        "glitch_flag": 1,
        "index_armed": 1,
        "index_latched": 1,
        "index_position": 32,
        "edge_period_cycles": 32,
        "edge_age_cycles": 32,
        "direction": 1,
    }
    assert set(dut.signature.members) == set(widths)
    for name, width in widths.items():
        shape = getattr(dut, name).shape()
        assert (shape.width, shape.signed) == (width, name in signed_32), name
    Fragment.get(dut, None)  # and it elaborates


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"position_width": 1}, "position_width must be an integer >= 2, not 1"),
        ({"position_width": "32"}, "position_width must be an integer >= 2, not '32'"),
        ({"position_width": True}, "position_width must be an integer >= 2, not True"),
        ({"timer_width": 0}, "timer_width must be an integer >= 2, not 0"),
        ({"error_count_width": -3}, "error_count_width must be an integer >= 2, not -3"),
    ],
)
def test_bad_widths_raise_value_error_naming_the_value(kwargs, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        QuadratureDecoder(**kwargs)


# --- latency and rate -----------------------------------------------------------------------------


@pytest.mark.parametrize("filter_cycles", [0, 1, 2, 5])
def test_pin_to_position_latency_is_three_plus_filter_clocks(filter_cycles):
    stimulus = hold(SETTLE_CYCLES + 2, filter_cycles=filter_cycles)
    stimulus += hold(20, a=1, filter_cycles=filter_cycles)
    got = check_against_reference(stimulus)
    first_edge = SETTLE_CYCLES + 2  # index of the first clock that samples a = 1
    changed = next(i for i, r in enumerate(got) if r["position"] != 0)
    # records[i] is read after edge i + 1; the sampling edge is edge first_edge + 1
    assert changed - first_edge + 1 == 3 + max(filter_cycles, 1)
    assert got[changed]["position"] == 1


@pytest.mark.parametrize("filter_cycles", [0, 1, 2, 3, 4, 7, 8])
def test_counts_without_loss_at_the_maximum_rate_the_filter_allows(filter_cycles):
    # Constant direction: each phase holds a level for 2 * spacing >= max(filter_cycles, 1) clocks,
    # so edges may come every ceil(filter_cycles / 2) clocks. At a reversal the phase that moved
    # last moves back, so that one level lasts only the reversal gap: it needs max(filter_cycles, 1).
    n = max(filter_cycles, 1)
    spacing = max(1, math.ceil(filter_cycles / 2))
    up, phase = quadrature([+1] * 40, spacing, filter_cycles)
    up += hold(n - spacing, *STATE[phase], filter_cycles=filter_cycles)
    down, _ = quadrature([-1] * 40, spacing, filter_cycles, phase)
    stimulus = START + up + down + hold(16, filter_cycles=filter_cycles)
    got = check_against_reference(stimulus)
    peak = max(r["position"] for r in got)
    assert (peak, got[-1]["position"]) == (40, 0)
    assert (got[-1]["glitch_count"], got[-1]["illegal_count"]) == (0, 0)
    # at full speed the period equals the spacing: one edge every `spacing` clocks
    assert got[len(START) + 8 * spacing]["edge_period_cycles"] == spacing


@pytest.mark.parametrize("filter_cycles", [2, 3, 8])
def test_reversal_gap_one_clock_shorter_than_filter_loses_the_reversal_and_counts_a_glitch(filter_cycles):
    up, phase = quadrature([+1] * 4, filter_cycles, filter_cycles)
    up = up[:-1]  # last up level held filter_cycles - 1 clocks
    down, _ = quadrature([-1] * 4, filter_cycles, filter_cycles, phase)
    got = check_against_reference(START + up + down + hold(12, filter_cycles=filter_cycles))
    assert max(r["position"] for r in got) == 3  # the fourth edge never passed the filter
    assert (got[-1]["position"], got[-1]["glitch_count"]) == (0, 1)


@pytest.mark.parametrize("filter_cycles", [2, 3, 8])
def test_level_one_clock_shorter_than_filter_is_rejected_and_counted(filter_cycles):
    n = filter_cycles
    stimulus = START + hold(n - 1, a=1, filter_cycles=n) + hold(n + 4, filter_cycles=n)
    stimulus += hold(n, a=1, filter_cycles=n) + hold(n + 4, filter_cycles=n)
    got = check_against_reference(stimulus)
    short_end = len(START) + 2 * n + 3
    assert got[short_end]["glitch_count"] == 1 and got[short_end]["glitch_flag"] == 1
    assert all(r["position"] == 0 for r in got[: short_end + 1])
    # the pulse of exactly n clocks passes: up then back down
    assert max(r["position"] for r in got) == 1
    assert (got[-1]["position"], got[-1]["glitch_count"]) == (0, 1)


def test_direction_reversal_counts_down_and_sets_direction():
    up, phase = quadrature([+1] * 5, 3)
    down, _ = quadrature([-1] * 7, 3, phase=phase)
    got = check_against_reference(START + up + down + hold(6, *STATE[(phase - 7) % 4]))
    positions = [r["position"] for r in got]
    changes = [p for i, p in enumerate(positions) if i == 0 or p != positions[i - 1]]
    assert changes == [0, 1, 2, 3, 4, 5, 4, 3, 2, 1, 0, -1, -2]
    first_down = positions.index(4, positions.index(5))
    assert got[first_down - 1]["direction"] == 1 and got[first_down]["direction"] == 0


# --- errors ---------------------------------------------------------------------------------------


def test_both_phases_changing_together_is_counted_illegal_not_motion():
    stimulus = START + hold(6, a=1, b=1)  # 00 -> 11: illegal
    stimulus += hold(6, a=0, b=1)  # 11 -> 01: legal step up from the new state
    stimulus += hold(6, a=1, b=0)  # 01 -> 10: illegal again
    got = check_against_reference(stimulus)
    after_first = got[len(START) + 5]
    assert (after_first["position"], after_first["illegal_count"], after_first["illegal_flag"]) == (0, 1, 1)
    assert after_first["edge_age_cycles"] == len(START) + 6  # no motion: still time since reset
    assert after_first["edge_period_cycles"] == 0
    assert (got[-1]["position"], got[-1]["illegal_count"]) == (1, 2)


def test_clear_zeroes_counters_and_flags_but_keeps_an_event_in_the_same_clock():
    stimulus = START + hold(2, a=1, filter_cycles=4) + hold(4, filter_cycles=4)  # one glitch
    stimulus += hold(4, a=1, b=1) + hold(4, filter_cycles=0)  # two illegals
    got_before = check_against_reference(stimulus)[-1]
    assert (got_before["glitch_count"], got_before["illegal_count"]) == (1, 2)
    # clear alone
    cleared = check_against_reference(stimulus + hold(3, clear=1))[-1]
    assert (
        cleared["glitch_count"],
        cleared["illegal_count"],
        cleared["glitch_flag"],
        cleared["illegal_flag"],
    ) == (0, 0, 0, 0)
    # clear on the very clock edge that registers an illegal transition
    racing = stimulus + hold(8, a=1, b=1)
    counts = [r["illegal_count"] for r in check_against_reference(racing)]
    edge = counts.index(3)
    racing[edge]["clear"] = 1
    got = check_against_reference(racing)
    assert got[edge - 1]["illegal_count"] == 2
    assert (got[edge]["illegal_count"], got[edge]["illegal_flag"], got[edge]["glitch_count"]) == (1, 1, 0)


def test_error_counters_saturate_at_all_ones():
    stimulus = list(START)
    for _ in range(5):
        stimulus += hold(1, a=1, b=1, index=1, filter_cycles=3) + hold(4, filter_cycles=3)
    for _ in range(5):
        stimulus += hold(4, a=1, b=1) + hold(4)
    got = check_against_reference(stimulus, error_count_width=3)
    assert got[-1]["glitch_count"] == 7 and got[-1]["illegal_count"] == 7
    assert got[len(START) + 4]["glitch_count"] == 3  # A, B and index glitch in the same clock


def test_encoder_resting_at_any_state_after_reset_counts_nothing():
    for a, b, index in [(1, 1, 1), (1, 0, 0), (0, 1, 1)]:
        got = check_against_reference(hold(1, a, b, index, index_arm=1) + hold(12, a, b, index))
        assert got[-1]["position"] == 0 and got[-1]["illegal_count"] == 0
        assert got[-1]["index_armed"] == 1 and got[-1]["index_latched"] == 0


# --- wrap -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("position_width", [4, 8])
def test_position_wraps_from_max_positive_to_min_negative(position_width):
    top = (1 << (position_width - 1)) - 1
    up, phase = quadrature([+1] * (top + 3), 1)
    down, _ = quadrature([-1] * (top + 6), 1, phase=phase)
    got = check_against_reference(
        START + up + down + hold(6, *STATE[(phase - top - 6) % 4]), position_width=position_width
    )
    positions = [r["position"] for r in got]
    wrap = positions.index(top)
    assert positions[wrap + 1] == -top - 1  # 0b0111..1 + 1 = 0b1000..0
    assert positions[-1] == wrap_signed(-3, position_width)


def test_default_width_wraps_down_through_zero_and_presets_near_int32_max_wrap_up():
    dut = QuadratureDecoder()
    records = []

    async def testbench(ctx):
        for _ in range(SETTLE_CYCLES + 2):
            await ctx.tick()
        # Testbench-only fault injection: overwrite the position register's state.
        ctx.set(dut.position, 0x7FFF_FFFE)
        for phase in [1, 2, 3, 0, 1]:
            a, b = STATE[phase]
            ctx.set(dut.a, a)
            ctx.set(dut.b, b)
            await ctx.tick()
            records.append(ctx.get(dut.position))
        for _ in range(4):
            await ctx.tick()
            records.append(ctx.get(dut.position))

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    distinct = [v for i, v in enumerate(records) if i == 0 or v != records[i - 1]]
    assert distinct == [0x7FFF_FFFE, 0x7FFF_FFFF, -0x8000_0000, -0x7FFF_FFFF, -0x7FFF_FFFE, -0x7FFF_FFFD]

    down, _ = quadrature([-1] * 3, 2)
    got = check_against_reference(START + down + hold(6, *STATE[1]))
    assert got[-1]["position"] == -3
    assert got[-1]["position"] & 0xFFFF_FFFF == 0xFFFF_FFFD


# --- index ----------------------------------------------------------------------------------------


def test_index_latches_position_once_when_armed_and_stays_latched_until_rearmed():
    rows, phase = quadrature([+1] * 6, 3)
    stimulus = START + hold(4, index=1) + hold(4)  # unarmed index pulse: ignored
    stimulus += hold(1, index_arm=1) + rows
    stimulus += hold(6, *STATE[phase], index=1) + hold(3, *STATE[phase])  # latched at 6
    more, phase2 = quadrature([-1] * 2, 3, phase=phase)
    stimulus += more + hold(6, *STATE[phase2], index=1) + hold(3, *STATE[phase2])  # not re-latched
    got = check_against_reference(stimulus)
    assert all(r["index_latched"] == 0 for r in got[: len(START) + 9])
    final = got[-1]
    assert (final["index_latched"], final["index_armed"], final["index_position"]) == (1, 0, 6)
    assert final["position"] == 4
    rearmed = check_against_reference(stimulus + hold(2, *STATE[phase2], index_arm=1))[-1]
    assert (rearmed["index_latched"], rearmed["index_armed"], rearmed["index_position"]) == (0, 1, 6)


def test_index_edge_with_a_count_edge_in_the_same_clock_latches_the_new_position():
    stimulus = START + hold(1, index_arm=1) + hold(6, a=1, index=1) + hold(4, a=1)
    got = check_against_reference(stimulus)
    assert got[-1]["index_position"] == 1 and got[-1]["index_latched"] == 1


def test_index_latched_rises_one_clock_after_armed_falls_and_an_arm_in_between_keeps_it_low():
    # got[c]: the outputs after the clock edge that ends row c of the stimulus
    stimulus = START + hold(1, index_arm=1) + hold(3, a=1) + hold(9, a=1, index=1)
    got = check_against_reference(stimulus)
    fall = next(c for c in range(len(START) + 1, len(got)) if not got[c]["index_armed"])
    rise = next(c for c in range(len(got)) if got[c]["index_latched"])
    assert rise == fall + INDEX_LATCH_CYCLES == fall + 1
    assert got[rise - 1]["index_position"] == 0 and got[rise]["index_position"] == 1
    # an arm in row fall + 1 (its edge would raise the flag): armed again, flag low, position loaded
    rearmed = [dict(row, index_arm=row["index_arm"] | (c == fall + 1)) for c, row in enumerate(stimulus)]
    got = check_against_reference(rearmed)
    assert not any(r["index_latched"] for r in got)
    assert (got[-1]["index_armed"], got[-1]["index_position"]) == (1, 1)


def test_index_glitch_shorter_than_filter_is_rejected_and_counted():
    stimulus = START + hold(1, index_arm=1, filter_cycles=4) + hold(3, index=1, filter_cycles=4)
    stimulus += hold(8, filter_cycles=4)
    got = check_against_reference(stimulus)
    assert (got[-1]["index_latched"], got[-1]["index_armed"], got[-1]["glitch_count"]) == (0, 1, 1)


# --- edge timing ----------------------------------------------------------------------------------


def test_edge_period_is_the_spacing_of_the_last_two_edges_and_age_counts_from_the_last():
    gaps = [3, 7, 12, 5, 1, 9]
    stimulus, phase = list(START), 0
    for gap in gaps:
        phase = (phase + 1) % 4
        stimulus += hold(gap, *STATE[phase])
    stimulus += hold(10, *STATE[phase])
    got = check_against_reference(stimulus)
    assert [r["edge_age_cycles"] for r in got[:3]] == [1, 2, 3]  # time since reset, no edge yet
    assert got[0]["edge_period_cycles"] == 0
    edges = [i for i in range(1, len(got)) if got[i]["position"] != got[i - 1]["position"]]
    assert [edges[i + 1] - edges[i] for i in range(len(edges) - 1)] == gaps[:-1]
    assert [got[e]["edge_period_cycles"] for e in edges[1:]] == gaps[:-1]
    assert got[edges[0]]["edge_period_cycles"] == 0  # one edge: no period yet
    assert [got[edges[-1] + k]["edge_age_cycles"] for k in range(6)] == list(range(6))


def test_edge_timers_saturate_at_all_ones():
    stimulus = START + hold(3, a=1) + hold(40, a=1, b=1) + hold(20, a=0, b=1)
    got = check_against_reference(stimulus, timer_width=4)
    assert got[len(START) + 20]["edge_period_cycles"] == 3  # below saturation: exact
    assert got[-1]["edge_period_cycles"] == 15 and got[-1]["edge_age_cycles"] == 15


# --- random streams -------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_seeded_random_edge_streams_match_the_reference_model(seed):
    rng = random.Random(seed)
    a = b = index = 0
    filter_cycles = rng.choice([0, 1, 2, 3, 5])
    stimulus = list(START)
    for _ in range(1500):
        if rng.random() < 0.01:
            filter_cycles = rng.choice([0, 1, 2, 3, 5, 9])
        r = rng.random()
        if r < 0.25:
            a ^= 1
        elif r < 0.5:
            b ^= 1
        elif r < 0.53:
            a ^= 1
            b ^= 1
        if rng.random() < 0.05:
            index ^= 1
        stimulus.append(
            dict(
                a=a,
                b=b,
                index=index,
                filter_cycles=filter_cycles,
                index_arm=int(rng.random() < 0.02),
                clear=int(rng.random() < 0.01),
            )
        )
    got = check_against_reference(stimulus, position_width=6, timer_width=5, error_count_width=4)
    # the stream must have exercised every path the model knows
    assert max(r["glitch_count"] for r in got) > 0 and max(r["illegal_count"] for r in got) > 0
    assert any(r["index_latched"] for r in got)
    assert len({r["position"] for r in got}) > 10
