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

Line calibration. A real encoder's x4 lines are not evenly spaced: a quadrature phase error φ
and a duty error δ move each line by up to φ/180 + 2δ counts depending on its quadrature class
(line mod 4; 0.16 count at 10° and 5 %), and p_k, anchored at the last edge's line, jumps by that
at every edge (measured in docs/experiments.md: MDDS's TV(u) 6× the ideal encoder's). So each
class c has an offset o_c (counts, :data:`~formats.MT_LINE_OFFSET`), learned online: the last
edge sits at x_k + o_c, ΔX and the position use the corrected lines, and on every sample where
the last edges of samples k-1 and k are on lines of different classes, both samples had an edge,
in the same direction (steady motion), the residual of the new edge against the previous
sample's rate, ``e = ΔX - rate_{k-1}·ΔT``, under 1/4 count (larger ones are acceleration, not
line error), moves the two classes apart by ``e/16``: o_c -= e/16, o_{c'} += e/16 (the gradient
of e² in both offsets, so the offsets keep a zero sum, which the residual cannot see, and a
constant acceleration bias cancels over the classes), each clamped to ±3/8 count (the encoder
model's lines stay < 1/2 count from their place). The position clamp is the current count
between its two corrected lines. Converges in a few hundred edges at Experiment 2's speeds; a
once-per-revolution error (1 count over 8000 lines) is smooth, unseen by the residual and
harmless to TV(u). ``tests/test_mtdiff_calibration.py`` checks the learned offsets against the
encoder model's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp.control import ControlParamError
from deltaservo.dsp.measure import Measurement, MeasurementFormats, QMeasurement
from deltaservo.dsp.mt import (
    _AGE_SAT,
    _FLOAT_OFFSET_MAX,
    _OMAX,
    _ONE,
    _OSHIFT,
    MT,
    MT_FORMATS,
    QMT,
    EdgeTiming,
    MTState,
    QMTState,
)
from deltaservo.dsp.mtstep import (
    CAL_BOUND,
    CAL_GATE,
    CAL_REL_SHIFT,
    CAL_SHIFT,
    compile_plain_step,
    diff_source,
)
from deltaservo.dsp.target import CycleCounter, Target

__all__ = ["MTDiff", "MTDiffState", "QMTDiff", "QMTDiffState", "CALIBRATION_OPS"]

_HALF = 1 << (F.MT_POSITION.frac_bits - 1)
_VSHIFT = F.MT_POSITION.frac_bits - F.MT_VELOCITY.frac_bits  # position LSBs -> velocity LSBs
assert _VSHIFT == 0
_OFRAC = F.MT_POSITION.frac_bits
#: the line calibration's constants in counts (the bit-true ones are raw MT_LINE_OFFSET)
CAL_GAIN = 2.0**-CAL_SHIFT
CAL_REL = float(1 << CAL_REL_SHIFT)
CAL_BOUND_COUNTS = CAL_BOUND / (1 << _OFRAC)
CAL_GATE_COUNTS = CAL_GATE / (1 << _OFRAC)


class MTDiffState(NamedTuple):
    """Float state: mt's state, the previous position [rad] (None before the first sample) and
    the four learned line offsets [counts] (by the line's quadrature class, line mod 4)."""

    mt: MTState
    theta_rad: float | None
    line_offsets: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class MTDiff:
    """Float ``mtdiff``: :class:`~.mt.MT`'s rules on the calibrated lines (module docstring),
    velocity (p_k - p_{k-1})/h_s [rad/s], 0 on the first sample; clamped to ±1/min_edge_s
    counts/s (when min_edge_s > 0). Parameters and inputs as :class:`~.mt.MT`."""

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
        counts, age, up_in = inputs
        n, up, a = int(counts), 1 if up_in else 0, min(float(age), self.age_max_s)
        (n_prev, a_prev, up_prev, v, seen), prev, offs = state
        o = list(offs)
        dn = n - n_prev if n_prev is not None else 0
        c = (n + 1 - up) & 3
        h = self.h_s
        if a < h:
            if seen or dn:
                dx, cp = dn, c
                if seen and n_prev is not None:  # seen implies a previous count
                    dx, cp = dn + up_prev - up, (n_prev + 1 - up_prev) & 3
                d = dx + o[c] - o[cp]
                dt = h - a + a_prev
                vn = d / dt
                if self.min_edge_s and abs(vn) * self.min_edge_s > 1.0:
                    vn = math.copysign(1.0 / self.min_edge_s, vn)
                if c != cp and a_prev < h and up == up_prev:
                    e = d - v * dt
                    if abs(e) < CAL_GATE_COUNTS and abs(e) * CAL_REL < abs(dx):
                        de = e * CAL_GAIN
                        o[c] = min(max(o[c] - de, -CAL_BOUND_COUNTS), CAL_BOUND_COUNTS)
                        o[cp] = min(max(o[cp] + de, -CAL_BOUND_COUNTS), CAL_BOUND_COUNTS)
                v = vn
            else:
                v = 0.0
        elif a >= self.age_max_s:
            v = 0.0
        elif abs(v) * a > 1.0:
            v = math.copysign(1.0 / a, v)
        seen = seen or dn != 0
        if seen:
            c2 = (n + up) & 3
            lo, hi = (o[c], o[c2]) if up else (o[c2], o[c])
            off = min(max(1 - up + o[c] + v * a, lo), _FLOAT_OFFSET_MAX + hi)
        else:
            off = 0.5
        cpr = self.counts_per_rad
        theta = (n + off) / cpr
        w = 0.0 if prev is None else (theta - prev) / h
        if self.min_edge_s:
            w_max = 1.0 / (self.min_edge_s * cpr)
            w = min(max(w, -w_max), w_max)
        mt_state = MTState(n, a, up, v, seen)
        return MTDiffState(mt_state, theta, (o[0], o[1], o[2], o[3])), Measurement(theta, w)


class QMTDiffState(NamedTuple):
    """Bit-true state: mt's 5 words (:class:`~.mt.QMTState`'s fields), the previous position
    (:data:`~formats.MT_POSITION`, SQ32.16 counts) and the learned line offsets of the four
    quadrature classes (:data:`~formats.MT_LINE_OFFSET`, SQ2.16 counts, within ±3/8); flat, as
    the C struct."""

    counts: int
    age: int
    up: int
    rate: int
    seen: int
    position: int
    offset0: int = 0
    offset1: int = 0
    offset2: int = 0
    offset3: int = 0

    @property
    def mt(self) -> QMTState:
        """mt's part of the state."""
        return QMTState(self.counts, self.age, self.up, self.rate, self.seen)


#: the worst path's ops beyond mt's (without its velocity multiply), by hand from the rules
#: (QMTDiff._step_instrumented). The four offsets are an array in the firmware: a look-up or a
#: store at the class is an address add and a load or store (the generated C spells it as a
#: four-way select, the translator having no subscripts). Clamps are MINL/MAXL-like compares
#: (ALU ops, as mt's offset clamp).
CALIBRATION_OPS = {
    "load": 3,  # the offsets at c, cp and the count's other line
    "store": 2,  # the two updated offsets
    "add": 12,  # three classes; five addresses; ΔX + o_c; the update; the position; its top
    "sub": 9,  # two classes; - o_cp; the residual; the update; the two updates' clamps
    "shift": 10,  # class masks; ΔX and ΔT to .16; rate·ΔT >> 14; de; the position's wrap; the relative gate
    "mul": 1,  # rate·ΔT
    "abs": 2,  # |residual|, |ΔX|
    "branch": 6,  # the learning gate (class, fresh edge, direction), the residual's two gates, lo/hi
}
#: mtdiff's own ops beyond mt's: the previous position (two words) loaded and stored, and the
#: line calibration
_EXTRA_OPS = {op: CALIBRATION_OPS.get(op, 0) + {"load": 2, "store": 2}.get(op, 0) for op in CALIBRATION_OPS}
_DIFF_OPS = {"sub": 4, "branch": 2}  # the 48-bit difference and its clamp (velocity=True)


@dataclass(frozen=True)
class QMTDiff:
    """Bit-true ``mtdiff``. Reads POSITION, EDGE_AGE_CYCLES, ENC_STATUS per axis (as :class:`~.mt.QMT`).

    mt's rules (:class:`~.mt.QMT`'s formats) with each last edge's line moved by the learned
    offset of its class (module docstring): ΔX in SQ32.16 counts, the rate ``_IQ30div(|ΔX|, ΔT)``
    (a Q16 numerator shifted by 14), the residual ``ΔX - rate_{k-1}·ΔT`` SQ32.16, the update
    ``residual >> CAL_SHIFT`` floor (the two classes move by opposite amounts, so the offsets
    keep a zero sum unless clamped), each offset clamped to ±:data:`~.mtstep.CAL_BOUND`.
    Position: the line plus rate·a, clamped between the current count's two (corrected) lines,
    :data:`~formats.MT_POSITION` (SQ32.16 counts, wraps like the counter). Velocity: p_k - p_{k-1}
    wrapped to MT_POSITION, clamped to ±``timing.velocity_limit_raw`` (the physically possible
    Ts/min_edge counts/sample, inside :data:`~formats.MT_VELOCITY` SQ16.16); exact otherwise
    (same fraction bits). Reset: p = counts0 + 1/2, offsets 0. ``velocity=False``: velocity 0,
    the difference skipped (the previous position is still kept).
    """

    EXPECTED_OVERFLOW_SITES: ClassVar[tuple[str, ...]] = ("dpos", "dt", "dposition")

    name: ClassVar[str] = "mtdiff"
    registers: ClassVar[tuple[str, ...]] = QMT.registers
    formats: ClassVar[MeasurementFormats] = MT_FORMATS

    timing: EdgeTiming
    velocity: bool = True
    instrument: fx.Instrument | None = field(default=None, compare=False)
    counter: CycleCounter | None = field(default=None, compare=False)
    prefix: str = "mtdiff"
    _mt: QMT = field(init=False, repr=False, compare=False)
    _step: Callable[..., tuple[QMTDiffState, QMeasurement]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.velocity, bool):
            raise ControlParamError(f"velocity must be True or False, not {self.velocity!r}")
        object.__setattr__(self, "_mt", QMT(self.timing, False))
        fn: Callable[..., Any]
        if self.instrument is None and self.counter is None:  # the generated step (the C's source)
            t = self.timing
            src = diff_source(
                t.sample_period_cycles,
                t.min_edge_cycles,
                t.direction_lsb,
                self.velocity,
                t.velocity_limit_raw,
            )
            fn = compile_plain_step(src, QMTDiffState, QMeasurement)
        else:
            fn = self._step_instrumented
        object.__setattr__(self, "_step", fn)

    def initial_state(self, counts0: int) -> QMTDiffState:
        st = self._mt.initial_state(counts0)
        return QMTDiffState(*st, (st.counts << F.MT_POSITION.frac_bits) + _HALF)

    def step_ops(self) -> dict[str, int]:
        """Census of the worst path: mt's (without its velocity multiply), plus the line
        calibration (:data:`CALIBRATION_OPS`) and, with ``velocity``, the 48-bit subtraction (two
        ops... four with the wrap) and the clamp."""
        ops = dict(self._mt.step_ops())
        extra = dict(_EXTRA_OPS)
        if self.velocity:
            for op, k in _DIFF_OPS.items():
                extra[op] = extra.get(op, 0) + k
        for op, k in extra.items():
            ops[op] = ops.get(op, 0) + k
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
        return self._step(state, *words)

    def _step_instrumented(self, state: QMTDiffState, *words: int) -> tuple[QMTDiffState, QMeasurement]:
        """The step with probes and cycle charges: the rules written again (the generated step
        must give the same words, tests/test_mtdiff.py)."""
        counts, age, status = words
        C, inst = self.counter, self.instrument
        ch = C.charge if C is not None else None
        t = self.timing
        ts, dmin = t.sample_period_cycles, t.min_edge_cycles
        n_prev, a_prev, up_prev, r, seen, p_prev, *offs = state
        o = list(offs)
        if ch:  # the whole worst path is charged up front (the census), not branch by branch
            for op, k in self.step_ops().items():
                ch(op, k)
        n = _wrap32(counts)
        a = age & _AGE_SAT
        up = (status >> t.direction_lsb) & 1
        dn_exact = n - n_prev
        dn = _wrap32(dn_exact)
        if inst is not None:
            self._record(inst, "dpos", dn_exact, F.DPOS, wrap=True)
        c = (n + 1 - up) & 3
        if a < ts:
            if seen or dn:
                dx, cp = (_wrap32(dn + up_prev - up), (n_prev + 1 - up_prev) & 3) if seen else (dn, c)
                d16 = (dx << _OFRAC) + o[c] - o[cp]
                dt = ts - a + a_prev
                if inst is not None:
                    self._record(inst, "dt", dt, F.MT_INTERVAL, sat=True)
                dt = min(dt, F.MT_INTERVAL.max_raw)
                mag = abs(d16)
                q = (
                    _ONE // dmin
                    if mag * dmin >= dt << _OFRAC
                    else (mag << (F.MT_RATE.frac_bits - _OFRAC)) // dt
                )
                rn = -q if d16 < 0 else q
                if c != cp and a_prev < ts and up == up_prev:
                    e = d16 - ((r * dt) >> _OSHIFT)
                    if abs(e) < CAL_GATE and abs(e) << CAL_REL_SHIFT < abs(dx) << _OFRAC:
                        de = e >> CAL_SHIFT
                        o[c] = min(max(o[c] - de, -CAL_BOUND), CAL_BOUND)
                        o[cp] = min(max(o[cp] + de, -CAL_BOUND), CAL_BOUND)
                        if inst is not None:
                            inst.probe(f"{self.prefix}.line_offset").record(o[c], F.MT_LINE_OFFSET)
                r = rn
            else:
                r = 0
        elif a == _AGE_SAT:
            r = 0
        elif abs(r) * a > _ONE:
            q = _ONE // a
            r = -q if r < 0 else q
        if dn and not seen:
            seen = 1
        if seen:
            c2 = (n + up) & 3
            lo, hi = (o[c], o[c2]) if up else (o[c2], o[c])
            off = ((1 - up) << _OFRAC) + o[c] + ((r * a) >> _OSHIFT)
            off = min(max(off, lo), _OMAX + hi)
        else:
            off = _HALF
        pos = fx.wrap((n << _OFRAC) + off, F.MT_POSITION)  # a line offset may cross the wrap
        if inst is not None:
            inst.probe(f"{self.prefix}.rate").record(r, F.MT_RATE)
            inst.probe(f"{self.prefix}.position").record(pos, F.MT_POSITION)
        v = 0
        if self.velocity:
            d = pos - p_prev
            dw = fx.wrap(d, F.MT_POSITION)
            lim = t.velocity_limit_raw
            v = lim if dw > lim else (-lim if dw < -lim else dw)
            if inst is not None:
                p = inst.probe(f"{self.prefix}.dposition")
                p.record(d, F.MT_POSITION)
                if dw != d:
                    p.wraps += 1
                if v != dw:
                    p.saturations += 1
        return QMTDiffState(n, a, up, r, seen, pos, *o), QMeasurement(pos, v)

    def _record(
        self, inst: fx.Instrument, site: str, x: int, fmt: fx.QFormat, wrap: bool = False, sat: bool = False
    ) -> None:
        p = inst.probe(f"{self.prefix}.{site}")
        p.record(x, fmt)
        if not fmt.contains(x):
            if wrap:
                p.wraps += 1
            if sat:
                p.saturations += 1


def _wrap32(x: int) -> int:
    return ((x + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)
