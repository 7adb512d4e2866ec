"""Wishbone B4 classic master for the co-simulation, by register name or address, at given cycles.

One :class:`WishboneMaster` is built per simulation and reused for every access. An access issued
in cycle ``c`` drives ``cyc``/``stb`` (and ``we``, ``adr``, ``dat_w``, ``sel``) during cycle
``c``; the core's bank answers, after one wait state, with ``ack`` and ``dat_r`` in cycle
``c + 2``, when the master takes the data and releases the bus. So an access occupies
:data:`~deltaservo.hdl.regmap.BUS_ACCESS_CYCLES` = 3 cycles and the next one can be issued in
cycle ``c + 3`` at the earliest; an access asked for earlier waits for the bus, and the record
says so. Python wakes twice per access.

Register names resolve through the build's :class:`~deltaservo.hdl.regmap.RegisterMap` (no
address is written here); signed registers read back as signed integers.
"""

from __future__ import annotations

from dataclasses import dataclass

from deltaservo.hdl.regmap import BUS_ACCESS_CYCLES, RegisterMap

__all__ = ["WishboneMaster", "BusRecord", "BusProtocolError"]


class BusProtocolError(RuntimeError):
    """The slave did not acknowledge in the cycle the bus timing promises."""


@dataclass(frozen=True)
class BusRecord:
    """One completed access: ``cycle`` it was issued (``asked_cycle`` it was asked for),
    word ``address``, register ``label`` (``POSITION_1``, or ``None`` if unmapped), ``write``,
    ``value`` written or read (raw 32-bit word)."""

    asked_cycle: int
    cycle: int
    address: int
    label: str | None
    write: bool
    value: int


class WishboneMaster:
    """Master on the ``bus_*`` ports of ``cosim_tb``; ``tb`` is the :class:`~.tb.Testbench`."""

    def __init__(self, tb, regmap: RegisterMap, *, keep_records: bool = True):
        d = tb.dut
        self.tb = tb
        self.regmap = regmap
        self._adr, self._dat_w, self._dat_r = d.bus_adr, d.bus_dat_w, d.bus_dat_r
        self._cyc, self._stb, self._we, self._sel, self._ack = (
            d.bus_cyc,
            d.bus_stb,
            d.bus_we,
            d.bus_sel,
            d.bus_ack,
        )
        self._by_address = regmap.by_address()
        self._free_cycle = 0
        self.keep_records = keep_records
        self.records: list[BusRecord] = []
        self.count = 0

    @property
    def free_cycle(self) -> int:
        """First cycle a new access can be issued."""
        return self._free_cycle

    async def access(
        self, address: int, value: int | None = None, *, cycle: int | None = None, sel: int = 0xF
    ) -> int:
        """Read (``value`` None) or write word ``address`` in ``cycle`` (default: as soon as the
        bus is free); returns the word read (or written)."""
        tb = self.tb
        asked = tb.cycle() if cycle is None else cycle
        issue = max(asked, self._free_cycle, tb.cycle())
        await tb.wait_cycle(issue)
        write = value is not None
        self._adr.value = address
        self._we.value = int(write)
        if write:
            self._dat_w.value = value & 0xFFFFFFFF
        if sel != 0xF:
            self._sel.value = sel
        self._cyc.value = 1
        self._stb.value = 1
        ack_cycle = issue + BUS_ACCESS_CYCLES - 1
        await tb.wait_cycle(ack_cycle)
        if not int(self._ack.value):
            raise BusProtocolError(
                f"no ack in cycle {ack_cycle} for the access to 0x{address:X} in cycle {issue}"
            )
        word = value & 0xFFFFFFFF if write else int(self._dat_r.value)
        self._cyc.value = 0
        self._stb.value = 0
        if sel != 0xF:
            self._sel.value = 0xF
        self._free_cycle = issue + BUS_ACCESS_CYCLES
        self.count += 1
        if self.keep_records:
            placed = self._by_address.get(address)
            self.records.append(
                BusRecord(asked, issue, address, placed.label if placed else None, write, word)
            )
        return word

    async def read(self, name: str, axis: int | None = None, *, cycle: int | None = None) -> int:
        """Read register ``name`` (of ``axis``); signed registers come back signed."""
        placed = self.regmap.get(name, axis)
        word = await self.access(placed.address, cycle=cycle)
        reg = placed.register
        if reg.signed and word >> (reg.width - 1) & 1:
            word -= 1 << reg.width
        return word

    async def write(
        self, name: str, value: int, axis: int | None = None, *, cycle: int | None = None
    ) -> None:
        """Write ``value`` (masked to 32 bits) to register ``name`` (of ``axis``)."""
        # a write to an RO register is passed on: the bank flags it (BUS_ERROR.ro_write)
        await self.access(self.regmap.address(name, axis), value, cycle=cycle)

    def field_value(self, register: str, **fields) -> int:
        """A register word from named field values (``field_value("TRIGGER", commit=1, irq_ack=1)``)."""
        reg = self.regmap.definition(register)
        word = 0
        for name, v in fields.items():
            f = reg.field(name)
            if not 0 <= v < (1 << f.width):
                raise ValueError(f"{register}.{name} must fit {f.width} bits, not {v!r}")
            word |= v << f.lsb
        return word
