"""Bit-true fixed-point MDDS (literal and anti-windup), one joint: the DSP firmware's arithmetic.

It follows :mod:`deltaservo.dsp.mdds` step for step, rewritten in the counts domain (positions in
counts, velocities in counts/sample) with the command side in per-unit of the DAC full scale FS
(formats in :mod:`deltaservo.dsp.formats`). The measurement (θ [counts], θ̇·h [counts/sample])
comes from an estimator (:mod:`deltaservo.dsp.measure`) in the formats it declares; the step is
generated for them. With e1 = θd - θ [counts], e2 = θ̇d·h - θ̇·h [counts/sample] (x1 and h·x2 of
the float law, times counts_per_rad), the law is

    s      = e1 + e2                    sliding = c1h·s            (c1h = c1·h)
    f      = θ̈d·h² + ah·θ̇·h             (ah = a·h)
    u_es  += g·(e2 - x2*) + aw          (primed samples only; eq 35)
    u      = g·(f + sliding + e2) + u_es                          (eq 36; g = 1/(-b̄·h²·cpr·FS))
    u_v    = clamp(u, ±u_limit)         command = round(u_v) in cmd_fmt, saturated
    x2*    = -sliding                   aw = u_v - u (anti-windup) or 0 (literal)

with, when the design has a rest band (:class:`~deltaservo.dsp.mdds.MddsParams` ``rest_band_rad``
δ1, ``rest_band_rad_s`` δ2; coefficients ``rest_band`` = δ1·cpr in POS_ERROR counts and
``rest_band_v`` = δ2·h·cpr in the measurement's velocity format), e1 and the measured velocity
θ̇·h replaced by their dead zones x - clamp(x, ±δ) on samples whose reference velocity and
acceleration words are both exactly 0 (the float law tests θ̇d = θ̈d = 0; a reference that rounds
to 0 words but is not 0 in float is the only case where the two differ, and it is not at rest).

All divisions are in the coefficients (``g`` replaces 1/(b̄·h) and 1/b̄). The float law adds
b̄·h·(u_v - u) to x2*, which the next sample divides by b̄·h again; here that product is folded
into ``aw`` (b̄·h · 1/(b̄·h) = 1 exactly), so the anti-windup term is exact, not a product of two
rounded coefficients.

Rounding and overflow, per operation: floor and wrap (the target's native choice) everywhere
except: ``u_es``, ``u`` and ``aw`` saturate to :data:`~deltaservo.dsp.formats.PU_ACC` (the
literal law winds u_es up without bound; a wrap would flip its sign), the limit clamps, and the
command rounds half-up (a floor would put a -0.5 LSB offset on the amplifier) and saturates.
The wrap of e1 is the intended wrap-safe difference of a wrapping counter.

Latency: the command of a sample uses that sample's measurement (no added delay). Reset state:
:meth:`QMdds.initial_state` (u_es = 0, unprimed).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import NamedTuple

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp import qlaw
from deltaservo.dsp.codegen import AxesStep, fuse_steps
from deltaservo.dsp.mdds import MddsParams
from deltaservo.dsp.measure import MeasurementFormats, QBackDiff, QMeasurement, check_measurement_formats
from deltaservo.dsp.target import CycleCounter, Target

__all__ = ["QMdds", "QMddsState", "coefficients", "axes_step", "EXPECTED_OVERFLOW_SITES"]

#: sites where an overflow event is the design, not a fault (probe name suffixes)
EXPECTED_OVERFLOW_SITES = ("e1", "u_v", "command")

_G_SHIFT = F.COEF_G.frac_bits + F.COUNTS_ACC.frac_bits - F.PU_ACC.frac_bits
_C1H_SHIFT = F.COEF_C1H.frac_bits
assert F.REF_ACCELERATION.frac_bits == F.COUNTS_ACC.frac_bits == F.POS_ERROR.frac_bits


class QMddsState(NamedTuple):
    """State between samples, raw ints. x2_star: x2* for this sample (:data:`~formats.COUNTS_ACC`,
    counts/sample); aw: anti-windup carry u_v - u (:data:`~formats.PU_ACC`); u_es: disturbance
    estimate (PU_ACC, reset 0); primed: False before the first sample."""

    x2_star: int
    aw: int
    u_es: int
    primed: bool


@dataclass(frozen=True)
class QMdds(qlaw.GeneratedLaw[QMddsState]):
    """One joint's quantised MDDS law (a :class:`~deltaservo.dsp.qlaw.FixedPointLaw`): the
    coefficients and the step generated for them and for the measurement formats.

    ``coefficients``: (g, c1h, ah, u_limit) as :class:`~deltaservo.dsp.fixed.Coefficient`
    (raw, represented value, error), and ``rest_band`` (POS_ERROR counts) when the design has a
    rest band. ``limit_raw`` is u_limit in PU_ACC; ``band_raw``, ``band_v_raw`` the rest band's
    position (POS_ERROR) and velocity (measurement format) half-widths (0: none).
    """

    params: MddsParams
    counts_per_rad: float
    cmd_fmt: fx.QFormat
    full_scale_v: float
    coefficients: tuple[fx.Coefficient, ...]
    g: int
    c1h: int
    ah: int
    limit_raw: int
    meas_formats: MeasurementFormats
    step_fn: qlaw.StepFn[QMddsState] = field(repr=False, compare=False)
    band_raw: int = 0
    band_v_raw: int = 0

    @property
    def anti_windup(self) -> bool:
        return self.params.anti_windup

    @property
    def uses_velocity(self) -> bool:
        return True

    def initial_state(self) -> QMddsState:
        """Reset state: u_es = 0, unprimed (the first sample's x2* is not used)."""
        return QMddsState(0, 0, 0, False)

    def instrumented(
        self,
        instrument: fx.Instrument | None = None,
        counter: CycleCounter | None = None,
        prefix: str | None = None,
    ) -> QMdds:
        """The same law built from :mod:`~deltaservo.dsp.fixed`'s compiled sites, each with a
        probe ``<prefix>.<site>`` (default prefix "mdds") in ``instrument`` and, when given,
        charging ``counter`` per executed op. Bit-identical to :meth:`step`; slower
        (docs/performance.md)."""
        fn = _instrumented(
            self,
            instrument if instrument is not None else fx.Instrument(),
            counter,
            prefix if prefix is not None else "mdds",
        )
        return dataclasses.replace(self, step_fn=fn)

    def step_ops(self, primed: bool = True) -> dict[str, int]:
        """Operation census of one step (what the firmware executes), op name -> count.

        Listed by hand from the step, independently of the compiled sites' own charges (a test
        checks that the two agree): subs e1, e2, x2*; add s; mul c1h·s; mac for B (1 mul, 3 adds,
        1 shift); mac for u (1 mul, 1 add, 1 shift, 1 sat); clamp (sat); command (round, sat);
        primed only: sub e2 - x2*, mac for u_es (1 mul, 2 adds, 1 shift, 1 sat); anti-windup
        only: sub aw (+ sat); e2 aligns the velocity to COUNTS_ACC when neither input has its
        24 fraction bits (1 shift); rest band only (worst path): the two bands loaded, two tests
        of the reference, two of e1 and two of the velocity (6 branches) and each dead zone's
        add or sub.
        """
        e2_frac = max(F.REF_VELOCITY.frac_bits, self.meas_formats.velocity.frac_bits)
        ops = {
            "sub": 3,
            "add": 1 + 3 + 1,
            "mul": 1 + 1 + 1,
            "shift": 1 + 1 + int(e2_frac != F.COUNTS_ACC.frac_bits),
            "sat": 1 + 1 + 1,
            "round": 1,
        }
        if primed:
            ops["sub"] += 1
            ops["mul"] += 1
            ops["add"] += 2
            ops["shift"] += 1
            ops["sat"] += 1
        if self.anti_windup:
            ops["sub"] += 1
            ops["sat"] += 1
        if self.band_raw or self.band_v_raw:
            ops["sub"] += 2
            ops["branch"] = ops.get("branch", 0) + 6
            ops["load"] = ops.get("load", 0) + 2
        for k, v in _moves().items():
            ops[k] = ops.get(k, 0) + v
        return ops

    def step_cycles(self, target: Target, primed: bool = True) -> int:
        """DSP cycles of one step on ``target`` (default steady state: primed), from
        :meth:`step_ops`."""
        return target.cycles(self.step_ops(primed))


def coefficients(
    params: MddsParams,
    counts_per_rad: float,
    cmd_fmt: fx.QFormat,
    full_scale_v: float,
    meas_formats: MeasurementFormats = QBackDiff.formats,
) -> QMdds:
    """Quantise an MDDS design for the DSP (half-up rounding, one-line error when out of range)
    and generate its step.

    counts_per_rad > 0 [counts/rad]; cmd_fmt: the command word's signed format (hdl.formats:
    SQ1.15); full_scale_v > 0: volts at command 1.0 (hdl.formats: 10 V); meas_formats: the
    estimator's output formats (default: ``backdiff``'s).
    """
    if not isinstance(params, MddsParams):
        raise F.QFormatError(f"params must be an MddsParams, not {params!r}")
    cpr = qlaw.check_counts_per_rad(counts_per_rad)
    F.check_command_format(cmd_fmt, full_scale_v)
    check_measurement_formats(meas_formats)
    h = params.h_s
    g_value = 1.0 / (-params.b_bar * h * h * cpr * full_scale_v)
    coefs: tuple[fx.Coefficient, ...] = (
        fx.quantize_coefficient("g", g_value, F.COEF_G),
        fx.quantize_coefficient("c1h", params.c1_1_s * h, F.COEF_C1H),
        fx.quantize_coefficient("ah", params.a_1_s * h, F.COEF_AH),
        fx.quantize_coefficient("u_limit", params.u_limit_v / full_scale_v, F.COEF_LIMIT),
    )
    for c in coefs[:2]:
        if c.raw == 0:
            raise fx.FixedPointError(f"coefficient {c.name} = {c.value!r} rounds to 0 in {c.fmt.name}")
    g, c1h, ah, lim = (c.raw for c in coefs)
    band = band_v = 0
    if params.rest_band_rad or params.rest_band_rad_s:
        band_c = fx.quantize_coefficient("rest_band", params.rest_band_rad * cpr, F.POS_ERROR)
        vfmt = meas_formats.velocity
        band_vc = fx.quantize_coefficient("rest_band_v", params.rest_band_rad_s * h * cpr, vfmt)
        coefs += (band_c, band_vc)
        band, band_v = band_c.raw, band_vc.raw
    limit_raw = lim << (F.PU_ACC.frac_bits - F.COEF_LIMIT.frac_bits)
    fn = _generate(g, c1h, ah, limit_raw, cmd_fmt, params.anti_windup, meas_formats, band, band_v)
    return QMdds(
        params,
        cpr,
        cmd_fmt,
        float(full_scale_v),
        coefs,
        g,
        c1h,
        ah,
        limit_raw,
        meas_formats,
        fn,
        band,
        band_v,
    )


def _generate(
    g: int,
    c1h: int,
    ah: int,
    lim: int,
    cmd_fmt: fx.QFormat,
    anti_windup: bool,
    mf: MeasurementFormats,
    band: int = 0,
    band_v: int = 0,
) -> qlaw.StepFn[QMddsState]:
    """The hot step as one function with every coefficient and shift as a literal."""
    pmax, pmin = F.PU_ACC.max_raw, F.PU_ACC.min_raw
    ew = F.POS_ERROR.word_bits
    ca = F.COUNTS_ACC.frac_bits
    ah_shift = F.COEF_AH.frac_bits + mf.velocity.frac_bits - ca
    rest = _rest_band_src(band, band_v)
    src = (
        f"""
def mdds_step(state, meas, ref, _S=QMddsState, _new=tuple.__new__):
    x2s, aw, ues, primed = state
    mp, mv = meas
    pos, vel, acc = ref
    e1 = pos - {qlaw.shift_src("mp", mf.position, F.POS_ERROR.frac_bits)}
    if e1 > {(1 << (ew - 1)) - 1} or e1 < {-(1 << (ew - 1))}:
        e1 = ((e1 + {1 << (ew - 1)}) & {(1 << ew) - 1}) - {1 << (ew - 1)}
{rest}    e2 = {qlaw.shift_src("vel", F.REF_VELOCITY, ca)} - {qlaw.shift_src("mv", mf.velocity, ca)}
    sl = ({c1h} * (e1 + e2)) >> {_C1H_SHIFT}
    if primed:
        ues += aw + (({g} * (e2 - x2s)) >> {_G_SHIFT})
        if ues > {pmax}:
            ues = {pmax}
        elif ues < {pmin}:
            ues = {pmin}
    u = (({g} * (acc + (({ah} * mv) >> {ah_shift}) + sl + e2)) >> {_G_SHIFT}) + ues
    if u > {lim}:
        uv = {lim}
        if u > {pmax}:
            u = {pmax}
    elif u < {-lim}:
        uv = {-lim}
        if u < {pmin}:
            u = {pmin}
    else:
        uv = u
"""
        + "\n".join(qlaw.command_src("uv", cmd_fmt))
        + "\n"
    )
    if anti_windup:
        # |u_v| <= 2 pu and |u| <= 2**23 pu, so only the ends of PU_ACC can be crossed.
        src += f"""    w = uv - u
    if w > {pmax}:
        w = {pmax}
    elif w < {pmin}:
        w = {pmin}
    return _new(_S, (-sl, w, ues, True)), cmd
"""
    else:
        src += "    return _new(_S, (-sl, 0, ues, True)), cmd\n"
    return qlaw.compile_step(src, "mdds_step", QMddsState, "qmdds")


def _rest_band_src(band: int, band_v: int) -> str:
    """The dead zones of e1 and of the measured velocity while the reference words are at rest
    (empty without a band)."""
    if not (band or band_v):
        return ""
    return f"""    if vel == 0 and acc == 0:
        if e1 > {band}:
            e1 -= {band}
        elif e1 < {-band}:
            e1 += {band}
        else:
            e1 = 0
        if mv > {band_v}:
            mv -= {band_v}
        elif mv < {-band_v}:
            mv += {band_v}
        else:
            mv = 0
"""


# --- instrumented variant and cycle cost ----------------------------------------------------------


def _instrumented(
    law: QMdds, inst: fx.Instrument, counter: CycleCounter | None, prefix: str
) -> qlaw.StepFn[QMddsState]:
    def P(site: str) -> fx.Probe:  # noqa: N802 (reads as a constructor in the site list)
        return inst.probe(f"{prefix}.{site}")

    C = counter  # one letter: every site below takes it
    ca, pu, mf = F.COUNTS_ACC, F.PU_ACC, law.meas_formats
    sat, half = fx.SATURATE, fx.HALF_UP
    e1_op = fx.sub_op(F.REF_POSITION, mf.position, F.POS_ERROR, probe=P("e1"), counter=C)
    e2_op = fx.sub_op(F.REF_VELOCITY, mf.velocity, ca, probe=P("e2"), counter=C)
    s_op = fx.add_op(F.POS_ERROR, ca, ca, probe=P("s"), counter=C)
    sl_op = fx.mul_op(F.COEF_C1H, ca, ca, probe=P("sliding"), counter=C)
    b_op = fx.mac_op(
        [(F.COEF_AH, mf.velocity)], ca, addends=[F.REF_ACCELERATION, ca, ca], probe=P("B"), counter=C
    )
    d_op = fx.sub_op(ca, ca, ca, probe=P("e2-x2*"), counter=C)
    ues_op = fx.mac_op([(F.COEF_G, ca)], pu, addends=[pu, pu], overflow=sat, probe=P("u_es"), counter=C)
    u_op = fx.mac_op([(F.COEF_G, ca)], pu, addends=[pu], overflow=sat, probe=P("u"), counter=C)
    cmd_op = fx.cast_op(pu, law.cmd_fmt, half, sat, probe=P("command"), counter=C)
    w_op = fx.sub_op(pu, pu, pu, overflow=sat, probe=P("aw"), counter=C)
    neg_op = fx.sub_op(ca, ca, ca, probe=P("x2*"), counter=C)
    p_uv = P("u_v")
    g, c1h, ah, lim, band, band_v = law.g, law.c1h, law.ah, law.limit_raw, law.band_raw, law.band_v_raw
    aw_on = law.anti_windup
    moves = _moves()

    def mdds_step_instrumented(
        state: QMddsState, meas: QMeasurement, ref: F.QReference
    ) -> tuple[QMddsState, int]:
        x2s, aw, ues, primed = state
        mp, mv = meas
        pos, vel, acc = ref
        qlaw.charge_moves(C, moves)
        e1 = e1_op(pos, mp)
        if band or band_v:
            if C is not None:
                C.charge("load", 2)
                C.charge("branch", 6)
                C.charge("sub", 2)
            if vel == 0 and acc == 0:
                e1 = e1 - band if e1 > band else (e1 + band if e1 < -band else 0)
                mv = mv - band_v if mv > band_v else (mv + band_v if mv < -band_v else 0)
        e2 = e2_op(vel, mv)
        sl = sl_op(c1h, s_op(e1, e2))
        if primed:
            ues = ues_op(g, d_op(e2, x2s), ues, aw)
        u = u_op(g, b_op(ah, mv, acc, sl, e2), ues)
        p_uv.record(u, pu)
        uv = fx.iq_sat(u, lim, -lim)
        if uv != u:
            p_uv.saturations += 1
        if C is not None:
            C.charge("sat")
        cmd = cmd_op(uv)
        w = w_op(uv, u) if aw_on else 0
        return QMddsState(neg_op(0, sl), w, ues, True), cmd

    return mdds_step_instrumented


def _moves() -> dict[str, int]:
    # 32-bit words moved per step: state (x2* 2, aw 2, u_es 2, primed 1), reference (2 + 1 + 1),
    # coefficients (4); stores: the state back. One branch: the primed test. (The measurement
    # arrives in registers from the estimator, which keeps its own state.)
    return {"load": 7 + 4 + 4, "store": 7, "branch": 1}


def axes_step(laws: list[QMdds]) -> AxesStep:
    """One generated function stepping several joints at once (the hot loop of a multi-axis
    firmware model): ``f(states, meass, refs) -> (states, commands)`` (tuples, one entry per
    joint), bit-identical to :meth:`QMdds.step` per joint and faster than three calls
    (docs/performance.md)."""
    return fuse_steps([qlaw.source_of(c.step_fn) for c in laws], {"_S": QMddsState})
