"""CenterAlignedPwm: exact duty, centre alignment, boundary-only compare load, DIR, dead time, safe.

Expectations are hand-derived from the documented contract: a period is 2·top clocks; a channel
with compare c = floor(|duty|·top / 2**15) is high on the 2·c clocks j = top - c .. top + c - 1 of
the period (j counted from period_start); duty is sampled at the middle of a period and used for
the next one.
"""

from functools import cache

import pytest
from amaranth_trace import run_trace

from deltaservo.hdl.pwm import CenterAlignedPwm, PwmConfigError, min_top_cycles

PINS = ("pwm_h", "pwm_l", "dir", "period_start")


def run_pwm(n_cycles, stimulus, n_channels=3):
    """``stimulus(cycle) -> {input: value}`` (``duty`` as a list); return per-cycle pins."""
    dut = CenterAlignedPwm(n_channels)
    return run_trace(
        dut,
        n_cycles,
        stimulus,
        lambda ctx: tuple(ctx.get(getattr(dut, n)) for n in PINS),
        clock_period_s=20e-9,
    )


def constant(**inputs):
    return lambda cycle: inputs if cycle == 0 else {}


def periods(trace):
    """Split a trace into whole periods: lists of (pwm_h, pwm_l, dir) starting at period_start."""
    starts = [c for c, pins in enumerate(trace) if pins[3]]
    return starts, [[p[:3] for p in trace[a:b]] for a, b in zip(starts, starts[1:])]


def bit(word, i):
    return word >> i & 1


def compare(duty, top):
    return abs(duty) * top >> 15


def high_window(duty, top):
    c = compare(duty, top)
    return set(range(top - c, top + c))


def settled(trace, top, skip=3):
    """Periods after the start-up ones (2-clock periods after reset, then the first full ones)."""
    _starts, ps = periods(trace)
    full = [p for p in ps if len(p) == 2 * top]
    return full[skip:]


@pytest.mark.parametrize(
    "top, duties",
    [
        (52, [16384, -32768, 1]),  # minimum top for 3 channels; 50 %, 100 %, below 1 LSB
        (77, [32767, -631, 425]),  # 631·77/2**15 = 1.48 → 1, 425·77/2**15 = 0.9987 → 0
        (300, [-1093, 1092, -12345]),  # 1093·300/2**15 = 10.007 → 10, 1092 → 9.998 → 9
        (1000, [0, -32767, 20000]),
    ],
)
def test_high_clocks_per_period_are_twice_the_floor_compare_over_many_periods(top, duties):
    n_periods = 2 + max(2, 2000 // (2 * top))
    trace = run_pwm(2 * top * n_periods + 120, constant(top_cycles=top, duty=duties))
    ps = settled(trace, top, skip=0)  # the first full period already uses the duty of cycle 0
    assert len(ps) >= 2
    for p in ps:
        for i, d in enumerate(duties):
            assert sum(bit(h, i) for h, _, _ in p) == 2 * compare(d, top)


def test_every_period_lasts_two_top_clocks_and_all_pulses_are_centred_on_its_middle():
    top, duties = 101, [5000, -20000, 31000]
    trace = run_pwm(2 * top * 6, constant(top_cycles=top, duty=duties))
    starts, _ps = periods(trace)
    assert [b - a for a, b in zip(starts[-5:], starts[-4:])] == [2 * top] * 4
    for p in settled(trace, top, skip=1):
        for i, d in enumerate(duties):
            high = [j for j, (h, _, _) in enumerate(p) if bit(h, i)]
            assert set(high) == high_window(d, top)
            assert high == list(range(high[0], high[-1] + 1))  # one contiguous pulse
            assert high[0] + high[-1] == 2 * top - 1  # centre at top - 1/2 for every channel


@cache
def long_period_starts(top, n_cycles):
    """period_start cycles of full-length periods (they do not depend on duty or mode)."""
    trace = run_pwm(n_cycles, constant(top_cycles=top))
    starts = [c for c, pins in enumerate(trace) if pins[3]]
    return [a for a, b in zip(starts, starts[1:]) if b - a == 2 * top]


def pulse_windows(trace, start, top, n_channels=3):
    return [{j for j in range(2 * top) if bit(trace[start + j][0], i)} for i in range(n_channels)]


# Duty is sampled in the clock the counter turns: cycle s + top - 2 for the period starting
# (period_start) at s, i.e. top + 2 clocks before the next period starts.
@pytest.mark.parametrize(
    "offset, first_new",
    [
        (lambda t: t // 2, 1),
        (lambda t: t - 2, 1),
        (lambda t: t - 1, 2),
        (lambda t: 3 * t // 2, 2),
    ],
)
def test_duty_change_mid_period_never_alters_the_running_period(offset, first_new):
    # Long pulses that the new duties would cut short (and one they would stretch), so a load
    # anywhere but at the boundary would show in the running period.
    top, old, new = 100, [30000, -31000, 8000], [1000, -2000, 30000]
    n_cycles = 2 * top * 7
    starts = long_period_starts(top, n_cycles)
    k = 2
    change = starts[k] + offset(top)
    trace = run_pwm(n_cycles, lambda c: {"top_cycles": top, "duty": old if c < change else new})
    for n in range(first_new + 2):
        expect = old if n < first_new else new
        assert pulse_windows(trace, starts[k + n], top) == [high_window(d, top) for d in expect]
    assert starts[k + first_new] - change <= 3 * top + 2  # within 1.5 periods + 2 clocks


def test_min_top_cycles_is_the_smallest_top_that_updates_in_the_next_period():
    n = 3
    assert min_top_cycles(n) == 17 * n + 1  # 1 load + 16 shift-add clocks per channel, + 1

    def periods_until_new(top, k):
        old, new = [0, 0, 0], [16384, -16384, 16384]
        n_cycles = 2 * top * 10
        starts = long_period_starts(top, n_cycles)
        change = starts[k] + top // 2  # before the middle of period k
        trace = run_pwm(n_cycles, lambda c: {"top_cycles": top, "duty": old if c < change else new})
        want = [high_window(d, top) for d in new]
        return next(i for i in range(1, 5) if pulse_windows(trace, starts[k + i], top) == want)

    top = min_top_cycles(n)
    assert [periods_until_new(top, k) for k in (2, 3)] == [1, 1]
    slow = [periods_until_new(top - 1, k) for k in (2, 3)]  # multiplier still busy at the boundary
    assert sorted(slow) == [2, 3]  # refreshed every second period, whole sets only


def test_sign_magnitude_mode_dir_is_the_sign_for_whole_periods_and_pwm_l_stays_low():
    top = 64
    seq = [[-1000, 1000, -32768], [1000, -1000, 0], [-5, 5, 32767]]

    def stimulus(c):
        return {"top_cycles": top, "mode": 0, "duty": seq[min(c // (4 * top), 2)]}

    trace = run_pwm(2 * top * 8, stimulus)
    assert not any(pins[1] for pins in trace)  # pwm_l
    _, ps = periods(trace)
    seen = set()
    for p in ps[2:]:
        dirs = {d for _, _, d in p}
        assert len(dirs) == 1  # DIR changes only at a period boundary
        seen |= dirs
    expected = {sum(1 << i for i, d in enumerate(duties) if d < 0) for duties in seq}
    assert expected <= seen


@pytest.mark.parametrize("deadtime", [0, 3, 17])
def test_complementary_mode_both_low_exactly_deadtime_after_each_edge_and_never_both_high(deadtime):
    top, duties = 90, [20000, -32768, 0]
    trace = run_pwm(2 * top * 6, constant(top_cycles=top, duty=duties, mode=1, deadtime_cycles=deadtime))
    assert not any(h & lo for h, lo, _, _ in trace)
    for p in settled(trace, top, skip=1):
        for i, d in enumerate(duties):
            c = compare(d, top)
            ideal = [int(j in high_window(d, top)) for j in range(2 * top)]
            # rising edges delayed by the dead time: the ideal level must have held that long
            exp_h = [int(ideal[j] and (c == top or j - (top - c) >= deadtime)) for j in range(2 * top)]
            exp_l = [
                int(not ideal[j] and (c == 0 or j < top - c or j - (top + c) >= deadtime))
                for j in range(2 * top)
            ]
            assert [bit(h, i) for h, _, _ in p] == exp_h
            assert [bit(lo, i) for _, lo, _ in p] == exp_l
            if 0 < c < top:
                assert sum(1 for h, lo, _ in p if not bit(h, i) and not bit(lo, i)) == 2 * deadtime


def test_safe_forces_every_output_low_on_one_clock_and_resumes_at_a_period_start():
    top = 80
    duties = [-32768, -16000, -4000]  # dir high on all, pwm_h high around the middle
    n_cycles = 2 * top * 7
    starts = long_period_starts(top, n_cycles)
    t_safe = starts[2] + top  # middle of a period: every pwm_h and dir is high
    t_release = t_safe + 30

    def stimulus(c):
        return {"top_cycles": top, "duty": duties, "mode": 0, "safe": int(t_safe <= c < t_release)}

    trace = run_pwm(n_cycles, stimulus)
    assert trace[t_safe][0] == 0b111 and trace[t_safe][2] == 0b111  # all high up to the edge
    assert all(pins[:3] == (0, 0, 0) for pins in trace[t_safe + 1 : t_release + 1])
    resume = starts[3]
    assert all(pins[:3] == (0, 0, 0) for pins in trace[t_release:resume])
    reference = run_pwm(n_cycles, lambda c: {"top_cycles": top, "duty": duties, "mode": 0})
    assert trace[resume:] == reference[resume:]  # the same waveform as if safe had never come


def test_top_zero_keeps_every_output_low_in_both_modes():
    for mode in (0, 1):
        trace = run_pwm(600, constant(top_cycles=0, duty=[-32768, 1000, -1000], mode=mode))
        assert not any(pins[:3] != (0, 0, 0) for pins in trace)


def test_new_top_takes_effect_at_a_boundary_with_compares_rescaled():
    duties = [16384, -8192, 32767]

    def stimulus(c):
        return {"duty": duties, "top_cycles": 60 if c < 600 else 150}

    trace = run_pwm(2000, stimulus)
    _, ps = periods(trace)
    ps = [p for p in ps if len(p) > 2]  # after the 2-clock start-up periods
    lengths = [len(p) for p in ps]
    switch = lengths.index(300)
    assert switch >= 3 and set(lengths[:switch]) == {120} and set(lengths[switch:]) == {300}
    for p in ps[switch:]:
        for i, d in enumerate(duties):
            assert {j for j, (h, _, _) in enumerate(p) if bit(h, i)} == high_window(d, 150)


def test_single_channel_instance_works_at_its_own_minimum_top():
    top = min_top_cycles(1)
    assert top == 18
    trace = run_pwm(2 * top * 8, constant(top_cycles=top, duty=[-9000]), n_channels=1)
    for p in settled(trace, top):
        assert {j for j, (h, _, _) in enumerate(p) if h} == high_window(-9000, top)
        assert all(d == 1 for _, _, d in p)


@pytest.mark.parametrize("bad", [0, 17, -3, 1.5, False])
def test_constructor_rejects_bad_channel_counts_naming_the_value(bad):
    with pytest.raises(PwmConfigError, match=r"^n_channels must be an integer in 1\.\.16, not "):
        CenterAlignedPwm(bad)
    assert issubclass(PwmConfigError, ValueError)


def test_an_active_low_pair_is_the_inverse_of_the_active_high_pair_and_off_high_in_reset_and_safe():
    def stim(cycle):
        out = {"top_cycles": 300, "duty": [12000, 12000, -20000], "mode": 1, "deadtime_cycles": 4}
        if cycle == 0:
            return out
        return {"safe": int(2500 <= cycle < 2600)}

    def run(mask):
        dut = CenterAlignedPwm(3, active_low=mask)
        return run_trace(
            dut, 3400, stim, lambda ctx: tuple(ctx.get(getattr(dut, n)) for n in PINS), clock_period_s=20e-9
        )

    high, low = run(0), run(0b101)
    assert low[0][:2] == (0b101, 0b101)  # off = 1 on the active-low pairs from reset
    assert all(
        lo[0] == hi[0] ^ 0b101 and lo[1] == hi[1] ^ 0b101 and lo[2:] == hi[2:] for hi, lo in zip(high, low)
    )
    assert any(hi[0] & 1 for hi in high[:2500])  # the pair did switch
    assert all(lo[0] == lo[1] == 0b101 for lo in low[2502:2600])  # safe: every pair off


def test_active_low_mask_wider_than_the_channels_is_a_one_line_error():
    with pytest.raises(PwmConfigError, match=r"^active_low must be a bit mask in 0..7, not 8$"):
        CenterAlignedPwm(3, active_low=8)
