"""PIL figures on Experiment 2 (1 s, 1000 interrupts): wall time of ``--backend pil``, and per
interrupt the emulated Cortex-M4's instructions and estimated cycles beside the firmware model's
Cortex-M4 cycle model (``dsp/target.py``'s ``CORTEX_M4_168MHZ``).

Method: one run per controller with instruction counting (unicorn's code hook on every
instruction); per strobe the estimator and law steps of the three axes (``ds_estimate`` +
``ds_law``), the cycle estimate from the executed instruction mix (:mod:`deltaservo.sim.pil`'s
docstring has the timings). The whole ``ds_control_isr`` (register reads and writes as MMIO, the
calls, the switch dispatch) is measured by :func:`deltaservo.sim.pil.measure_isr` on 10
interrupts with register words from the run. Model figures: the laws' and estimators'
``step_cycles(CORTEX_M4_168MHZ)``; the model's interrupt cycles add isr_entry/exit and the bus.

``--velocity mt|mtdiff``: the laws' estimator; the whole-ISR words then move every axis 9 counts
per strobe with an edge in every sample at a varying age (the M/T division on every axis: the
worst path, Experiment 2's top speed).

    .venv/bin/python bench/bench_pil.py [--controller mdds,pid-tuned] [--velocity mtdiff]
"""

from __future__ import annotations

import argparse
import statistics
import time

from deltaservo.dsp.target import CORTEX_M4_168MHZ
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import build_loop
from deltaservo.sim.params import RobotParams
from deltaservo.sim.pil import measure_isr, run_pil
from deltaservo.sim.sil import firmware_files


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="mdds,pid-tuned")
    ap.add_argument("--velocity", default=None)
    args = ap.parse_args()
    exp, params = EXPERIMENTS["trajectory"], RobotParams()
    rows = []
    for ctrl in args.controller.split(","):
        got = []
        t = time.perf_counter()
        est = {"estimator": args.velocity} if args.velocity else {}
        run = run_pil(exp, ctrl, params, on_firmware=got.append, **est)
        loop = build_loop(exp, ctrl, params, **est)
        wall = time.perf_counter() - t
        pil = got[0]
        n = len(run.meta.isr_commands)
        instr, cyc, mix = pil.cycles()
        steps = [a + b for a, b in zip(pil.per_call["ds_estimate"], pil.per_call["ds_law"])]
        per_strobe = [sum(steps[3 * k : 3 * k + 3]) for k in range(n)]
        model = sum(
            a.estimator.step_cycles(CORTEX_M4_168MHZ) + a.law.step_cycles(CORTEX_M4_168MHZ) for a in loop.axes
        )
        rm = loop.regmap
        refs = [tuple(r) for r in loop.source.samples[500]]
        isr = measure_isr(
            firmware_files(loop), _words(rm, 20), refs, list(loop.counts0), rm.address("SEQ"), 20
        )
        rows.append(
            (
                ctrl,
                wall,
                statistics.median(per_strobe),
                max(per_strobe),
                cyc / n,
                model,
                statistics.median(i for i, _, _ in isr),
                statistics.median(c for _, c, _ in isr),
                {k: round(v / n) for k, v in sorted(mix.items())},
            )
        )
        del instr
    print(
        "| controller | PIL wall, 1 s | steps: instructions/ISR (median, max) | steps: est. cycles/ISR "
        "(mean) | model step cycles/ISR | whole ISR: instructions, est. cycles | mix per ISR |"
    )
    print("|---|---:|---:|---:|---:|---:|---|")
    for c, w, med, mx, cy, mo, ii, ic, mix in rows:
        print(f"| {c} | {w:.0f} s | {med:.0f}, {mx} | {cy:.0f} | {mo} | {ii:.0f}, {ic:.0f} | {mix} |")


def _words(rm, strobes):
    """Per strobe the register words: every axis 9 counts/strobe, an edge every strobe at an age
    that varies (the mt estimators' M/T division), direction up; POSITION only matters to backdiff."""
    ts = rm.clk_hz // 1000
    lsb = rm.definition("ENC_STATUS").field("direction").lsb
    out = []
    for k in range(strobes):
        w = {}
        for i in range(rm.n_axes):
            w[rm.address("POSITION", i)] = (1000 * (i + 1) + 9 * k) & 0xFFFFFFFF
            w[rm.address("EDGE_AGE_CYCLES", i)] = (7919 * k + 1000 * i) % (ts // 9)
            w[rm.address("ENC_STATUS", i)] = 1 << lsb
        out.append(w)
    return out


if __name__ == "__main__":
    main()
