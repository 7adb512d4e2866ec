"""Board top: the board oscillator through a PLL into the ``sync`` domain, reset held by the
reset synchroniser until the PLL has locked (and while the reset button is pressed), and the
:class:`~deltaservo.hdl.top.ServoCore` (SPI host interface) with every port on a header pin.

Pin placement: the core's ports in signature order, bit by bit, onto the board's header pins in
the order :data:`~deltaservo.hdl.boards.boards.BOARDS` lists them (:func:`pin_plan`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from amaranth import ClockDomain, Elaboratable, Instance, Module, Signal
from amaranth.build import Attrs, Pins, Resource
from amaranth.lib.cdc import ResetSynchronizer
from amaranth.lib.wiring import In

from deltaservo.hdl.boards.boards import Board
from deltaservo.hdl.boards.pll import Ecp5Pll, Ice40Pll, ecp5_pll, ice40_pll

__all__ = ["BoardTop", "PinUse", "pin_plan", "PinsExhausted", "make_core", "ROW_PINS"]


class PinsExhausted(ValueError):
    """The build needs more header pins than the board has."""


@dataclass(frozen=True)
class PinUse:
    port: str  # core port, with [bit] for multi-bit ports
    direction: str  # "i" or "o"
    label: str  # header pin as printed on the board
    conn: tuple[str, int]
    pin: str
    package_pin: str


def make_core(n_axes: int, clk_hz: int, output: str, **kw: Any) -> Any:
    """ServoCore with the SPI host interface (issue 16's bridge); a core without one is refused."""
    import inspect

    from deltaservo.hdl.top import ServoCore

    if "bus" not in inspect.signature(ServoCore).parameters:
        raise ValueError(
            "this build's ServoCore has no SPI host interface (hdl/spi.py, issue 16): "
            "merge the board-safe work first"
        )
    kwargs: dict[str, Any] = {"n_axes": n_axes, "clk_hz": clk_hz, "output": output, "bus": "spi", **kw}
    return ServoCore(**kwargs)


#: header pins per row: a group of ports (the host SPI, the DAC, one encoder, ...) starts a row
ROW_PINS = 4


def _groups(core):
    """The core's port bits in wiring groups: host SPI, safety pins, each DAC, each encoder, each
    PWM pair, anything else last."""
    bits = {}
    for path, member, value in core.signature.flatten(core):
        name = "_".join(map(str, path))
        d = "i" if member.flow is In else "o"
        many = len(value) > 1 or name.startswith(("enc_", "dac_", "pwm_"))
        for bit in range(len(value)):
            bits[(name, bit)] = (f"{name}[{bit}]" if many else name, d)
    groups = [
        [k for k in bits if k[0].startswith("spi_")],
        [k for k in bits if k[0] in ("estop_n", "drive_enable_n", "irq")],
    ]
    for prefix, names in (
        ("dac", ("dac_sclk", "dac_sdin", "dac_sync_n", "dac_ldac_n")),
        ("enc", ("enc_a", "enc_b", "enc_index")),
        ("pwm", ("pwm_h", "pwm_l", "pwm_dir")),
    ):
        width = max((k[1] + 1 for k in bits if k[0].startswith(prefix + "_")), default=0)
        groups += [[(n, i) for n in names if (n, i) in bits] for i in range(width)]
    placed = {k for g in groups for k in g}
    groups.append([k for k in bits if k not in placed])
    return [[bits[k] for k in g] for g in groups if g]


def pin_plan(board: Board, core: Any) -> list[PinUse]:
    """Every port bit of ``core`` on a header pin of ``board``, each group from the start of a row
    of :data:`ROW_PINS` (:class:`PinsExhausted` if the headers are short)."""
    groups = _groups(core)
    rows = sum(-(-len(g) // ROW_PINS) for g in groups)
    have = len(board.pins) // ROW_PINS
    if rows > have:
        n_bits = sum(len(g) for g in groups)
        raise PinsExhausted(
            f"this build needs {n_bits} pins in {rows} rows of {ROW_PINS}, {board.name} has "
            f"{have} rows on its headers: use fewer --axes or --output dac"
        )
    plat = board.platform_class()
    conns = {(c.name, c.number): c for c in plat.connectors}
    plan, row = [], 0
    for g in groups:
        for k, (port, d) in enumerate(g):
            label, cname, cnum, pin = board.pins[row * ROW_PINS + k]
            plan.append(PinUse(port, d, label, (cname, cnum), pin, conns[(cname, cnum)].mapping[pin]))
        row += -(-len(g) // ROW_PINS)
    return plan


class BoardTop(Elaboratable):
    """``core`` (from :func:`make_core`) at ``clk_hz`` on ``board``."""

    def __init__(self, board: Board, core: Any, clk_hz: int) -> None:
        self.board, self.core, self.clk_hz = board, core, clk_hz
        try:
            self.pll: Ice40Pll | Ecp5Pll = (ice40_pll if board.family == "ice40" else ecp5_pll)(
                board.osc_hz, clk_hz
            )
            self.plan = pin_plan(board, core)
        except ValueError:
            core._MustUse__silence = True  # a refused build is not an unused design
            self._MustUse__silence = True
            raise

    def resources(self) -> list[Resource]:
        attrs = dict(self.board.io_attrs)
        res = []
        for k, use in enumerate(self.plan):
            a = dict(attrs)
            if use.port == "spi_cs_n":  # no host plugged in: no frame
                a[self.board.pullup[0]] = self.board.pullup[1]
            res.append(Resource(f"ds_{k}", 0, Pins(use.pin, dir=use.direction, conn=use.conn), Attrs(**a)))
        return res

    def elaborate(self, platform):
        m = Module()
        m.domains.sync = cd_sync = ClockDomain("sync")
        lock = Signal()
        b, p = self.board, self.pll
        if isinstance(p, Ice40Pll):
            osc = platform.request(b.osc, dir="-")
            m.submodules.pll = Instance(
                "SB_PLL40_PAD",
                p_FEEDBACK_PATH="SIMPLE",
                p_DIVR=p.divr,
                p_DIVF=p.divf,
                p_DIVQ=p.divq,
                p_FILTER_RANGE=p.filter_range,
                i_PACKAGEPIN=osc.io,
                i_RESETB=1,
                i_BYPASS=0,
                o_PLLOUTGLOBAL=cd_sync.clk,
                o_LOCK=lock,
            )
        else:
            assert isinstance(p, Ecp5Pll)
            osc = platform.request(b.osc)
            m.submodules.pll = Instance(
                "EHXPLLL",
                a_FREQUENCY_PIN_CLKI=str(b.osc_hz // 1_000_000),
                a_FREQUENCY_PIN_CLKOP=str(self.clk_hz // 1_000_000),
                a_ICP_CURRENT="12",
                a_LPF_RESISTOR="8",
                a_MFG_ENABLE_FILTEROPAMP="1",
                a_MFG_GMCREF_SEL="2",
                p_PLLRST_ENA="DISABLED",
                p_INTFB_WAKE="DISABLED",
                p_STDBY_ENABLE="DISABLED",
                p_DPHASE_SOURCE="DISABLED",
                p_OUTDIVIDER_MUXA="DIVA",
                p_OUTDIVIDER_MUXB="DIVB",
                p_OUTDIVIDER_MUXC="DIVC",
                p_OUTDIVIDER_MUXD="DIVD",
                p_CLKI_DIV=p.clki_div,
                p_CLKOP_ENABLE="ENABLED",
                p_CLKOP_DIV=p.clkop_div,
                p_CLKOP_CPHASE=(p.clkop_div - 1) // 2,
                p_CLKOP_FPHASE=0,
                p_FEEDBK_PATH="CLKOP",
                p_CLKFB_DIV=p.clkfb_div,
                i_RST=0,
                i_STDBY=0,
                i_CLKI=osc.i,
                o_CLKOP=cd_sync.clk,
                i_CLKFB=cd_sync.clk,
                i_PHASESEL0=0,
                i_PHASESEL1=0,
                i_PHASEDIR=1,
                i_PHASESTEP=1,
                i_PHASELOADREG=1,
                i_PLLWAKESYNC=0,
                i_ENCLKOP=0,
                o_LOCK=lock,
            )
        # nextpnr derives the core clock's constraint from the oscillator pin's through the PLL
        # (a constraint on cd_sync.clk would be named after a core net nextpnr does not find)
        # reset: asserted at once while the PLL is unlocked or the button is pressed, released
        # synchronously two clocks after both are gone
        button = platform.request(*b.reset)
        m.submodules.reset_sync = ResetSynchronizer(~lock | button.i, domain="sync")

        m.submodules.core = core = self.core
        ports = {}
        for path, _, value in core.signature.flatten(core):
            ports["_".join(map(str, path))] = value
        for k, use in enumerate(self.plan):
            pad = platform.request(f"ds_{k}", 0)
            name, _, bit = use.port.partition("[")
            value = ports[name][int(bit[:-1])] if bit else ports[name]
            m.d.comb += value.eq(pad.i) if use.direction == "i" else pad.o.eq(value)
        return m
