"""The paper's two experiments: their references and their float closed-loop runs.

Experiment 1 (``step``): every joint steps 0 → −1 rad at t = 0.1 s (Table 1).
Experiment 2 (``trajectory``): P_d(t) = [5(1 − cos 2πt), 5(1 − cos 2πt), −335] mm for 1 s, mapped to
the joints through inverse kinematics (Table 2); ``trajectory-fast`` is the same path at 4 Hz;
joint velocity and acceleration references through the
Jacobian (θ̇ = J⁻¹ṗ, θ̈ = J⁻¹(p̈ − J̇θ̇)).

Beyond the paper (docs/paths.md): ``pick-place``, the Adept cycle scaled to this robot with an
S-curve per segment and its cycle time as a parameter (:mod:`deltaservo.sim.pick_place`), and
``path``, a reference read from a user's CSV of tool positions or joint angles
(:mod:`deltaservo.sim.paths`); :func:`resolve` builds either from the command line's options,
:func:`to_spec` / :func:`from_spec` carry them into a co-simulation's job.

All are sampled at the control rate (1 kHz, h = 1 ms) with ±10 V effort. A run returns a
:class:`~deltaservo.sim.results.Run` with everything the metrics, the CSV export and the plots need.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from deltaservo.common.numbers import require_number
from deltaservo.sim import pick_place
from deltaservo.sim.params import RobotParams
from deltaservo.sim.paths import PathError, PathReference, check_drive_limits, joint_references, load_path_csv
from deltaservo.sim.results import Run  # re-exported: a run's typed result lives in sim/results.py

__all__ = [
    "EXPERIMENTS",
    "Experiment",
    "ReferenceTrack",
    "Run",
    "reference_track",
    "resolve",
    "check_reference",
    "extra_metrics",
    "to_spec",
    "from_spec",
]


@dataclass(frozen=True)
class Experiment:
    """One experiment of the paper; ``kind`` selects how the reference is built."""

    name: str
    kind: str
    duration_s: float
    description: str
    step_time_s: float = 0.0
    step_target_rad: float = 0.0
    amplitude_m: float = 0.0
    frequency_hz: float = 0.0
    height_m: float = 0.0
    #: pick-place: motion time of the round trip and the dwell at each point [s]
    cycle_s: float = 0.0
    dwell_s: float = 0.0
    #: path: the validated reference read from a CSV (None in the registry's placeholder)
    path: PathReference | None = None


EXPERIMENTS = {
    "step": Experiment(
        name="step",
        kind="step",
        duration_s=1.0,
        step_time_s=0.1,
        step_target_rad=-1.0,
        description="Experiment 1: all joints step 0 -> -1 rad at t = 0.1 s",
    ),
    "trajectory": Experiment(
        name="trajectory",
        kind="cartesian",
        duration_s=1.0,
        amplitude_m=0.005,
        frequency_hz=1.0,
        height_m=-0.335,
        description="Experiment 2: P_d(t) = [5(1-cos 2πt), 5(1-cos 2πt), -335] mm for 1 s",
    ),
    # The paper's path is gentle (joint speeds <= 0.2 rad/s); the same path four times as fast
    # (16x the acceleration) shows how the controllers degrade.
    "trajectory-fast": Experiment(
        name="trajectory-fast",
        kind="cartesian",
        duration_s=1.0,
        amplitude_m=0.005,
        frequency_hz=4.0,
        height_m=-0.335,
        description="stress case: Experiment 2's path at 4 Hz, "
        "P_d(t) = [5(1-cos 8πt), 5(1-cos 8πt), -335] mm",
    ),
    "pick-place": Experiment(
        name="pick-place",
        kind="pick-place",
        duration_s=pick_place.DEFAULT_CYCLE_S + 2 * pick_place.DWELL_S,
        cycle_s=pick_place.DEFAULT_CYCLE_S,
        dwell_s=pick_place.DWELL_S,
        description="Adept cycle (up 25, across 305, down 25 mm and back, scaled to the workspace), "
        "S-curve segments, at z = -335 mm",
    ),
    # the reference comes from the CSV of --path (resolve); this entry only names the experiment
    "path": Experiment(name="path", kind="path", duration_s=0.0, description="a reference from a CSV file"),
}


@dataclass(frozen=True)
class ReferenceTrack:
    """Joint references at the control instants t_k = k·h, arrays of shape (N, 3) (t_s: (N,))."""

    t_s: np.ndarray
    theta_rad: np.ndarray
    omega_rad_s: np.ndarray
    alpha_rad_s2: np.ndarray

    @property
    def theta0_rad(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.theta_rad[0])


def _cartesian_path(exp: Experiment, t: np.ndarray):
    w = 2 * math.pi * exp.frequency_hz
    a = exp.amplitude_m
    xy = a * (1 - np.cos(w * t))
    dxy = a * w * np.sin(w * t)
    ddxy = a * w * w * np.cos(w * t)
    zeros = np.zeros_like(t)
    p = np.stack([xy, xy, np.full_like(t, exp.height_m)], axis=-1)
    dp = np.stack([dxy, dxy, zeros], axis=-1)
    ddp = np.stack([ddxy, ddxy, zeros], axis=-1)
    return p, dp, ddp


def reference_track(exp: Experiment, params: RobotParams) -> ReferenceTrack:
    """Sample the experiment's reference at the control rate of ``params`` (a path's first
    duration_s / h samples; ValueError if it was read for another control rate or is shorter)."""
    h = 1.0 / params.timing.control_rate_hz
    n = int(round(exp.duration_s / h))
    t = np.arange(n) * h
    if exp.kind == "step":
        theta = np.where(t[:, None] >= exp.step_time_s - 1e-12, exp.step_target_rad, 0.0) * np.ones(3)
        zeros = np.zeros_like(theta)
        return ReferenceTrack(t, theta, zeros, zeros.copy())
    if exp.kind == "path":
        ref = exp.path
        if ref is None:
            raise ValueError("the path experiment needs its CSV: experiment path --path FILE.csv")
        if ref.control_rate_hz != params.timing.control_rate_hz or n > ref.n_samples:
            raise ValueError(
                f"{ref.source}: read for {ref.n_samples} samples at {ref.control_rate_hz} Hz, "
                f"not {n} at {params.timing.control_rate_hz} Hz"
            )
        return ReferenceTrack(
            t, ref.theta_rad[:n].copy(), ref.omega_rad_s[:n].copy(), ref.alpha_rad_s2[:n].copy()
        )
    if exp.kind == "pick-place":
        p, dp, ddp = pick_place.cartesian_path(params, exp.cycle_s, exp.dwell_s, t)
    else:
        p, dp, ddp = _cartesian_path(exp, t)
    return ReferenceTrack(t, *joint_references(params.geometry, p, dp, ddp))


def resolve(name: str, params: RobotParams, *, path=None, cycle_s=None) -> Experiment:
    """The experiment the command line names: ``name`` from :data:`EXPERIMENTS`, with ``path``
    (``--path``, only for "path": the CSV, read and validated by
    :func:`~deltaservo.sim.paths.load_path_csv`) and ``cycle_s`` (``--cycle-s``, only for
    "pick-place", in :data:`~deltaservo.sim.pick_place.CYCLE_RANGE_S`). One-line ValueError
    naming the option otherwise."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose from {', '.join(EXPERIMENTS)}")
    if path is not None and name != "path":
        raise ValueError(f"--path goes with the path experiment (path --path FILE.csv), not with {name!r}")
    if cycle_s is not None and name != "pick-place":
        raise ValueError(f"--cycle-s goes with the pick-place experiment, not with {name!r}")
    exp = EXPERIMENTS[name]
    if name == "path":
        if path is None:
            raise ValueError("the path experiment needs --path FILE.csv (docs/paths.md)")
        ref = load_path_csv(path, params)
        duration_s = ref.n_samples / params.timing.control_rate_hz
        return dataclasses.replace(exp, duration_s=duration_s, path=ref, description=ref.source)
    if cycle_s is not None:
        lo, hi = pick_place.CYCLE_RANGE_S
        cycle_s = require_number("--cycle-s", cycle_s, lo, hi)
        exp = dataclasses.replace(exp, cycle_s=cycle_s, duration_s=cycle_s + 2 * exp.dwell_s)
    return exp


def check_reference(exp: Experiment, params: RobotParams) -> None:
    """What a reference needs beyond its own construction, before any run: a path read for this
    control rate; a pick-place cycle that fits the workspace and that the drives can follow
    (the rules of :mod:`deltaservo.sim.paths`: no-load speed, inverse-dynamics command)."""
    track = reference_track(exp, params)
    if exp.kind == "pick-place":

        def where(k):
            return f"pick-place with a {exp.cycle_s:g} s cycle (--cycle-s), at t = {track.t_s[k]:.3f} s"

        check_drive_limits(params, track.theta_rad, track.omega_rad_s, track.alpha_rad_s2, where, ValueError)


def extra_metrics(exp: Experiment, run: Run, params: RobotParams) -> dict:
    """The experiment's own entries beside the common figures: pick-place its points' arrival
    errors and settling times (:func:`deltaservo.sim.pick_place.summary`), a path its file (as
    given), sha256, kind and whether it was resampled; others none."""
    if exp.kind == "path" and exp.path is not None:
        ref = exp.path
        return {
            "path": {"file": ref.source, "sha256": ref.sha256, "kind": ref.kind, "resampled": ref.resampled}
        }
    if exp.kind != "pick-place":
        return {}
    return {"pick_place": pick_place.summary(run.t_s, run.theta_rad, params, exp.cycle_s, exp.dwell_s)}


def to_spec(exp: Experiment) -> dict | None:
    """What a co-simulation job needs to rebuild ``exp`` beyond its name (JSON-ready; None for
    a registry experiment as it stands): a path's file (absolute) and its sha256, a pick-place
    cycle time."""
    if exp.kind == "path" and exp.path is not None:
        from pathlib import Path

        return {"path_csv": str(Path(exp.path.source).absolute()), "sha256": exp.path.sha256}
    if exp.kind == "pick-place" and exp.cycle_s != EXPERIMENTS["pick-place"].cycle_s:
        return {"cycle_s": exp.cycle_s}
    return None


def from_spec(name: str, spec: dict | None, params: RobotParams) -> Experiment:
    """The experiment of a job's name and :func:`to_spec` (the CSV read again, for the same
    params, and refused if it changed since)."""
    if not spec:
        return resolve(name, params)
    exp = resolve(name, params, path=spec.get("path_csv"), cycle_s=spec.get("cycle_s"))
    if exp.path is not None and exp.path.sha256 != spec.get("sha256"):
        raise PathError(f"{spec['path_csv']}: changed since the run was checked (its sha256 differs)")
    return exp
