"""The ``mtdiff`` estimator: :mod:`.mt`'s interpolated position, and as velocity its backward
difference over one sample. Float (:class:`MTDiff`) and bit-true (:class:`QMTDiff`).

Why (measured in docs/experiments.md, "MDDS with the M/T estimator: what limits it"): ``mt``'s
velocity ΔX/ΔT is the mean speed between the last edges of samples k-1 and k, so it refers to
the middle of [τ_{k-1}, τ_k], ``h/2 + (a_k + a_{k-1})/2`` before the strobe: half a sample like
the backward difference plus the mean edge age, up to one edge period (Experiment 2's joints
run at 0-9 counts/sample, so that is a large fraction of a sample, and unbounded near a
reversal where the low-speed rule takes over). MDDS (|b̄| = 3b, one plant step of command
latency) has little phase margin to spare, and that extra lag leaves a ~100 Hz mode barely
damped. The difference of the interpolated positions p_k = x_k + v·a_k (clamped inside the
count) has exactly the backward difference's lag, h/2, but not its one-count quantisation:
the error of p is (true mean speed over [τ_k, t_k] - v)·a_k, a fraction of a count.

    p_k = mt position (counts)           v_k = p_k - p_{k-1}   (counts/sample)

clamped to the physically possible ±Ts/min_edge counts/sample of :mod:`.mt` (the difference
of two positions inside their counts can exceed the true displacement by < 2 counts). Reads
what ``mt`` reads (POSITION, EDGE_AGE_CYCLES, ENC_STATUS); formats :data:`~.mt.MT_FORMATS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp.control import ControlParamError
from deltaservo.dsp.measure import Measurement, MeasurementFormats, QMeasurement
from deltaservo.dsp.mt import MT, MT_FORMATS, QMT, EdgeTiming, MTState, QMTState
from deltaservo.dsp.target import CycleCounter, Target

__all__ = ["MTDiff", "MTDiffState", "QMTDiff", "QMTDiffState"]

_HALF = 1 << (F.MT_POSITION.frac_bits - 1)
_VSHIFT = F.MT_POSITION.frac_bits - F.MT_VELOCITY.frac_bits  # position LSBs -> velocity LSBs
assert _VSHIFT == 0


class MTDiffState(NamedTuple):
    """Float state: mt's state and the previous position [rad] (None before the first sample)."""

    mt: MTState
    theta_rad: float | None


@dataclass(frozen=True)
class MTDiff:
    """Float ``mtdiff``: :class:`~.mt.MT`'s position, velocity (p_k - p_{k-1})/h_s [rad/s],
    0 on the first sample; clamped to ±1/min_edge_s counts/s (when min_edge_s > 0). Parameters
    and inputs as :class:`~.mt.MT`."""

    name: ClassVar[str] = "mtdiff"
    inputs: ClassVar[tuple[str, ...]] = MT.inputs

    h_s: float
    counts_per_rad: float
    min_edge_s: float = 0.0
    age_max_s: float = math.inf
    _mt: MT = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_mt", MT(self.h_s, self.counts_per_rad, self.min_edge_s, self.age_max_s))

    def initial_state(self, theta0_rad: float) -> MTDiffState:
        return MTDiffState(self._mt.initial_state(theta0_rad), None)

    def step(self, state: MTDiffState, *inputs: float) -> tuple[MTDiffState, Measurement]:
        mt_state, m = self._mt.step(state.mt, *inputs)
        prev = state.theta_rad
        w = 0.0 if prev is None else (m.theta_rad - prev) / self.h_s
        if self.min_edge_s:
            w_max = 1.0 / (self.min_edge_s * self.counts_per_rad)
            w = min(max(w, -w_max), w_max)
        return MTDiffState(mt_state, m.theta_rad), Measurement(m.theta_rad, w)


class QMTDiffState(NamedTuple):
    """Bit-true state: mt's 5 words and the previous position (:data:`~formats.MT_POSITION`,
    SQ32.16 counts, two words)."""

    mt: QMTState
    position: int


@dataclass(frozen=True)
class QMTDiff:
    """Bit-true ``mtdiff``. Reads POSITION, EDGE_AGE_CYCLES, ENC_STATUS per axis (as :class:`~.mt.QMT`).

    Position: :class:`~.mt.QMT`'s, :data:`~formats.MT_POSITION` (SQ32.16 counts, wraps like the
    counter). Velocity: p_k - p_{k-1} wrapped to MT_POSITION (the wrap-safe difference of a
    wrapping position), clamped to ±``timing.velocity_limit_raw`` (the physically possible
    Ts/min_edge counts/sample, inside :data:`~formats.MT_VELOCITY` SQ16.16); exact otherwise
    (same fraction bits). Reset: p = counts0 + 1/2 (mt's output at rest before a count change).
    The inner QMT runs with ``velocity=False`` (its rate·Ts multiply is not needed).
    ``velocity=False``: velocity 0, the difference skipped (the previous position is still kept).
    """

    EXPECTED_OVERFLOW_SITES: ClassVar[tuple[str, ...]] = QMT.EXPECTED_OVERFLOW_SITES + ("dposition",)

    name: ClassVar[str] = "mtdiff"
    registers: ClassVar[tuple[str, ...]] = QMT.registers
    formats: ClassVar[MeasurementFormats] = MT_FORMATS

    timing: EdgeTiming
    velocity: bool = True
    instrument: fx.Instrument | None = field(default=None, compare=False)
    counter: CycleCounter | None = field(default=None, compare=False)
    prefix: str = "mtdiff"
    _mt: QMT = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.velocity, bool):
            raise ControlParamError(f"velocity must be True or False, not {self.velocity!r}")
        object.__setattr__(self, "_mt", QMT(self.timing, False, self.instrument, self.counter, self.prefix))

    def initial_state(self, counts0: int) -> QMTDiffState:
        st = self._mt.initial_state(counts0)
        return QMTDiffState(st, (st.counts << F.MT_POSITION.frac_bits) + _HALF)

    def step_ops(self) -> dict[str, int]:
        """Census of the worst path: mt's (without its velocity multiply), plus the previous
        position loaded and stored (two words each), the 48-bit subtraction (two ops) and the
        clamp (two compares and branches)."""
        ops = dict(self._mt.step_ops())
        extra = {"load": 2, "store": 2}
        if self.velocity:
            extra.update({"sub": 4, "branch": 2})
        for op, n in extra.items():
            ops[op] = ops.get(op, 0) + n
        return ops

    def step_cycles(self, target: Target) -> int:
        return target.cycles(self.step_ops())

    def instrumented(
        self,
        instrument: fx.Instrument | None = None,
        counter: CycleCounter | None = None,
        prefix: str = "mtdiff",
    ) -> QMTDiff:
        return QMTDiff(
            self.timing,
            self.velocity,
            instrument if instrument is not None else fx.Instrument(),
            counter,
            prefix,
        )

    def step(self, state: QMTDiffState, *words: int) -> tuple[QMTDiffState, QMeasurement]:
        mt_state, m = self._mt.step(state.mt, *words)
        C = self.counter
        if C is not None:
            C.charge("load", 2)
            C.charge("store", 2)
        v = 0
        if self.velocity:
            if C is not None:
                C.charge("sub", 4)
                C.charge("branch", 2)
            d = m.position - state.position
            dw = fx.wrap(d, F.MT_POSITION)
            lim = self.timing.velocity_limit_raw
            v = lim if dw > lim else (-lim if dw < -lim else dw)
            if self.instrument is not None:
                p = self.instrument.probe(f"{self.prefix}.dposition")
                p.record(d, F.MT_POSITION)
                if dw != d:
                    p.wraps += 1
                if v != dw:
                    p.saturations += 1
        return QMTDiffState(mt_state, m.position), QMeasurement(m.position, v)
