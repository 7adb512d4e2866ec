"""Test-only reference: a bit-level SPI master (mode 0, 32-bit words) as pure Python, one entry
per FPGA clock, written from the frame description of :mod:`deltaservo.hdl.spi`, not from its HDL."""

from dataclasses import dataclass, field

from amaranth.sim import Simulator

from deltaservo.hdl import spi

__all__ = ["Frame", "Waveform", "master_waveform", "decode", "drive", "run_bridge"]


@dataclass
class Frame:
    """One CS̄-low frame of ``words`` (MSB first); ``cut_bits`` ends it that many bits early."""

    words: list
    cut_bits: int = 0


@dataclass
class Waveform:
    pins: list = field(default_factory=list)  # (cs_n, sclk, mosi) per cycle
    samples: list = field(default_factory=list)  # (cycle, frame index) of every MISO sample
    rises: list = field(default_factory=list)  # per frame: pin cycle of each SCLK rising edge


def master_waveform(
    frames,
    *,
    period=8,
    high=None,
    lead=spi.CS_LEAD_MIN_CYCLES,
    lag=2,
    gap=spi.CS_HIGH_MIN_CYCLES,
    sample_lead=1,
    idle=6,
    starts=None,
):
    """Mode 0 from the master's side: SCLK idles low, MOSI changes while SCLK is low, the slave's
    MISO is sampled ``sample_lead`` cycles before each rising edge (the master's setup and pad
    budget; 1 = the last cycle before the edge). ``starts``: the cycle CS̄ falls for each frame
    (CS̄ stays high until then), else ``idle`` cycles, then frames ``gap`` cycles apart."""
    high = period // 2 if high is None else high
    w = Waveform()
    w.pins += [(1, 0, 0)] * idle
    for fi, fr in enumerate(frames):
        if starts is not None:
            assert starts[fi] >= len(w.pins), "frames overlap"
            w.pins += [(1, 0, 0)] * (starts[fi] - len(w.pins))
        bits = [(word >> (31 - b)) & 1 for word in fr.words for b in range(32)]
        bits = bits[: len(bits) - fr.cut_bits]
        start = len(w.pins)
        rises = [start + lead + i * period for i in range(len(bits))]
        end = (rises[-1] + high + lag) if bits else start + lead
        for t in range(start, end):
            if not bits or t < rises[0]:
                w.pins.append((0, 0, bits[0] if bits else 0))
                continue
            i = min((t - rises[0]) // period, len(bits) - 1)
            in_high = t - rises[i] < high
            mosi = bits[i] if in_high or i + 1 == len(bits) else bits[i + 1]
            w.pins.append((0, int(in_high), mosi))
        w.samples += [(r - sample_lead, fi) for r in rises]
        w.rises.append(rises)
        w.pins += [(1, 0, 0)] * (gap if starts is None else 1)
    w.pins += [(1, 0, 0)] * idle
    return w


def decode(samples_by_frame):
    """Master side: group sampled bits into 32-bit words, MSB first."""
    out = []
    for bits in samples_by_frame:
        out.append([int("".join(map(str, bits[i : i + 32])), 2) for i in range(0, len(bits) - 31, 32)])
    return out


async def drive(ctx, cs_n, sclk, mosi, miso, frames, **timing):
    """Play ``frames`` (see :func:`master_waveform`) on the pins in an Amaranth testbench, one
    ``ctx.tick()`` per cycle; returns the MISO words of each frame."""
    w = master_waveform(frames, **timing)
    sampled = [[] for _ in frames]
    sample_at = dict(w.samples)
    for t, (c, s, d) in enumerate(w.pins):
        ctx.set(cs_n, c), ctx.set(sclk, s), ctx.set(mosi, d)
        if t in sample_at:
            sampled[sample_at[t]].append(ctx.get(miso))
        await ctx.tick()
    return decode(sampled)


def run_bridge(frames, mem, *, addr_width=6, input_delay=0, bus_error=0, **timing):
    """Drive ``frames``; ``mem`` (address -> word) is the Wishbone slave's memory. ``input_delay``
    holds the pins back that many cycles on their way to the bridge (a late-resolving synchroniser
    and slow pads), while the master keeps its own timeline. Returns (MISO words per frame,
    requests [(cycle, we, adr, dat_w)], frame_error per cycle, waveform)."""
    dut = spi.SpiBridge(addr_width)
    w = master_waveform(frames, **timing)
    sampled = [[] for _ in frames]
    sample_at = dict(w.samples)
    requests, errors = [], []

    async def tb(ctx):
        ack_at, data = None, 0
        for t in range(len(w.pins) + input_delay):
            cs_n, sclk, mosi = w.pins[t - input_delay] if t >= input_delay else (1, 0, 0)
            ctx.set(dut.cs_n, cs_n), ctx.set(dut.sclk, sclk), ctx.set(dut.mosi, mosi)
            ctx.set(dut.bus_error, bus_error)
            ack = int(ack_at == t)
            ctx.set(dut.bus.ack, ack), ctx.set(dut.bus.dat_r, data if ack else 0xBADBAD00)
            if t in sample_at:
                sampled[sample_at[t]].append(ctx.get(dut.miso))
            errors.append(ctx.get(dut.frame_error))
            if ctx.get(dut.bus.cyc) and ctx.get(dut.bus.stb) and ack_at is None:
                we, adr, dat = ctx.get(dut.bus.we), ctx.get(dut.bus.adr), ctx.get(dut.bus.dat_w)
                assert ctx.get(dut.bus.sel) == 0xF
                requests.append((t, we, adr, dat))
                data = mem.get(adr, 0)
                if we:
                    mem[adr] = dat
                ack_at = t + 2
            elif ack:
                ack_at = None
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    return decode(sampled), requests, errors, w
