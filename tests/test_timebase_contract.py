"""The shared closed-loop time base: edge schedule, DSP/FPGA time, commit rule, and the contract's
promise that the strobe on boundary n latches exactly c_n (checked in the bit-true FPGA model)."""

import random

import pytest

from deltaservo.firmware_model.timebase import (
    QUADRATURE_STATES,
    EncoderTooFastError,
    TimeBase,
    TimeBaseError,
    decoder_latency_cycles,
    edge_schedule,
    first_strobe_from_irq,
    pin_levels,
)
from deltaservo.hdl.model import ServoCoreModel
from deltaservo.hdl.regmap import BUS_ACCESS_CYCLES


def test_edge_schedule_walks_one_quadrature_step_per_event_up_and_down():
    for c_from, c_to in ((0, 5), (7, 2), (-3, 1)):
        ev = edge_schedule(c_from, c_to, 1000, 5000)
        assert len(ev) == abs(c_to - c_from)
        levels = [pin_levels(c_from)] + [(a, b) for _, a, b in ev]
        for (a0, b0), (a1, b1) in zip(levels, levels[1:]):
            assert (a0 != a1) + (b0 != b1) == 1  # never an illegal (double) change
        assert levels[-1] == QUADRATURE_STATES[c_to % 4]


def test_edges_are_evenly_spaced_and_the_last_leaves_the_decoder_latency():
    guard = decoder_latency_cycles(3)  # 3 + 3
    ev = edge_schedule(0, 3, 100, 5000, filter_cycles=3)
    spacing = (5000 - guard) // 3  # 1664, by hand
    assert [c for c, _, _ in ev] == [100 + spacing, 100 + 2 * spacing, 100 + 3 * spacing]
    assert ev[-1][0] <= 100 + 5000 - guard


def test_no_motion_gives_no_events():
    assert edge_schedule(42, 42, 0, 5000) == []


def test_more_edges_than_the_filter_allows_is_a_one_line_error():
    # filter 3: spacing >= 3, guard 6 -> at most (5000 - 6) // 3 = 1664 counts per window
    assert len(edge_schedule(0, 1664, 0, 5000, filter_cycles=3)) == 1664
    with pytest.raises(EncoderTooFastError, match=r"^encoder moves 1665 counts .* 1664 ") as exc:
        edge_schedule(0, 1665, 0, 5000, filter_cycles=3)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"plant_rate_hz": 7_000}, "plant_rate_hz must divide clk_hz"),
        ({"control_rate_hz": 3_000}, "control_rate_hz must divide clk_hz"),
        ({"plant_rate_hz": 4_000, "control_rate_hz": 1_000, "clk_hz": 50_000_000}, None),
        (
            {"plant_rate_hz": 2_500, "control_rate_hz": 2_000, "clk_hz": 50_000_000},
            "must be a multiple of control_rate_hz",
        ),
        ({"filter_cycles": 256}, "filter_cycles must be <= 255, not 256"),
        ({"dsp_clock_hz": 0}, "dsp_clock_hz must be a number > 0, not 0"),
    ],
)
def test_rates_that_do_not_give_whole_cycles_are_rejected(kwargs, message):
    if message is None:
        assert TimeBase(**kwargs).plant_steps_per_sample == 4
        return
    with pytest.raises(TimeBaseError, match=message):
        TimeBase(**kwargs)


def test_default_rates_give_the_contract_figures():
    tb = TimeBase()
    assert (tb.cycles_per_plant_step, tb.sample_period_cycles, tb.plant_steps_per_sample) == (
        5000,
        50_000,
        10,
    )
    tb = tb.with_t0(13)
    assert tb.boundary_cycle(10) == tb.strobe_cycle(1) == 13 + 50_000
    assert tb.irq_cycle(0) == 14 and first_strobe_from_irq(14) == 13
    assert tb.first_boundary_at_or_after(13) == 0
    assert tb.first_boundary_at_or_after(14) == 1
    assert tb.first_boundary_at_or_after(13 + 5000) == 1


def test_dsp_time_maps_to_the_next_fpga_cycle_and_back():
    tb = TimeBase()  # 150 MHz DSP, 50 MHz FPGA: 3 DSP cycles per FPGA cycle
    assert [tb.dsp_to_fpga_cycle(100, d) for d in range(8)] == [100, 101, 101, 101, 102, 102, 102, 103]
    for m in range(100, 120):
        d = tb.fpga_to_dsp_cycle(100, m)
        assert tb.dsp_to_fpga_cycle(100, d) >= m  # the DSP has reached m ...
        assert d == 0 or tb.dsp_to_fpga_cycle(100, d - 1) < m  # ... and not one cycle earlier
    odd = TimeBase(dsp_clock_hz=168e6)  # Cortex-M4: 3.36 DSP cycles per FPGA cycle
    assert odd.dsp_to_fpga_cycle(0, 336) == 100 and odd.dsp_to_fpga_cycle(0, 337) == 101


def test_commit_is_late_at_or_after_the_apply_point():
    tb = TimeBase()
    # the pulse is 2 cycles after the write: write at strobe + d - 3 pulses at phase d - 1 (in time)
    assert not tb.commit_is_late(1000 + 2497, 1000, 2500)
    assert tb.commit_is_late(1000 + 2498, 1000, 2500)
    assert not tb.commit_is_late(1000 + 40_000, 1000, 0)  # immediate mode
    assert tb.commit_is_late(1000 + 49_999, 1000, 0)  # pulse in the next period


def _configure(model, tb, t):
    rm = model.regmap
    for name, value in (("SAMPLE_PERIOD_CYCLES", tb.sample_period_cycles), ("CONTROL", 1)):
        model.write(t, rm.address(name), value)
        t += BUS_ACCESS_CYCLES
    model.advance(t)
    return model.next_strobe_cycle()


def test_snapshot_at_each_strobe_is_the_count_scheduled_for_that_boundary():
    """Random walk with the maximum rate included: POSITION latched on the strobe of boundary n
    equals c_n, for every strobe, in the bit-true FPGA model."""
    rng = random.Random(4)
    tb = TimeBase(plant_rate_hz=10_000, control_rate_hz=5_000)  # 2 boundaries per strobe
    model = ServoCoreModel(1, tb.clk_hz, "dac", sample_rate_hz=tb.control_rate_hz)
    t0 = _configure(model, tb, 10)
    tb = tb.with_t0(t0)
    c, expected, seen = 0, [], []
    for n in range(40):
        if n % tb.plant_steps_per_sample == 0:
            expected.append(c)
        step = rng.choice([0, 1, -1, 7, -30, 1664, -1664])
        model.add_encoder_events(0, [(cy, a, b, 0) for cy, a, b in tb.window_edges(n, c, c + step)])
        c += step
        if n % tb.plant_steps_per_sample == 0:
            word = model.read(
                tb.strobe_cycle(n // tb.plant_steps_per_sample) + 1, model.regmap.address("POSITION", 0)
            )
            seen.append(word - (1 << 32) if word >> 31 else word)
    assert seen == expected
