"""The one home of every fixed-point controller signal's Q format (MDDS and PID, per joint).

The bit-true controllers (:mod:`.qmdds`, :mod:`.qpid`) and the estimators feeding them
(:mod:`.measure`) work in two domains:

counts domain
    positions in encoder counts, velocities in counts per sample, accelerations in counts per
    sample². A rad becomes ``counts_per_rad`` counts, a rad/s ``h·counts_per_rad`` counts/sample.
per-unit (pu) domain
    command-side values in units of the DAC full scale (1.0 pu = ``full_scale_v`` volts), so the
    command word is a plain cast (SQ1.15: 1 LSB = 2**-15 pu).

Headroom rule: every internal counts-domain word is :data:`COUNTS_ACC` (SQ40.24) and every
pu-domain word :data:`PU_ACC` (SQ24.40), both 64-bit. Inputs are at most 32 integer bits of
counts, so the sums and products of the laws (coefficients < 4) stay below 2**36 counts and
cannot wrap (the probes of an instrumented run show it); the pu-domain integrators and the
pre-limit command can grow without bound (the literal MDDS law winds up to about 600 pu on the
paper's step), so they saturate explicitly at ±2**23 pu instead of wrapping.

``FORMATS`` lists every signal with its unit and role; ``docs/dsp.md`` is checked against it.
"""

from __future__ import annotations

from typing import NamedTuple

from deltaservo.dsp.fixed import SQ, UQ, QFormat

__all__ = [
    "POSITION",
    "REF_POSITION",
    "REF_VELOCITY",
    "REF_ACCELERATION",
    "DPOS",
    "EDGE_AGE",
    "MT_INTERVAL",
    "MT_RATE",
    "MT_VELOCITY",
    "MT_POSITION",
    "POS_ERROR",
    "COUNTS_ACC",
    "PU_ACC",
    "COEF_G",
    "COEF_C1H",
    "COEF_AH",
    "COEF_LIMIT",
    "COEF_KP",
    "COEF_KI",
    "COEF_KD",
    "COEF_KFF_VEL",
    "COEF_KFF_ACC",
    "COEF_FRACTION",
    "COEF_ESO_L2",
    "COEF_ADRC_B",
    "SignalFormat",
    "FORMATS",
    "formats_table",
    "QFormatError",
    "QReference",
    "quantize_reference",
    "check_command_format",
]

# --- inputs (FPGA snapshot and host reference) ----------------------------------------------------
#: encoder position, x4 counts, int32 from the FPGA snapshot; wraps modulo 2**32
POSITION = SQ(32, 0)
#: reference position, counts with 24 fraction bits (56-bit word in an int64); wraps with POSITION
REF_POSITION = SQ(32, 24)
#: reference velocity, counts/sample (±2048 = ±32 rad/s at 63 662 counts/rad and 1 kHz)
REF_VELOCITY = SQ(12, 20)
#: reference acceleration, counts/sample² (±128 = ±2011 rad/s² at 63 662 counts/rad and 1 kHz)
REF_ACCELERATION = SQ(8, 24)

# --- internal signals -----------------------------------------------------------------------------
#: wrap-safe position difference counts(k) - counts(k-1), counts/sample (wraps by design): the
#: velocity of the ``backdiff`` estimator (:mod:`deltaservo.dsp.measure`)
DPOS = SQ(32, 0)
#: EDGE_AGE_CYCLES as read: FPGA clocks since the last counted edge (saturates at all ones)
EDGE_AGE = UQ(32, 0)
#: ``mt``: clocks between the last edges of two samples, Ts - a(k) + a(k-1), saturated
MT_INTERVAL = SQ(32, 0)
#: ``mt``: speed in counts per FPGA clock, |.| <= 1/min_edge <= 1 (the decoder's count rate)
MT_RATE = SQ(2, 30)
#: ``mt`` velocity, counts/sample (±32768 = ±515 rad/s at 63 662 counts/rad and 1 kHz)
MT_VELOCITY = SQ(16, 16)
#: ``mt`` position: the count plus the interpolated offset inside it; wraps with POSITION
MT_POSITION = SQ(32, 16)
#: wrap-safe position error θd - θ, counts (wraps by design, like the counter)
POS_ERROR = SQ(32, 24)
#: every other counts-domain signal (int64): 8 bits of headroom over the 32-bit counter
COUNTS_ACC = SQ(40, 24)
#: every pu-domain signal (int64): u, u_es, integral, derivative, anti-windup terms; saturating
PU_ACC = SQ(24, 40)

# --- coefficients (32-bit words, quantised once by the host, half-up) ------------------------------
#: MDDS 1/(-b̄·h²·counts_per_rad·full_scale): pu per count (0.0155 for the paper's robot)
COEF_G = UQ(2, 30)
#: MDDS c1·h (0 < c1·h < 1 is required by MddsParams)
COEF_C1H = UQ(0, 32)
#: MDDS a·h (a·h < 2, i.e. a < 2000 1/s at 1 kHz)
COEF_AH = UQ(1, 31)
#: command limit u_limit_v / full_scale_v, pu (both laws)
COEF_LIMIT = UQ(1, 31)
#: PID kp/(counts_per_rad·full_scale) and kp·(1-β)/(...): pu per count (1.5e-4 for the tuned PID)
COEF_KP = UQ(-6, 38)
#: PID h·ki/(counts_per_rad·full_scale): pu per count per sample (2.0e-6 for the tuned PID)
COEF_KI = UQ(-10, 42)
#: PID kd/(h·counts_per_rad·full_scale): pu per count/sample (2.1e-3 for the tuned PID)
COEF_KD = UQ(-4, 36)
#: PID kff_vel/(h·counts_per_rad·full_scale): pu per count/sample (signed feed-forward gain)
COEF_KFF_VEL = SQ(-3, 35)
#: PID kff_acc/(h²·counts_per_rad·full_scale): pu per count/sample² (signed)
COEF_KFF_ACC = SQ(2, 30)
#: fractions in [0, 1]: PID derivative filter h/(Tf + h), back-calculation h/Tt; ADRC ESO gains
#: l1 = 1 - β³ and l3·h² = (1 - β)³, control gains kp·h² = ωc²·h² and kd·h = 2ωc·h
COEF_FRACTION = UQ(1, 31)
#: ADRC ESO gain l2·h = 1.5·(1 - β)²·(1 + β), in [0, 3) (β = exp(-ωo·h) in (0, 1))
COEF_ESO_L2 = UQ(2, 30)
#: ADRC b0·h²·cpr·FS: counts/sample² per pu (32.3 for the paper's robot at 1 kHz; < 1024)
COEF_ADRC_B = UQ(10, 22)


class SignalFormat(NamedTuple):
    """One row of :data:`FORMATS`: signal name, format, unit, role."""

    name: str
    fmt: QFormat
    unit: str
    role: str


FORMATS: tuple[SignalFormat, ...] = (
    SignalFormat("counts", POSITION, "counts", "input: encoder position (int32, wraps)"),
    SignalFormat("ref.position", REF_POSITION, "counts", "input: θd (host-quantised, wraps)"),
    SignalFormat("ref.velocity", REF_VELOCITY, "counts/sample", "input: θ̇d·h"),
    SignalFormat("ref.acceleration", REF_ACCELERATION, "counts/sample²", "input: θ̈d·h²"),
    SignalFormat("dpos", DPOS, "counts/sample", "backdiff velocity: wrap-safe θ(k) - θ(k-1)"),
    SignalFormat("edge_age", EDGE_AGE, "clocks", "input: EDGE_AGE_CYCLES (saturating)"),
    SignalFormat("mt.dt", MT_INTERVAL, "clocks", "mt: time between the last edges of two samples"),
    SignalFormat("mt.rate", MT_RATE, "counts/clock", "mt: ΔX/ΔT, clamped to 1/min_edge"),
    SignalFormat("mt.velocity", MT_VELOCITY, "counts/sample", "mt velocity: rate·Ts (saturated)"),
    SignalFormat("mt.position", MT_POSITION, "counts", "mt position: count + offset in it (wraps)"),
    SignalFormat("e1", POS_ERROR, "counts", "wrap-safe θd - θ (MDDS x1, PID e)"),
    SignalFormat(
        "e2, s, sliding, f, B, x2*", COUNTS_ACC, "counts or counts/sample", "MDDS counts-domain terms; PID Δe"
    ),
    SignalFormat(
        "u, u_es, aw, I, D, v",
        PU_ACC,
        "pu of full scale",
        "pre-limit command, estimates, integrator; saturating",
    ),
    SignalFormat(
        "command",
        SQ(1, 15),
        "pu of full scale",
        "output: passed in by the caller (hdl.formats: SQ1.15, ±10 V)",
    ),
    SignalFormat("z1", REF_POSITION, "counts", "ADRC observed position (wraps with the counter)"),
    SignalFormat("z2, z3", COUNTS_ACC, "counts/sample, counts/sample²", "ADRC observed θ̇·h and f·h²"),
    SignalFormat("g", COEF_G, "pu/count", "MDDS 1/(-b̄·h²·cpr·FS); ADRC 1/(b0·h²·cpr·FS)"),
    SignalFormat("c1h", COEF_C1H, "1", "MDDS c1·h"),
    SignalFormat("ah", COEF_AH, "1", "MDDS a·h"),
    SignalFormat("u_limit", COEF_LIMIT, "pu", "u_limit_v / FS"),
    SignalFormat("kp, kp_ref", COEF_KP, "pu/count", "PID kp/(cpr·FS), kp·(1-β)/(cpr·FS)"),
    SignalFormat("ki", COEF_KI, "pu/count", "PID h·ki/(cpr·FS)"),
    SignalFormat("kd", COEF_KD, "pu/(count/sample)", "PID kd/(h·cpr·FS)"),
    SignalFormat("kff_vel", COEF_KFF_VEL, "pu/(count/sample)", "PID kff_vel/(h·cpr·FS)"),
    SignalFormat("kff_acc", COEF_KFF_ACC, "pu/(count/sample²)", "PID kff_acc/(h²·cpr·FS)"),
    SignalFormat(
        "d_filter, kt, l1, l3, kp_h2, kd_h", COEF_FRACTION, "1", "PID h/(Tf+h), h/Tt; ADRC ESO and PD gains"
    ),
    SignalFormat("l2", COEF_ESO_L2, "1", "ADRC ESO l2·h"),
    SignalFormat("b0", COEF_ADRC_B, "counts/sample² per pu", "ADRC b0·h²·cpr·FS"),
)


def formats_table() -> str:
    """Markdown table of :data:`FORMATS` (what docs/dsp.md carries; a test compares them)."""
    lines = ["| signal | format | word | range | LSB | unit | role |", "|---|---|---:|---|---|---|---|"]
    for s in FORMATS:
        f = s.fmt
        lines.append(
            f"| {s.name} | `{f.name}` | {f.word_bits} | {f.min_value:.6g} .. "
            f"{f.max_value:.6g} | 2^{-f.frac_bits} | {s.unit} | {s.role} |"
        )
    return "\n".join(lines)


# --- the quantised reference (host side) and the command format -----------------------------------


class QFormatError(ValueError):
    """A bad reference value, command format or full scale (one-line message naming it)."""


class QReference(NamedTuple):
    """Reference of one joint at one sample, raw ints: ``position`` in :data:`REF_POSITION`
    (counts, wraps like the counter), ``velocity`` in :data:`REF_VELOCITY` (counts/sample),
    ``acceleration`` in :data:`REF_ACCELERATION` (counts/sample²). Built by
    :func:`quantize_reference` (the host quantises; the DSP never converts floats)."""

    position: int
    velocity: int = 0
    acceleration: int = 0


def quantize_reference(
    theta_rad: float, omega_rad_s: float, alpha_rad_s2: float, counts_per_rad: float, h_s: float
) -> QReference:
    """Host-side quantisation of a float reference (half-up rounding).

    The position wraps modulo 2**32 counts like the encoder counter; a velocity or acceleration
    outside its format raises :class:`QFormatError` naming the value.
    """
    from deltaservo.dsp.fixed import HALF_UP, SATURATE, WRAP, FixedPointError

    vals = []
    for name, x, scale, fmt, ovf in (
        ("theta_rad", theta_rad, counts_per_rad, REF_POSITION, WRAP),
        ("omega_rad_s", omega_rad_s, counts_per_rad * h_s, REF_VELOCITY, SATURATE),
        ("alpha_rad_s2", alpha_rad_s2, counts_per_rad * h_s * h_s, REF_ACCELERATION, SATURATE),
    ):
        try:
            raw = fmt.quantize(float(x) * scale, HALF_UP, ovf)
        except (FixedPointError, TypeError, ValueError):
            raise QFormatError(f"{name} must be a finite number, not {x!r}") from None
        if ovf is SATURATE and raw in (fmt.min_raw, fmt.max_raw):
            limit = fmt.max_value / scale
            raise QFormatError(
                f"{name} = {x!r} is outside the reference format {fmt.name} (|{name}| < {limit:.6g})"
            )
        vals.append(raw)
    return QReference(*vals)


def check_command_format(cmd_fmt: QFormat, full_scale_v: float) -> None:
    """Raise :class:`QFormatError` unless ``cmd_fmt`` is a signed format with 1..39 fraction bits
    and ``full_scale_v`` > 0 (volts at 1.0 of the command format)."""
    if (
        not isinstance(cmd_fmt, QFormat)
        or not cmd_fmt.signed
        or not 1 <= cmd_fmt.frac_bits < PU_ACC.frac_bits
    ):
        raise QFormatError(
            f"cmd_fmt must be a signed QFormat with 1..{PU_ACC.frac_bits - 1} fraction bits, not {cmd_fmt!r}"
        )
    if (
        isinstance(full_scale_v, bool)
        or not isinstance(full_scale_v, (int, float))
        or not full_scale_v > 0
        or full_scale_v == float("inf")
    ):
        raise QFormatError(f"full_scale_v must be > 0 V, not {full_scale_v!r}")
