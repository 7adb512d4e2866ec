"""Cost of the plant: µs per plant step and real-time factors (run: python bench/bench_plant.py).

Prints, for each integrator, the best of several repeats (the machine is shared): µs per plant
step of ``DeltaPlant.advance`` and its real-time factor at the default plant rate, then the
real-time factor of a float closed loop (1 kHz PD on the encoder counts, three coupled joints),
which must stay >= 3.
"""

from __future__ import annotations

import time

from deltaservo.sim.params import RobotParams
from deltaservo.sim.plant import DeltaPlant

REPEATS = 5


def _best_seconds(fn) -> float:
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_advance(params: RobotParams, integrator: str, sim_s: float = 0.5) -> float:
    n = round(sim_s * params.timing.plant_rate_hz)

    def run():
        DeltaPlant(params, integrator=integrator).advance((3.0, -2.0, 1.0), n)

    return _best_seconds(run) / n


def bench_closed_loop(params: RobotParams, sim_s: float = 0.5) -> float:
    """Wall seconds per simulated second of a PD loop reading the encoder at 1 kHz."""
    per = params.timing.plant_steps_per_control
    cpr = params.counts_per_rad
    target = (-1.0, -0.6, -0.3)
    n_control = round(sim_s * params.timing.control_rate_hz)
    h = params.control_period_s

    def run():
        plant = DeltaPlant(params)
        last = [0.0, 0.0, 0.0]
        for _ in range(n_control):
            counts = plant.encoder_counts()
            theta = [c / cpr for c in counts]
            u = [100.0 * (t_d - t) - 2.0 * (t - t0) / h for t_d, t, t0 in zip(target, theta, last)]
            last = theta
            plant.advance(u, per)

    return _best_seconds(run) / sim_s


def main() -> None:
    params = RobotParams()
    rate = params.timing.plant_rate_hz
    print(f"plant rate {rate} Hz, step {1e6 / rate:.0f} µs, best of {REPEATS}")
    for integrator in ("midpoint-rk4", "rk4"):
        step_s = bench_advance(params, integrator)
        print(
            f"  {integrator:13s} {step_s * 1e6:6.1f} µs/step   advance real-time factor "
            f"{1.0 / (step_s * rate):5.1f}x"
        )
    wall = bench_closed_loop(params)
    print(
        f"  closed loop (PD at {params.timing.control_rate_hz} Hz, default integrator): "
        f"real-time factor {1.0 / wall:5.1f}x"
    )


if __name__ == "__main__":
    main()
