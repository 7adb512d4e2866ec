"""The measurement stage between the encoder and the control laws: estimators of a joint's
position and velocity, float and bit-true.

Every law (:mod:`.mdds`, :mod:`.pid`, :mod:`.tdc` and their fixed-point versions :mod:`.qmdds`,
:mod:`.qpid`) takes a measurement instead of differencing θ itself::

    est_state, meas = estimator.step(est_state, *inputs)          # once per joint per sample
    law_state, u = law.step(..., law_state, meas, ref)

Float: :class:`Measurement` (θ [rad], θ̇ [rad/s]). Fixed point: :class:`QMeasurement`, raw ints
in the formats the estimator declares (:attr:`FixedPointEstimator.formats`: position in counts,
velocity in counts/sample, at most 24 fraction bits; the laws generate their step for them).

An estimator declares what it reads. The bit-true one lists the FPGA registers it needs per axis
(:attr:`FixedPointEstimator.registers`, names of :mod:`deltaservo.hdl.regmap`, all latched on
the same strobe); the firmware's interrupt reads exactly those, axis by axis in that order, and
passes the words to :meth:`~FixedPointEstimator.step` in that order (POSITION as the homed,
sign-extended count the firmware logs, every other register as its raw word). Its DSP cost is
:meth:`~FixedPointEstimator.step_cycles`. The float one lists the plant readings it needs
(:attr:`FloatEstimator.inputs`); the float backend supplies them.

Estimators (:data:`ESTIMATORS`): ``backdiff``, the backward difference θ̇(k) = (θ(k) - θ(k-1)) / h
(:class:`BackDiff`, :class:`QBackDiff`): half a sample of lag, one count per sample of
quantisation (1/h counts/s); ``mt`` (:mod:`deltaservo.dsp.mt`), the M/T method on the edge
timing the FPGA latches with POSITION (EDGE_AGE_CYCLES, ENC_STATUS.direction): no count
quantisation, and the position interpolated inside the count; ``mtdiff``
(:mod:`deltaservo.dsp.mtdiff`): mt's position and its backward difference as velocity (the
backward difference's h/2 lag without its count quantisation).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple, Protocol, TypeVar

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp.control import ControlParamError, check_positive
from deltaservo.dsp.target import CycleCounter, Target

__all__ = [
    "Measurement",
    "QMeasurement",
    "MeasurementFormats",
    "FloatEstimator",
    "FixedPointEstimator",
    "BackDiff",
    "QBackDiff",
    "ESTIMATORS",
    "float_estimator",
    "fixed_estimator",
    "check_measurement_formats",
]

S = TypeVar("S")


class Measurement(NamedTuple):
    """A joint's measurement at one sample: ``theta_rad`` θ [rad] (the encoder's quantised angle
    for ``backdiff``), ``omega_rad_s`` θ̇ [rad/s]."""

    theta_rad: float
    omega_rad_s: float


class QMeasurement(NamedTuple):
    """A joint's measurement at one sample, raw ints: ``position`` [counts] and ``velocity``
    [counts/sample] in the estimator's :class:`MeasurementFormats`."""

    position: int
    velocity: int


class MeasurementFormats(NamedTuple):
    """Formats of a :class:`QMeasurement`: ``position`` (counts, wraps like the counter) and
    ``velocity`` (counts/sample); signed, at most 32 integer bits and
    ``formats.POS_ERROR.frac_bits`` (24) fraction bits (the laws' internal words)."""

    position: fx.QFormat
    velocity: fx.QFormat


def check_measurement_formats(fmts: MeasurementFormats) -> MeasurementFormats:
    """Return ``fmts`` or raise :class:`~formats.QFormatError` naming the format a law's internal
    words cannot hold."""
    for name, fmt in (("position", fmts.position), ("velocity", fmts.velocity)):
        if (
            not isinstance(fmt, fx.QFormat)
            or not fmt.signed
            or fmt.int_bits > 32
            or not 0 <= fmt.frac_bits <= F.POS_ERROR.frac_bits
        ):
            raise F.QFormatError(
                f"measurement {name} format must be signed with at most 32 integer "
                f"and {F.POS_ERROR.frac_bits} fraction bits, not {fmt!r}"
            )
    return fmts


class FloatEstimator(Protocol[S]):
    """A float estimator of one joint. ``inputs``: names of the plant readings ``step`` takes, in
    order: "theta_rad" (the encoder's angle, counts / counts_per_rad), "counts" (the count, int),
    "edge_age_s" (s from the last counted edge to the sample instant), "edge_up" (1 if that edge
    counted up, else 0)."""

    @property
    def name(self) -> str: ...
    @property
    def inputs(self) -> tuple[str, ...]: ...
    def initial_state(self, theta0_rad: float) -> S: ...
    def step(self, state: S, *inputs: float) -> tuple[S, Measurement]: ...


class FixedPointEstimator(Protocol[S]):
    """A bit-true estimator of one joint (see the module docstring for ``registers``).

    ``formats``: its output formats; ``initial_state(counts0)``: at rest at ``counts0`` (homed
    count); ``step_cycles(target)``: DSP cycles of one step; ``instrumented(...)``: the same
    estimator with a probe per arithmetic site (``<prefix>.<site>``) and per-op charges on
    ``counter``, bit-identical.
    """

    @property
    def name(self) -> str: ...
    @property
    def registers(self) -> tuple[str, ...]: ...
    @property
    def formats(self) -> MeasurementFormats: ...
    def initial_state(self, counts0: int) -> S: ...
    def step(self, state: S, *words: int) -> tuple[S, QMeasurement]: ...
    def step_ops(self) -> dict[str, int]: ...
    def step_cycles(self, target: Target) -> int: ...
    def instrumented(
        self,
        instrument: fx.Instrument | None = None,
        counter: CycleCounter | None = None,
        prefix: str = "backdiff",
    ) -> FixedPointEstimator[S]: ...


# --- backdiff ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BackDiff:
    """Float backward difference: θ̇(k) = (θ(k) - θ(k-1)) / h_s, θ(k) as read.

    h_s > 0 [s]: the sampling interval (the law's ``h_s``). State: θ(k-1) [rad]; reset
    ``initial_state(theta0_rad)`` = θ0 (at rest there: the first velocity is (θ(0) - θ0)/h).
    Latency: the velocity is that of the midpoint of the last sample (h/2 behind).
    """

    name: ClassVar[str] = "backdiff"
    inputs: ClassVar[tuple[str, ...]] = ("theta_rad",)

    h_s: float

    def __post_init__(self) -> None:
        check_positive("h_s", self.h_s)

    def initial_state(self, theta0_rad: float) -> float:
        return float(theta0_rad)

    def step(self, state: float, *inputs: float) -> tuple[float, Measurement]:
        (theta_rad,) = inputs
        return theta_rad, Measurement(theta_rad, (theta_rad - state) / self.h_s)


#: backdiff's outputs: the count itself (:data:`~formats.POSITION`) and Δθ (:data:`~formats.DPOS`)
_BACKDIFF_FORMATS = MeasurementFormats(F.POSITION, F.DPOS)


def _backdiff_step(state: int, counts: int) -> tuple[int, QMeasurement]:
    dp = counts - state
    if dp > 2147483647 or dp < -2147483648:
        dp = ((dp + 2147483648) & 4294967295) - 2147483648
    return counts, QMeasurement(counts, dp)


def _backdiff_position_only(state: int, counts: int) -> tuple[int, QMeasurement]:
    return counts, QMeasurement(counts, 0)


@dataclass(frozen=True)
class QBackDiff:
    """Bit-true backward difference. Reads POSITION only.

    Input: ``counts``, the homed count (int32 range). Outputs: position = counts
    (:data:`~formats.POSITION` SQ32.0, counts), velocity = counts - θ(k-1) wrapped to
    :data:`~formats.DPOS` (SQ32.0, counts/sample; the wrap is the wrap-safe difference of a wrapping
    counter; |Δθ| < 2**31 counts/sample). State: θ(k-1), reset ``counts0``. Latency: none added
    (the velocity is h/2 behind, as :class:`BackDiff`).

    ``velocity=False`` (a law that never reads the velocity, e.g. PID with its derivative on the
    error) skips the subtraction and returns velocity 0; it still keeps θ(k-1), as the firmware's
    census always has (one load and one store).
    """

    #: sites where an overflow event is the design, not a fault (probe name suffixes)
    EXPECTED_OVERFLOW_SITES: ClassVar[tuple[str, ...]] = ("dpos",)

    name: ClassVar[str] = "backdiff"
    registers: ClassVar[tuple[str, ...]] = ("POSITION",)
    formats: ClassVar[MeasurementFormats] = _BACKDIFF_FORMATS

    velocity: bool = True
    instrument: fx.Instrument | None = field(default=None, compare=False)
    counter: CycleCounter | None = field(default=None, compare=False)
    prefix: str = "backdiff"
    _step: Callable[[int, int], tuple[int, QMeasurement]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.velocity, bool):
            raise ControlParamError(f"velocity must be True or False, not {self.velocity!r}")
        fn: Callable[[int, int], tuple[int, QMeasurement]]
        if self.instrument is None and self.counter is None:
            fn = _backdiff_step if self.velocity else _backdiff_position_only
        else:
            fn = self._instrumented_step()
        object.__setattr__(self, "_step", fn)

    def initial_state(self, counts0: int) -> int:
        return fx.wrap(int(counts0), F.POSITION)

    def step(self, state: int, *words: int) -> tuple[int, QMeasurement]:
        return self._step(state, *words)

    def step_ops(self) -> dict[str, int]:
        """Census: θ(k-1) loaded and stored; the Δθ subtraction when ``velocity``."""
        ops = {"load": 1, "store": 1}
        if self.velocity:
            ops["sub"] = 1
        return ops

    def step_cycles(self, target: Target) -> int:
        return target.cycles(self.step_ops())

    def instrumented(
        self,
        instrument: fx.Instrument | None = None,
        counter: CycleCounter | None = None,
        prefix: str = "backdiff",
    ) -> QBackDiff:
        return QBackDiff(
            self.velocity, instrument if instrument is not None else fx.Instrument(), counter, prefix
        )

    def _instrumented_step(self) -> Callable[[int, int], tuple[int, QMeasurement]]:
        inst = self.instrument if self.instrument is not None else fx.Instrument()
        C = self.counter
        dpos = (
            fx.sub_op(F.POSITION, F.POSITION, F.DPOS, probe=inst.probe(f"{self.prefix}.dpos"), counter=C)
            if self.velocity
            else None
        )

        def backdiff_instrumented(state: int, counts: int) -> tuple[int, QMeasurement]:
            if C is not None:
                C.charge("load")
                C.charge("store")
            return counts, QMeasurement(counts, dpos(counts, state) if dpos is not None else 0)

        return backdiff_instrumented


# --- registry --------------------------------------------------------------------------------------

#: a float estimator factory ``f(h_s, counts_per_rad)`` (counts_per_rad may be None when unused)
FloatFactory = Callable[[float, "float | None"], "FloatEstimator[Any]"]
#: a bit-true estimator factory ``f(velocity, timing)`` (timing: an :class:`~.mt.EdgeTiming` or None)
FixedFactory = Callable[[bool, Any], "FixedPointEstimator[Any]"]


def _backdiff_float(h_s: float, counts_per_rad: float | None) -> BackDiff:
    return BackDiff(h_s)


def _backdiff_fixed(velocity: bool, timing: Any) -> QBackDiff:
    return QBackDiff(velocity)


def _mt_float(h_s: float, counts_per_rad: float | None) -> FloatEstimator[Any]:
    if counts_per_rad is None:
        raise ControlParamError("estimator 'mt' needs counts_per_rad")
    return _mt.MT(h_s, counts_per_rad)


def _mt_fixed(velocity: bool, timing: Any) -> FixedPointEstimator[Any]:
    if timing is None:
        raise ControlParamError("estimator 'mt' needs the FPGA's edge timing (an EdgeTiming)")
    return _mt.QMT(timing, velocity)


def _mtdiff_float(h_s: float, counts_per_rad: float | None) -> FloatEstimator[Any]:
    if counts_per_rad is None:
        raise ControlParamError("estimator 'mtdiff' needs counts_per_rad")
    from deltaservo.dsp.mtdiff import MTDiff  # mtdiff builds on mt, which imports this module

    return MTDiff(h_s, counts_per_rad)


def _mtdiff_fixed(velocity: bool, timing: Any) -> FixedPointEstimator[Any]:
    if timing is None:
        raise ControlParamError("estimator 'mtdiff' needs the FPGA's edge timing (an EdgeTiming)")
    from deltaservo.dsp.mtdiff import QMTDiff

    return QMTDiff(timing, velocity)


#: estimator name -> (float factory, bit-true factory)
ESTIMATORS: dict[str, tuple[FloatFactory, FixedFactory]] = {
    "backdiff": (_backdiff_float, _backdiff_fixed),
    "mt": (_mt_float, _mt_fixed),
    "mtdiff": (_mtdiff_float, _mtdiff_fixed),
}


def _lookup(name: str) -> tuple[FloatFactory, FixedFactory]:
    try:
        return ESTIMATORS[name]
    except KeyError:
        raise ControlParamError(f"unknown estimator {name!r}; choose from {', '.join(ESTIMATORS)}") from None


def float_estimator(name: str, h_s: float, *, counts_per_rad: float | None = None) -> FloatEstimator[Any]:
    """The float estimator ``name`` for sampling interval ``h_s`` [s] (``counts_per_rad``: needed
    by ``mt``, which works in counts)."""
    return _lookup(name)[0](h_s, counts_per_rad)


def fixed_estimator(name: str, *, velocity: bool = True, timing: Any = None) -> FixedPointEstimator[Any]:
    """The bit-true estimator ``name``; ``velocity=False`` when the law never reads it;
    ``timing``: the FPGA's :class:`~deltaservo.dsp.mt.EdgeTiming` (needed by ``mt``)."""
    return _lookup(name)[1](velocity, timing)


from deltaservo.dsp import mt as _mt  # noqa: E402 (mt builds on the types above)
