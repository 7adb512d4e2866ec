"""SampleTimebase: strobe period, sequence number, interrupt request and overrun count."""

import random

from amaranth.sim import Simulator
from amaranth_trace import run_trace, sample

from deltaservo.hdl.timebase import SampleTimebase

OUTPUTS = ("strobe", "seq", "phase_cycles", "irq", "irq_overrun_count")


def run_cycles(stimulus, n_cycles):
    """Drive ``stimulus(cycle) -> {input: value}`` for ``n_cycles`` clocks; return, per cycle,
    the outputs as seen in that cycle (after its inputs were applied, before its clock edge)."""
    dut = SampleTimebase()
    return run_trace(dut, n_cycles, stimulus, lambda ctx: sample(ctx, dut, OUTPUTS))


def strobe_cycles(trace):
    return [cycle for cycle, out in enumerate(trace) if out["strobe"]]


class TimebaseModel:
    """Cycle model of the documented contract (not of the gate structure)."""

    def __init__(self):
        self.phase = 0
        self.period = 2  # period of the running interval, taken at its strobe
        self.seq = 0
        self.irq = 0
        self.overrun = 0

    def cycle(self, enable, period_cycles, irq_ack):
        strobe = int(bool(enable) and self.phase == 0)
        out = {
            "strobe": strobe,
            "seq": self.seq,
            "phase_cycles": self.phase,
            "irq": self.irq,
            "irq_overrun_count": self.overrun,
        }
        if strobe:
            self.period = max(period_cycles, 2)
        if not enable:
            self.phase = 0
        else:
            self.phase = (self.phase + 1) % self.period
        if strobe:
            self.seq = (self.seq + 1) % 2**32
            if self.irq and not irq_ack:
                self.overrun = min(self.overrun + 1, 0xFFFF)
            self.irq = 1
        elif irq_ack:
            self.irq = 0
        return out


def test_strobe_period_is_exact_over_many_periods_and_phase_counts_clocks_since_strobe():
    period = 7
    trace = run_cycles(lambda c: {"enable": 1, "period_cycles": period}, 60 * period + 3)
    assert strobe_cycles(trace) == list(range(0, 60 * period + 3, period))
    assert [out["phase_cycles"] for out in trace] == [c % period for c in range(len(trace))]


def test_new_period_takes_effect_from_the_next_strobe_and_stays_exact():
    def stimulus(cycle):
        return {"enable": 1, "period_cycles": 10 if cycle < 15 else 3 if cycle < 40 else 50}

    trace = run_cycles(stimulus, 200)
    # 10 latched at 0 and 10; 3 latched at 20 .. 38; 50 latched from 41 on.
    assert strobe_cycles(trace) == [0, 10, 20, 23, 26, 29, 32, 35, 38, 41, 91, 141, 191]


def test_period_shorter_than_elapsed_phase_does_not_cut_the_running_period():
    def stimulus(cycle):
        return {"enable": 1, "period_cycles": 100 if cycle < 60 else 4}

    trace = run_cycles(stimulus, 120)
    assert strobe_cycles(trace) == [0, 100, 104, 108, 112, 116]


def test_period_below_two_acts_as_two():
    for period in (0, 1):
        trace = run_cycles(lambda c, p=period: {"enable": 1, "period_cycles": p}, 21)
        assert strobe_cycles(trace) == list(range(0, 21, 2)), period


def test_seq_counts_strobes_and_reads_the_new_value_from_the_cycle_after_each_strobe():
    trace = run_cycles(lambda c: {"enable": 1, "period_cycles": 5}, 53)
    for cycle, out in enumerate(trace):
        strobes_before = len(range(0, cycle, 5))  # strobes in cycles 0 .. cycle-1
        assert out["seq"] == strobes_before, cycle


def test_disable_holds_phase_at_zero_without_strobes_and_enable_strobes_at_once():
    def stimulus(cycle):
        return {"enable": int(not 13 <= cycle < 30), "period_cycles": 6}

    trace = run_cycles(stimulus, 50)
    assert strobe_cycles(trace) == [0, 6, 12, 30, 36, 42, 48]
    assert all(trace[c]["phase_cycles"] == 0 for c in range(14, 31))
    assert trace[13]["phase_cycles"] == 1  # the cycle enable falls still shows the count


def test_irq_is_set_by_strobe_cleared_by_ack_and_unacked_strobes_count_as_overruns():
    rng = random.Random(20240611)
    acks = [int(rng.random() < 0.08) for _ in range(600)]

    def stimulus(cycle):
        return {"enable": 1, "period_cycles": 9, "irq_ack": acks[cycle]}

    trace = run_cycles(stimulus, len(acks))
    model = TimebaseModel()
    expected = [model.cycle(1, 9, ack) for ack in acks]
    assert trace == expected
    # The random pattern must exercise both outcomes for this test to mean anything.
    assert 0 < trace[-1]["irq_overrun_count"] < len(strobe_cycles(trace))


def test_ack_in_a_strobe_cycle_keeps_irq_set_and_counts_no_overrun():
    # Strobes at 0, 4, 8; ack exactly on the strobe at 4 and 8.
    trace = run_cycles(lambda c: {"enable": 1, "period_cycles": 4, "irq_ack": int(c in (4, 8))}, 10)
    assert [out["irq"] for out in trace] == [0, 1, 1, 1, 1, 1, 1, 1, 1, 1]
    assert trace[-1]["irq_overrun_count"] == 0


def test_overrun_count_saturates_at_65535():
    dut = SampleTimebase()
    n_strobes = 0x10000 + 5

    async def testbench(ctx):
        ctx.set(dut.enable, 1)
        ctx.set(dut.period_cycles, 2)
        await ctx.tick().repeat(2 * n_strobes)
        assert ctx.get(dut.seq) == n_strobes
        assert ctx.get(dut.irq_overrun_count) == 0xFFFF

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()


def test_phase_zero_and_phase_plus_one_mirror_phase_through_enable_gaps_and_period_changes():
    rng = random.Random(11)
    stimuli = [
        {"enable": int(rng.random() < 0.9), "period_cycles": rng.choice([0, 1, 2, 3, 7, 12])}
        for _ in range(600)
    ]
    dut = SampleTimebase()
    seen = []

    async def testbench(ctx):
        for entry in stimuli:
            for name, value in entry.items():
                ctx.set(getattr(dut, name), value)
            seen.append(
                (ctx.get(dut.phase_cycles), ctx.get(dut.phase_zero), ctx.get(dut.phase_plus_one_cycles))
            )
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    assert all(zero == (phase == 0) and plus_one == phase + 1 for phase, zero, plus_one in seen)
    assert sum(zero for _, zero, _ in seen) > 100 and max(phase for phase, _, _ in seen) >= 10
