"""The ``mt`` estimator (M/T method): velocity from the FPGA's edge timing, and the position at
the strobe interpolated inside the current count. Float (:class:`MT`) and bit-true (:class:`QMT`).

Notation (counts, FPGA clocks; sample ``k`` is the strobe at ``t_k``, period ``Ts`` clocks = h):

``N_k``
    the count latched on the strobe (POSITION);
``a_k``
    clocks since the last counted edge (EDGE_AGE_CYCLES, latched with POSITION; saturates at
    2**32 - 1): that edge was at ``τ_k = t_k - a_k``;
``u_k``
    1 when that edge counted up (ENC_STATUS.direction, latched with POSITION).

The edge into count ``N`` counting up lies on the line ``N``; counting down (from ``N + 1``) on
the line ``N + 1``. So the last edge sits at ``x_k = N_k + 1 - u_k`` and ``ΔX = x_k - x_{k-1}``
is the exact displacement between the last edges of samples k-1 and k, reversals included
(``ΔN = 0`` with edges in between gives ΔX = 0 or ±1, never a phantom count).

Rules, one per sample:

edge (``a_k < Ts``: the age restarted since the last strobe)
    ``v = ΔX / ΔT`` with ``ΔT = τ_k - τ_{k-1} = Ts - a_k + a_{k-1}`` (>= 1 clock), clamped to
    ±``1 / min_edge`` counts/clock (below). The mean speed over [τ_{k-1}, τ_k]: no count
    quantisation, the speed of the interval's middle (about h/2 before the strobe for a steady
    edge rate, more at low speed).
no edge (``a_k >= Ts``)
    low-speed rule: the axis has not moved a count in ``a_k`` clocks, so ``|v| <= 1 / a_k``:
    ``v = sign(v_{k-1})·min(|v_{k-1}|, 1 / a_k)``, and 0 once the age saturates (a stopped axis
    decays as 1/a to 0). A count change without an edge (inconsistent words) is ignored here.
position
    ``x_k + v·a_k`` (the last edge's line moved on by the estimated speed), clamped inside the
    current count ``[N_k, N_k + 1)``. Before the first count change since reset the direction bit
    says nothing: the position is the count's middle ``N_k + 1/2`` and v = 0.

The physically possible range. The decoder counts at most one edge per clock, and with its
glitch filter of ``n = max(filter_cycles, 1)`` clocks a phase cannot flip twice within ``n``
clocks, so in a constant direction edges are at least ``min_edge = max(1, ceil(filter_cycles /
2))`` clocks apart (``QuadratureDecoder``'s maximum count rate; with reversals ``n``). No true
motion the decoder counts correctly is faster than ``1 / min_edge`` counts/clock, i.e.
``Ts / min_edge`` counts/sample or ``clk_hz / (min_edge·counts_per_rad)`` rad/s (50 MHz, filter
3, 63 662 counts/rad: 393 rad/s). Both estimators clamp their rate to that bound in every
branch, so no register word (glitch burst, illegal transition, wrapped counter, saturated age,
reversal) can give a speed outside it (``tests/test_mt.py`` proves it on the bit-true one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp.control import ControlParamError, check_positive
from deltaservo.dsp.measure import Measurement, MeasurementFormats, QMeasurement
from deltaservo.dsp.target import CycleCounter, Target

__all__ = ["EdgeTiming", "MT", "MTState", "QMT", "QMTState", "min_edge_cycles", "MT_FORMATS"]

_AGE_SAT = (1 << 32) - 1  # EDGE_AGE_CYCLES saturates at all ones (32-bit timer)
_ONE = 1 << F.MT_RATE.frac_bits  # one count per clock in MT_RATE
_VSHIFT = F.MT_RATE.frac_bits - F.MT_VELOCITY.frac_bits  # rate·clocks -> counts/sample
_OSHIFT = F.MT_RATE.frac_bits - F.MT_POSITION.frac_bits  # rate·clocks -> counts
_OFRAC = F.MT_POSITION.frac_bits
_OMAX = (1 << _OFRAC) - 1  # largest offset inside a count (1 - 1 LSB)
_HALF = 1 << (_OFRAC - 1)
#: the float offset's clamp below the next count (exact in a float64 beside counts < 2**32)
_FLOAT_OFFSET_MAX = 1.0 - 2.0**-20


def min_edge_cycles(filter_cycles: int) -> int:
    """The decoder's minimum spacing of counted edges in a constant direction, clocks:
    ``max(1, ceil(filter_cycles / 2))`` (``filter_cycles`` 0..255, FILTER_CYCLES)."""
    if isinstance(filter_cycles, bool) or not isinstance(filter_cycles, int) or not 0 <= filter_cycles <= 255:
        raise ControlParamError(f"filter_cycles must be an integer in 0..255, not {filter_cycles!r}")
    return max(1, -(-filter_cycles // 2))


@dataclass(frozen=True)
class EdgeTiming:
    """What the bit-true ``mt`` needs of the FPGA build.

    ``sample_period_cycles``: SAMPLE_PERIOD_CYCLES, Ts (2 .. 2**31 - 1 clocks);
    ``min_edge_cycles``: see :func:`min_edge_cycles` (1 .. Ts); ``direction_lsb``: the bit of
    ENC_STATUS.direction (from ``hdl/regmap.py``, the one home of the map; 0..31).
    """

    sample_period_cycles: int
    min_edge_cycles: int
    direction_lsb: int

    def __post_init__(self) -> None:
        ts = self.sample_period_cycles if isinstance(self.sample_period_cycles, int) else 1
        for name, v, lo, hi in (
            ("sample_period_cycles", self.sample_period_cycles, 2, (1 << 31) - 1),
            ("min_edge_cycles", self.min_edge_cycles, 1, ts),
            ("direction_lsb", self.direction_lsb, 0, 31),
        ):
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ControlParamError(f"{name} must be an integer in {lo}..{hi}, not {v!r}")

    @property
    def velocity_limit_raw(self) -> int:
        """The physically possible |velocity| in :data:`~formats.MT_VELOCITY` raw
        (Ts / min_edge counts/sample, floor; at most the format's maximum)."""
        r = _ONE // self.min_edge_cycles
        return min((r * self.sample_period_cycles) >> _VSHIFT, F.MT_VELOCITY.max_raw)


#: mt's outputs: position SQ32.16 counts (wraps like the counter), velocity SQ16.16 counts/sample
MT_FORMATS = MeasurementFormats(F.MT_POSITION, F.MT_VELOCITY)


# --- float ---------------------------------------------------------------------------------------


class MTState(NamedTuple):
    """Float mt state: the previous sample's count (None before the first sample), edge age [s],
    direction (1 up / 0 down), speed [counts/s], and whether a count change was seen since the
    start."""

    counts: int | None
    edge_age_s: float
    edge_up: int
    speed_counts_s: float
    seen: bool


@dataclass(frozen=True)
class MT:
    """Float M/T estimator (the rules of the module docstring, in reals).

    ``h_s`` > 0 the sampling interval; ``counts_per_rad`` > 0; ``min_edge_s`` >= 0 the decoder's
    minimum edge spacing (the speed clamp ±1/min_edge_s counts/s; 0: no clamp); ``age_max_s``
    (> h_s): the age at which the axis counts as stopped (the register's saturation,
    (2**32 - 1)/clk_hz; inf: never). Inputs per sample: ``counts`` (the count, int),
    ``edge_age_s`` (s since the last counted edge, >= 0), ``edge_up`` (1 if that edge counted
    up, else 0), all at the sample instant.
    """

    name: ClassVar[str] = "mt"
    inputs: ClassVar[tuple[str, ...]] = ("counts", "edge_age_s", "edge_up")

    h_s: float
    counts_per_rad: float
    min_edge_s: float = 0.0
    age_max_s: float = math.inf

    def __post_init__(self) -> None:
        check_positive("h_s", self.h_s)
        check_positive("counts_per_rad", self.counts_per_rad)
        if not isinstance(self.min_edge_s, (int, float)) or not 0 <= self.min_edge_s <= self.h_s:
            raise ControlParamError(f"min_edge_s must be in 0..h_s, not {self.min_edge_s!r}")
        if not isinstance(self.age_max_s, (int, float)) or not self.age_max_s > self.h_s:
            raise ControlParamError(f"age_max_s must be > h_s, not {self.age_max_s!r}")

    def initial_state(self, theta0_rad: float) -> MTState:
        """At rest (no edge seen yet). The first sample's count is taken as the previous one, so
        no rounding of θ0·counts_per_rad (or an encoder offset) can make a phantom count."""
        return MTState(None, self.age_max_s, 0, 0.0, False)

    def step(self, state: MTState, *inputs: float) -> tuple[MTState, Measurement]:
        counts, age, up_in = inputs
        n, up, a = int(counts), 1 if up_in else 0, min(float(age), self.age_max_s)
        n_prev, a_prev, up_prev, v, seen = state
        dn = n - n_prev if n_prev is not None else 0
        if a < self.h_s:
            if seen or dn:
                dx = dn + up_prev - up if seen else dn
                v = dx / (self.h_s - a + a_prev)
                if self.min_edge_s and abs(v) * self.min_edge_s > 1.0:
                    v = math.copysign(1.0 / self.min_edge_s, v)
            else:
                v = 0.0
        elif a >= self.age_max_s:
            v = 0.0
        elif abs(v) * a > 1.0:
            v = math.copysign(1.0 / a, v)
        seen = seen or dn != 0
        if seen:
            off = min(max(1 - up + v * a, 0.0), _FLOAT_OFFSET_MAX)
        else:
            off = 0.5
        cpr = self.counts_per_rad
        return MTState(n, a, up, v, seen), Measurement((n + off) / cpr, v / cpr)


# --- bit-true ------------------------------------------------------------------------------------


class QMTState(NamedTuple):
    """Bit-true mt state (5 words): previous count (SQ32.0), age (UQ32.0 clocks), direction bit,
    rate (:data:`~formats.MT_RATE` raw, counts/clock), seen (0/1)."""

    counts: int
    age: int
    up: int
    rate: int
    seen: int


def _wrap32(x: int) -> int:
    return ((x + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)


#: ops of the worst-case path (the M/T division), by hand from QMT._step; QMT.step_ops
_WORST_OPS = {
    "load": 5,
    "store": 5,  # the state words
    "shift": 2,  # direction: shift and mask (an ALU op each)
    "sub": 5,  # ΔN, ΔX, ΔT, the offset clamp's two compares
    "add": 3,  # ΔX, ΔT, the offset
    "sat": 1,  # ΔT to SQ32 (a 33-bit sum)
    "abs": 1,  # |ΔX|
    "mul": 2,  # |ΔX|·min_edge against ΔT; the offset rate·a
    "div": 1,  # _IQ30div(|ΔX|, ΔT)
    "mul_sat": 1,  # velocity = rate·Ts, SQ16.16 saturated
    "branch": 5,  # edge?, moved?, clamp?, the sign, seen?
}


@dataclass(frozen=True)
class QMT:
    """Bit-true M/T estimator. Reads POSITION, EDGE_AGE_CYCLES, ENC_STATUS per axis.

    Formats: in ``counts`` (homed count, wrapped to SQ32.0), ``age`` (EDGE_AGE_CYCLES raw,
    UQ32.0 clocks), ``status`` (ENC_STATUS raw; bit ``timing.direction_lsb``). Internal: ΔN, ΔX
    SQ32.0 (wrap by design: wrap-safe differences of the counter); ΔT = Ts - a + a_prev
    saturated to :data:`~formats.MT_INTERVAL` (SQ32.0 clocks; 43 s at 50 MHz: a longer gap only
    lowers the speed, which is then < 2**-30 counts/clock anyway); rate :data:`~formats.MT_RATE`
    (SQ2.30 counts/clock) =
    ``_IQ30div(|ΔX|, ΔT)`` toward zero with the sign applied after (magnitudes, as the C28x's
    conditional-subtract division), clamped to ``2**30 // min_edge`` before dividing, so the
    division never overflows; low-speed ``2**30 // a`` likewise (0 for a > 2**30, 21 s).
    Outputs: velocity = rate·Ts floor, saturated to :data:`~formats.MT_VELOCITY` (SQ16.16
    counts/sample); position = (N << 16) + offset in :data:`~formats.MT_POSITION` (SQ32.16
    counts, wraps like the counter), offset = (1 - u) + rate·a floored to 16 fraction bits and
    clamped to 0 .. 1 - 2**-16.

    ``velocity=False`` (a law that never reads the velocity): velocity 0, its multiply skipped;
    the rate is still needed for the interpolated position.
    Cost: :meth:`step_ops` is the worst path (the division), see docs/dsp.md.
    """

    EXPECTED_OVERFLOW_SITES: ClassVar[tuple[str, ...]] = ("dpos", "dt", "velocity")

    name: ClassVar[str] = "mt"
    registers: ClassVar[tuple[str, ...]] = ("POSITION", "EDGE_AGE_CYCLES", "ENC_STATUS")
    formats: ClassVar[MeasurementFormats] = MT_FORMATS

    timing: EdgeTiming
    velocity: bool = True
    instrument: fx.Instrument | None = field(default=None, compare=False)
    counter: CycleCounter | None = field(default=None, compare=False)
    prefix: str = "mt"

    def __post_init__(self) -> None:
        if not isinstance(self.timing, EdgeTiming):
            raise ControlParamError(f"timing must be an EdgeTiming, not {self.timing!r}")
        if not isinstance(self.velocity, bool):
            raise ControlParamError(f"velocity must be True or False, not {self.velocity!r}")

    def initial_state(self, counts0: int) -> QMTState:
        """At rest at ``counts0``; no edge seen yet (the age as if long stopped)."""
        return QMTState(fx.wrap(int(counts0), F.POSITION), _AGE_SAT, 0, 0, 0)

    def step_ops(self) -> dict[str, int]:
        """Census of the worst-case path (edge with a division; the others cost less)."""
        ops = dict(_WORST_OPS)
        if not self.velocity:
            del ops["mul_sat"]
        return ops

    def step_cycles(self, target: Target) -> int:
        return target.cycles(self.step_ops())

    def instrumented(
        self, instrument: fx.Instrument | None = None, counter: CycleCounter | None = None, prefix: str = "mt"
    ) -> QMT:
        return QMT(
            self.timing,
            self.velocity,
            instrument if instrument is not None else fx.Instrument(),
            counter,
            prefix,
        )

    def step(self, state: QMTState, *words: int) -> tuple[QMTState, QMeasurement]:
        counts, age, status = words
        C, inst = self.counter, self.instrument
        ts, dmin = self.timing.sample_period_cycles, self.timing.min_edge_cycles
        n_prev, a_prev, up_prev, r, seen = state
        ch = C.charge if C is not None else None
        if ch:
            ch("load", 5)
            ch("shift", 2)
            ch("sub")
            ch("branch", 2)
        n = _wrap32(counts)
        a = age & _AGE_SAT
        up = (status >> self.timing.direction_lsb) & 1
        dn_exact = n - n_prev
        dn = _wrap32(dn_exact)
        if inst is not None:
            self._record(inst, "dpos", dn_exact, F.DPOS, wrap=True)
        if a < ts:  # an edge since the last strobe
            if seen or dn:
                if seen:
                    dx = _wrap32(dn + up_prev - up)
                    if ch:
                        ch("add")
                        ch("sub")
                else:
                    dx = dn
                dt = ts - a + a_prev  # 1 .. 2**32 + Ts - 1
                if ch:
                    ch("sub")
                    ch("add")
                    ch("sat")
                if inst is not None:
                    self._record(inst, "dt", dt, F.MT_INTERVAL, sat=True)
                if dt > F.MT_INTERVAL.max_raw:
                    dt = F.MT_INTERVAL.max_raw
                mag = -dx if dx < 0 else dx
                if ch:
                    ch("abs")
                    ch("mul")
                    ch("branch")
                if mag * dmin >= dt:  # faster than the decoder can count
                    q = _ONE // dmin
                else:
                    q = (mag << F.MT_RATE.frac_bits) // dt  # toward zero (magnitude)
                    if ch:
                        ch("div")
                if ch:
                    ch("branch")
                r = -q if dx < 0 else q
            else:
                r = 0
        elif a == _AGE_SAT:  # stopped for 2**32 - 1 clocks or more
            r = 0
        else:
            mag = -r if r < 0 else r
            if ch:
                ch("abs")
                ch("mul")
                ch("branch")
            if mag * a > _ONE:  # |v| > 1 count / a: the bound applies
                q = _ONE // a
                if ch:
                    ch("div")
                    ch("branch")
                r = -q if r < 0 else q
        if dn and not seen:
            seen = 1
        if ch:
            if self.velocity:
                ch("mul_sat")
            ch("mul")
            ch("add")
            ch("sub", 2)
            ch("branch")
            ch("store", 5)
        v = (r * ts) >> _VSHIFT if self.velocity else 0
        if inst is not None:
            self._record(inst, "velocity", v, F.MT_VELOCITY, sat=True)
        if v > F.MT_VELOCITY.max_raw:
            v = F.MT_VELOCITY.max_raw
        elif v < F.MT_VELOCITY.min_raw:
            v = F.MT_VELOCITY.min_raw
        if seen:
            off = ((1 - up) << _OFRAC) + ((r * a) >> _OSHIFT)
            off = 0 if off < 0 else (_OMAX if off > _OMAX else off)
        else:
            off = _HALF
        pos = (n << _OFRAC) + off
        if inst is not None:
            inst.probe(f"{self.prefix}.rate").record(r, F.MT_RATE)
            inst.probe(f"{self.prefix}.position").record(pos, F.MT_POSITION)
        return QMTState(n, a, up, r, seen), QMeasurement(pos, v)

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
