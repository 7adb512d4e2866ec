"""Proof harness around :class:`~deltaservo.hdl.quadrature.QuadratureDecoder` (the servo core's
build: 32-bit position, 16-bit error counters); every pin and control input is free.

The filter's ``accept`` (the accepted level of A, B, index flips at this clock edge) is the
internal event the properties are stated against: the position moves two clocks after it.
"""

from __future__ import annotations

from typing import ClassVar

from amaranth import Module, Mux, Signal
from amaranth.hdl import Assert, Assume

from deltaservo.hdl.prove.harness import ProofHarness, inner, past
from deltaservo.hdl.quadrature import QuadratureDecoder

__all__ = ["DecoderHarness", "PROOF_FILTER_CYCLES"]

#: filter length of the short-pulse proof
PROOF_FILTER_CYCLES = 3


class DecoderHarness(ProofHarness):
    """``check``: ``moves_one_per_edge``, ``illegal_counted``, ``filter_holds_short_pulses``."""

    BUGS: ClassVar[dict[str, str]] = {
        "illegal_moves": "an illegal transition (A and B together) counts as a step",
        "illegal_not_counted": "the illegal-transition counter misses events",
        "filter_one_short": "the filter accepts a change seen one clock fewer than filter_cycles",
    }
    CHECKS = ("moves_one_per_edge", "illegal_counted", "filter_holds_short_pulses")

    def __init__(self, check: str, bug: str | None = None):
        super().__init__(bug)
        if check not in self.CHECKS:
            raise ValueError(f"unknown decoder check {check!r}")
        self.check = check
        self.inputs: list = []

    def build(self, m: Module, bug: str | None) -> None:
        dec = QuadratureDecoder()
        cm = self.core(m, "decoder", dec)
        free = {"a": 1, "b": 1, "index": 1, "filter_cycles": 8, "index_arm": 1, "clear": 1}
        ins = {k: Signal(w, name=k) for k, w in free.items()}
        self.inputs += list(ins.values())
        m.d.comb += [getattr(dec, k).eq(v) for k, v in ins.items()]

        accept = inner(cm, "accept")
        step, down, illegal = inner(cm, "step"), inner(cm, "down"), inner(cm, "illegal")
        pos = dec.position
        h = len(pos) // 2
        # invariants of the split position adder and the decode registers (proved with the rest)
        m.d.comb += [
            Assert(inner(cm, "lo_ones") == (pos[:h] == (1 << h) - 1)),
            Assert(inner(cm, "lo_nonzero") == (pos[:h] != 0)),
            Assert(~(step & illegal)),
            Assert(~down | step),
        ]

        if bug == "illegal_moves":
            cm.d.sync += step.eq(accept[0] | accept[1])
        elif bug == "illegal_not_counted":
            with cm.If(illegal & dec.illegal_count[0]):
                cm.d.sync += dec.illegal_count.eq(dec.illegal_count)
        elif bug == "filter_one_short":
            # ripe one clock early for filter lengths >= 2
            for k in range(3):
                ripe = inner(cm, f"filter_ripe_{k}")
                with cm.If(~ripe & inner(cm, f"filter_pending_{k}") & (ins["filter_cycles"] >= 2)):
                    cm.d.sync += ripe.eq(inner(cm, f"filter_count_inv_{k}") == 254)

        if self.check == "moves_one_per_edge":
            # exactly one of A, B accepted in cycle t => position moves by one at t + 2; any other
            # case (none, or both: illegal) => it holds
            one = past(m, accept[0] ^ accept[1], 2)
            delta = Signal(len(pos), name="delta")
            m.d.comb += delta.eq(pos - past(m, pos))
            m.d.comb += [
                Assert(~one | (delta == 1) | (delta == (1 << len(pos)) - 1)),
                Assert(one | (delta == 0)),
            ]
        elif self.check == "illegal_counted":
            # A and B accepted together in cycle t => illegal_count at t + 2 is one more than at
            # t + 1 (saturating), unless a clear came at t + 1
            both = past(m, accept[0] & accept[1], 2)
            cnt = dec.illegal_count
            prev = past(m, cnt)
            top = (1 << len(cnt)) - 1
            m.d.comb += Assert(~(both & ~past(m, ins["clear"])) | (cnt == Mux(prev == top, top, prev + 1)))
            # the saturation mirror, so induction need not unroll to 65535
            m.d.comb += Assert(inner(cm, "illegal_full") == (cnt == top))
        else:
            # filter_cycles held at N: a synchronised level that differs from the accepted one is
            # accepted only on its N-th consecutive clock (so a shorter pulse never moves it), and
            # always then
            n = PROOF_FILTER_CYCLES
            m.d.comb += Assume(ins["filter_cycles"] == n)
            settling = inner(cm, "settling")
            level = inner(cm, "level")
            synced = past(m, ins["a"], 2)  # the pin through the core's 2-FF synchroniser
            differs = synced != level[0]
            run_q = Signal(range(n + 1), name="differ_run")
            run = Signal(range(n + 2), name="differ_run_now")
            m.d.comb += run.eq(Mux(differs, run_q + 1, 0))
            m.d.sync += run_q.eq(Mux(settling | accept[0], 0, Mux(run > n, n, run)))
            ready = ~settling & ~past(m, settling, 1, init=1)
            m.d.comb += [
                Assert(~(ready & accept[0]) | (run >= n)),
                Assert(~(ready & differs & (run >= n)) | accept[0]),
            ]
            # the filter's own state follows the run (its count is 254 - clocks pending)
            count_inv = inner(cm, "filter_count_inv_0")
            m.d.comb += Assert(~ready | (count_inv == 254 - run_q))
