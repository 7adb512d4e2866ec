"""Bit-true fixed-point linear ADRC, one joint: :mod:`deltaservo.dsp.adrc` in the counts domain.

Observer states scaled by the sample interval so that Φ has only the entries 1 and 1/2:
z1 [counts] (:data:`~formats.REF_POSITION`, wraps with the counter), z2 = ẑ2·h·cpr
[counts/sample] and z3 = ẑ3·h²·cpr [counts/sample²] (:data:`~formats.COUNTS_ACC`); the command
side in per-unit of the DAC full scale FS (:data:`~formats.PU_ACC`). Per sample, with y the
measured position (the estimator's, aligned to 24 fraction bits):

    ey  = wrap(y - z1)                 z1 = wrap(z1 + l1·ey)   z2 += l2h·ey   z3 += l3h2·ey
    e1  = wrap(θd - z1)                e2 = θ̇d·h - z2
    u   = g·(θ̈d·h² + kph2·e1 + kdh·e2 - z3)        (saturated to PU_ACC)
    u_v = clamp(u, ±u_limit)           command = round(u_v) in cmd_fmt, saturated
    t   = z3 + gb·u_v                  z1 = wrap(z1 + z2 + t/2)   z2 += t      (prediction)

Coefficients (host-quantised, half-up): l1 = 1 - β³, l2h = 1.5·(1 - β)²·(1 + β), l3h2 = (1 - β)³
(β = exp(-ωo·h)), kph2 = ωc²·h², kdh = 2ωc·h, g = 1/(b0·h²·cpr·FS), gb = b0·h²·cpr·FS, u_limit.
Rounding: floor in every product and in t/2, half-up for the command. The counts-domain words
cannot wrap (headroom rule of :mod:`~deltaservo.dsp.formats`); only u saturates.

The law reads only the measured position (:attr:`QAdrc.uses_velocity` is False). Latency: none
added. Reset: :meth:`QAdrc.initial_state` (unprimed: the first sample sets z1 = y, z2 = z3 = 0).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp import qlaw
from deltaservo.dsp.adrc import AdrcParams
from deltaservo.dsp.measure import MeasurementFormats, QBackDiff, QMeasurement, check_measurement_formats
from deltaservo.dsp.target import CycleCounter, Target

__all__ = ["QAdrc", "QAdrcState", "coefficients", "EXPECTED_OVERFLOW_SITES"]

#: sites where an overflow event is the design, not a fault (probe name suffixes)
EXPECTED_OVERFLOW_SITES = ("u_v", "command")

_CA, _PU = F.COUNTS_ACC, F.PU_ACC
assert F.REF_POSITION.frac_bits == F.REF_ACCELERATION.frac_bits == _CA.frac_bits == F.POS_ERROR.frac_bits


class QAdrcState(NamedTuple):
    """State between samples, raw ints: z1 (REF_POSITION), z2, z3 (COUNTS_ACC): the observer's
    prediction for this sample; primed: False before the first sample."""

    z1: int
    z2: int
    z3: int
    primed: bool


@dataclass(frozen=True)
class QAdrc(qlaw.GeneratedLaw[QAdrcState]):
    """One joint's quantised ADRC (a :class:`~deltaservo.dsp.qlaw.FixedPointLaw`): its
    ``coefficients``, ``raw`` (name -> raw word), ``limit_raw`` (u_limit in PU_ACC) and the step
    built for the measurement formats."""

    params: AdrcParams
    counts_per_rad: float
    cmd_fmt: fx.QFormat
    full_scale_v: float
    coefficients: tuple[fx.Coefficient, ...]
    raw: dict[str, int] = field(compare=False)
    limit_raw: int
    meas_formats: MeasurementFormats
    step_fn: qlaw.StepFn[QAdrcState] = field(repr=False, compare=False)

    @property
    def uses_velocity(self) -> bool:
        """False: the ESO estimates the velocity from the position itself."""
        return False

    def initial_state(self) -> QAdrcState:
        """Reset state: unprimed."""
        return QAdrcState(0, 0, 0, False)

    def instrumented(
        self,
        instrument: fx.Instrument | None = None,
        counter: CycleCounter | None = None,
        prefix: str | None = None,
    ) -> QAdrc:
        """The same step, bit-identical, recording z1, z2, z3, u, u_v and the command in probes
        ``<prefix>.<signal>`` (default prefix "adrc") and charging :meth:`step_ops` on
        ``counter`` per step."""
        inst = instrument if instrument is not None else fx.Instrument()
        pre = prefix if prefix is not None else "adrc"
        fn = _build(self.raw, self.limit_raw, self.cmd_fmt, self.meas_formats, inst, pre, counter, self)
        return dataclasses.replace(self, step_fn=fn)

    def step_ops(self, primed: bool = True) -> dict[str, int]:
        """Operation census of one step, listed by hand: subs ey, e1, e2, "- z3"; adds of the
        three corrections, of u's two other terms, of t, of the prediction (z1: 2, z2: 1); seven
        products (l1, l2h, l3h2, kph2, kdh, g, gb), each with its shift, plus t/2, the e2
        alignment and (for a position with fewer than 24 fraction bits) y's; sats of u and of
        the clamp and the command's; one round. Unprimed, the first sample's initialisation
        replaces nothing (the same ops run on ey = 0). Moves: state (z1, z2, z3: 2 words each,
        primed 1), reference (2 + 1 + 1), 8 coefficients; stores the state; one branch."""
        ops = {
            "sub": 4,
            "add": 3 + 2 + 1 + 3,
            "mul": 7,
            "shift": 7 + 1 + 1 + int(self.meas_formats.position.frac_bits != _CA.frac_bits),
            "sat": 3,
            "round": 1,
            "load": 7 + 4 + 8,
            "store": 7,
            "branch": 1,
        }
        return ops

    def step_cycles(self, target: Target, primed: bool = True) -> int:
        """DSP cycles of one step on ``target`` from :meth:`step_ops`."""
        return target.cycles(self.step_ops(primed))


def coefficients(
    params: AdrcParams,
    counts_per_rad: float,
    cmd_fmt: fx.QFormat,
    full_scale_v: float,
    meas_formats: MeasurementFormats = QBackDiff.formats,
) -> QAdrc:
    """Quantise an ADRC design for the DSP (half-up; one-line error for a value out of range or
    rounding to 0) and build its step. Arguments as :func:`deltaservo.dsp.qmdds.coefficients`."""
    if not isinstance(params, AdrcParams):
        raise F.QFormatError(f"params must be an AdrcParams, not {params!r}")
    cpr = qlaw.check_counts_per_rad(counts_per_rad)
    F.check_command_format(cmd_fmt, full_scale_v)
    check_measurement_formats(meas_formats)
    h, fs = params.h_s, float(full_scale_v)
    beta = math.exp(-params.wo_rad_s * h)
    gb = params.b0_rad_s2_v * h * h * cpr * fs
    want = [
        ("l1", 1.0 - beta**3, F.COEF_FRACTION),
        ("l2h", 1.5 * (1.0 - beta) ** 2 * (1.0 + beta), F.COEF_ESO_L2),
        ("l3h2", (1.0 - beta) ** 3, F.COEF_FRACTION),
        ("kph2", (params.wc_rad_s * h) ** 2, F.COEF_FRACTION),
        ("kdh", 2.0 * params.wc_rad_s * h, F.COEF_FRACTION),
        ("g", 1.0 / gb, F.COEF_G),
        ("gb", gb, F.COEF_ADRC_B),
        ("u_limit", params.u_limit_v / fs, F.COEF_LIMIT),
    ]
    coefs = tuple(fx.quantize_coefficient(n, v, fmt) for n, v, fmt in want)
    for c in coefs:
        if c.raw == 0:
            raise fx.FixedPointError(f"coefficient {c.name} = {c.value!r} rounds to 0 in {c.fmt.name}")
    raw = {c.name: c.raw for c in coefs}
    limit_raw = raw["u_limit"] << (_PU.frac_bits - F.COEF_LIMIT.frac_bits)
    fn = _build(raw, limit_raw, cmd_fmt, meas_formats)
    return QAdrc(params, cpr, cmd_fmt, fs, coefs, raw, limit_raw, meas_formats, fn)


def _build(
    raw: dict[str, int],
    lim: int,
    cmd_fmt: fx.QFormat,
    mf: MeasurementFormats,
    inst: fx.Instrument | None = None,
    prefix: str = "adrc",
    counter: CycleCounter | None = None,
    law: QAdrc | None = None,
) -> Callable[[QAdrcState, QMeasurement, F.QReference], tuple[QAdrcState, int]]:
    """The step as a closure over the raw coefficients (probes and charges when ``inst`` given)."""
    l1, l2, l3 = raw["l1"], raw["l2h"], raw["l3h2"]
    kp, kd, g, gb = raw["kph2"], raw["kdh"], raw["g"], raw["gb"]
    fr = F.COEF_FRACTION.frac_bits
    l2s = F.COEF_ESO_L2.frac_bits
    g_shift = F.COEF_G.frac_bits + _CA.frac_bits - _PU.frac_bits
    gb_shift = F.COEF_ADRC_B.frac_bits + _PU.frac_bits - _CA.frac_bits
    y_shift = _CA.frac_bits - mf.position.frac_bits
    v_shift = _CA.frac_bits - F.REF_VELOCITY.frac_bits
    half, mask, pmax, pmin = 1 << 55, (1 << 56) - 1, _PU.max_raw, _PU.min_raw
    cs = _PU.frac_bits - cmd_fmt.frac_bits
    cround, cmax, cmin = 1 << (cs - 1), cmd_fmt.max_raw, cmd_fmt.min_raw
    probes = None
    if inst is not None:
        probes = {n: inst.probe(f"{prefix}.{n}") for n in ("z1", "z2", "z3", "u", "u_v", "command")}
    ops = law.step_ops() if law is not None else {}

    def adrc_step(state: QAdrcState, meas: QMeasurement, ref: F.QReference) -> tuple[QAdrcState, int]:
        z1, z2, z3, primed = state
        pos, vel, acc = ref
        y = meas.position << y_shift
        if not primed:
            z1, z2, z3 = y, 0, 0
        ey = ((y - z1 + half) & mask) - half
        z1 = ((z1 + ((l1 * ey) >> fr) + half) & mask) - half
        z2 += (l2 * ey) >> l2s
        z3 += (l3 * ey) >> fr
        e1 = ((pos - z1 + half) & mask) - half
        e2 = (vel << v_shift) - z2
        u = (g * (acc + ((kp * e1) >> fr) + ((kd * e2) >> fr) - z3)) >> g_shift
        if u > pmax:
            u = pmax
        elif u < pmin:
            u = pmin
        uv = lim if u > lim else (-lim if u < -lim else u)
        cmd = (uv + cround) >> cs
        cmd = cmax if cmd > cmax else (cmin if cmd < cmin else cmd)
        t = z3 + ((gb * uv) >> gb_shift)
        z1n = ((z1 + z2 + (t >> 1) + half) & mask) - half
        if probes is not None:
            for n, v, fmt in (
                ("z1", z1n, F.REF_POSITION),
                ("z2", z2 + t, _CA),
                ("z3", z3, _CA),
                ("u", u, _PU),
                ("u_v", uv, _PU),
                ("command", cmd, cmd_fmt),
            ):
                probes[n].record(v, fmt)
            if uv != u:
                probes["u_v"].saturations += 1
            qlaw.charge_moves(counter, ops)
        return QAdrcState(z1n, z2 + t, z3, True), cmd

    return adrc_step
