"""The co-simulation step of ``deltaservo demo``: a short Experiment 2 window on the generated
Verilog, compared sample for sample with the model backend, both with the demo's velocity
estimator. Writes only ``mdds_cosim.csv`` (its last column the estimator) into its folder; the
simulator's files live in a run folder of the build cache (removed after a successful run, kept
and named after a failed one)."""

from __future__ import annotations

import dataclasses

from deltaservo.sim.controllers import DEFAULT_ESTIMATOR

__all__ = ["run", "DEMO_WINDOW_S", "CosimFailed"]

#: simulated seconds of the demo window
DEMO_WINDOW_S = 0.1


class CosimFailed(ValueError):
    """The demo's co-simulation failed (one line for the CLI; the log is named in it)."""


def run(params, out_dir, config: str | None = None, *, estimator: str = DEFAULT_ESTIMATOR) -> bool:
    """Co-simulate ``DEMO_WINDOW_S`` of the trajectory with MDDS (Verilator) into ``out_dir``;
    print both metrics tables and the comparison with the model backend; return whether they are
    identical. ``config`` is the robot TOML that ``params`` came from (None: the defaults);
    ``estimator`` the velocity estimator of both runs (a name of ``dsp.measure.ESTIMATORS``)."""
    import pathlib
    import shutil

    import numpy as np

    from deltaservo.sim import report
    from deltaservo.sim.cosim.build import CosimError, run_dir
    from deltaservo.sim.cosim.closed_loop import run_cosim
    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.model_loop import run_model

    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    work = run_dir("demo-trajectory-mdds")
    try:
        r = run_cosim(
            "trajectory",
            "mdds",
            simulator="verilator",
            duration_s=DEMO_WINDOW_S,
            config=config,
            out_dir=work,
            estimator=estimator,
        )
    except CosimError as exc:  # one line (the run folder with its log stays)
        raise CosimFailed(str(exc)) from None
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    shutil.rmtree(work, ignore_errors=True)
    report.write_csv(r, out / "mdds_cosim.csv", velocity=estimator)
    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=DEMO_WINDOW_S)
    mod = run_model(exp, "mdds", params, estimator=estimator)
    same = np.array_equal(mod.counts, r.counts) and np.array_equal(
        mod.meta.plant_voltage_v, r.meta.plant_voltage_v
    )
    for run in (mod, r):
        print(report.format_table([report.summarize(run, params)]))
    m = r.meta
    print(
        f"{DEMO_WINDOW_S * 1000:.0f} ms of trajectory/mdds (velocity {estimator}) on Verilator: "
        f"{m.cosim.loop_cycles} cycles in "
        f"{m.cosim.loop_wall_s:.1f} s; model backend {'identical sample for sample' if same else 'DIFFERS'}"
    )
    return same
