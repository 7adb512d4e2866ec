"""``deltaservo hdl build --board``: PLL settings, the pin plan and the refusals (fast). The
bitstreams themselves come from bench/bench_boards.py (minutes of place and route)."""

from fractions import Fraction

import pytest

from deltaservo.hdl.boards.boards import BOARDS
from deltaservo.hdl.boards.pll import PllError, ecp5_pll, ice40_pll
from deltaservo.hdl.boards.top import ROW_PINS, PinsExhausted, make_core, pin_plan
from deltaservo.sim import cli


def test_ice40_pll_makes_the_clock_exactly_within_the_vco_and_pfd_ranges():
    for f_out in (36_000_000, 42_000_000, 48_000_000):
        p = ice40_pll(12_000_000, f_out)
        pfd = Fraction(12_000_000, p.divr + 1)
        vco = pfd * (p.divf + 1)
        assert vco / (1 << p.divq) == f_out
        assert 10e6 <= pfd <= 133e6 and 533e6 <= vco <= 1066e6
    # icepll -i 12 -o 36 (yowasp-icepll 0.11) prints DIVR 0, DIVF 47, DIVQ 4, FILTER_RANGE 1
    p = ice40_pll(12_000_000, 36_000_000)
    assert (p.divr, p.divf, p.divq, p.filter_range) == (0, 47, 4, 1)


def test_ecp5_pll_matches_ecppll_for_100_mhz_from_25():
    p = ecp5_pll(25_000_000, 100_000_000)
    # ecppll -i 25 -o 100: refclk divisor 1, feedback divisor 4, clkout0 divisor 6, VCO 600 MHz
    assert (p.clki_div, p.clkfb_div, p.clkop_div) == (1, 4, 6)


def test_a_clock_the_pll_cannot_make_names_the_option_and_the_nearest():
    with pytest.raises(PllError, match=r"--clk-mhz 41 MHz .*nearest: 40\.5, 41\.25, 42 MHz"):
        ice40_pll(12_000_000, 41_000_000)


def _core(n, pwm):
    """The real ServoCore with the SPI host interface (ports only are used: never elaborated)."""
    core = make_core(n, 48_000_000, "both" if pwm else "dac")
    core._MustUse__silence = True
    return core


@pytest.mark.parametrize("name,pwm", [("icebreaker", False), ("ulx3s-25f", True)])
def test_pin_plan_places_every_port_bit_once_on_distinct_pins_in_row_groups(name, pwm):
    core = _core(3, pwm)
    plan = pin_plan(BOARDS[name], core)
    expected = sum(len(v) for _, _, v in core.signature.flatten(core))
    assert len(plan) == expected == len({u.port for u in plan}) == len({u.package_pin for u in plan})
    index = {u.port: [p[0] for p in BOARDS[name].pins].index(u.label) for u in plan}
    for first in ("spi_sclk", "estop_n", "dac_sclk[0]", "enc_a[0]", "enc_a[1]", "enc_a[2]"):
        assert index[first] % ROW_PINS == 0, first
    assert index["enc_b[1]"] == index["enc_a[1]"] + 1  # one encoder's pins side by side


def test_icebreaker_cannot_fit_three_axes_with_pwm():
    with pytest.raises(PinsExhausted, match="29 pins in 9 rows of 4, icebreaker has 6 rows"):
        pin_plan(BOARDS["icebreaker"], _core(3, True))


@pytest.mark.parametrize(
    "argv,names",
    [
        (["--board", "de10"], "--board"),
        (["--board", "icebreaker", "--clk-mhz", "41"], "--clk-mhz"),
        (["--board", "ulx3s-25f", "--axes", "9"], "--axes"),
        (["--board", "ulx3s-25f", "--output", "both!"], "--output"),
    ],
)
def test_bad_build_options_are_one_line_and_write_nothing(capsys, tmp_path, argv, names):
    out = tmp_path / "board"
    rc = cli.main(["hdl", "build", *argv, "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and names in err
    assert not out.exists()


def test_missing_synthesis_tool_is_one_line_naming_it_and_the_extra(capsys, tmp_path, monkeypatch):
    from deltaservo.hdl.boards import build

    monkeypatch.setitem(build._TOOLS, "ice40", ("yosys", "nextpnr-nowhere", "icepack"))
    out = tmp_path / "board"
    rc = cli.main(["hdl", "build", "--board", "icebreaker", "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "yowasp-nextpnr-nowhere not found" in err and "pip install -e .[synth]" in err
    assert not out.exists()
