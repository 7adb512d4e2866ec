"""The boards ``hdl build --board`` knows: their oscillator, PLL family, default clock and the
header pins the core's ports are placed on (in the order of the core's signature)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Board", "BOARDS", "board"]


@dataclass(frozen=True)
class Board:
    """``pins``: (label on the board, connector name, connector number, pin) in placement order.
    ``clk_hz``: the default core clock, the highest the PLL makes exactly that met timing in the
    measurement of docs/boards.md. ``reset``: the user button used as reset (resource, number)."""

    name: str
    platform: str  # amaranth_boards module.class
    family: str  # "ice40" or "ecp5"
    osc: str  # the oscillator resource
    osc_hz: int
    clk_hz: int
    reset: tuple[str, int]
    pins: tuple[tuple[str, str, int, str], ...]
    default_output: str
    io_attrs: tuple[tuple[str, str | int], ...]
    pullup: tuple[str, str | int]

    def platform_class(self):
        import importlib

        module, cls = self.platform.rsplit(".", 1)
        return getattr(importlib.import_module(module), cls)


def _pmods():
    out = []
    for conn, label in ((0, "PMOD1A"), (1, "PMOD1B"), (2, "PMOD2")):
        out += [(f"{label}-{p}", "pmod", conn, str(p)) for p in (1, 2, 3, 4, 7, 8, 9, 10)]
    return tuple(out)


def _gpio():
    out = []
    for k in range(28):
        out += [(f"GP{k}", "gpio", 0, f"{k}+"), (f"GN{k}", "gpio", 0, f"{k}-")]
    return tuple(out)


BOARDS = {
    "icebreaker": Board(
        "icebreaker",
        "amaranth_boards.icebreaker.ICEBreakerPlatform",
        "ice40",
        "clk12",
        12_000_000,
        48_000_000,
        ("button", 0),
        _pmods(),
        "dac",
        (("IO_STANDARD", "SB_LVCMOS"),),
        ("PULLUP", 1),
    ),
    "ulx3s-25f": Board(
        "ulx3s-25f",
        "amaranth_boards.ulx3s.ULX3S_25F_Platform",
        "ecp5",
        "clk25",
        25_000_000,
        150_000_000,
        ("button_fire", 0),
        _gpio(),
        "both",
        (("IO_TYPE", "LVCMOS33"),),
        ("PULLMODE", "UP"),
    ),
}


def board(name: str, option: str = "--board") -> Board:
    if name not in BOARDS:
        raise ValueError(f"{option} must be one of {', '.join(BOARDS)}, not {name!r}")
    return BOARDS[name]
