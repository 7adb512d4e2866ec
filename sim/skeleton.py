"""The closed loop's skeleton: the schedule of a run, built once, and how the float backend steps.

A run is a reference sampled at the control instants t_k = k·h (h = 1 / control rate), the plant
(:class:`~deltaservo.sim.plant.DeltaPlant`) at rest at the reference's first pose, one
controller's laws, a time base (plant steps per sample) and the logs (counts latched at t_k,
command applied after it). :class:`Schedule` is the common part; a backend brings only how it
steps and the laws it runs:

============  ==================================================================  =====================
backend       how it steps                                                        module
============  ==================================================================  =====================
float         per sample: encoders -> float laws -> ZOH (:class:`FloatBackend`)    ``sim/loop.py``
model         per plant boundary: FPGA outputs -> plant -> encoder pins; firmware  ``sim/model_loop.py``
              interrupts at their FPGA cycles (:class:`~deltaservo.sim.bittrue.
              BitTrueLoop` holds the set-up, the boundary logs and the folding)
cosim         the same on the generated Verilog, in cocotb                         ``sim/cosim/closed_loop``
============  ==================================================================  =====================

Every backend returns a :class:`~deltaservo.sim.results.Run` through :func:`make_run`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from deltaservo.common.numbers import require_int
from deltaservo.sim.encoder import EncoderModel
from deltaservo.sim.experiments import Experiment, ReferenceTrack, reference_track
from deltaservo.sim.params import RobotParams
from deltaservo.sim.plant import DeltaPlant
from deltaservo.sim.results import BitTrueMeta, FloatMeta, Run

__all__ = ["Schedule", "make_run", "FloatBackend", "FloatLog", "Control"]

#: ``control(k, counts) -> volts``: the commands (one per joint [V]) of sample k from its counts
Control = Callable[[int, tuple[int, ...]], Sequence[float]]


def make_run(
    exp: Experiment,
    params: RobotParams,
    ref: ReferenceTrack,
    controller: str,
    backend: str,
    counts: np.ndarray,
    u_v: np.ndarray,
    meta: FloatMeta | BitTrueMeta,
) -> Run:
    """The :class:`Run` of per-sample ``counts`` (N, 3) int64 and commands ``u_v`` (N, 3) [V]."""
    return Run(
        exp.name,
        controller,
        backend,
        ref.t_s,
        ref.theta_rad,
        counts / params.counts_per_rad,
        u_v,
        counts,
        meta=meta,
    )


@dataclass
class Schedule:
    """What every backend's run starts from: ``exp``, ``params``, the reference ``ref`` at the
    control instants, the ``plant`` at rest at its first pose, its ``encoders`` (one
    :class:`~deltaservo.sim.encoder.EncoderModel` per joint, ``params.encoder``'s imperfections)
    and the counts ``counts0`` they show there."""

    exp: Experiment
    params: RobotParams
    ref: ReferenceTrack
    plant: DeltaPlant
    counts0: tuple[int, ...]
    encoders: tuple[EncoderModel, ...] = ()

    @classmethod
    def build(cls, exp: Experiment, params: RobotParams) -> Schedule:
        ref = reference_track(exp, params)
        plant = DeltaPlant(params, theta0_rad=ref.theta0_rad)
        encoders = tuple(EncoderModel.from_params(params) for _ in range(3))
        counts0 = tuple(e.count(th) for e, th in zip(encoders, plant.theta_rad.tolist()))
        return cls(exp, params, ref, plant, counts0, encoders)

    def encoder_counts(self) -> tuple[int, ...]:
        """The counts the encoders show at the plant's present angles (for an ideal encoder
        ``plant.encoder_counts()``)."""
        return tuple(e.count(th) for e, th in zip(self.encoders, self.plant.theta_rad.tolist()))

    @property
    def n_samples(self) -> int:
        return self.ref.t_s.size

    def run(self, controller: str, backend: str, counts, u_v, meta) -> Run:
        return make_run(self.exp, self.params, self.ref, controller, backend, counts, u_v, meta)


@dataclass(frozen=True)
class FloatLog:
    """Per sample k (N rows): ``counts`` (N, 3) int64 read at t_k, ``u_v`` (N, 3) the commands
    [V], ``time_s`` (N,) the plant's own time at t_k [s]."""

    counts: np.ndarray
    u_v: np.ndarray
    time_s: np.ndarray


class FloatBackend:
    """How the float loop steps ``plant``: at t_k the encoders are read and ``control(k, counts)``
    gives the commands; they reach the plant ``delay_plant_steps`` plant steps later (the previous
    ones held until then) and are held until the next arrive (ZOH).

    ``plant_steps_per_sample`` >= 1; ``delay_plant_steps`` in 0 .. plant_steps_per_sample;
    ``read_counts()`` the encoder counts at t_k (default ``plant.encoder_counts``, the ideal encoder).
    """

    def __init__(
        self,
        plant: DeltaPlant,
        plant_steps_per_sample: int,
        delay_plant_steps: int = 0,
        read_counts: Callable[[], tuple[int, ...]] | None = None,
    ):
        n_sub = plant_steps_per_sample
        require_int("delay_plant_steps", delay_plant_steps, 0, n_sub)
        self.plant = plant
        self.plant_steps_per_sample = n_sub
        self.delay_plant_steps = delay_plant_steps
        self.read_counts = read_counts if read_counts is not None else plant.encoder_counts

    def run(self, n_samples: int, control: Control, progress=None) -> FloatLog:
        """Step ``n_samples`` samples; ``progress(100)`` is called every 100 samples."""
        plant, delay, read_counts = self.plant, self.delay_plant_steps, self.read_counts
        rest = self.plant_steps_per_sample - delay
        u_log = np.empty((n_samples, 3))
        counts_log = np.empty((n_samples, 3), dtype=np.int64)
        time_log = np.empty(n_samples)
        u_prev = [0.0, 0.0, 0.0]
        for k in range(n_samples):
            counts = read_counts()
            time_log[k] = plant.time_s
            u = control(k, counts)
            u_log[k] = u
            counts_log[k] = counts
            if delay:
                plant.advance(u_prev, delay)
            plant.advance(u, rest)
            u_prev = u
            if progress is not None and k % 100 == 99:
                progress(100)
        return FloatLog(counts_log, u_log, time_log)
