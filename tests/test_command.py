"""CommandPath: atomic commit, apply point timing, late commits."""

import random

import pytest
from amaranth.sim import Simulator
from amaranth_trace import run_trace, sample

from deltaservo.hdl.command import APPLY_DELAY_LATENCY_CYCLES, CommandPath, CommandPathParameterError

SCALARS = ("applied", "applied_seq", "late_commit_count", "commit_pending")


def timebase_inputs(cycle, period_cycles):
    """Hand-derived SampleTimebase outputs for an always-enabled timebase (strobes at
    0, P, 2P, ...): phase = clocks since the strobe, seq = strobes in cycles before this one."""
    return {"phase_cycles": cycle % period_cycles, "seq": -(-cycle // period_cycles)}


def run_cycles(n_axes, stimulus, n_cycles):
    """Per cycle: apply ``stimulus(cycle)``, record outputs (before the clock edge), tick."""
    dut = CommandPath(n_axes)

    def record(ctx):
        out = sample(ctx, dut, SCALARS)
        active = ctx.get(dut.active)
        out["active"] = [active[i] for i in range(n_axes)]
        return out

    return run_trace(dut, n_cycles, lambda cycle: {"wr_en": 0, "commit": 0} | stimulus(cycle), record)


class CommandModel:
    """Cycle model of the documented contract."""

    def __init__(self, n_axes):
        self.n = n_axes
        self.shadow = [0] * n_axes
        self.staged = [0] * n_axes
        self.active = [0] * n_axes
        self.applied = 0
        self.applied_seq = 0
        self.late = 0
        self.pending = 0
        self.delay = 0  # the apply delay in force: last cycle's input

    def cycle(self, wr_en=0, wr_axis=0, wr_data=0, commit=0, seq=0, phase_cycles=0, apply_delay_cycles=0):
        out = {
            "applied": self.applied,
            "applied_seq": self.applied_seq,
            "late_commit_count": self.late,
            "commit_pending": self.pending,
            "active": list(self.active),
        }
        delay, self.delay = self.delay, apply_delay_cycles
        apply_now = self.pending and (delay == 0 or phase_cycles == delay)
        self.applied = int(apply_now)
        if apply_now:
            self.active = list(self.staged)
            self.applied_seq = seq
            self.pending = 0
        if commit:
            self.staged = list(self.shadow)
            self.pending = 1
            if delay and phase_cycles >= delay:
                self.late = min(self.late + 1, 0xFFFF)
        if wr_en and wr_axis < self.n:
            self.shadow[wr_axis] = wr_data
        return out


def change_cycles(trace):
    return [c for c in range(1, len(trace)) if trace[c]["active"] != trace[c - 1]["active"]]


def test_n_axes_below_one_is_rejected_with_the_value_in_the_message():
    with pytest.raises(CommandPathParameterError, match=r"^n_axes must be an integer >= 1, not 0$"):
        CommandPath(0)
    with pytest.raises(ValueError, match=r"not 2\.0"):
        CommandPath(2.0)


def test_writes_after_commit_do_not_leak_and_all_axes_change_on_one_clock_edge():
    period, delay = 20, 8
    first, second = [1000, -2000, 3000], [-7, 8, -9]

    def stimulus(cycle):
        inputs = timebase_inputs(cycle, period) | {"apply_delay_cycles": delay}
        if 0 <= cycle < 3:  # period 0: write the first set, commit at phase 3
            inputs |= {"wr_en": 1, "wr_axis": cycle, "wr_data": first[cycle]}
        if cycle == 3:
            inputs |= {"commit": 1}
        if 4 <= cycle < 7:  # overwrite every shadow before the apply point
            inputs |= {"wr_en": 1, "wr_axis": cycle - 4, "wr_data": second[cycle - 4]}
        if cycle == 25:  # period 1, phase 5: commit the second set on time
            inputs |= {"commit": 1}
        return inputs

    trace = run_cycles(3, stimulus, 60)
    # Each set takes effect in phase delay + 1 of the period it was committed in.
    assert change_cycles(trace) == [delay + 1, period + delay + 1]
    assert trace[delay]["active"] == [0, 0, 0]
    assert all(trace[c]["active"] == first for c in range(delay + 1, period + delay + 1))
    assert all(trace[c]["active"] == second for c in range(period + delay + 1, 60))
    assert [c for c, out in enumerate(trace) if out["applied"]] == [delay + 1, period + delay + 1]
    assert trace[delay + 1]["applied_seq"] == 1 and trace[period + delay + 1]["applied_seq"] == 2


def test_random_concurrent_writes_and_commits_match_the_model_and_only_committed_sets_appear():
    rng = random.Random(7)
    n_axes, period, delay = 3, 16, 6
    inputs = []
    for cycle in range(1500):
        entry = timebase_inputs(cycle, period) | {"apply_delay_cycles": delay}
        entry |= {
            "wr_en": int(rng.random() < 0.7),
            "wr_axis": rng.randrange(4),
            "wr_data": rng.randrange(-(2**15), 2**15),
            "commit": int(rng.random() < 0.06),
        }
        inputs.append(entry)

    trace = run_cycles(n_axes, lambda c: inputs[c], len(inputs))
    model = CommandModel(n_axes)
    assert trace == [model.cycle(**entry) for entry in inputs]

    # Independent of the model: every active set is a snapshot of the shadows at some commit.
    shadow, snapshots = [0] * n_axes, [[0] * n_axes]
    for entry in inputs:
        if entry["commit"]:
            snapshots.append(list(shadow))
        if entry["wr_en"] and entry["wr_axis"] < n_axes:
            shadow[entry["wr_axis"]] = entry["wr_data"]
    assert all(out["active"] in snapshots for out in trace)
    changes = change_cycles(trace)
    assert len(changes) > 40 and all(trace[c]["applied"] for c in changes)
    # ... and it changes only on the edge that ends a cycle with phase == delay.
    assert all(inputs[c - 1]["phase_cycles"] == delay for c in changes)
    assert trace[-1]["late_commit_count"] > 10


def test_immediate_mode_applies_on_the_clock_after_commit():
    def stimulus(cycle):
        inputs = timebase_inputs(cycle, 10) | {"apply_delay_cycles": 0}
        if cycle == 2:
            inputs |= {"wr_en": 1, "wr_axis": 1, "wr_data": -32768}
        if cycle in (4, 10):  # cycle 10 is a strobe cycle: never late in immediate mode
            inputs |= {"commit": 1}
        return inputs

    trace = run_cycles(2, stimulus, 16)
    assert change_cycles(trace) == [6]
    assert trace[6]["active"] == [0, -32768]
    assert [c for c, out in enumerate(trace) if out["applied"]] == [6, 12]
    assert [out["commit_pending"] for out in trace[4:14]] == [0, 1, 0, 0, 0, 0, 0, 1, 0, 0]
    assert trace[6]["applied_seq"] == 1
    assert trace[12]["applied_seq"] == 2  # commit in strobe cycle 10, apply edge ends cycle 11
    assert trace[-1]["late_commit_count"] == 0


@pytest.mark.parametrize("delay", [1, 5, 19])
def test_strobe_mode_applies_on_the_edge_ending_phase_equal_to_apply_delay(delay):
    period = 20

    def stimulus(cycle):
        inputs = timebase_inputs(cycle, period) | {"apply_delay_cycles": delay}
        if cycle == 0:
            inputs |= {"wr_en": 1, "wr_axis": 0, "wr_data": 123}
        if cycle == period + delay - 1:  # period 1, one clock before its apply point
            inputs |= {"commit": 1}
        return inputs

    trace = run_cycles(1, stimulus, 3 * period)
    assert change_cycles(trace) == [period + delay + 1]
    assert [c for c, out in enumerate(trace) if out["applied"]] == [period + delay + 1]
    assert trace[period + delay + 1]["applied_seq"] == 2
    assert trace[-1]["late_commit_count"] == 0


@pytest.mark.parametrize("late_phase", [5, 6, 19])
def test_late_commit_is_counted_and_applied_at_the_next_apply_point(late_phase):
    period, delay = 20, 5

    def stimulus(cycle):
        inputs = timebase_inputs(cycle, period) | {"apply_delay_cycles": delay}
        if cycle == 0:
            inputs |= {"wr_en": 1, "wr_axis": 1, "wr_data": -5}
        if cycle == period + late_phase:  # at or after the apply point of period 1
            inputs |= {"commit": 1}
        return inputs

    trace = run_cycles(2, stimulus, 4 * period)
    assert change_cycles(trace) == [2 * period + delay + 1]
    assert trace[2 * period + delay + 1]["active"] == [0, -5]
    assert trace[2 * period + delay + 1]["applied_seq"] == 3
    assert [out["late_commit_count"] for out in trace][period + late_phase :][:2] == [0, 1]
    assert trace[-1]["late_commit_count"] == 1


def test_commit_in_the_apply_cycle_applies_the_earlier_set_now_and_its_own_set_next_period():
    period, delay = 10, 4

    def stimulus(cycle):
        inputs = timebase_inputs(cycle, period) | {"apply_delay_cycles": delay}
        if cycle == 1:
            inputs |= {"wr_en": 1, "wr_axis": 0, "wr_data": 11}
        if cycle in (2, 4):  # on time, then exactly at the apply point (late)
            inputs |= {"commit": 1}
        if cycle == 3:
            inputs |= {"wr_en": 1, "wr_axis": 0, "wr_data": 22}
        return inputs

    trace = run_cycles(1, stimulus, 30)
    assert change_cycles(trace) == [5, 15]
    assert trace[5]["active"] == [11] and trace[15]["active"] == [22]
    assert trace[-1]["late_commit_count"] == 1


def test_write_in_the_commit_cycle_belongs_to_the_next_commit():
    def stimulus(cycle):
        inputs = {"apply_delay_cycles": 0}
        if cycle == 0:
            inputs |= {"wr_en": 1, "wr_axis": 0, "wr_data": 1}
        if cycle == 1:
            inputs |= {"wr_en": 1, "wr_axis": 0, "wr_data": 2, "commit": 1}
        if cycle == 5:
            inputs |= {"commit": 1}
        return inputs

    trace = run_cycles(1, stimulus, 10)
    assert [trace[c]["active"][0] for c in (3, 7)] == [1, 2]


def test_write_to_an_axis_beyond_n_axes_is_ignored():
    def stimulus(cycle):
        inputs = {"apply_delay_cycles": 0}
        if cycle == 0:
            inputs |= {"wr_en": 1, "wr_axis": 3, "wr_data": 99}
        if cycle == 1:
            inputs |= {"commit": 1}
        return inputs

    trace = run_cycles(3, stimulus, 5)
    assert trace[3]["applied"] == 1 and trace[3]["active"] == [0, 0, 0]


def test_late_commit_count_saturates_at_65535():
    dut = CommandPath(1)
    n_commits = 0x10000 + 3

    async def testbench(ctx):
        ctx.set(dut.apply_delay_cycles, 1)
        ctx.set(dut.phase_cycles, 2)  # held past the apply point: every commit is late
        ctx.set(dut.commit, 1)
        await ctx.tick().repeat(n_commits)
        assert ctx.get(dut.late_commit_count) == 0xFFFF

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()


@pytest.mark.parametrize("lookahead", [False, True])
@pytest.mark.parametrize("change_cycle, first_change", [(4, 6), (5, 26)])
def test_a_new_apply_delay_is_in_force_one_clock_after_it_is_presented(lookahead, change_cycle, first_change):
    # Period 20, commit in cycle 1, delay 8 until `change_cycle`, then 5: presented in cycle 4 it
    # governs phase 5 (cycle 5); presented in cycle 5 it comes too late for phase 5 and 8 no longer
    # holds, so the set waits for phase 5 of the next period (APPLY_DELAY_LATENCY_CYCLES = 1).
    assert APPLY_DELAY_LATENCY_CYCLES == 1
    period = 20
    dut = CommandPath(1, lookahead=lookahead)
    changes = []

    async def testbench(ctx):
        ctx.set(dut.wr_data, 77)
        ctx.set(dut.wr_en, 1)
        for cycle in range(2 * period + 10):
            phase = cycle % period
            ctx.set(dut.phase_cycles, phase)
            ctx.set(dut.seq, -(-cycle // period))
            if lookahead:
                ctx.set(dut.phase_zero, int(phase == 0))
                ctx.set(dut.phase_plus_one_cycles, phase + 1)
                ctx.set(dut.apply_delay_next, 8 if cycle + 1 < change_cycle else 5)
            ctx.set(dut.apply_delay_cycles, 8 if cycle < change_cycle else 5)
            ctx.set(dut.commit, int(cycle == 1))
            if ctx.get(dut.applied):
                changes.append(cycle)
            await ctx.tick()
            ctx.set(dut.wr_en, 0)

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    assert changes == [first_change]


def test_lookahead_mode_matches_the_model_clock_for_clock_with_delay_changes_and_phase_resets():
    # A timebase-like phase (enable gaps, periods changing at strobes) and delays changed at
    # random, commit cycles and the ones around them included.
    rng = random.Random(3)
    n_axes, n_cycles = 2, 3000
    delays = [0]
    for _ in range(n_cycles):
        delays.append(
            rng.choice([0, 1, 2, 5, 9, 13, 40, 0x100, 0x1000005]) if rng.random() < 0.03 else delays[-1]
        )
    inputs, phase, last, seq = [], 0, 1, 0
    for cycle in range(n_cycles):
        enable = rng.random() < 0.95
        commit = int(rng.random() < 0.08 and cycle != 1)  # cycle 1: see apply_delay_next
        inputs.append(
            {
                "wr_en": int(rng.random() < 0.5),
                "wr_axis": rng.randrange(2),
                "wr_data": rng.randrange(-(2**15), 2**15),
                "commit": commit,
                "seq": seq,
                "phase_cycles": phase,
                "apply_delay_cycles": delays[cycle],
            }
        )
        strobe = enable and phase == 0
        if strobe:
            last, seq = rng.choice([2, 3, 6, 10, 14]) - 1, seq + 1
        phase = 0 if not enable or phase == last else phase + 1
    extra = [
        {
            "phase_zero": int(e["phase_cycles"] == 0),
            "phase_plus_one_cycles": e["phase_cycles"] + 1,
            "apply_delay_next": delays[c + 1],
        }
        for c, e in enumerate(inputs)
    ]

    dut = CommandPath(n_axes, lookahead=True)
    trace = []

    async def testbench(ctx):
        for entry, more in zip(inputs, extra):
            for name, value in (entry | more).items():
                ctx.set(getattr(dut, name), value)
            out = {name: ctx.get(getattr(dut, name)) for name in SCALARS}
            out["active"] = [ctx.get(dut.active)[i] for i in range(n_axes)]
            trace.append(out)
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    model = CommandModel(n_axes)
    assert trace == [model.cycle(**entry) for entry in inputs]
    assert trace == run_cycles(n_axes, lambda c: inputs[c], n_cycles)  # and the plain mode
    assert sum(out["applied"] for out in trace) > 50 and trace[-1]["late_commit_count"] > 20


def test_lookahead_must_be_a_bool():
    with pytest.raises(CommandPathParameterError, match=r"^lookahead must be True or False, not 1$"):
        CommandPath(1, lookahead=1)


def test_zero_loads_a_zero_active_set_and_drops_sets_applied_while_it_is_high():
    def stimulus(c):
        return {
            "wr_en": int(c in (1, 30)),
            "wr_axis": 0,
            "wr_data": 1000 if c == 1 else 2000,
            "commit": int(c in (3, 20, 32)),
            "zero": int(10 <= c < 25),
            "apply_delay_cycles": 0,
            "seq": 0,
            "phase_cycles": 0,
        }

    trace = run_cycles(2, stimulus, 40)
    assert trace[6]["active"] == [1000, 0]
    assert trace[10]["active"] == [1000, 0] and trace[11]["active"] == [0, 0]  # zeroed from 11
    assert trace[22]["applied"] == 1 and trace[22]["active"] == [0, 0]  # applied, set dropped
    assert all(trace[c]["active"] == [0, 0] for c in range(11, 34))  # nothing returns by itself
    assert trace[34]["active"] == [2000, 0]  # the fresh commit after zero fell
