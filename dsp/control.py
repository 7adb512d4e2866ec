"""Small types shared by the floating-point reference controllers (:mod:`.pid`, :mod:`.mdds`,
:mod:`.tdc`).

Every controller in this package is a pure step function for ONE joint, run once per sample:

    state, u_v = module.step(params, state, meas, ref)

``meas`` is the joint's :class:`~deltaservo.dsp.measure.Measurement` (θ [rad], θ̇ [rad/s]) from
the measurement stage (:mod:`deltaservo.dsp.measure`: today the backward difference
``(θ(k) - θ(k-1)) / h`` of the encoder angle, as the DSP forms it), ``ref`` the reference for the
same instant and ``u_v`` the command already limited to ``±params.u_limit_v``. No law differences
θ itself.
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = ["Reference", "ControlParamError", "check_positive", "check_finite", "clamp"]


class Reference(NamedTuple):
    """Reference of one joint at one sample.

    theta_rad: desired angle θd [rad]; omega_rad_s: θ̇d [rad/s]; alpha_rad_s2: θ̈d [rad/s²].
    A plain step is ``Reference(theta_rad)`` (its derivatives are zero, not impulses).
    """

    theta_rad: float
    omega_rad_s: float = 0.0
    alpha_rad_s2: float = 0.0


class ControlParamError(ValueError):
    """A controller parameter is out of range (one-line message naming the value)."""


def check_finite(name: str, value: float) -> float:
    """Return ``float(value)`` or raise :class:`ControlParamError` if it is not a finite number."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ControlParamError(f"{name} must be a number, not {value!r}") from None
    if not math.isfinite(value):
        raise ControlParamError(f"{name} must be finite, not {value}")
    return value


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``float(value)`` or raise :class:`ControlParamError` unless it is > 0 (or >= 0)."""
    value = check_finite(name, value)
    if value < 0.0 or (value == 0.0 and not allow_zero):
        raise ControlParamError(f"{name} must be {'>=' if allow_zero else '>'} 0, not {value:g}")
    return value


def clamp(value: float, limit: float) -> float:
    """Limit ``value`` to ``[-limit, +limit]`` (the amplifier's bounded effort)."""
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return value
