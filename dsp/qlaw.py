"""What every bit-true control law declares (:class:`FixedPointLaw`) and the helpers their
generated steps share. Implemented by :class:`deltaservo.dsp.qmdds.QMdds` and
:class:`deltaservo.dsp.qpid.QPid`; the firmware model (:mod:`deltaservo.firmware_model.interrupt`)
runs any object with this interface.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Generic, Protocol, TypeVar, cast

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp.measure import MeasurementFormats, QMeasurement
from deltaservo.dsp.target import CycleCounter, Target

__all__ = [
    "FixedPointLaw",
    "GeneratedLaw",
    "StepFn",
    "check_counts_per_rad",
    "shift_src",
    "command_src",
    "compile_step",
    "source_of",
    "charge_moves",
]

S = TypeVar("S")
#: a law's step: ``f(state, measurement, reference) -> (state, command raw)``
StepFn = Callable[[S, QMeasurement, F.QReference], tuple[S, int]]


class FixedPointLaw(Protocol[S]):
    """One joint's quantised control law: its coefficients, a generated step and its DSP cost.

    ``step(state, meas, ref)``: ``meas`` in :attr:`meas_formats` (the estimator's), ``ref`` from
    :meth:`reference`; returns the command raw in ``cmd_fmt``, limited and saturated.
    ``initial_state()``: the reset state. ``uses_velocity``: whether ``step`` reads
    ``meas.velocity`` (the estimator may skip it). ``step_cycles(target)``: DSP cycles of one
    steady-state step. ``instrumented(...)``: the same law, bit-identical, with a probe per
    arithmetic site (``<prefix>.<site>`` in ``instrument``) and per-op charges on ``counter``.
    """

    @property
    def coefficients(self) -> tuple[fx.Coefficient, ...]: ...
    @property
    def cmd_fmt(self) -> fx.QFormat: ...
    @property
    def meas_formats(self) -> MeasurementFormats: ...
    @property
    def uses_velocity(self) -> bool: ...
    def initial_state(self) -> S: ...
    def step(self, state: S, meas: QMeasurement, ref: F.QReference) -> tuple[S, int]: ...
    def step_cycles(self, target: Target) -> int: ...
    def reference(
        self, theta_rad: float, omega_rad_s: float = 0.0, alpha_rad_s2: float = 0.0
    ) -> F.QReference: ...
    def instrumented(
        self,
        instrument: fx.Instrument | None = None,
        counter: CycleCounter | None = None,
        prefix: str | None = None,
    ) -> FixedPointLaw[S]: ...


def check_counts_per_rad(counts_per_rad: float) -> float:
    """``float(counts_per_rad)`` or :class:`~formats.QFormatError` unless finite and > 0."""
    if (
        isinstance(counts_per_rad, bool)
        or not isinstance(counts_per_rad, (int, float))
        or not 0 < counts_per_rad < math.inf
    ):
        raise F.QFormatError(f"counts_per_rad must be > 0, not {counts_per_rad!r}")
    return float(counts_per_rad)


class _Sampled(Protocol):
    @property
    def h_s(self) -> float: ...


class GeneratedLaw(Generic[S]):
    """What a law whose step is generated source shares: a base for dataclasses with the fields
    ``params`` (with ``h_s`` [s]), ``counts_per_rad``, ``coefficients`` and ``step_fn``."""

    params: _Sampled
    counts_per_rad: float
    coefficients: tuple[fx.Coefficient, ...]
    step_fn: Callable[[S, QMeasurement, F.QReference], tuple[S, int]]

    def coefficient(self, name: str) -> fx.Coefficient:
        """The coefficient called ``name`` (KeyError naming it otherwise)."""
        for c in self.coefficients:
            if c.name == name:
                return c
        raise KeyError(name)

    def reference(
        self, theta_rad: float, omega_rad_s: float = 0.0, alpha_rad_s2: float = 0.0
    ) -> F.QReference:
        """Host-side quantised reference (see :func:`deltaservo.dsp.formats.quantize_reference`)."""
        return F.quantize_reference(
            theta_rad, omega_rad_s, alpha_rad_s2, self.counts_per_rad, self.params.h_s
        )

    def step(self, state: S, meas: QMeasurement, ref: F.QReference) -> tuple[S, int]:
        """One sample: ``meas`` in the law's ``meas_formats``, ``ref`` from :meth:`reference`
        -> (new state, command raw in ``cmd_fmt``, limited to ±u_limit and saturated)."""
        return self.step_fn(state, meas, ref)


def shift_src(var: str, fmt: fx.QFormat, to_frac_bits: int) -> str:
    """Source of ``var`` (raw in ``fmt``) aligned to ``to_frac_bits`` (>= fmt's) by a left shift."""
    n = to_frac_bits - fmt.frac_bits
    return f"({var} << {n})" if n else var


def command_src(var: str, cmd_fmt: fx.QFormat, indent: str = "    ") -> list[str]:
    """Lines rounding ``var`` (PU_ACC) half-up to ``cmd`` in ``cmd_fmt``, saturated."""
    cs = F.PU_ACC.frac_bits - cmd_fmt.frac_bits
    return [
        f"{indent}cmd = ({var} + {1 << (cs - 1)}) >> {cs}",
        f"{indent}if cmd > {cmd_fmt.max_raw}:",
        f"{indent}    cmd = {cmd_fmt.max_raw}",
        f"{indent}elif cmd < {cmd_fmt.min_raw}:",
        f"{indent}    cmd = {cmd_fmt.min_raw}",
    ]


def compile_step(src: str, fn_name: str, state_cls: type, label: str) -> StepFn[Any]:
    """Compile a generated step (source built from ints only); ``fn.source`` keeps the text for
    :func:`deltaservo.dsp.codegen.fuse_steps`."""
    env: dict[str, object] = {state_cls.__name__: state_cls, "tuple": tuple, "__builtins__": {}}
    exec(compile(src, f"<{label} step>", "exec"), env)  # noqa: S102 (source built from ints only)
    fn = cast("StepFn[Any]", env[fn_name])
    fn.source = src  # type: ignore[attr-defined]
    return fn


def source_of(fn: Callable[..., object]) -> str:
    """The source of a step compiled by :func:`compile_step` (an instrumented step has none)."""
    src = getattr(fn, "source", None)
    if not isinstance(src, str):
        raise TypeError(f"{fn!r} is not a generated step (instrumented laws cannot be fused)")
    return src


def charge_moves(counter: CycleCounter | None, moves: dict[str, int]) -> None:
    """Charge an instrumented step's word moves and branches (op -> count) on ``counter``."""
    if counter is not None:
        for op, n in moves.items():
            if n:
                counter.charge(op, n)
