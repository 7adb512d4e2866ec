"""PLL settings for the board oscillators, solved exactly (integer dividers, no rounding): a clock
the PLL cannot make is refused with the nearest ones it can.

iCE40 SB_PLL40_PAD, simple feedback (iCE40 sysCLOCK PLL guide, as icepll):
``f_out = f_in·(DIVF + 1) / ((DIVR + 1)·2^DIVQ)``, DIVR 0..15, DIVF 0..127, DIVQ 1..6, PFD
``f_in/(DIVR + 1)`` in 10..133 MHz, VCO ``PFD·(DIVF + 1)`` in 533..1066 MHz, out 16..275 MHz.

ECP5 EHXPLLL, CLKOP fed back (as ecppll): ``f_out = f_in·CLKFB_DIV / CLKI_DIV``, CLKI_DIV
1..128, CLKFB_DIV 1..80, CLKOP_DIV 1..128, PFD ``f_in/CLKI_DIV`` >= 3.125 MHz, VCO
``f_out·CLKOP_DIV`` in 400..800 MHz.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

__all__ = ["PllError", "Ice40Pll", "Ecp5Pll", "ice40_pll", "ecp5_pll"]


class PllError(ValueError):
    """The requested clock is not an exact PLL output of the board oscillator."""


@dataclass(frozen=True)
class Ice40Pll:
    divr: int
    divf: int
    divq: int
    filter_range: int
    f_out_hz: int


@dataclass(frozen=True)
class Ecp5Pll:
    clki_div: int
    clkfb_div: int
    clkop_div: int
    f_out_hz: int


def _refuse(option, f_out_hz, f_in_hz, exact):
    near = sorted(exact, key=lambda f: abs(f - f_out_hz))[:3]
    raise PllError(
        f"{option} {f_out_hz / 1e6:g} MHz is not an exact PLL output of the {f_in_hz / 1e6:g} MHz "
        f"oscillator; nearest: {', '.join(f'{f / 1e6:g}' for f in sorted(near))} MHz"
    )


def ice40_pll(f_in_hz: int, f_out_hz: int, option: str = "--clk-mhz") -> Ice40Pll:
    """The iCE40 setting with the lowest VCO that makes ``f_out_hz`` exactly."""
    mhz = Fraction(1_000_000)
    found, exact = [], set()
    for divr in range(16):
        pfd = Fraction(f_in_hz, divr + 1)
        if not 10 * mhz <= pfd <= 133 * mhz:
            continue
        for divf in range(128):
            vco = pfd * (divf + 1)
            if not 533 * mhz <= vco <= 1066 * mhz:
                continue
            for divq in range(1, 7):
                out = vco / (1 << divq)
                if 16 * mhz <= out <= 275 * mhz and out.denominator == 1:
                    exact.add(int(out))
                    if out == f_out_hz:
                        found.append((vco, divr, divf, divq, pfd))
    if not found:
        _refuse(option, f_out_hz, f_in_hz, exact)
    _, divr, divf, divq, pfd = min(found)
    # FILTER_RANGE by PFD band (as icepll)
    fr = next((i for i, top in enumerate((17, 26, 44, 66, 101), 1) if pfd < top * mhz), 6)
    return Ice40Pll(divr, divf, divq, fr, f_out_hz)


def ecp5_pll(f_in_hz: int, f_out_hz: int, option: str = "--clk-mhz") -> Ecp5Pll:
    """The ECP5 setting with the highest PFD and a VCO nearest 600 MHz that makes ``f_out_hz``."""
    mhz = Fraction(1_000_000)
    best, exact = None, set()
    for clki in range(1, 129):
        pfd = Fraction(f_in_hz, clki)
        if pfd < Fraction(3125, 1000) * mhz or pfd > 400 * mhz:
            continue
        for clkfb in range(1, 81):
            out = pfd * clkfb
            for clkop in range(1, 129):
                vco = out * clkop
                if 400 * mhz <= vco <= 800 * mhz:
                    if out.denominator == 1:
                        exact.add(int(out))
                    if out == f_out_hz:
                        key = (-pfd, abs(vco - 600 * mhz))
                        if best is None or key < best[0]:
                            best = (key, Ecp5Pll(clki, clkfb, clkop, f_out_hz))
    if best is None:
        _refuse(option, f_out_hz, f_in_hz, exact)
        raise AssertionError  # _refuse raised
    return best[1]
