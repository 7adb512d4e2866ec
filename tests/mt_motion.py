"""Encoder registers synthesised from an analytic motion, for the ``mt`` estimator's tests.

The motion is ``y(t)`` in counts (the count is ``floor(y)``). Edges are the crossings of the
integer lines found on a fine time grid (linear inside a grid step: the grid is far finer than
the edge spacing of every motion used), quantised to the FPGA clock as the encoder model does
(the first cycle at or after the crossing). At strobe ``k`` (cycle ``k·Ts``, k = 0..n-1) the
registers are what the decoder latches: POSITION (count after the last edge at or before the strobe),
EDGE_AGE_CYCLES (clocks since that edge, saturating at 2**32 - 1; before the first edge, clocks
since t = 0 plus ``age0``, default saturated: at rest long before), direction (1 if that edge
counted up; 0 before any edge). The decoder's constant latency is left out (it delays every edge
alike).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

AGE_SAT = (1 << 32) - 1


@dataclass
class Registers:
    """Per strobe k = 0..n-1: ``counts``, ``age_cycles``, ``up``; ``t_s`` strobe times,
    ``strobe_cycles``; the edges (``edge_cycles``, ``edge_counts``, ``edge_up``)."""

    t_s: np.ndarray
    strobe_cycles: np.ndarray
    counts: np.ndarray
    age_cycles: np.ndarray
    up: np.ndarray
    edge_cycles: np.ndarray
    edge_counts: np.ndarray
    edge_up: np.ndarray


def synthesise(
    y: Callable[[np.ndarray], np.ndarray],
    duration_s: float,
    *,
    clk_hz: int = 50_000_000,
    sample_rate_hz: int = 1000,
    grid_s: float = 2e-7,
    age0: int = AGE_SAT,
) -> Registers:
    """The registers of ``y`` (counts, vectorised in t [s]) sampled for ``duration_s``."""
    t = np.arange(0.0, duration_s + grid_s, grid_s)
    yy = y(t)
    f = np.floor(yy).astype(np.int64)
    idx = np.nonzero(np.diff(f))[0]
    cyc, cnt, up = [], [], []
    for i in idx:
        y0, y1 = yy[i], yy[i + 1]
        lo, hi = f[i], f[i + 1]
        lines = range(lo + 1, hi + 1) if hi > lo else range(lo, hi, -1)
        for line in lines:
            tc = t[i] + (line - y0) / (y1 - y0) * grid_s
            cyc.append(int(np.ceil(tc * clk_hz)))
            cnt.append(line if hi > lo else line - 1)
            up.append(1 if hi > lo else 0)
    edge_cycles = np.array(cyc, dtype=np.int64)
    edge_counts = np.array(cnt, dtype=np.int64)
    edge_up = np.array(up, dtype=np.int64)
    ts = clk_hz // sample_rate_hz
    n = int(round(duration_s * sample_rate_hz))
    strobes = np.arange(0, n, dtype=np.int64) * ts
    j = np.searchsorted(edge_cycles, strobes, side="right") - 1
    have = j >= 0
    jj = np.where(have, j, 0)
    counts = np.where(have, edge_counts[jj] if edge_counts.size else 0, int(f[0]))
    age = np.where(have, strobes - (edge_cycles[jj] if edge_cycles.size else 0), strobes + age0)
    age = np.minimum(age, AGE_SAT)
    upk = np.where(have, edge_up[jj] if edge_up.size else 0, 0)
    return Registers(strobes / clk_hz, strobes, counts, age, upk, edge_cycles, edge_counts, edge_up)
