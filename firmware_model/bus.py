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

Over SPI (``link`` = an :class:`SpiLink`, for a ``bus="spi"`` build) every access is a frame of
the bridge (:mod:`deltaservo.hdl.spi`): the DSP pays ``spi_frame`` + ``spi_word`` per word
(command included), then its SPI master clocks the frame, FPGA-synchronously (the edges of
:meth:`SpiLink.rise_cycle`), and the DSP waits for CS̄ to rise. Each word's
:class:`Transaction` carries the cycle of the Wishbone request the bridge raises for it, so an
FPGA model that takes Wishbone requests needs no SPI knowledge. :meth:`Bus.read_burst` reads a
run of consecutive registers in one frame; :func:`plan_frames` says which reads are worth
merging (a gap of unneeded words costs less than a frame's command word and CS̄ overhead).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Iterable
from dataclasses import dataclass

from deltaservo.dsp.target import CycleCounter
from deltaservo.firmware_model.timebase import BUS_ACCESS_CYCLES, TimeBase
from deltaservo.hdl import formats as frame
from deltaservo.hdl.regmap import Access, PlacedRegister, RegisterMap

__all__ = ["BusError", "Transaction", "Bus", "drive", "FirmwareProgram", "SpiLink", "plan_frames"]


class BusError(ValueError):
    """A register name, axis or value the map does not allow (one-line message)."""


@dataclass(frozen=True)
class Transaction:
    """One bus access. ``kind`` "read" or "write"; ``name``/``axis`` the register (axis None for
    a global one), ``address`` its word address; ``value`` the written word (None for a read);
    ``dsp_cycle`` DSP cycles after the interrupt (or program) origin when it was issued,
    ``fpga_cycle`` the FPGA cycle of its Wishbone request; ``stall_dsp_cycles`` DSP cycles it
    waited for the bus; over SPI ``frame_cycle`` is the cycle CS̄ falls for its frame and
    ``frame_words`` that frame's word count (command included), else both None."""

    kind: str
    name: str
    axis: int | None
    address: int
    value: int | None
    dsp_cycle: int
    fpga_cycle: int
    stall_dsp_cycles: int = 0
    frame_cycle: int | None = None
    frame_words: int | None = None

    @property
    def label(self) -> str:
        return self.name if self.axis is None else f"{self.name}_{self.axis}"


@dataclass(frozen=True)
class SpiLink:
    """The DSP's SPI master on the bridge, in FPGA clocks (the master is assumed synchronous to
    the FPGA clock, as in the co-simulation; a real one drifts by up to a clock per edge).

    ``sclk_period_cycles`` (>= :data:`~deltaservo.hdl.formats.SCLK_MIN_PERIOD_CYCLES`; SCLK = clk /
    period), ``cs_lead_cycles`` (CS̄ falling to the first SCLK rising, >= CS_LEAD_MIN_CYCLES),
    ``cs_high_cycles`` (CS̄ high between frames, >= CS_HIGH_MIN_CYCLES). Waveform of a frame whose
    CS̄ falls in cycle ``c``: SCLK rising edge k (k = 0 .. 32·words - 1) in cycle
    :meth:`rise_cycle`, SCLK high for ``period // 2`` cycles, CS̄ rises one period after the last
    rising edge (:meth:`end_cycle`); the next frame may begin ``cs_high_cycles`` later."""

    sclk_period_cycles: int = frame.SCLK_MIN_PERIOD_CYCLES
    cs_lead_cycles: int = frame.CS_LEAD_MIN_CYCLES
    cs_high_cycles: int = frame.CS_HIGH_MIN_CYCLES

    def __post_init__(self) -> None:
        for name, least in (
            ("sclk_period_cycles", frame.SCLK_MIN_PERIOD_CYCLES),
            ("cs_lead_cycles", frame.CS_LEAD_MIN_CYCLES),
            ("cs_high_cycles", frame.CS_HIGH_MIN_CYCLES),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < least:
                raise BusError(f"{name} must be an integer >= {least}, not {v!r}")

    @classmethod
    def at_sclk_hz(cls, clk_hz: int, sclk_hz: float, **kw: int) -> SpiLink:
        """The fastest whole-cycle period not above ``sclk_hz`` (checked against the bridge)."""
        frame.check_sclk(clk_hz, sclk_hz)
        return cls(math.ceil(clk_hz / sclk_hz), **kw)

    @property
    def sclk_high_cycles(self) -> int:
        return self.sclk_period_cycles // 2

    def rise_cycle(self, cs_fall_cycle: int, k: int) -> int:
        """Pin cycle of SCLK rising edge ``k`` of the frame."""
        return cs_fall_cycle + self.cs_lead_cycles + k * self.sclk_period_cycles

    def end_cycle(self, cs_fall_cycle: int, words: int) -> int:
        """First cycle CS̄ is high again after a frame of ``words`` words (command included)."""
        return self.rise_cycle(cs_fall_cycle, frame.WORD_BITS * words)

    def frame_cycles(self, words: int) -> int:
        """CS̄-low duration of a frame of ``words`` words, plus the CS̄-high gap after it."""
        return self.end_cycle(0, words) + self.cs_high_cycles

    def frame_s(self, words: int, clk_hz: int) -> float:
        """:meth:`frame_cycles` in seconds at ``clk_hz``."""
        return self.frame_cycles(words) / clk_hz

    def request_cycle(self, cs_fall_cycle: int, read: bool, word: int) -> int:
        """Cycle of the Wishbone request the bridge raises for data word ``word`` (1-based)."""
        return (
            self.rise_cycle(cs_fall_cycle, frame.request_rise_index(read, word))
            + frame.REQUEST_LATENCY_CYCLES
        )

    @property
    def overhead_words(self) -> float:
        """A frame's cost beyond its data words, in words: the command word plus lead and gap."""
        return 1 + (self.cs_lead_cycles + self.cs_high_cycles) / (frame.WORD_BITS * self.sclk_period_cycles)


def plan_frames(addresses: Iterable[int], link: SpiLink) -> list[tuple[int, int]]:
    """(first address, word count) of the read frames that fetch every address in ``addresses``
    in the least link time: consecutive addresses share a frame, and a gap of ``g`` unneeded words
    is read through when ``g`` < :attr:`SpiLink.overhead_words` (a new frame would cost more)."""
    frames: list[list[int]] = []
    for a in sorted(set(addresses)):
        if frames and a - (frames[-1][0] + frames[-1][1]) < link.overhead_words:
            frames[-1][1] = a - frames[-1][0] + 1
        else:
            frames.append([a, 1])
    return [(a, n) for a, n in frames]


#: a firmware routine: yields transactions, receives read data, returns its result
FirmwareProgram = Generator[Transaction, "int | None", object]


class Bus:
    """Register access for one firmware routine that starts at FPGA cycle ``origin_cycle``.

    ``regmap`` resolves names; ``timebase`` converts DSP time; ``counter`` (a
    :class:`~deltaservo.dsp.target.CycleCounter`) is charged every access and every computation
    the routine reports through :meth:`compute`; its ``cycles`` is the DSP time since the origin.
    ``log`` is the list of transactions issued so far. ``link``: None for the parallel bus, an
    :class:`SpiLink` for an SPI build (each access a frame; see the module docstring).
    """

    def __init__(
        self,
        regmap: RegisterMap,
        timebase: TimeBase,
        counter: CycleCounter,
        origin_cycle: int,
        bus_free_cycle: int = 0,
        link: SpiLink | None = None,
    ) -> None:
        if link is not None and not isinstance(link, SpiLink):
            raise BusError(f"link must be an SpiLink or None, not {link!r}")
        self.link = link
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

    def _resolve(self, name: str, axis: int | None) -> PlacedRegister:
        try:
            return self.regmap.get(name, axis)
        except KeyError:
            raise BusError(f"no register {name!r} with axis={axis!r} in the register map") from None

    def _frame(
        self, link: SpiLink, kind: str, placed: list[PlacedRegister], values: list[int | None]
    ) -> list[Transaction]:
        """One SPI frame on ``link`` over ``placed`` (consecutive addresses); the DSP returns after
        CS̄ rises."""
        tb, c = self.timebase, self.counter
        words = 1 + len(placed)
        c.charge("spi_frame")
        c.charge("spi_word", words)
        want = tb.dsp_to_fpga_cycle(self.origin_cycle, c.cycles)
        stall = 0
        if want < self._free:
            at = tb.fpga_to_dsp_cycle(self.origin_cycle, self._free)
            stall = at - c.cycles
            c.cycles = at
            want = self._free
        read = kind == "read"
        txs = [
            Transaction(
                kind,
                p.name,
                p.axis,
                p.address,
                v,
                c.cycles,
                link.request_cycle(want, read, i + 1),
                stall if i == 0 else 0,
                want,
                words,
            )
            for i, (p, v) in enumerate(zip(placed, values))
        ]
        end = link.end_cycle(want, words)
        self._free = end + link.cs_high_cycles
        c.cycles = max(c.cycles, tb.fpga_to_dsp_cycle(self.origin_cycle, end))
        self.log += txs
        return txs

    def read_burst(self, name: str, count: int, axis: int | None = None) -> list[Transaction]:
        """``count`` consecutive registers from ``name`` (of ``axis``) in one SPI frame; yield each
        transaction in turn to get its word. Only with an :class:`SpiLink`."""
        if self.link is None:
            raise BusError("read_burst needs an SPI link (the parallel bus has no bursts)")
        first = self._resolve(name, axis)
        if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= frame.MAX_BURST_WORDS:
            raise BusError(f"count must be an integer in 1..{frame.MAX_BURST_WORDS}, not {count!r}")
        by_address = self.regmap.by_address()
        placed = []
        for a in range(first.address, first.address + count):
            if a not in by_address:
                raise BusError(f"a burst of {count} from {first.label} reaches unmapped address 0x{a:X}")
            placed.append(by_address[a])
        return self._frame(self.link, "read", placed, [None] * count)

    def _issue(self, kind: str, name: str, axis: int | None, value: int | None, cost: str) -> Transaction:
        placed = self._resolve(name, axis)
        if self.link is not None:
            return self._frame(self.link, kind, [placed], [value])[0]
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
            value = int(v) if isinstance(v, bool) else v
            if not isinstance(value, int) or not 0 <= value < (1 << f.width):
                raise BusError(f"field {name}.{fname} must be in 0..{(1 << f.width) - 1}, not {value!r}")
            word |= value << f.lsb
        return word

    def unpack(self, name: str, word: int, field: str) -> int:
        """Field ``field`` of a word read from register ``name``."""
        f = self.regmap.definition(name).field(field)
        return (word >> f.lsb) & ((1 << f.width) - 1)


def drive(program: FirmwareProgram, access: Callable[[Transaction], int | None]) -> object:
    """Run a firmware ``program`` to its end against a synchronous ``access(tx) -> data``
    (data for reads, None for writes); return the program's result."""
    try:
        tx = next(program)
        while True:
            tx = program.send(access(tx))
    except StopIteration as stop:
        return stop.value
