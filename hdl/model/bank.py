"""Model of :class:`~deltaservo.hdl.bank.RegisterBank`: register file, bus pipeline, bus errors."""

from __future__ import annotations

from collections.abc import Callable, Mapping

from deltaservo.hdl.model.records import check_cycle
from deltaservo.hdl.regmap import BUS_ACCESS_CYCLES, UNMAPPED_READ_VALUE, Access, PlacedRegister, RegisterMap

#: register name -> function returning the word the core shows in it now
CoreValues = Mapping[str, Callable[[], int]]

__all__ = ["RegisterBankModel", "SNAPSHOT_INDEX"]

#: 32-bit write mask of each Wishbone ``sel`` (byte enable) pattern
_SEL_MASK = [sum(0xFF << (8 * i) for i in range(4) if sel >> i & 1) for sel in range(16)]

#: position of each per-axis snapshot register in an ``axis_snapshots`` tuple
SNAPSHOT_INDEX = {
    "POSITION": 0,
    "EDGE_PERIOD_CYCLES": 1,
    "EDGE_AGE_CYCLES": 2,
    "ENC_ERRORS": 3,
    "ENC_STATUS": 4,
    "INDEX_POSITION": 5,
}


class RegisterBankModel:
    """The bank's stored words, its one-access pipeline, BUS_ERROR and the TRIGGER pulse.

    ``words`` holds every RW register by address. The read-only words the core shows come from
    ``axis_snapshots`` (per axis, in :data:`SNAPSHOT_INDEX` order, written by the core on a
    strobe) and from ``core_values`` (register name -> function returning its word now, for
    every global RO register). An access is requested in cycle *n* (:meth:`request`), read at
    once (:meth:`read`), and its effect (a write, or an unmapped read's error flag) staged for
    cycle *n* + WRITE_EFFECT_CYCLES (:meth:`stage`, then :meth:`apply_staged` in that cycle).
    """

    __slots__ = (
        "regmap",
        "by_address",
        "address_mask",
        "words",
        "axis_snapshots",
        "bus_error",
        "trigger_cycle",
        "trigger_bits",
        "staged",
        "last_request_cycle",
        "readers",
        "_unmapped_read",
        "_unmapped_write",
        "_ro_write",
        "locked",
    )

    def __init__(self, regmap: RegisterMap, core_values: CoreValues):
        self.regmap = regmap
        self.by_address = regmap.by_address()
        self.address_mask = (1 << regmap.addr_width) - 1
        self.words = {p.address: p.register.reset for p in regmap.registers if p.register.access is Access.RW}
        self.axis_snapshots = [(0,) * len(SNAPSHOT_INDEX) for _ in range(regmap.n_axes)]
        self.bus_error = 0
        self.locked = 0  # TRIGGER.lock_watchdog pulsed: lockable registers are read-only
        errors = regmap.definition("BUS_ERROR")
        self._unmapped_read = errors.field("unmapped_read").mask
        self._unmapped_write = errors.field("unmapped_write").mask
        self._ro_write = errors.field("ro_write").mask
        self.trigger_cycle, self.trigger_bits = -1, 0  # TRIGGER pulses trigger_bits in trigger_cycle
        # (effect cycle, address or None for an unmapped read, value, sel)
        self.staged: tuple[int, int | None, int, int] | None = None
        self.last_request_cycle = -BUS_ACCESS_CYCLES
        self.readers = {p.address: self._reader(p, core_values) for p in regmap.registers}

    def _reader(self, placed: PlacedRegister, core_values: CoreValues) -> Callable[[], int]:
        """A function returning the word a read of ``placed`` gets in the current cycle."""
        reg = placed.register
        if reg.access is Access.WO:
            return lambda: 0
        if reg.constant:
            constant = reg.reset
            return lambda: constant
        if reg.access is Access.RW:
            words, address = self.words, placed.address
            return lambda: words[address]
        if reg.access is Access.W1C:
            return lambda: self.bus_error
        if placed.axis is not None:
            snapshots, axis, index = self.axis_snapshots, placed.axis, SNAPSHOT_INDEX[reg.name]
            return lambda: snapshots[axis][index]
        if reg.name not in core_values:
            raise AssertionError(f"register {reg.name} not modelled")  # a new register in the map
        return core_values[reg.name]

    def request(self, cycle: int, now: int) -> None:
        """A request in ``cycle``: no sooner than ``now`` and BUS_ACCESS_CYCLES after the last
        one (a Wishbone classic master waits for the ack)."""
        earliest = self.last_request_cycle + BUS_ACCESS_CYCLES
        if earliest < now:
            earliest = now
        if cycle.__class__ is not int or cycle < earliest:
            check_cycle("bus request", cycle, earliest)
        self.last_request_cycle = cycle

    def read(self, addr: int, effect_cycle: int) -> int:
        """The word a read of ``addr`` returns now; an unmapped one stages its error flag."""
        reader = self.readers.get(addr & self.address_mask)
        if reader is None:
            self.staged = (effect_cycle, None, 0, 0)
            return UNMAPPED_READ_VALUE
        return reader()

    def stage(self, effect_cycle: int, addr: int, value: int, sel: int) -> None:
        """A write whose effect comes in ``effect_cycle``."""
        self.staged = (effect_cycle, addr, value, sel)

    def apply_staged(self, now: int) -> PlacedRegister | None:
        """Apply the staged access in its effect cycle ``now``. Returns the placed RW register it
        wrote (its new word in ``words``; the core passes it on), or None."""
        assert self.staged is not None
        _, addr, value, sel = self.staged
        self.staged = None
        if addr is None:
            self.bus_error |= self._unmapped_read
            return None
        placed = self.by_address.get(addr & self.address_mask)
        if placed is None:
            self.bus_error |= self._unmapped_write
            return None
        wmask = _SEL_MASK[sel & 0xF]
        reg = placed.register
        width_mask = (1 << reg.width) - 1
        access = reg.access
        if access is Access.RW and reg.lockable and self.locked:
            self.bus_error |= self._ro_write
            return None
        if access is Access.RW:
            a = placed.address
            self.words[a] = ((self.words[a] & ~wmask) | (value & wmask)) & width_mask
            return placed
        if access is Access.RO:
            self.bus_error |= self._ro_write
        elif access is Access.WO:
            self.trigger_cycle, self.trigger_bits = now, value & wmask & width_mask
        elif access is Access.W1C:
            self.bus_error &= ~(value & wmask & width_mask)
        return None
