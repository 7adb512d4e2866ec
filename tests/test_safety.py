"""SafetyMonitor: command watchdog timing, e-stop response, fault records, clear rules."""

import random

import pytest
from amaranth.sim import Simulator
from amaranth_trace import run_trace, sample

from deltaservo.hdl.regmap import DEFAULT_WATCHDOG_STROBES
from deltaservo.hdl.safety import (
    ESTOP_RESPONSE_CYCLES,
    WATCHDOG_RESPONSE_CYCLES,
    WATCHDOG_STROBES_LATENCY_CYCLES,
    SafetyMonitor,
    timeout_trip_cycle,
)

OUTPUTS = ("safe", "armed", "drive_enable_n", "fault_watchdog", "fault_estop", "fault_seq")
#: clock watchdog T of the short tests: beyond their length unless a test sets it
LONG_TIMEOUT = 1_000_000
PERIOD = 10  # strobes at cycles 0, 10, 20, ...


def timebase_inputs(cycle):
    """Hand-derived timebase outputs: strobe every PERIOD clocks from cycle 0; seq = strobes
    in the cycles before this one."""
    return {"strobe": int(cycle % PERIOD == 0), "seq": -(-cycle // PERIOD)}


def run_cycles(stimulus, n_cycles, timeout_init=LONG_TIMEOUT):
    """Per cycle: apply ``stimulus(cycle)`` over the defaults, record outputs, tick."""
    dut = SafetyMonitor(watchdog_timeout_cycles=timeout_init)
    defaults = {"applied": 0, "estop_n": 1, "clear": 0, "watchdog_strobes": 0, "arm": 0}
    return run_trace(
        dut,
        n_cycles,
        lambda cycle: defaults | timebase_inputs(cycle) | stimulus(cycle),
        lambda ctx: sample(ctx, dut, OUTPUTS),
    )


def first(trace, name, value=1, start=0):
    return next(c for c in range(start, len(trace)) if trace[c][name] == value)


class SafetyModel:
    """Cycle model of the documented contract."""

    def __init__(self, watchdog_strobes_init=DEFAULT_WATCHDOG_STROBES, timeout_init=LONG_TIMEOUT):
        self.n = watchdog_strobes_init  # the N in force: last cycle's input
        self.timeout = timeout_init
        self.trip_at = timeout_init  # first cycle of the clock watchdog's cause
        self.t = 0
        self.armed = self.on = 0
        self.sync = [1, 1]
        self.missed = 0
        self.fed = 1
        self.fault_watchdog = 0
        self.fault_estop = 0
        self.fault_seq = 0

    def cycle(self, strobe, applied, seq, watchdog_strobes, estop_n, clear, arm=0):
        watchdog_strobes, self.n = self.n, watchdog_strobes
        wd_cause = (watchdog_strobes != 0 and self.missed >= watchdog_strobes) or self.t >= self.trip_at
        estop_cause = not self.sync[1]
        safe = int(bool(self.fault_watchdog or self.fault_estop or wd_cause or estop_cause))
        if self.fault_watchdog or self.fault_estop or self.t >= self.trip_at or estop_cause:
            self.armed = self.on = 0  # a strobe-watchdog trip through its flag, a cycle later
        out = {
            "safe": safe,
            "armed": self.armed,
            "drive_enable_n": 1 - self.on,
            "fault_watchdog": self.fault_watchdog,
            "fault_estop": self.fault_estop,
            "fault_seq": self.fault_seq,
        }
        self.on = int(self.on or (self.armed and applied))
        self.armed = int(self.armed or arm)
        if applied:
            self.trip_at = self.t + 1 + self.timeout
        self.t += 1
        if not (self.fault_watchdog or self.fault_estop) and (wd_cause or estop_cause):
            self.fault_seq = seq
        self.fault_watchdog = int(wd_cause or (self.fault_watchdog and not clear))
        self.fault_estop = int(estop_cause or (self.fault_estop and not clear))
        if watchdog_strobes == 0 or applied:
            self.missed = 0
        elif strobe and not self.fed:
            self.missed = min(self.missed + 1, 0xFFFF)
        if watchdog_strobes == 0:
            self.fed = 1
        else:
            self.fed = 0 if strobe else int(self.fed or applied)
        self.sync = [estop_n, self.sync[0]]
        return out


@pytest.mark.parametrize("n_strobes", [1, 3, 7])
def test_watchdog_trips_exactly_after_n_periods_without_an_applied_commit(n_strobes):
    last_applied = 44  # phase 4 of periods 0 .. 4; periods 5, 6, ... stay empty

    def stimulus(cycle):
        return {"watchdog_strobes": n_strobes, "applied": int(cycle % PERIOD == 4 and cycle <= last_applied)}

    trace = run_cycles(stimulus, 50 + PERIOD * n_strobes + 5)
    tripping_strobe_cycle = 50 + PERIOD * n_strobes  # ends the N-th empty period
    assert first(trace, "safe") == tripping_strobe_cycle + WATCHDOG_RESPONSE_CYCLES
    assert first(trace, "fault_watchdog") == tripping_strobe_cycle + WATCHDOG_RESPONSE_CYCLES + 1
    assert all(out["drive_enable_n"] == 1 for out in trace)  # never armed
    # fault_seq holds the number of the tripping strobe (strobe k is at cycle (k - 1) * PERIOD).
    assert trace[-1]["fault_seq"] == tripping_strobe_cycle // PERIOD + 1
    assert trace[-1]["fault_estop"] == 0


def test_applied_in_the_strobe_cycle_counts_for_the_period_that_strobe_ends():
    trace = run_cycles(lambda c: {"watchdog_strobes": 1, "applied": int(c % PERIOD == 0 and c > 0)}, 200)
    assert not any(out["safe"] for out in trace)


def test_disabled_watchdog_never_trips_and_enabling_it_starts_counting_afresh():
    trace = run_cycles(lambda c: {"watchdog_strobes": 0 if c < 105 else 2}, 140)
    # Switched on in period 10 (cycles 100..109), which counts as fed; periods 11 and 12 are
    # empty, the second ends at the strobe at 130.
    assert first(trace, "safe") == 130 + WATCHDOG_RESPONSE_CYCLES


def test_lowering_watchdog_strobes_below_the_missed_count_trips_once_the_new_value_is_in_force():
    trace = run_cycles(lambda c: {"watchdog_strobes": 50 if c < 43 else 3}, 50)
    # Empty periods ended by the strobes at 10, 20, 30, 40: 4 >= 3 once 3 is in force, one
    # clock after it is presented.
    assert WATCHDOG_STROBES_LATENCY_CYCLES == 1
    assert first(trace, "safe") == 43 + WATCHDOG_STROBES_LATENCY_CYCLES


@pytest.mark.parametrize("fall_cycle", [37, 40, 41])
def test_estop_forces_safe_after_the_documented_response_and_records_fault_seq(fall_cycle):
    trace = run_cycles(lambda c: {"estop_n": int(c < fall_cycle), "watchdog_strobes": 0}, 60)
    assert ESTOP_RESPONSE_CYCLES == 2  # 2-FF synchroniser, safe combinational from its output
    assert first(trace, "safe") == fall_cycle + ESTOP_RESPONSE_CYCLES
    assert all(out["drive_enable_n"] == 1 for out in trace)  # never armed
    assert first(trace, "fault_estop") == fall_cycle + ESTOP_RESPONSE_CYCLES + 1
    recorded_in = fall_cycle + ESTOP_RESPONSE_CYCLES  # the cycle whose edge sets the flag
    assert trace[-1]["fault_seq"] == -(-recorded_in // PERIOD)


def test_one_cycle_estop_pulse_is_latched_as_a_sticky_fault():
    trace = run_cycles(lambda c: {"estop_n": int(c != 20)}, 40)
    assert first(trace, "safe") == 22
    assert all(out["safe"] and out["fault_estop"] for out in trace[23:])


def test_estop_clear_is_refused_while_the_pin_is_held_and_accepted_once_it_is_released():
    release = 40
    clears = (10, 30, release, release + 1, release + 2)

    def stimulus(cycle):
        return {"estop_n": int(not 5 <= cycle < release), "clear": int(cycle in clears)}

    trace = run_cycles(stimulus, 60)
    assert all(trace[c]["fault_estop"] for c in range(8, release + 3))
    # The released level reaches the synchroniser output 2 edges later: clear at release + 2 wins.
    assert first(trace, "fault_estop", 0, start=8) == release + 3
    assert first(trace, "safe", 0, start=8) == release + 3
    assert all(out["safe"] == 0 for out in trace[release + 3 :])


def test_watchdog_clear_is_refused_until_commands_resume_and_then_accepted():
    clears = (45, 70, 78)

    def stimulus(cycle):
        return {"watchdog_strobes": 2, "applied": int(cycle == 75), "clear": int(cycle in clears)}

    trace = run_cycles(stimulus, 100)
    assert first(trace, "fault_watchdog") == 22  # empty periods end at strobes 10 and 20
    assert all(trace[c]["fault_watchdog"] for c in range(22, 79))
    assert first(trace, "fault_watchdog", 0, start=22) == 79
    assert all(out["safe"] == 0 for out in trace[79:])
    assert trace[-1]["fault_seq"] == 3


def test_fault_seq_keeps_the_first_fault_until_every_fault_is_cleared():
    def stimulus(cycle):
        return {
            "watchdog_strobes": 1,
            "estop_n": int(not 3 <= cycle < 6),
            "applied": int(cycle in (2, 45, 55)),
            "clear": int(cycle in (30, 58)),
        }

    trace = run_cycles(stimulus, 80)
    assert trace[6]["fault_estop"] == 1 and trace[6]["fault_seq"] == 1  # recorded in cycle 5
    assert trace[22]["fault_watchdog"] == 1 and trace[22]["fault_seq"] == 1  # not overwritten
    # Clear at 30: e-stop clears, watchdog cause persists; clear at 58 (after applied): clears.
    assert trace[31]["fault_estop"] == 0 and trace[31]["fault_watchdog"] == 1
    assert all(trace[c]["safe"] == 0 for c in range(59, 71))
    # A new trip after the full clear records again: empty period ended by the strobe at 70.
    assert trace[72]["fault_watchdog"] == 1 and trace[72]["fault_seq"] == 8


def test_random_stimulus_matches_the_cycle_model():
    rng = random.Random(99)
    inputs = []
    estop_n = 1
    for cycle in range(3000):
        if rng.random() < 0.01:
            estop_n ^= 1
        entry = timebase_inputs(cycle) | {
            "applied": int(rng.random() < 0.06),
            "watchdog_strobes": 2 if cycle < 2000 else 1,
            "estop_n": estop_n,
            "clear": int(rng.random() < 0.05),
        }
        inputs.append(entry)

    trace = run_cycles(lambda c: inputs[c], len(inputs))
    model = SafetyModel()
    assert trace == [model.cycle(**entry) for entry in inputs]
    # Both faults must have tripped and cleared more than once for the comparison to mean much.
    for name in ("fault_watchdog", "fault_estop"):
        rises = sum(1 for a, b in zip(trace, trace[1:]) if b[name] and not a[name])
        assert rises >= 3, name


@pytest.mark.parametrize("lookahead", [False, True])
def test_missed_period_count_saturates_so_a_long_outage_never_releases_the_watchdog(lookahead):
    dut = SafetyMonitor(lookahead=lookahead, watchdog_strobes_init=0xFFFF)

    async def testbench(ctx):
        ctx.set(dut.estop_n, 1)
        ctx.set(dut.watchdog_strobes, 0xFFFF)
        if lookahead:
            ctx.set(dut.watchdog_strobes_next, 0xFFFF)
        ctx.set(dut.strobe, 1)  # a strobe every clock: the fastest way to 2**16 empty periods
        await ctx.tick().repeat(0xFFFF + 2)  # first strobe ends the fed reset period
        assert ctx.get(dut.fault_watchdog) == 1
        await ctx.tick().repeat(10)  # a wrapping counter would read < 65535 by now
        ctx.set(dut.clear, 1)
        await ctx.tick()
        ctx.set(dut.clear, 0)
        await ctx.tick()
        assert ctx.get(dut.fault_watchdog) == 1 and ctx.get(dut.safe) == 1

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()


def test_lookahead_mode_matches_the_cycle_model_with_watchdog_strobes_changing_at_random():
    rng = random.Random(17)
    n_cycles = 3000
    limits = [3]
    for _ in range(n_cycles):
        limits.append(rng.choice([0, 1, 2, 3, 5]) if rng.random() < 0.01 else limits[-1])
    inputs, estop_n = [], 1
    for cycle in range(n_cycles):
        if rng.random() < 0.005:
            estop_n ^= 1
        inputs.append(
            timebase_inputs(cycle)
            | {
                "applied": int(rng.random() < 0.04),
                "watchdog_strobes": limits[cycle],
                "estop_n": estop_n,
                "clear": int(rng.random() < 0.05),
                "arm": int(rng.random() < 0.05),
            }
        )

    dut = SafetyMonitor(lookahead=True, watchdog_strobes_init=limits[0])
    trace = []

    async def testbench(ctx):
        for cycle, entry in enumerate(inputs):
            for name, value in (entry | {"watchdog_strobes_next": limits[cycle + 1]}).items():
                ctx.set(getattr(dut, name), value)
            trace.append({name: ctx.get(getattr(dut, name)) for name in OUTPUTS})
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(testbench)
    sim.run()
    model = SafetyModel(limits[0])
    assert trace == [model.cycle(**entry) for entry in inputs]
    rises = sum(1 for a, b in zip(trace, trace[1:]) if b["fault_watchdog"] and not a["fault_watchdog"])
    assert rises >= 3


def test_lookahead_must_be_a_bool():
    with pytest.raises(ValueError, match=r"^lookahead must be True or False, not 'yes'$"):
        SafetyMonitor(lookahead="yes")


def test_watchdog_strobes_init_out_of_range_is_a_one_line_error():
    with pytest.raises(
        ValueError, match=r"^watchdog_strobes_init must be an integer in 0..65535, not 70000$"
    ):
        SafetyMonitor(lookahead=True, watchdog_strobes_init=70000)


# --- drive enable: off from reset and after any fault until arm + a fresh applied set ---------


def test_drive_enable_n_stays_high_from_reset_with_no_firmware_and_commits_alone_do_not_enable():
    trace = run_cycles(lambda c: {"applied": int(c % PERIOD == 4)}, 100)
    assert all(out["drive_enable_n"] == 1 and out["armed"] == 0 for out in trace)


def test_drive_turns_on_only_at_the_first_applied_set_after_the_arm_cycle():
    # applied in the arm cycle itself does not count; the next one (cycle 24) does
    trace = run_cycles(lambda c: {"arm": int(c == 14), "applied": int(c in (4, 14, 24))}, 40)
    assert first(trace, "armed") == 15
    assert first(trace, "drive_enable_n", 0) == 25
    assert all(out["drive_enable_n"] == 0 for out in trace[25:])


def test_safe_drops_the_drive_in_the_same_cycle_and_clear_alone_never_brings_it_back():
    press, release, clear = 30, 40, 50

    def stimulus(c):
        return {
            "arm": int(c in (5, 60)),
            "applied": int(c % PERIOD == 8),
            "estop_n": int(not press <= c < release),
            "clear": int(c == clear),
        }

    trace = run_cycles(stimulus, 100)
    assert first(trace, "drive_enable_n", 0) == 9
    off = first(trace, "safe")
    assert off == press + ESTOP_RESPONSE_CYCLES
    assert trace[off]["drive_enable_n"] == 1 and trace[off]["armed"] == 0
    assert trace[off - 1]["drive_enable_n"] == 0
    # cleared at 50 (safe 0 from 51), applied sets at 58 and 68: off until the arm at 60 and
    # the first applied set after it (68)
    assert first(trace, "safe", 0, start=off) == clear + 1
    assert all(trace[c]["drive_enable_n"] == 1 for c in range(off, 69))
    assert trace[69]["drive_enable_n"] == 0


def test_arm_while_safe_is_refused():
    trace = run_cycles(
        lambda c: {"estop_n": int(c >= 20), "arm": int(c == 10), "applied": int(c % PERIOD == 4)}, 60
    )
    assert all(out["armed"] == 0 and out["drive_enable_n"] == 1 for out in trace)


# --- clock watchdog: counts clocks from reset, needs no strobe, cannot be disabled ------------


@pytest.mark.parametrize("timeout", [1, 7, 40])
def test_clock_watchdog_trips_t_cycles_after_reset_with_no_strobe_and_the_strobe_watchdog_off(timeout):
    trace = run_cycles(lambda c: {"strobe": 0, "watchdog_strobes": 0}, timeout + 5, timeout_init=timeout)
    assert first(trace, "safe") == timeout == timeout_trip_cycle(None, timeout)
    assert first(trace, "fault_watchdog") == timeout + 1


@pytest.mark.parametrize("timeout", [31, 45, 300])
def test_clock_watchdog_trips_t_plus_one_after_the_last_applied_set(timeout):
    last = 30  # applied sets at 10, 20, 30 restart the count; T > 30, so none trips before
    trace = run_cycles(
        lambda c: {"strobe": 0, "applied": int(c in (10, 20, last))},
        last + timeout + 10,
        timeout_init=timeout,
    )
    assert first(trace, "safe") == last + 1 + timeout == timeout_trip_cycle(last, timeout)


def test_clock_watchdog_expiry_state_is_found_for_the_longest_timeout():
    """T = 2^24 - 1 (the register's width): the LFSR's expiry state is one step before the seed
    comes round again, and the compare still matches only after T steps."""
    from deltaservo.hdl.safety import _LFSR_SEED, _lfsr_jump, _lfsr_step

    t_max = (1 << 24) - 1
    assert _lfsr_step(_lfsr_jump(_LFSR_SEED, t_max - 1)) == _LFSR_SEED
    seen, s = set(), _LFSR_SEED
    for _ in range(5000):  # no early repeat near the seed
        assert s not in seen
        seen.add(s)
        s = _lfsr_step(s)


def test_clock_watchdog_trip_is_cleared_only_after_a_new_applied_set():
    trace = run_cycles(
        lambda c: {"strobe": 0, "clear": int(c in (30, 45)), "applied": int(c == 40)}, 60, timeout_init=20
    )
    assert first(trace, "fault_watchdog") == 21
    assert trace[31]["fault_watchdog"] == 1  # cause persists at the first clear
    assert first(trace, "fault_watchdog", 0, start=21) == 46


def test_random_stimulus_with_arm_and_clock_watchdog_matches_the_cycle_model():
    rng = random.Random(5)
    inputs, estop_n = [], 1
    for cycle in range(3000):
        if rng.random() < 0.004:
            estop_n ^= 1
        inputs.append(
            timebase_inputs(cycle)
            | {
                "applied": int(rng.random() < 0.03),
                "watchdog_strobes": rng.choice([0, 3]) if cycle % 500 == 0 else 3,
                "estop_n": estop_n,
                "clear": int(rng.random() < 0.05),
                "arm": int(rng.random() < 0.05),
            }
        )
    for cycle in range(1, 3000):  # hold watchdog_strobes between the 500-cycle changes
        if cycle % 500:
            inputs[cycle]["watchdog_strobes"] = inputs[cycle - 1]["watchdog_strobes"]
    trace = run_cycles(lambda c: inputs[c], len(inputs), timeout_init=30)
    model = SafetyModel(timeout_init=30)
    assert trace == [model.cycle(**entry) for entry in inputs]
    ons = sum(1 for a, b in zip(trace, trace[1:]) if a["drive_enable_n"] and not b["drive_enable_n"])
    assert ons >= 3


def test_watchdog_timeout_out_of_range_is_a_one_line_error():
    with pytest.raises(
        ValueError, match=r"^watchdog_timeout_cycles must be an integer in 1..16777215, not 0$"
    ):
        SafetyMonitor(watchdog_timeout_cycles=0)


@pytest.mark.parametrize("n_filter", [2, 4])
def test_estop_filter_ignores_low_pulses_shorter_than_n_and_trips_on_n(n_filter):
    def stimulus(c):
        short = 10 <= c < 10 + n_filter - 1  # one clock too short
        long_ = 40 <= c < 40 + n_filter  # exactly N
        return {"estop_n": int(not (short or long_))}

    dut = SafetyMonitor(watchdog_timeout_cycles=LONG_TIMEOUT, estop_filter_cycles=n_filter)
    defaults = {"applied": 0, "clear": 0, "watchdog_strobes": 0, "arm": 0}
    trace = run_trace(
        dut, 80, lambda c: defaults | timebase_inputs(c) | stimulus(c), lambda ctx: sample(ctx, dut, OUTPUTS)
    )
    assert all(trace[c]["safe"] == 0 for c in range(40))
    assert first(trace, "safe") == 40 + ESTOP_RESPONSE_CYCLES + n_filter - 1


def test_estop_filter_cycles_out_of_range_is_a_one_line_error():
    with pytest.raises(ValueError, match=r"^estop_filter_cycles must be an integer in 0..65535, not -1$"):
        SafetyMonitor(estop_filter_cycles=-1)
