"""Speed of hdl/model/ in a closed-loop-shaped run: 1 kHz strobes, 3 axes, firmware bus traffic.

Usage: ``.venv/bin/python bench/bench_fpga_model.py [--seconds 1.0] [--edges-per-s 1e5]``.
Only the model calls are timed (process CPU time: the machine is shared); the encoder edge lists
are built beforehand (the plant's job).
"""

import argparse
import math
import time

from deltaservo.hdl.model import ServoCoreModel
from deltaservo.hdl.regmap import BUS_ACCESS_CYCLES

QUAD_UP = [(0, 0), (1, 0), (1, 1), (0, 1)]


def edge_lists(n_axes, clk_hz, seconds, edges_per_s, period):
    """Per axis and sample period: (cycle, a, b, 0) events of a sinusoidal speed profile whose
    mean edge rate is edges_per_s per axis (reversals included)."""
    out = []
    total = int(seconds * clk_hz)
    for axis in range(n_axes):
        chunks, k, pos = [], 0, 0
        peak = edges_per_s * math.pi / 2  # mean |sin| = 2/pi
        t = 0.0
        chunk, chunk_end = [], period
        while True:
            speed = peak * math.sin(2 * math.pi * (3 + axis) * t / clk_hz + axis)
            dt = clk_hz / max(abs(speed), edges_per_s / 50)
            t += dt
            c = int(t)
            if c >= total:
                break
            while c >= chunk_end:
                chunks.append(chunk)
                chunk, chunk_end = [], chunk_end + period
            pos += 1 if speed >= 0 else -1
            chunk.append((c, *QUAD_UP[pos % 4], 0))
            k += 1
        chunks.append(chunk)
        out.append(chunks)
    return out


def run(seconds, edges_per_s, n_axes=3, clk_hz=50_000_000, sample_rate_hz=1000):
    model = ServoCoreModel(n_axes=n_axes, clk_hz=clk_hz)
    rm = model.regmap
    period = clk_hz // sample_rate_hz
    edges = edge_lists(n_axes, clk_hz, seconds, edges_per_s, period)
    n_edges = sum(len(c) for ax in edges for c in ax)
    edges = [[tuple(zip(*chunk))[:3] if chunk else None for chunk in ax] for ax in edges]
    a = rm.address
    trig = rm.definition("TRIGGER")
    ack_commit = trig.field("irq_ack").mask | trig.field("commit").mask
    t0 = time.process_time()
    bus = BUS_ACCESS_CYCLES  # clocks from one access's request to the next one's
    c = 1
    for reg, v in (("APPLY_DELAY_CYCLES", period // 2), ("CONTROL", 1)):
        model.write(c, a(reg), v)
        c += bus
    n_periods = int(seconds * sample_rate_hz)
    for k in range(n_periods):
        for axis in range(n_axes):
            if k < len(edges[axis]) and edges[axis][k]:
                model.add_encoder_arrays(axis, *edges[axis][k])
        strobe = model.next_strobe_cycle()
        c = max(c, strobe + 1 + 2000)  # firmware wakes 40 us after the irq
        for reg in ("SEQ", "STATUS"):
            model.read(c, a(reg))
            c += bus
        for axis in range(n_axes):
            p = model.read(c, a("POSITION", axis))
            model.read(c + bus, a("EDGE_PERIOD_CYCLES", axis))
            model.write(c + 2 * bus, a("COMMAND", axis), (-(p & 0xFFFF)) & 0x7FFF)
            c += 3 * bus
        model.write(c, a("TRIGGER"), ack_commit)
        c += bus
        model.advance(min((k + 1) * period, int(seconds * clk_hz)))
    model.flush_pwm(int(seconds * clk_hz))
    wall = time.process_time() - t0
    return wall, n_edges, model


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--edges-per-s", type=float, default=1e5, help="mean edge rate per axis")
    args = ap.parse_args()
    wall, n_edges, model = run(args.seconds, args.edges_per_s)
    print(
        f"simulated {args.seconds:g} s, {n_edges} encoder edges, {len(model.dac_updates)} DAC updates, "
        f"{len(model.pwm_loads)} PWM load changes: {wall:.3f} s CPU = {args.seconds / wall:.1f}x real time"
    )


if __name__ == "__main__":
    main()
