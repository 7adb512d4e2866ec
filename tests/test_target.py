"""deltaservo.dsp.target: costs as data, the cycle counter, custom targets."""

from __future__ import annotations

import pytest

from deltaservo.dsp import fixed as fx
from deltaservo.dsp.target import (
    C28X_150MHZ,
    CORTEX_M4_168MHZ,
    CycleCounter,
    Target,
    UnknownOperationError,
    bus_access_cycles,
    c28x_target,
)


def test_c28x_costs_are_the_iqmath_readme_figures_from_the_notes():
    t = C28X_150MHZ
    assert t.clock_hz == 150e6
    figures = {
        "mul": 5,
        "mul_round": 22,
        "mul_round_sat": 30,
        "sat": 7,
        "abs": 2,
        "div": 73,
        "sqrt": 70,
        "sin": 49,
        "cos": 47,
        "atan2": 118,
        "mpy_i32": 3,
        "iq_to_f": 23,
    }
    assert {op: t.cost(op) for op in figures} == figures
    for op in figures:
        assert t.sources[op].startswith("notes"), op


def test_rounding_and_saturating_multiply_cost_4_to_6_times_the_plain_one_on_c28x():
    t = C28X_150MHZ
    assert 4 <= t.cost("mul_round") / t.cost("mul") <= 6
    assert 4 <= t.cost("mul_round_sat") / t.cost("mul") <= 6


def test_every_cost_has_a_source():
    for t in (C28X_150MHZ, CORTEX_M4_168MHZ):
        assert set(t.sources) == set(t.costs), t.name


def test_unknown_operation_error_names_the_op_on_one_line():
    with pytest.raises(
        UnknownOperationError,
        match=r"^unknown operation 'fft' for target "
        r"C28x-150MHz \(known: abs, add, ",
    ) as e:
        C28X_150MHZ.cost("fft")
    assert "\n" not in str(e.value) and isinstance(e.value, ValueError)
    with pytest.raises(UnknownOperationError, match=r"^unknown operation 'sqrt' for target Cortex-M4-168MHz"):
        CycleCounter(CORTEX_M4_168MHZ).charge("sqrt")


def test_counter_sums_charged_costs_and_counts_per_op():
    c = CycleCounter(C28X_150MHZ)
    for _ in range(3):
        c.charge("mul")
    c.charge("sat")
    c.charge("load", 4)
    assert c.cycles == 3 * 5 + 7 + 4 * 1
    assert c.counts == {"mul": 3, "sat": 1, "load": 4}
    assert c.seconds == pytest.approx(26 / 150e6)
    c.reset()
    assert (c.cycles, c.counts) == (0, {})


def test_failed_charge_leaves_the_counter_unchanged():
    c = CycleCounter(C28X_150MHZ)
    c.charge("add")
    with pytest.raises(UnknownOperationError):
        c.charge("nop")
    assert (c.cycles, c.counts) == (1, {"add": 1})


def test_custom_target_is_plain_data_and_drives_compiled_sites():
    toy = Target("toy-1MHz", 1e6, {"mul": 2, "add": 1, "sat": 3, "shift": 1})
    c = CycleCounter(toy)
    q = fx.SQ(1, 15)
    mul = fx.mul_op(q, q, q, counter=c)
    add = fx.add_op(q, q, q, overflow=fx.SATURATE, counter=c)
    add(mul(100, 200), 5)
    assert c.cycles == 2 + 1 + 3
    assert toy.seconds(c.cycles) == pytest.approx(6e-6)
    with pytest.raises(UnknownOperationError, match=r"^unknown operation 'mul_round' for target toy-1MHz"):
        fx.mul_op(q, q, q, fx.HALF_UP, counter=c)


def test_with_costs_overrides_and_marks_the_source():
    fast = C28X_150MHZ.with_costs("C28x-fastdiv", div=40, cla_mpy=2)
    assert (fast.name, fast.cost("div"), fast.cost("cla_mpy"), fast.cost("mul")) == ("C28x-fastdiv", 40, 2, 5)
    assert fast.sources["div"] == "override" and C28X_150MHZ.cost("div") == 73


def test_costs_mapping_is_read_only():
    with pytest.raises(TypeError):
        C28X_150MHZ.costs["mul"] = 1  # type: ignore[index]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"clock_hz": 0}, r"^clock_hz must be > 0, not 0$"),
        ({"costs": {"mul": -1}}, r"^cost of 'mul' must be an int >= 0 cycles, not -1$"),
        ({"costs": {"mul": True}}, r"^cost of 'mul' must be an int >= 0 cycles, not True$"),
        ({"costs": {"mul": 2.5}}, r"^cost of 'mul' must be an int >= 0 cycles, not 2\.5$"),
        ({"name": ""}, r"^target name must be a non-empty str, not ''$"),
        ({"sources": {"div": "x"}}, r"^source given for unknown operation 'div'$"),
    ],
)
def test_bad_target_is_rejected_naming_the_value(kwargs, message):
    args = {"name": "t", "clock_hz": 1e6, "costs": {"mul": 1}} | kwargs
    with pytest.raises(ValueError, match=message):
        Target(**args)


def test_external_bus_cost_is_lead_plus_active_plus_trail():
    assert bus_access_cycles(1, 3, 1) == 5
    assert C28X_150MHZ.cost("xbus_read") == 5 and C28X_150MHZ.cost("xbus_write") == 4
    slow = c28x_target(xintf_read=(3, 7, 3), xintf_write=(3, 7, 3))
    assert slow.cost("xbus_read") == 13 and "3+7+3" in slow.sources["xbus_read"]
    with pytest.raises(ValueError, match=r"^bus active must be an int >= 1 cycles, not 0$"):
        bus_access_cycles(1, 0, 1)


def test_cortex_m4_charges_wide_arithmetic_per_32_bit_word_with_trm_sources():
    t = CORTEX_M4_168MHZ
    assert t.clock_hz == 168e6
    assert (t.cost("sat32"), t.cost("div")) == (1, 12)  # SSAT 1, SDIV worst case 12
    # a 32-bit core: an add or sub costs one instruction per 32-bit word of its operands
    for op in ("add", "sub"):
        assert [t.cost(f"{op}{w}") for w in (32, 64, 128)] == [1, 2, 4]
    assert t.cost("mul32x64") == 2 * t.cost("mul32") + t.cost("add64")  # two long multiplies + carry
    assert t.cost("sat32") < t.cost("sat64") < t.cost("sat128")
    # the census keys are charged at the width the model runs them (64-bit accumulators, exact
    # products of a 32-bit coefficient and a 64-bit accumulator)
    assert (t.cost("mul"), t.cost("add"), t.cost("sub")) == (
        t.cost("mul32x64"),
        t.cost("add128"),
        t.cost("sub64"),
    )
    for op in ("add64", "mul32x64", "sat128", "load", "branch", "div"):
        assert "Cortex-M4 TRM" in t.sources[op]
    assert t.cost("mul_round_sat") < C28X_150MHZ.cost("mul_round_sat")


def test_interrupt_latency_is_in_the_table():
    assert C28X_150MHZ.cost("isr_entry") == 14
    assert CORTEX_M4_168MHZ.cost("isr_entry") == 12
