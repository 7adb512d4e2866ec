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

    .venv/bin/python bench/bench_pil.py [--controller mdds,pid-tuned]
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
    args = ap.parse_args()
    exp, params = EXPERIMENTS["trajectory"], RobotParams()
    rows = []
    for ctrl in args.controller.split(","):
        got = []
        t = time.perf_counter()
        run = run_pil(exp, ctrl, params, on_firmware=got.append)
        wall = time.perf_counter() - t
        pil = got[0]
        n = len(run.meta.isr_commands)
        instr, cyc, mix = pil.cycles()
        steps = [a + b for a, b in zip(pil.per_call["ds_estimate"], pil.per_call["ds_law"])]
        per_strobe = [sum(steps[3 * k : 3 * k + 3]) for k in range(n)]
        loop = build_loop(exp, ctrl, params)
        model = sum(
            a.estimator.step_cycles(CORTEX_M4_168MHZ) + a.law.step_cycles(CORTEX_M4_168MHZ) for a in loop.axes
        )
        rm = loop.regmap
        words = {rm.address("POSITION", i): (1000 * (i + 1)) & 0xFFFFFFFF for i in range(rm.n_axes)}
        refs = [tuple(r) for r in loop.source.samples[500]]
        isr = measure_isr(firmware_files(loop), words, refs, list(loop.counts0), rm.address("SEQ"))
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


if __name__ == "__main__":
    main()
