"""Coefficient sets: float controller parameters -> the quantised words the DSP firmware loads,
with a report of every coefficient's raw value, format, represented value and error.

A :class:`CoefficientSet` is one joint of one law. It is what :mod:`.cheader` writes as a C
header or JSON; the bit-true steps (:mod:`.qmdds`, :mod:`.qpid`) use the same quantisation, so the
exported words are the ones the model ran with. An :class:`EstimatorSet` is the velocity
estimator feeding every law (:mod:`.measure`): its name, the registers it reads, its formats and
its integer constants, taken from the bit-true estimator object itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from deltaservo.common.numbers import is_int
from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp import qmdds, qpid
from deltaservo.dsp.mdds import MddsParams
from deltaservo.dsp.measure import MeasurementFormats, QBackDiff
from deltaservo.dsp.pid import ANTI_WINDUP_MODES, PidParams

__all__ = [
    "CoefficientSet",
    "EstimatorConstant",
    "EstimatorSet",
    "estimator_set",
    "mdds_set",
    "pid_set",
    "report",
]


@dataclass(frozen=True)
class CoefficientSet:
    """One joint's quantised coefficients.

    controller: "mdds" or "pid"; joint: 0-based index; coefficients: in the order the firmware
    reads them; flags: compile-time switches (name -> int, e.g. ``anti_windup``); h_s [s],
    counts_per_rad, full_scale_v [V], cmd_fmt: the design context.
    """

    controller: str
    joint: int
    coefficients: tuple[fx.Coefficient, ...]
    flags: tuple[tuple[str, int], ...]
    h_s: float
    counts_per_rad: float
    full_scale_v: float
    cmd_fmt: fx.QFormat


def _check_joint(joint: int) -> int:
    if not is_int(joint) or joint < 0:
        raise fx.FixedPointError(f"joint must be an int >= 0, not {joint!r}")
    return joint


def mdds_set(
    params: MddsParams,
    joint: int,
    counts_per_rad: float,
    cmd_fmt: fx.QFormat,
    full_scale_v: float,
    meas_formats: MeasurementFormats = QBackDiff.formats,
) -> CoefficientSet:
    """Quantise one joint's MDDS (:func:`deltaservo.dsp.qmdds.coefficients`; ``meas_formats``
    the estimator's, as the model backend builds it)."""
    c = qmdds.coefficients(params, counts_per_rad, cmd_fmt, full_scale_v, meas_formats)
    return CoefficientSet(
        "mdds",
        _check_joint(joint),
        c.coefficients,
        (("anti_windup", int(params.anti_windup)),),
        params.h_s,
        c.counts_per_rad,
        c.full_scale_v,
        cmd_fmt,
    )


def pid_set(
    params: PidParams,
    joint: int,
    counts_per_rad: float,
    cmd_fmt: fx.QFormat,
    full_scale_v: float,
    meas_formats: MeasurementFormats = QBackDiff.formats,
) -> CoefficientSet:
    """Quantise one joint's PID (:func:`deltaservo.dsp.qpid.coefficients`; ``meas_formats``
    as :func:`mdds_set`)."""
    c = qpid.coefficients(params, counts_per_rad, cmd_fmt, full_scale_v, meas_formats)
    flags = (
        ("anti_windup", ANTI_WINDUP_MODES.index(params.anti_windup)),
        ("derivative_on_error", int(params.derivative_on == "error")),
        ("derivative_filter", int(c.filtered)),
        ("setpoint_weight", int(c.weighted)),
    )
    return CoefficientSet(
        "pid",
        _check_joint(joint),
        c.coefficients,
        flags,
        params.h_s,
        c.counts_per_rad,
        c.full_scale_v,
        cmd_fmt,
    )


@dataclass(frozen=True)
class EstimatorConstant:
    """One integer constant of an estimator: ``name`` (C macro suffix), ``value``, ``fmt`` the
    Q format of a raw word (None: a plain count, e.g. clocks or a bit index), ``doc`` its
    meaning with its unit."""

    name: str
    value: int
    fmt: fx.QFormat | None
    doc: str


@dataclass(frozen=True)
class EstimatorSet:
    """The velocity estimator every law is fed by, for the firmware.

    name: a name of :data:`deltaservo.dsp.measure.ESTIMATORS`; registers: what it reads per
    axis, in order (names of ``hdl/regmap.py``); formats: its outputs' formats (position
    [counts], velocity [counts/sample]); constants: its integer constants; clk_hz [Hz] the FPGA
    clock, h_s [s] the sample period, counts_per_rad: the scales from raw words to SI units.
    """

    name: str
    registers: tuple[str, ...]
    formats: MeasurementFormats
    constants: tuple[EstimatorConstant, ...]
    clk_hz: int
    h_s: float
    counts_per_rad: float

    @property
    def scales(self) -> tuple[tuple[str, float, str], ...]:
        """(name, value, meaning) of the SI scales of its raw words: the position and velocity
        outputs' LSBs and, for an edge-timing estimator, the rate's (MT_RATE counts/clock)."""
        cpr, f = self.counts_per_rad, self.formats
        out = [
            ("RAD_PER_POSITION_LSB", 2.0**-f.position.frac_bits / cpr, "rad of one position LSB"),
            (
                "RAD_S_PER_VELOCITY_LSB",
                2.0**-f.velocity.frac_bits / (self.h_s * cpr),
                "rad/s of one velocity LSB",
            ),
        ]
        if any(c.fmt == F.MT_RATE for c in self.constants):
            out.append(
                ("RAD_S_PER_RATE_LSB", self.clk_hz * 2.0**-F.MT_RATE.frac_bits / cpr, "rad/s of one rate LSB")
            )
        return tuple(out)


def estimator_set(est: Any, clk_hz: int, h_s: float, counts_per_rad: float) -> EstimatorSet:
    """The :class:`EstimatorSet` of a bit-true estimator (``dsp.measure.fixed_estimator``): its
    declared registers and formats; for an edge-timing estimator (``mt``, ``mtdiff``) the
    constants of its :class:`~deltaservo.dsp.mt.EdgeTiming` and the rate formats' scales
    (``dsp/mt.py`` has the rules they enter)."""
    consts: list[EstimatorConstant] = []
    timing = getattr(est, "timing", None)
    if timing is not None:
        one = 1 << F.MT_RATE.frac_bits
        consts += [
            EstimatorConstant(
                "SAMPLE_PERIOD_CYCLES", timing.sample_period_cycles, None, "Ts, FPGA clocks per sample"
            ),
            EstimatorConstant(
                "MIN_EDGE_CYCLES", timing.min_edge_cycles, None, "minimum spacing of counted edges, clocks"
            ),
            EstimatorConstant("DIRECTION_LSB", timing.direction_lsb, None, "bit of ENC_STATUS.direction"),
            EstimatorConstant(
                "AGE_SATURATED", F.EDGE_AGE.max_raw, F.EDGE_AGE, "EDGE_AGE_CYCLES of a stopped axis, clocks"
            ),
            EstimatorConstant("RATE_ONE", one, F.MT_RATE, "one count per clock"),
            EstimatorConstant(
                "RATE_LIMIT",
                one // timing.min_edge_cycles,
                F.MT_RATE,
                "1/min_edge counts/clock: the rate clamp",
            ),
            EstimatorConstant(
                "VELOCITY_LIMIT",
                timing.velocity_limit_raw,
                F.MT_VELOCITY,
                "Ts/min_edge counts/sample: the velocity clamp",
            ),
            EstimatorConstant(
                "VELOCITY_SHIFT",
                F.MT_RATE.frac_bits - F.MT_VELOCITY.frac_bits,
                None,
                "rate*Ts >> this: counts/sample",
            ),
            EstimatorConstant(
                "OFFSET_SHIFT",
                F.MT_RATE.frac_bits - F.MT_POSITION.frac_bits,
                None,
                "rate*age >> this: position fraction",
            ),
        ]
    return EstimatorSet(
        est.name,
        tuple(est.registers),
        est.formats,
        tuple(consts),
        int(clk_hz),
        float(h_s),
        float(counts_per_rad),
    )


def report(sets: list[CoefficientSet]) -> str:
    """Text table: one line per coefficient (set, name, format, design value, represented value,
    raw, hex, absolute and relative error)."""
    head = (
        f"{'set':<8} {'name':<9} {'format':>9} {'value':>16} {'represented':>16} "
        f"{'raw':>11} {'hex':>10} {'error':>10} {'rel':>9}"
    )
    lines = [head, "-" * len(head)]
    for s in sets:
        for c in s.coefficients:
            lines.append(
                f"{s.controller + str(s.joint):<8} {c.name:<9} {c.fmt.name:>9} {c.value:>16.10g} "
                f"{c.represented:>16.10g} {c.raw:>11} {c.raw & ((1 << c.fmt.word_bits) - 1):>#10x} "
                f"{c.error_abs:>10.2e} {c.error_rel:>9.1e}"
            )
    return "\n".join(lines)
