"""Wishbone B4 classic register bank generated from a :class:`~deltaservo.hdl.regmap.RegisterMap`.

The ports of the bank follow from the map (``name`` is the register name in lower case; per-axis
registers are ``data.ArrayLayout(unsigned(width), n_axes)`` views, indexed by axis):

======  =====================================================================================
RO      ``name: In(width)`` value the core shows (constant registers have no port)
RW      ``name: Out(width)`` stored value (reset = map reset); ``name_wstb: Out(1 or n_axes)``
        one-clock pulse on the clock after a write, when ``name`` already holds the new value
WO      ``name: Out(width)`` one-clock pulse of the bits written 1 (the clock after the write)
W1C     ``name: Out(width)`` sticky bits; ``name_set: In(width)`` sets bits (set wins over a
        clear in the same clock). ``BUS_ERROR`` bits are also set by the bank itself.
======  =====================================================================================

Bus timing (all in ``sync`` clocks): a request (``cyc & stb``) in clock *n* is acknowledged in
clock *n + 1* with ``dat_r`` from a register (no combinational path from the request to
``dat_r``/``ack``); the master must drop ``stb`` or start a new request after ``ack``. A write
takes effect on the edge that ends clock *n*. ``sel`` byte enables apply to RW, WO and W1C
registers. Unmapped reads return :data:`~deltaservo.hdl.regmap.UNMAPPED_READ_VALUE`; reads of WO
registers return 0; error cases are listed in :mod:`deltaservo.hdl.regmap`.
"""

from __future__ import annotations

from amaranth import Cat, Const, Module, Mux, Signal, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from deltaservo.hdl.formats import BUS_DATA_BITS
from deltaservo.hdl.regmap import UNMAPPED_READ_VALUE, Access, RegisterMap

__all__ = ["wishbone_signature", "RegisterBank", "BankParameterError", "port_name"]


def wishbone_signature(addr_width: int) -> wiring.Signature:
    """Wishbone B4 classic, master's view: ``adr`` (word address), ``dat_w``, ``dat_r`` (32 bits),
    ``sel`` (4 byte enables), ``cyc``, ``stb``, ``we``, ``ack``. A slave takes ``In(...)`` of it."""
    if not isinstance(addr_width, int) or addr_width < 1:
        raise ValueError(f"addr_width must be a positive integer, not {addr_width!r}")
    return wiring.Signature({
        "adr": Out(addr_width),
        "dat_w": Out(BUS_DATA_BITS),
        "dat_r": In(BUS_DATA_BITS),
        "sel": Out(BUS_DATA_BITS // 8),
        "cyc": Out(1),
        "stb": Out(1),
        "we": Out(1),
        "ack": In(1),
    })


def port_name(register_name: str) -> str:
    """Bank port of a register (``"POSITION"`` -> ``"position"``)."""
    return register_name.lower()


def _shape(reg, n_axes):
    return data.ArrayLayout(unsigned(reg.width), n_axes) if reg.per_axis else unsigned(reg.width)


def _init(reg, n_axes):
    return [reg.reset] * n_axes if reg.per_axis else reg.reset


class BankParameterError(ValueError):
    """A :class:`RegisterBank` constructor argument that does not fit the map."""


class RegisterBank(wiring.Component):
    """Register bank of ``regmap`` (see the module docstring for ports and timing).

    Reset: RW registers hold the map's reset values, WO pulses and W1C bits are 0, ``ack`` is 0.

    ``lookahead``: names of RW registers that also get a ``name_next: Out(shape)`` port, the
    value ``name`` will hold in the next cycle (``name`` itself while no write to it is decoded,
    the written bytes merged in during the write request's clock). Combinational from the bus,
    for users that must compare against a register one clock early. The same merge in parts,
    for users that compare each candidate byte first and select after (shorter paths):
    ``name_write_lanes: Out(ceil(width / 8))`` (per-axis: an ``ArrayLayout`` of those), byte
    ``k`` of ``name_next`` comes from ``name_write_data`` when bit ``k`` is 1, else from
    ``name``; ``name_write_data: Out(width)``, the bus ``dat_w`` (shared by every axis).
    """

    def __init__(self, regmap: RegisterMap, *, lookahead=()):
        if not isinstance(regmap, RegisterMap):
            self._MustUse__silence = True  # a rejected constructor call is not an unused design
            raise TypeError(f"regmap must be a RegisterMap, not {regmap!r}")
        for name in lookahead:
            try:
                ok = regmap.definition(name).access is Access.RW
            except (KeyError, ValueError):
                ok = False
            if not ok:
                self._MustUse__silence = True
                raise BankParameterError(f"lookahead needs RW register names, not {name!r}")
        self.regmap = regmap
        self.lookahead = tuple(lookahead)
        n = regmap.n_axes
        members = {"bus": In(wishbone_signature(regmap.addr_width))}
        for reg in regmap.definitions():
            name = port_name(reg.name)
            if reg.access is Access.RO:
                if not reg.constant:
                    members[name] = In(_shape(reg, n))
            elif reg.access is Access.RW:
                members[name] = Out(_shape(reg, n), init=_init(reg, n))
                members[name + "_wstb"] = Out(n if reg.per_axis else 1)
                if reg.name in self.lookahead:
                    lanes = -(-reg.width // 8)
                    members[name + "_next"] = Out(_shape(reg, n))
                    members[name + "_write_lanes"] = Out(data.ArrayLayout(lanes, n) if reg.per_axis else lanes)
                    members[name + "_write_data"] = Out(reg.width)
            elif reg.access is Access.WO:
                members[name] = Out(_shape(reg, n))
            else:  # W1C
                members[name] = Out(_shape(reg, n))
                members[name + "_set"] = In(_shape(reg, n))
        super().__init__(members)

    def _port(self, placed):
        port = getattr(self, port_name(placed.name))
        value = port[placed.axis] if placed.axis is not None else port
        return value.as_value() if isinstance(value, data.View) else value

    def elaborate(self, platform):
        m = Module()
        bus, rm = self.bus, self.regmap
        ack = Signal()
        dat_r = Signal(BUS_DATA_BITS)
        m.d.comb += [bus.ack.eq(ack), bus.dat_r.eq(dat_r)]

        req = Signal()
        m.d.comb += req.eq(bus.cyc & bus.stb & ~ack)
        m.d.sync += ack.eq(req)
        byte_mask = Cat(*[bus.sel[i].replicate(8) for i in range(BUS_DATA_BITS // 8)])
        wdata = Signal(BUS_DATA_BITS)
        m.d.comb += wdata.eq(bus.dat_w & byte_mask)

        err = {"unmapped_read": Signal(), "unmapped_write": Signal(), "ro_write": Signal()}

        # strobes default to 0 every clock
        for placed in rm.registers:
            reg = placed.register
            if reg.access is Access.WO:
                m.d.sync += self._port(placed).eq(0)
            elif reg.access is Access.RW:
                stb = getattr(self, port_name(reg.name) + "_wstb")
                m.d.sync += (stb[placed.axis] if placed.axis is not None else stb).eq(0)

        # W1C: hardware sets (bank errors included), bus clears; set wins
        w1c_clear = {}
        for placed in rm.registers:
            reg = placed.register
            if reg.access is not Access.W1C:
                continue
            value = self._port(placed)
            setp = getattr(self, port_name(reg.name) + "_set")
            setv = setp[placed.axis].as_value() if placed.axis is not None else setp
            if reg.name == "BUS_ERROR":
                setv = setv | self._bus_error_bits(reg, err)
            clear = Signal(reg.width, name=f"{placed.label.lower()}_clear")
            w1c_clear[placed.address] = clear
            m.d.sync += value.eq((value & ~clear) | setv)

        # lookahead: the stored value with this cycle's write merged in (per byte lane)
        for placed in rm.registers:
            reg = placed.register
            if reg.name not in self.lookahead:
                continue
            value = self._port(placed)
            nxt = getattr(self, port_name(reg.name) + "_next")
            nxt = nxt[placed.axis] if placed.axis is not None else nxt
            nxt = nxt.as_value() if isinstance(nxt, data.View) else nxt
            lanes = getattr(self, port_name(reg.name) + "_write_lanes")
            lanes = lanes[placed.axis] if placed.axis is not None else lanes
            if placed.axis in (None, 0):
                m.d.comb += getattr(self, port_name(reg.name) + "_write_data").eq(bus.dat_w[:reg.width])
            hit = req & bus.we & (bus.adr == placed.address)
            for lane in range(-(-reg.width // 8)):
                lo, hi = 8 * lane, min(8 * lane + 8, reg.width)
                m.d.comb += [lanes[lane].eq(hit & bus.sel[lane]),
                             nxt[lo:hi].eq(Mux(lanes[lane], bus.dat_w[lo:hi], value[lo:hi]))]

        with m.If(req & bus.we):
            with m.Switch(bus.adr):
                for placed in rm.registers:
                    reg = placed.register
                    with m.Case(placed.address):
                        if reg.access is Access.RO:
                            m.d.comb += err["ro_write"].eq(1)
                        elif reg.access is Access.RW:
                            value = self._port(placed)
                            # one flip-flop enable per byte lane: no per-bit merge logic
                            for lane in range(-(-reg.width // 8)):
                                lo, hi = 8 * lane, min(8 * lane + 8, reg.width)
                                with m.If(bus.sel[lane]):
                                    m.d.sync += value[lo:hi].eq(bus.dat_w[lo:hi])
                            stb = getattr(self, port_name(reg.name) + "_wstb")
                            m.d.sync += (stb[placed.axis] if placed.axis is not None else stb).eq(1)
                        elif reg.access is Access.WO:
                            m.d.sync += self._port(placed).eq(wdata[:reg.width])
                        else:
                            m.d.comb += w1c_clear[placed.address].eq(wdata[:reg.width])
                with m.Default():
                    m.d.comb += err["unmapped_write"].eq(1)

        with m.If(req & ~bus.we):
            with m.Switch(bus.adr):
                for placed in rm.registers:
                    reg = placed.register
                    with m.Case(placed.address):
                        if reg.access is Access.WO:
                            m.d.sync += dat_r.eq(0)
                        elif reg.constant:
                            m.d.sync += dat_r.eq(reg.reset)
                        else:
                            m.d.sync += dat_r.eq(self._port(placed))
                with m.Default():
                    m.d.sync += dat_r.eq(UNMAPPED_READ_VALUE)
                    m.d.comb += err["unmapped_read"].eq(1)
        return m

    @staticmethod
    def _bus_error_bits(reg, err):
        out = Const(0, reg.width)
        for f in reg.fields:
            out = out | (err[f.name] << f.lsb)
        return out[:reg.width]
