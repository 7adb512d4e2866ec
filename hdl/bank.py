"""Wishbone B4 classic register bank generated from a :class:`~deltaservo.hdl.regmap.RegisterMap`.

The ports of the bank follow from the map (``name`` is the register name in lower case; per-axis
registers are ``data.ArrayLayout(unsigned(width), n_axes)`` views, indexed by axis):

======  =====================================================================================
RO      ``name: In(width)`` value the core shows (constant registers have no port)
RW      ``name: Out(width)`` stored value (reset = map reset); ``name_wstb: Out(1 or n_axes)``
        one-clock pulse in the first clock ``name`` holds a written value
WO      ``name: Out(width)`` one-clock pulse of the bits written 1 (in clock *n + 2*)
W1C     ``name: Out(width)`` sticky bits; ``name_set: In(width)`` sets bits (set wins over a
        clear in the same clock). ``BUS_ERROR`` bits are also set by the bank itself.
======  =====================================================================================

Lockable RW registers (``Register.lockable``) add a ``lock: In(1)`` port: while it is 1 in the
request clock, a write to one of them is ignored and sets ``BUS_ERROR.ro_write``.

Bus timing (all in ``sync`` clocks; one wait state): a request (``cyc & stb``) in clock *n* is
acknowledged in clock *n + 2* (:data:`BUS_ACCESS_CYCLES` = 3 clocks per access, the next request may
start in *n + 3*); ``dat_r`` comes from a register and holds the word as it was in clock *n*. The
request is registered first (address decoded into one flip-flop per writable register), so no
path runs from the bus pins through the decoder into a register's enable or the read multiplexer's
last stage. A write takes effect on the edge that ends clock *n + 1*: the register holds the new
value from clock *n + 2* (:data:`WRITE_EFFECT_CYCLES`), as do BUS_ERROR flags raised by the access.
The master must hold ``stb`` until ``ack``; requests are not pipelined. ``sel`` byte enables
apply to RW, WO and W1C registers. Unmapped reads return
:data:`~deltaservo.hdl.regmap.UNMAPPED_READ_VALUE`; reads of WO
registers return 0; error cases are listed in :mod:`deltaservo.hdl.regmap`.
"""

from __future__ import annotations

from collections.abc import Iterable

from amaranth import Cat, Const, Module, Mux, Signal, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from deltaservo.hdl.formats import BUS_DATA_BITS
from deltaservo.hdl.kept import kept
from deltaservo.hdl.regmap import (
    BUS_ACCESS_CYCLES,
    UNMAPPED_READ_VALUE,
    WRITE_EFFECT_CYCLES,
    Access,
    PlacedRegister,
    RegisterMap,
)

__all__ = [
    "wishbone_signature",
    "RegisterBank",
    "BankParameterError",
    "port_name",
    "READ_BLOCK_BITS",
    "BUS_ACCESS_CYCLES",
    "WRITE_EFFECT_CYCLES",
]

#: The read multiplexer selects within blocks of 2**READ_BLOCK_BITS word addresses first.
READ_BLOCK_BITS = 3


def wishbone_signature(addr_width: int) -> wiring.Signature:
    """Wishbone B4 classic, master's view: ``adr`` (word address), ``dat_w``, ``dat_r`` (32 bits),
    ``sel`` (4 byte enables), ``cyc``, ``stb``, ``we``, ``ack``. A slave takes ``In(...)`` of it."""
    if not isinstance(addr_width, int) or addr_width < 1:
        raise ValueError(f"addr_width must be a positive integer, not {addr_width!r}")
    return wiring.Signature(
        {
            "adr": Out(addr_width),
            "dat_w": Out(BUS_DATA_BITS),
            "dat_r": In(BUS_DATA_BITS),
            "sel": Out(BUS_DATA_BITS // 8),
            "cyc": Out(1),
            "stb": Out(1),
            "we": Out(1),
            "ack": In(1),
        }
    )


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
    value ``name`` will hold in the next cycle (``name`` itself while no write to it is staged,
    the written bytes merged in during clock *n + 1* of the write). One LUT level from the
    stage flip-flops, for users that must compare against a register one clock early. The same merge in parts,
    for users that compare each candidate byte first and select after (shorter paths):
    ``name_write_lanes: Out(ceil(width / 8))`` (per-axis: an ``ArrayLayout`` of those), byte
    ``k`` of ``name_next`` comes from ``name_write_data`` when bit ``k`` is 1, else from
    ``name``; ``name_write_data: Out(width)``, the staged ``dat_w`` (shared by every axis).
    """

    def __init__(self, regmap: RegisterMap, *, lookahead: Iterable[str] = ()):
        if not isinstance(regmap, RegisterMap):
            self._MustUse__silence: bool = True  # a rejected constructor call is not an unused design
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
        if any(r.lockable for r in regmap.definitions()):
            members["lock"] = In(1)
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
                    members[name + "_write_lanes"] = Out(
                        data.ArrayLayout(lanes, n) if reg.per_axis else lanes
                    )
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
        aw = rm.addr_width
        ack = Signal()
        busy = Signal()  # clock n + 1 of an access: the request sits in the stage registers
        dat_r = Signal(BUS_DATA_BITS)
        m.d.comb += [bus.ack.eq(ack), bus.dat_r.eq(dat_r)]

        req = kept(m, "req", bus.cyc & bus.stb & ~busy & ~ack)
        m.d.sync += [busy.eq(req), ack.eq(busy)]

        # Stage 1 (edge ending clock n): the request, with the address decoded once into one
        # flip-flop per writable register and per error case, so clock n + 1 starts from
        # flip-flops and no bus decode sits in front of a write enable or a lookahead compare.
        # The decode is two one-hot halves of the address (kept nets) and one AND per register:
        # 3 LUT levels from the bus, whatever the map.
        p_we = Signal()
        p_sel = Signal(BUS_DATA_BITS // 8)
        p_dat = Signal(BUS_DATA_BITS)
        m.d.sync += [p_we.eq(bus.we), p_sel.eq(bus.sel), p_dat.eq(bus.dat_w)]
        p_mask = Cat(*[p_sel[i].replicate(8) for i in range(BUS_DATA_BITS // 8)])
        p_wdata = Signal(BUS_DATA_BITS)
        m.d.comb += p_wdata.eq(p_dat & p_mask)

        bb = min(READ_BLOCK_BITS, aw)
        wr = kept(m, "wr", req & bus.we)
        rd = kept(m, "rd", req & ~bus.we)
        hi_of = {}
        lo_of = {}

        def decoded(address):
            hi, lo = address >> bb, address & ((1 << bb) - 1)
            if hi not in hi_of:
                hi_of[hi] = kept(m, f"adr_hi_{hi}", bus.adr[bb:] == hi)
            if lo not in lo_of:
                lo_of[lo] = kept(m, f"adr_lo_{lo}", bus.adr[:bb] == lo)
            return hi_of[hi] & lo_of[lo]

        def in_set(name, addresses):
            """The address is one of ``addresses``: per block, a kept net of the low address bits
            (one LUT) ANDed with the block's decode, ORed over the blocks: 3 LUT levels however
            many addresses (an OR of per-address decodes is chained 6 deep by ABC)."""
            by_hi: dict[int, set[int]] = {}
            for address in addresses:
                by_hi.setdefault(address >> bb, set()).add(address & ((1 << bb) - 1))
            terms = []
            for hi, los in sorted(by_hi.items()):
                if hi not in hi_of:
                    hi_of[hi] = kept(m, f"adr_hi_{hi}", bus.adr[bb:] == hi)
                low = kept(m, f"{name}_lo_{hi}", Cat(*[bus.adr[:bb] == lo for lo in sorted(los)]).any())
                terms.append(hi_of[hi] & low)
            return kept(m, name, Cat(*terms).any())

        hit = {}  # address -> stage flip-flop: a write to it is in clock n + 1
        for placed in rm.registers:
            if placed.register.access is not Access.RO:
                h = hit[placed.address] = Signal(name=f"{placed.label.lower()}_whit")
                open_ = ~self.lock if placed.register.lockable else 1
                m.d.sync += h.eq(wr & decoded(placed.address) & open_)
        err = {"unmapped_read": Signal(), "unmapped_write": Signal(), "ro_write": Signal()}
        is_mapped = in_set("adr_mapped", [p.address for p in rm.registers])
        is_ro = in_set("adr_ro", [p.address for p in rm.registers if p.register.access is Access.RO])
        locked = [p.address for p in rm.registers if p.register.lockable]
        if locked:
            is_ro = is_ro | (in_set("adr_lockable", locked) & self.lock)
        m.d.sync += [
            err["ro_write"].eq(wr & is_ro),
            err["unmapped_write"].eq(wr & ~is_mapped),
            err["unmapped_read"].eq(rd & ~is_mapped),
        ]

        # Stage 2 (edge ending clock n + 1): the write takes effect.
        for placed in rm.registers:
            reg = placed.register
            if reg.access is Access.RO:
                continue  # hardware drives it; a write only sets BUS_ERROR.ro_write
            value = self._port(placed)
            if reg.access is Access.RW:
                h = hit[placed.address]
                # one flip-flop enable per byte lane: no per-bit merge logic
                for lane in range(-(-reg.width // 8)):
                    lo, hi = 8 * lane, min(8 * lane + 8, reg.width)
                    with m.If(h & p_sel[lane]):
                        m.d.sync += value[lo:hi].eq(p_dat[lo:hi])
                stb = getattr(self, port_name(reg.name) + "_wstb")
                m.d.sync += (stb[placed.axis] if placed.axis is not None else stb).eq(h)
            elif reg.access is Access.WO:
                m.d.sync += value.eq(Mux(hit[placed.address], p_wdata[: reg.width], 0))
            elif reg.access is Access.W1C:
                # hardware sets (bank errors included), bus clears; set wins
                setp = getattr(self, port_name(reg.name) + "_set")
                setv = setp[placed.axis].as_value() if placed.axis is not None else setp
                if reg.name == "BUS_ERROR":
                    setv = setv | self._bus_error_bits(reg, err)
                clear = Signal(reg.width, name=f"{placed.label.lower()}_clear")
                m.d.comb += clear.eq(Mux(hit[placed.address], p_wdata[: reg.width], 0))
                m.d.sync += value.eq((value & ~clear) | setv)

        # lookahead: the stored value with the staged write merged in (per byte lane)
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
                m.d.comb += getattr(self, port_name(reg.name) + "_write_data").eq(p_dat[: reg.width])
            for lane in range(-(-reg.width // 8)):
                lo, hi = 8 * lane, min(8 * lane + 8, reg.width)
                m.d.comb += [
                    lanes[lane].eq(hit[placed.address] & p_sel[lane]),
                    nxt[lo:hi].eq(Mux(lanes[lane], p_dat[lo:hi], value[lo:hi])),
                ]

        # Read, in two halves. Every clock, within each block of 2**READ_BLOCK_BITS addresses the
        # low address bits select a word, registered as 0 unless the address is in that block (a
        # synchronous reset from one LUT of the address, no request logic in front of it); in the
        # request clock n that is the requested register as it is in clock n. Clock n + 1: one OR
        # over the blocks into dat_r, loaded only for a read.
        by_block: dict[int, list[PlacedRegister]] = {}
        for placed in rm.registers:
            by_block.setdefault(placed.address >> bb, []).append(placed)
        words = []
        for blk in range(1 << (aw - bb)):
            regs = by_block.get(blk)
            if not regs:
                continue
            word = Signal(BUS_DATA_BITS, name=f"read_block_{blk}")
            words.append(word)
            if blk not in hi_of:
                hi_of[blk] = kept(m, f"adr_hi_{blk}", bus.adr[bb:] == blk)
            with m.If(hi_of[blk]), m.Switch(bus.adr[:bb]):
                for placed in regs:
                    reg = placed.register
                    with m.Case(placed.address & ((1 << bb) - 1)):
                        if reg.access is Access.WO:
                            m.d.sync += word.eq(0)
                        elif reg.constant:
                            m.d.sync += word.eq(reg.reset)
                        else:
                            m.d.sync += word.eq(self._port(placed))
                with m.Default():
                    m.d.sync += word.eq(UNMAPPED_READ_VALUE)
            with m.Else():
                m.d.sync += word.eq(0)
        unmapped_block = Signal()
        m.d.sync += unmapped_block.eq(~Cat(*[hi_of[blk] for blk in by_block]).any())
        merged = Mux(unmapped_block, UNMAPPED_READ_VALUE, 0)
        for word in words:
            merged = merged | word
        with m.If(busy & ~p_we):
            m.d.sync += dat_r.eq(merged)
        return m

    @staticmethod
    def _bus_error_bits(reg, err):
        out = Const(0, reg.width)
        for f in reg.fields:
            out = out | (err[f.name] << f.lsb)
        return out[: reg.width]
