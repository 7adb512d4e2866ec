"""Coefficient sets: float controller parameters -> the quantised words the DSP firmware loads,
with a report of every coefficient's raw value, format, represented value and error.

A :class:`CoefficientSet` is one joint of one law. It is what :mod:`.cheader` writes as a C
header or JSON; the bit-true steps (:mod:`.qmdds`, :mod:`.qpid`) use the same quantisation, so the
exported words are the ones the model ran with.
"""

from __future__ import annotations

from dataclasses import dataclass

from deltaservo.common.numbers import is_int
from deltaservo.dsp import fixed as fx
from deltaservo.dsp import qmdds, qpid
from deltaservo.dsp.mdds import MddsParams
from deltaservo.dsp.pid import ANTI_WINDUP_MODES, PidParams

__all__ = ["CoefficientSet", "mdds_set", "pid_set", "report"]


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
    params: MddsParams, joint: int, counts_per_rad: float, cmd_fmt: fx.QFormat, full_scale_v: float
) -> CoefficientSet:
    """Quantise one joint's MDDS (:func:`deltaservo.dsp.qmdds.coefficients`)."""
    c = qmdds.coefficients(params, counts_per_rad, cmd_fmt, full_scale_v)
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
    params: PidParams, joint: int, counts_per_rad: float, cmd_fmt: fx.QFormat, full_scale_v: float
) -> CoefficientSet:
    """Quantise one joint's PID (:func:`deltaservo.dsp.qpid.coefficients`)."""
    c = qpid.coefficients(params, counts_per_rad, cmd_fmt, full_scale_v)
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
