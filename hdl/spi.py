"""``SpiBridge``: an SPI slave (mode 0, 32-bit words) that masters the Wishbone register bank.

Frame (CS̄ low to CS̄ high; every word 32 bits, MSB first; MOSI sampled on SCLK rising, MISO to
be sampled by the master on SCLK rising)::

    word 0 (command)   MOSI  [31] R/W̄ (1 = read)  [30:24] reserved, send 0
                             [23:16] N, data words in the frame (0..255; 0 = status only)
                             [15:8]  A, word address of the first data word  [7:0] reserved, 0
                       MISO  status: [31:24] STATUS_SYNC (0xA5), [1] bus_error (the bank's
                             STATUS.bus_error), [0] frame_error (sticky, see below)
    words 1..N         read:  MISO = the register at A + i - 1 (i = 1..N), MOSI ignored
                       write: MOSI = the word for A + i - 1, MISO 0

The address auto-increments (modulo 2^addr_width), so one read frame with A = the first POSITION
and N = n_axes · axis_stride returns every axis' snapshot. ``frame_error`` (sticky, reported in
the status word of the next frame, cleared as that status word is loaded at CS̄ falling) is set by:
CS̄ rising mid-word (the partial word is dropped), CS̄ rising before the N data words are in, a
data word beyond N (ignored: not written, MISO 0), or an A with bits set above ``addr_width``
(the whole frame is then ignored, no access is made). Accesses the bank rejects (unmapped, RO
writes) set its BUS_ERROR flags as on the parallel bus; the status word shows their OR.

Timing (``sync`` clocks; a pin level "in cycle t" is sampled by the edge ending t): SCLK, MOSI
and CS̄ each pass a :data:`SYNC_STAGES`-flop synchroniser; an SCLK rising edge whose pin is high
from cycle ``r`` is acted on in cycle ``r + SYNC_STAGES`` (:data:`EDGE_LATENCY_CYCLES`), so the
MOSI bit is the pin level in cycle ``r``, MISO shows the next bit from cycle ``r + 3``, and a
Wishbone request raised by that edge starts in cycle ``r + 3`` (:data:`REQUEST_LATENCY_CYCLES`)
and is acked 2 clocks later. Per frame (``r_k`` = pin cycle of SCLK rising edge k, k = 0 ..):

- read of data word 1: request in ``r_23 + 3`` (the address byte is in); data word i >= 2:
  ``r_(32(i-2)+31) + 3`` (when word i - 1 starts shifting out). The word is the register as it
  is in its request cycle, so a burst that spans a sample strobe mixes two snapshots.
- write of data word i: request in ``r_(32i+31) + 3``; in its register from 2 clocks later.

The master's limits follow from the worst-case edge-to-action delay of :data:`MISO_VALID_CYCLES`
= 4 clocks (up to 1 clock until the first flop samples the edge, 1 more if it goes metastable
and resolves late, then the second stage and the registered action): MISO changes between 2 and
4 clocks after SCLK rises (hold >= 2 clocks for the master). With a period of
:data:`SCLK_MIN_PERIOD_CYCLES` = 8 clocks the master then has 4 clocks (80 ns at 50 MHz) for the
pad and board delays and its own MISO setup time: maximum SCLK = clk / 8 (6.25 MHz at 50 MHz).
SCLK high and low each >= :data:`SCLK_MIN_LEVEL_CYCLES` = 3 clocks; CS̄ falling to the first SCLK
rising >= :data:`CS_LEAD_MIN_CYCLES` = 8 clocks (4 until status bit 31 is out, 4 for the same
pad/setup budget); CS̄ may rise once SCLK is low again (the last edge needs 2 clocks, less than
the high time); CS̄ high between frames >= :data:`CS_HIGH_MIN_CYCLES` = 4 clocks (the status word
then includes the bus errors of every earlier frame). MISO is always driven (no tri-state). The
synchronisers make the bridge safe for an asynchronous master; the simulator tests use
FPGA-synchronous masters at and beyond these limits, with a one-cycle late input path standing
in for a metastable first flop.
"""

from __future__ import annotations

from amaranth import Cat, Module, Signal
from amaranth.lib import wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out

from deltaservo.hdl.bank import wishbone_signature
from deltaservo.hdl.formats import (
    ADDRESS_BITS,
    CMD_ADDRESS_SHIFT,
    CMD_COUNT_SHIFT,
    CMD_READ_BIT,
    CS_HIGH_MIN_CYCLES,
    CS_LEAD_MIN_CYCLES,
    EDGE_LATENCY_CYCLES,
    MAX_BURST_WORDS,
    MISO_VALID_CYCLES,
    REQUEST_LATENCY_CYCLES,
    SCLK_MIN_LEVEL_CYCLES,
    SCLK_MIN_PERIOD_CYCLES,
    STATUS_BUS_ERROR_BIT,
    STATUS_FRAME_ERROR_BIT,
    STATUS_SYNC,
    SYNC_STAGES,
    WORD_BITS,
    SpiFrameError,
    check_sclk,
    command_word,
    max_sclk_hz,
    request_rise_index,
)

__all__ = [
    "SpiBridge",
    "SpiFrameError",
    "WORD_BITS",
    "SYNC_STAGES",
    "EDGE_LATENCY_CYCLES",
    "REQUEST_LATENCY_CYCLES",
    "MISO_VALID_CYCLES",
    "SCLK_MIN_PERIOD_CYCLES",
    "SCLK_MIN_LEVEL_CYCLES",
    "CS_LEAD_MIN_CYCLES",
    "CS_HIGH_MIN_CYCLES",
    "STATUS_SYNC",
    "MAX_BURST_WORDS",
    "ADDRESS_BITS",
    "CMD_READ_BIT",
    "CMD_COUNT_SHIFT",
    "CMD_ADDRESS_SHIFT",
    "STATUS_FRAME_ERROR_BIT",
    "STATUS_BUS_ERROR_BIT",
    "command_word",
    "max_sclk_hz",
    "check_sclk",
    "request_rise_index",
]


class SpiBridge(wiring.Component):
    """SPI slave to Wishbone master (frame and timing: see the module docstring).

    ``addr_width`` (1..8): width of the bank's word address.

    Pins: ``sclk``, ``mosi``, ``cs_n: In(1)`` (``cs_n`` idles high; asynchronous, synchronised
    here), ``miso: Out(1)`` (a flip-flop gated by one AND; 0 while no word is due).
    ``bus: Out(wishbone_signature(addr_width))`` masters the bank (``sel`` always 0xF; one access
    at a time, ``stb`` held until ``ack``; ``dat_r`` taken with ``ack``). ``bus_error: In(1)``:
    the bank's STATUS.bus_error, copied into each status word. ``frame_error: Out(1)``: the
    sticky frame-error flag (reset 0; cleared when the next frame's status word is loaded).
    """

    def __init__(self, addr_width: int):
        if (
            isinstance(addr_width, bool)
            or not isinstance(addr_width, int)
            or not 1 <= addr_width <= ADDRESS_BITS
        ):
            self._MustUse__silence = True  # a rejected constructor call is not an unused design
            raise SpiFrameError(f"addr_width must be an integer in 1..{ADDRESS_BITS}, not {addr_width!r}")
        self.addr_width = addr_width
        super().__init__(
            {
                "sclk": In(1),
                "mosi": In(1),
                "cs_n": In(1, init=1),
                "miso": Out(1),
                "bus": Out(wishbone_signature(addr_width)),
                "bus_error": In(1),
                "frame_error": Out(1),
            }
        )

    def elaborate(self, platform):
        m = Module()
        aw, bus = self.addr_width, self.bus
        sclk, mosi, cs = Signal(), Signal(), Signal(init=1)
        m.submodules.sync_sclk = FFSynchronizer(self.sclk, sclk, stages=SYNC_STAGES)
        m.submodules.sync_mosi = FFSynchronizer(self.mosi, mosi, stages=SYNC_STAGES)
        m.submodules.sync_cs_n = FFSynchronizer(self.cs_n, cs, init=1, stages=SYNC_STAGES)
        sclk_d, cs_d = Signal(), Signal(init=1)
        m.d.sync += [sclk_d.eq(sclk), cs_d.eq(cs)]

        ring = Signal(WORD_BITS, init=1)  # one-hot: bit k set = k bits of the word clocked in
        in_cmd = Signal()  # the current word is the command
        read = Signal()
        ignore = Signal()  # bad address: no access in this frame
        remaining = Signal(8)  # data words of the frame not yet started
        expect = Signal()  # the word being clocked is a data word of the frame
        addr = Signal(aw)
        pending = Signal()  # Wishbone request raised, waiting for ack
        tx = Signal(WORD_BITS)  # MOSI shifts in at bit 0 while MISO leaves from bit 31
        valid = Signal()  # tx holds a word for the master (else MISO is 0)
        error = Signal()
        m.d.comb += [
            self.miso.eq(tx[-1] & valid),
            self.frame_error.eq(error),
            bus.adr.eq(addr),
            bus.dat_w.eq(tx),
            bus.sel.eq(0xF),
            bus.we.eq(~read),
            bus.cyc.eq(pending),
            bus.stb.eq(pending),
        ]
        rdata = Signal(WORD_BITS)  # Wishbone data is valid with ack only: keep it for the next word
        with m.If(bus.ack):
            m.d.sync += [pending.eq(0), addr.eq(addr + 1)]
            with m.If(read):
                m.d.sync += rdata.eq(bus.dat_r)

        rise = sclk & ~sclk_d & ~cs
        byte_in = Cat(mosi, tx[:7])  # the byte that the current rising edge completes
        last = ring[-1]
        # "any word left" and "a word after the next" as flip-flops, one clock behind remaining:
        # it only changes on SCLK edges or CS̄ falling, and the next use is >= 3 clocks later
        more, more2 = Signal(), Signal()
        m.d.sync += [more.eq(remaining != 0), more2.eq(remaining[1:].any())]
        active = read & ~ignore
        # one source per event for tx, so each of its bits is one 2-input select behind the
        # flip-flop's enable and synchronous set/reset (the status word's constant bits); a
        # one-hot bit ring instead of a counter: the field positions are single flip-flops
        with m.If(~cs & cs_d):  # CS̄ falling: a new frame, the status word goes out
            status = (
                (STATUS_SYNC << 24)
                | (self.bus_error << STATUS_BUS_ERROR_BIT)
                | (error << STATUS_FRAME_ERROR_BIT)
            )
            m.d.sync += [
                ring.eq(1),
                in_cmd.eq(1),
                ignore.eq(0),
                remaining.eq(0),
                expect.eq(0),
                tx.eq(status),
                valid.eq(1),
                error.eq(0),
            ]
        with m.Elif(cs & ~cs_d & (~ring[0] | more | expect)):  # CS̄ rising mid-word / words missing
            m.d.sync += error.eq(1)
        with m.Elif(rise):
            m.d.sync += [ring.eq(ring.rotate_left(1))]
            with m.If(last & read):  # a read frame's next word (or the unused status echo)
                m.d.sync += tx.eq(rdata)
            with m.Else():  # MOSI in at the bottom, MISO out at the top: one register for both
                m.d.sync += tx.eq(Cat(mosi, tx[:-1]))
            with m.If(last):  # a word boundary: the next word, if the frame has one, starts
                m.d.sync += [valid.eq(active & more), expect.eq(more), in_cmd.eq(0)]
                with m.If(more):
                    m.d.sync += remaining.eq(remaining - 1)
                with m.If(active & more2):  # prefetch the word after it
                    m.d.sync += pending.eq(1)
                with m.If(~in_cmd):  # a data word is complete
                    with m.If(~expect):
                        m.d.sync += error.eq(1)
                    with m.Elif(~read & ~ignore):
                        m.d.sync += pending.eq(1)
            with m.If(in_cmd):
                with m.If(ring[0]):
                    m.d.sync += read.eq(mosi)
                with m.If(ring[WORD_BITS - 1 - CMD_COUNT_SHIFT]):
                    m.d.sync += remaining.eq(byte_in)
                with m.If(ring[WORD_BITS - 1 - CMD_ADDRESS_SHIFT]):
                    m.d.sync += addr.eq(byte_in[:aw])
                    bad = byte_in[aw:].any() if aw < ADDRESS_BITS else 0
                    with m.If(bad):
                        m.d.sync += [ignore.eq(1), error.eq(1)]
                    with m.Elif(read & more):
                        m.d.sync += pending.eq(1)
        return m
