"""Crossing-time error of the encoder edge schedule (:mod:`deltaservo.sim.encoder`) against a finer
integration, on the float closed loop of the step and trajectory experiments (MDDS by default).

For every plant step of the run (default 10 kHz) the plant is re-integrated from the same start
state with the same voltage at ``--fine`` times the rate; each count crossing of that fine path
(Hermite on each fine sub-step, bisection: an interpolation error 1/fine⁴ as large) is compared with
the crossing the schedule places from the coarse end states. Prints per experiment the largest
error as a fraction of the plant step and in FPGA cycles; ``--plot PATH`` draws the errors over
time (PNG).

    python bench/encoder_timing.py [--controller mdds] [--fine 10] [--plot docs/img/encoder_timing.png]
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from deltaservo.hdl.regmap import DEFAULT_CLK_HZ
from deltaservo.sim.encoder import EncoderModel
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.loop import run_float
from deltaservo.sim.params import RobotParams
from deltaservo.sim.plant import DeltaPlant


def fine_crossings(params: RobotParams, theta0, omega0, u_v, fine: int, axis: int, cpr: float):
    """(s, count) of one axis over one plant step, from ``fine`` sub-steps of a finer plant; and
    that axis's (θ, ω) at the end of the fine path."""
    rate = params.timing.plant_rate_hz * fine
    fp = DeltaPlant(
        params.with_overrides({"timing": {"plant_rate_hz": rate}}), theta0_rad=theta0, omega0_rad_s=omega0
    )
    hs = 1.0 / rate
    out = []
    th_a, om_a = float(theta0[axis]), float(omega0[axis])
    for i in range(fine):
        fp.advance(u_v, 1)
        th_b, om_b = float(fp.theta_rad[axis]), float(fp.omega_rad_s[axis])
        out += _sub_crossings(th_a, om_a, th_b, om_b, hs, cpr, i, fine)
        th_a, om_a = th_b, om_b
    return out, (th_a, om_a)


def _sub_crossings(th_a, om_a, th_b, om_b, hs, cpr, i, fine):
    """Crossings of integer counts in one fine sub-step by dense sampling plus bisection (an
    oracle written apart from sim/encoder.py's Newton solver)."""

    def y(s):
        s2, s3 = s * s, s * s * s
        return cpr * (
            (2 * s3 - 3 * s2 + 1) * th_a
            + (s3 - 2 * s2 + s) * hs * om_a
            + (3 * s2 - 2 * s3) * th_b
            + (s3 - s2) * hs * om_b
        )

    grid = [j / 16 for j in range(17)]
    vals = [cpr * th_a] + [y(s) for s in grid[1:-1]] + [cpr * th_b]
    out = []
    for (sa, va), (sb, vb) in zip(zip(grid, vals), zip(grid[1:], vals[1:])):
        ca, cb = math.floor(va), math.floor(vb)
        step = 1 if cb > ca else -1
        for m in range(ca + 1, cb + 1) if cb > ca else range(ca, cb, -1):
            lo, hi = sa, sb
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                if (y(mid) >= m) == (step > 0):
                    hi = mid
                else:
                    lo = mid
            out.append(((i + hi) / fine, m if step > 0 else m - 1))
    return out


def measure(name: str, controller: str, params: RobotParams, fine: int, every: int = 1):
    """Per checked plant step with crossings: t_s, the largest |Δs| over the axes of the schedule
    (Hermite through the coarse plant's end states) and of the interpolation alone (Hermite
    through the fine path's own end states), against the fine path; the number of axis-steps whose
    edge sequences differ; the number of edges compared."""
    run = run_float(EXPERIMENTS[name], controller, params)
    n_sub = params.timing.plant_steps_per_control
    cpr, h = params.counts_per_rad, params.plant_step_s
    plant = DeltaPlant(params, theta0_rad=tuple(run.theta_ref_rad[0]))
    enc = EncoderModel.from_params(params)
    t_log, err_log, interp_log, mismatched, n_edges = [], [], [], 0, 0
    n = 0
    for k in range(run.u_v.shape[0]):
        u = tuple(run.u_v[k])
        for _ in range(n_sub):
            th0, om0 = plant.theta_rad, plant.omega_rad_s
            plant.advance(u, 1)
            th1, om1 = plant.theta_rad, plant.omega_rad_s
            if n % every == 0:
                worst = interp = None
                for j in range(3):
                    if abs(om0[j]) + abs(om1[j]) == 0.0:
                        continue
                    got = enc.crossings(th0[j], om0[j], th1[j], om1[j], h)
                    want, (thf, omf) = fine_crossings(params, th0, om0, u, fine, j, cpr)
                    alone = enc.crossings(th0[j], om0[j], thf, omf, h)
                    if [c for _, c in got] != [c for _, c in want] or [c for _, c in alone] != [
                        c for _, c in want
                    ]:
                        mismatched += 1
                        continue
                    n_edges += len(got)
                    for (sg, _), (sa, _), (sw, _) in zip(got, alone, want):
                        worst = abs(sg - sw) if worst is None else max(worst, abs(sg - sw))
                        interp = abs(sa - sw) if interp is None else max(interp, abs(sa - sw))
                if worst is not None:
                    t_log.append(n * h)
                    err_log.append(worst)
                    interp_log.append(interp)
            n += 1
    return np.array(t_log), np.array(err_log), np.array(interp_log), mismatched, n_edges


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="mdds")
    ap.add_argument(
        "--fine",
        type=int,
        default=10,
        help="sub-steps of the reference per plant step (the plant accepts at most 100 kHz)",
    )
    ap.add_argument("--every", type=int, default=1, help="check every n-th plant step")
    ap.add_argument("--plot", help="PNG path for the figure")
    args = ap.parse_args(argv)
    params = RobotParams()
    cycles = DEFAULT_CLK_HZ // params.timing.plant_rate_hz
    results = {}
    for name in ("step", "trajectory"):
        t0 = time.process_time()
        t, err, interp, mismatched, n_edges = measure(name, args.controller, params, args.fine, args.every)
        results[name] = (t, err, interp)
        print(
            f"{name:10s} {args.controller}: {n_edges} edges in {t.size} plant steps; max error "
            f"{err.max():.2e} of a step ({err.max() * cycles:.3g} of {cycles} cycles), 99th "
            f"percentile {np.percentile(err, 99):.2e}; interpolation alone {interp.max():.2e}; "
            f"{mismatched} axis-steps with another edge sequence; {time.process_time() - t0:.0f} s CPU"
        )
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.2))
        for name, (t, err, interp) in results.items():
            ax.semilogy(t, np.maximum(err, 1e-12), ".", ms=2, label=f"{name} (max {err.max():.1e})")
            ax.semilogy(
                t,
                np.maximum(interp, 1e-12),
                ".",
                ms=1,
                alpha=0.4,
                label=f"{name}, interpolation alone (max {interp.max():.1e})",
            )
        ax.set_xlabel("t (s)")
        ax.set_ylabel("|crossing-time error| / plant step")
        ax.set_title(
            f"Hermite edge times vs {args.fine}x finer integration, {args.controller}, "
            f"{params.timing.plant_rate_hz // 1000} kHz plant"
        )
        ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
