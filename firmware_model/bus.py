"""The DSP's view of the FPGA: register accesses by NAME, timed by the DSP's cycle costs.

No simulator is assumed. Firmware code is a generator ("sans-I/O"): it yields each
:class:`Transaction` that :meth:`Bus.read` / :meth:`Bus.write` return and receives the read data
(``None`` for a write) from whoever performs the access, a Python FPGA model (:func:`drive`) or a
cocotb Wishbone driver (``data = await wb(tx.fpga_cycle, ...); tx = gen.send(data)``). So the
same firmware runs against both, and its time stamps never depend on the simulator.

Timing (rule 5 of :mod:`deltaservo.firmware_model.timebase`): the bus keeps the DSP time in
cycles since the interrupt request (``dsp_cycle``). An access is issued at
``TimeBase.dsp_to_fpga_cycle(origin, dsp_cycle)``, but not before the previous access left the
Wishbone bus (``BUS_ACCESS_CYCLES`` after its request; the DSP stalls, XREADY). It costs
``xbus_read`` / ``xbus_write`` DSP cycles from :mod:`deltaservo.dsp.target`; a read also holds
the DSP until its data is back (end of the ack cycle). Addresses come only from
:mod:`deltaservo.hdl.regmap`.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass

from deltaservo.dsp.target import CycleCounter
from deltaservo.firmware_model.timebase import BUS_ACCESS_CYCLES, TimeBase
from deltaservo.hdl.regmap import Access, RegisterMap

__all__ = ["BusError", "Transaction", "Bus", "drive", "FirmwareProgram"]


class BusError(ValueError):
    """A register name, axis or value the map does not allow (one-line message)."""


@dataclass(frozen=True)
class Transaction:
    """One bus access. ``kind`` "read" or "write"; ``name``/``axis`` the register (axis None for
    a global one), ``address`` its word address; ``value`` the written word (None for a read);
    ``dsp_cycle`` DSP cycles after the interrupt (or program) origin when it was issued,
    ``fpga_cycle`` the FPGA cycle of its Wishbone request; ``stall_dsp_cycles`` DSP cycles it
    waited for the bus."""

    kind: str
    name: str
    axis: int | None
    address: int
    value: int | None
    dsp_cycle: int
    fpga_cycle: int
    stall_dsp_cycles: int = 0

    @property
    def label(self) -> str:
        return self.name if self.axis is None else f"{self.name}_{self.axis}"


#: a firmware routine: yields transactions, receives read data, returns its result
FirmwareProgram = Generator[Transaction, "int | None", object]


class Bus:
    """Register access for one firmware routine that starts at FPGA cycle ``origin_cycle``.

    ``regmap`` resolves names; ``timebase`` converts DSP time; ``counter`` (a
    :class:`~deltaservo.dsp.target.CycleCounter`) is charged every access and every computation
    the routine reports through :meth:`compute`; its ``cycles`` is the DSP time since the origin.
    ``log`` is the list of transactions issued so far.
    """

    def __init__(self, regmap: RegisterMap, timebase: TimeBase, counter: CycleCounter,
                 origin_cycle: int, bus_free_cycle: int = 0) -> None:
        self.regmap = regmap
        self.timebase = timebase
        self.counter = counter
        self.origin_cycle = origin_cycle
        self.log: list[Transaction] = []
        self._free = bus_free_cycle  # first FPGA cycle a new request may be raised
        self._read_cost = counter.target.cost("xbus_read")
        self._write_cost = counter.target.cost("xbus_write")

    @property
    def dsp_cycle(self) -> int:
        """DSP cycles since the origin."""
        return self.counter.cycles

    @property
    def fpga_cycle(self) -> int:
        """FPGA cycle the DSP has reached."""
        return self.timebase.dsp_to_fpga_cycle(self.origin_cycle, self.counter.cycles)

    @property
    def bus_free_cycle(self) -> int:
        """First FPGA cycle at which a new Wishbone request may start."""
        return self._free

    def compute(self, op: str, n: int = 1) -> None:
        """Charge ``n`` times the target's cost of ``op`` (CPU work between accesses)."""
        self.counter.charge(op, n)

    def compute_cycles(self, cycles: int) -> None:
        """Charge a precomputed number of DSP cycles (e.g. a controller's ``step_cycles``)."""
        if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 0:
            raise BusError(f"cycles must be an int >= 0, not {cycles!r}")
        self.counter.cycles += cycles

    def _resolve(self, name: str, axis: int | None):
        try:
            return self.regmap.get(name, axis)
        except KeyError:
            raise BusError(f"no register {name!r} with axis={axis!r} in the register map") from None

    def _issue(self, kind: str, name: str, axis: int | None, value: int | None, cost: str) -> Transaction:
        placed = self._resolve(name, axis)
        tb, c = self.timebase, self.counter
        want = tb.dsp_to_fpga_cycle(self.origin_cycle, c.cycles)
        stall = 0
        if want < self._free:
            at = tb.fpga_to_dsp_cycle(self.origin_cycle, self._free)
            stall = at - c.cycles
            c.cycles = at
            want = self._free
        tx = Transaction(kind, name, axis, placed.address, value, c.cycles, want, stall)
        c.charge(cost)
        self._free = want + BUS_ACCESS_CYCLES
        if kind == "read":  # the data is there at the end of the ack cycle
            ready = tb.fpga_to_dsp_cycle(self.origin_cycle, want + BUS_ACCESS_CYCLES)
            if c.cycles < ready:
                c.cycles = ready
        self.log.append(tx)
        return tx

    def read(self, name: str, axis: int | None = None) -> Transaction:
        """A read of register ``name`` (of ``axis`` for a per-axis one); yield it to get the word."""
        return self._issue("read", name, axis, None, "xbus_read")

    def write(self, name: str, value: int, axis: int | None = None) -> Transaction:
        """A write of ``value`` (an int that fits 32 bits; negative values are written two's
        complement in the register's width) to ``name``; yield it to perform it."""
        placed = self._resolve(name, axis)
        reg = placed.register
        if isinstance(value, bool) or not isinstance(value, int):
            raise BusError(f"value for {placed.label} must be an integer, not {value!r}")
        if reg.access is Access.RO:
            raise BusError(f"{placed.label} is read-only; the firmware never writes it")
        if reg.signed:
            lo, hi = -(1 << (reg.width - 1)), (1 << reg.width) - 1
        else:
            lo, hi = 0, (1 << reg.width) - 1
        if not lo <= value <= hi:
            raise BusError(f"value for {placed.label} must be in {lo}..{hi}, not {value}")
        return self._issue("write", name, axis, value & ((1 << reg.width) - 1), "xbus_write")

    def pack(self, name: str, **fields: int) -> int:
        """A register word from named field values (each must fit its field)."""
        reg = self.regmap.definition(name)
        word = 0
        for fname, v in fields.items():
            try:
                f = reg.field(fname)
            except KeyError:
                raise BusError(f"register {name} has no field {fname!r}") from None
            if isinstance(v, bool):
                v = int(v)
            if not isinstance(v, int) or not 0 <= v < (1 << f.width):
                raise BusError(f"field {name}.{fname} must be in 0..{(1 << f.width) - 1}, not {v!r}")
            word |= v << f.lsb
        return word

    def unpack(self, name: str, word: int, field: str) -> int:
        """Field ``field`` of a word read from register ``name``."""
        f = self.regmap.definition(name).field(field)
        return (word >> f.lsb) & ((1 << f.width) - 1)


def drive(program: FirmwareProgram, access: Callable[[Transaction], int | None]):
    """Run a firmware ``program`` to its end against a synchronous ``access(tx) -> data``
    (data for reads, None for writes); return the program's result."""
    try:
        tx = next(program)
        while True:
            tx = program.send(access(tx))
    except StopIteration as stop:
        return stop.value
