"""Bit-true fixed-point PID, one joint: every option of :mod:`deltaservo.dsp.pid`, step for step.

Counts domain in, per-unit of the DAC full scale FS out (formats in
:mod:`deltaservo.dsp.formats`). The measurement (θ [counts], θ̇·h [counts/sample]) comes from an
estimator (:mod:`deltaservo.dsp.measure`) in the formats it declares; the step is generated for
them. With e = θd - θ [counts] and the rate r [counts/sample] (θ̇d·h - θ̇·h for
``derivative_on="measurement"``, e(k) - e(k-1) for ``"error"``, 0 on the first sample):

    d   = kd·r                       or, filtered, d = d_prev + λ·(kd·r - d_prev)   (λ = h/(Tf+h))
    v   = kp·e - kp_ref·θd + kff_vel·θ̇d·h + kff_acc·θ̈d·h² + I + d     (one exact sum, one cast)
    u_v = clamp(v, ±u_limit)          command = round(u_v) in cmd_fmt, saturated
    inc = ki·e
    I  += inc                          ("none"; "clamp": unless v is beyond the limit and inc
                                        pushes further; "back_calculation": I += inc + kt·(u_v - v))

Coefficients (all divisions precomputed): kp = kp/(cpr·FS), kp_ref = kp·(1-β)/(cpr·FS) (β = 1
drops that term), ki = h·ki/(cpr·FS), kd = kd/(h·cpr·FS), kff_vel = kff_vel/(h·cpr·FS),
kff_acc = kff_acc/(h²·cpr·FS), λ, kt = h/Tt. θd in the kp_ref term is the reference position read
as a signed 32-bit count (β < 1 needs absolute positions; a wrapped counter would jump).

Rounding and overflow: floor everywhere except the command (half-up, saturated); the pu-domain
sums v, d, I and the anti-windup difference saturate to PU_ACC (a wrap would flip the sign of the
command or of the integral); e wraps by design (wrap-safe difference).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import NamedTuple

from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp import qlaw
from deltaservo.dsp.codegen import AxesStep, fuse_steps
from deltaservo.dsp.measure import MeasurementFormats, QBackDiff, QMeasurement, check_measurement_formats
from deltaservo.dsp.pid import PidParams
from deltaservo.dsp.target import CycleCounter, Target

__all__ = ["QPid", "QPidState", "coefficients", "axes_step", "EXPECTED_OVERFLOW_SITES"]

#: sites where an overflow event is the design, not a fault (probe name suffixes)
EXPECTED_OVERFLOW_SITES = ("e", "u_v", "command")

_CA, _PU = F.COUNTS_ACC, F.PU_ACC


class QPidState(NamedTuple):
    """State between samples, raw ints: e_prev e(k-1) (POS_ERROR); integral I (PU_ACC, reset 0);
    derivative d(k-1) (PU_ACC, reset 0); primed (False at reset)."""

    e_prev: int
    integral: int
    derivative: int
    primed: bool


@dataclass(frozen=True)
class QPid(qlaw.GeneratedLaw[QPidState]):
    """One joint's quantised PID (a :class:`~deltaservo.dsp.qlaw.FixedPointLaw`):
    ``coefficients`` (only those the options use), ``raw`` (name -> raw word) and the step
    generated for them and for the measurement formats. ``limit_raw``: u_limit in PU_ACC."""

    params: PidParams
    counts_per_rad: float
    cmd_fmt: fx.QFormat
    full_scale_v: float
    coefficients: tuple[fx.Coefficient, ...]
    raw: dict[str, int] = field(compare=False)
    limit_raw: int
    meas_formats: MeasurementFormats
    step_fn: qlaw.StepFn[QPidState] = field(repr=False, compare=False)

    @property
    def filtered(self) -> bool:
        return self.params.derivative_filter_s > 0.0

    @property
    def weighted(self) -> bool:
        return self.params.setpoint_weight != 1.0

    @property
    def uses_velocity(self) -> bool:
        """True for the derivative on the measurement; the error derivative never reads it."""
        return self.params.derivative_on == "measurement"

    def initial_state(self) -> QPidState:
        """Reset state: I = 0, d = 0, unprimed."""
        return QPidState(0, 0, 0, False)

    def instrumented(
        self,
        instrument: fx.Instrument | None = None,
        counter: CycleCounter | None = None,
        prefix: str | None = None,
    ) -> QPid:
        """The same law from :mod:`~deltaservo.dsp.fixed`'s compiled sites with a probe per site
        (``<prefix>.<site>``, default prefix "pid") and, when given, per-op charges on
        ``counter``. Bit-identical to :meth:`step`."""
        fn = _instrumented(
            self,
            instrument if instrument is not None else fx.Instrument(),
            counter,
            prefix if prefix is not None else "pid",
        )
        return dataclasses.replace(self, step_fn=fn)

    def step_ops(self, primed: bool = True, integrating: bool = True) -> dict[str, int]:
        """Operation census of one step, listed by hand (a test checks it against the compiled
        sites' charges): sub e; measurement D: sub rate (+ a shift aligning it to COUNTS_ACC when
        neither input has its 24 fraction bits), error D: sub rate (primed); mul_sat kd·r;
        filter: sub_sat, mac (mul, add, shift, sat); v: mac of the products in use plus I and d
        (adds, shift, sat); clamp (sat); command (round, sat); integral: mul ki·e, then add_sat
        ("none"; "clamp" adds a branch and skips the add when ``integrating`` is False) or
        sub_sat + mac (mul, 2 adds, shift, sat) for back-calculation."""
        p, raw = self.params, self.raw
        ops: dict[str, int] = {
            "sub": 1,
            "mul_sat": 1,
            "shift": 0,
            "sat": 1 + 1 + 1,
            "round": 1,
            "mul": 0,
            "add": 0,
        }
        if p.derivative_on == "measurement":
            ops["sub"] += 1
            r_frac = max(F.REF_VELOCITY.frac_bits, self.meas_formats.velocity.frac_bits)
            ops["shift"] += int(r_frac != _CA.frac_bits)
        elif primed:
            ops["sub"] += 1
        if self.filtered:
            ops["sub"] += 1
            ops["mul"] += 1
            ops["add"] += 1
            ops["shift"] += 1
            ops["sat"] += 2
        n_prod = 1 + self.weighted + bool(raw["kff_vel"]) + bool(raw["kff_acc"])
        ops["mul"] += n_prod
        ops["add"] += n_prod + 1
        ops["shift"] += 1
        if raw["ki"]:
            ops["mul"] += 1
            if p.anti_windup == "none":
                ops["add"] += 1
                ops["sat"] += 1
            elif p.anti_windup == "clamp":
                ops["branch"] = 1
                if integrating:
                    ops["add"] += 1
                    ops["sat"] += 1
            else:
                ops["sub"] += 1
                ops["mul"] += 1
                ops["add"] += 2
                ops["shift"] += 1
                ops["sat"] += 2
        for k, v in _moves(self).items():
            ops[k] = ops.get(k, 0) + v
        return {k: v for k, v in ops.items() if v}

    def step_cycles(self, target: Target, primed: bool = True, integrating: bool = True) -> int:
        """DSP cycles of one step on ``target`` from :meth:`step_ops` (default: steady state)."""
        return target.cycles(self.step_ops(primed, integrating))


def coefficients(
    params: PidParams,
    counts_per_rad: float,
    cmd_fmt: fx.QFormat,
    full_scale_v: float,
    meas_formats: MeasurementFormats = QBackDiff.formats,
) -> QPid:
    """Quantise a PID design for the DSP (half-up; one-line error for a value out of range) and
    generate its step.

    counts_per_rad > 0; cmd_fmt: signed command format (hdl.formats: SQ1.15); full_scale_v > 0 V;
    meas_formats: the estimator's output formats (default: ``backdiff``'s).
    """
    if not isinstance(params, PidParams):
        raise F.QFormatError(f"params must be a PidParams, not {params!r}")
    cpr = qlaw.check_counts_per_rad(counts_per_rad)
    F.check_command_format(cmd_fmt, full_scale_v)
    check_measurement_formats(meas_formats)
    p, fs, h = params, float(full_scale_v), params.h_s
    want = [
        ("kp", p.kp_v_rad / (cpr * fs), F.COEF_KP),
        ("ki", h * p.ki_v_rad_s / (cpr * fs), F.COEF_KI),
        ("kd", p.kd_v_s_rad / (h * cpr * fs), F.COEF_KD),
        ("kff_vel", p.kff_vel_v_s_rad / (h * cpr * fs), F.COEF_KFF_VEL),
        ("kff_acc", p.kff_acc_v_s2_rad / (h * h * cpr * fs), F.COEF_KFF_ACC),
        ("u_limit", p.u_limit_v / fs, F.COEF_LIMIT),
    ]
    if p.setpoint_weight != 1.0:
        want.append(("kp_ref", p.kp_v_rad * (1.0 - p.setpoint_weight) / (cpr * fs), F.COEF_KP))
    if p.derivative_filter_s > 0.0:
        want.append(("d_filter", h / (p.derivative_filter_s + h), F.COEF_FRACTION))
    if p.anti_windup == "back_calculation":
        want.append(("kt", h / p.effective_tracking_time_s, F.COEF_FRACTION))
    coefs = tuple(fx.quantize_coefficient(n, v, fmt) for n, v, fmt in want)
    raw = {c.name: c.raw for c in coefs}
    limit_raw = raw["u_limit"] << (_PU.frac_bits - F.COEF_LIMIT.frac_bits)
    fn = _generate(p, raw, limit_raw, cmd_fmt, meas_formats)
    return QPid(p, cpr, cmd_fmt, fs, coefs, raw, limit_raw, meas_formats, fn)


def _sat(var: str, indent: str = "    ") -> str:
    return (
        f"{indent}if {var} > {_PU.max_raw}:\n{indent}    {var} = {_PU.max_raw}\n"
        f"{indent}elif {var} < {_PU.min_raw}:\n{indent}    {var} = {_PU.min_raw}\n"
    )


def _generate(
    p: PidParams, raw: dict[str, int], lim: int, cmd_fmt: fx.QFormat, mf: MeasurementFormats
) -> qlaw.StepFn[QPidState]:
    ew = F.POS_ERROR.word_bits
    # v's exact sum is taken at kp·e's fraction bits (the finest); every other term is aligned.
    fv = F.COEF_KP.frac_bits + F.POS_ERROR.frac_bits
    kd_shift = F.COEF_KD.frac_bits + _CA.frac_bits - _PU.frac_bits
    L = [
        "def pid_step(state, meas, ref, _S=QPidState, _new=tuple.__new__):",
        "    ep, integ, dprev, primed = state",
        "    mp, mv = meas",
        "    pos, vel, acc = ref",
        f"    e = pos - {qlaw.shift_src('mp', mf.position, F.POS_ERROR.frac_bits)}",
        f"    if e > {(1 << (ew - 1)) - 1} or e < {-(1 << (ew - 1))}:",
        f"        e = ((e + {1 << (ew - 1)}) & {(1 << ew) - 1}) - {1 << (ew - 1)}",
    ]
    if p.derivative_on == "measurement":
        vel = qlaw.shift_src("vel", F.REF_VELOCITY, _CA.frac_bits)
        L += [f"    r = {vel} - {qlaw.shift_src('mv', mf.velocity, _CA.frac_bits)}"]
    else:
        L += ["    r = e - ep if primed else 0"]
    L += [f"    d = ({raw['kd']} * r) >> {kd_shift}"]
    L += _sat("d").rstrip("\n").split("\n")
    if p.derivative_filter_s > 0.0:
        fl = F.COEF_FRACTION.frac_bits
        L += ["    dd = d - dprev"] + _sat("dd").rstrip("\n").split("\n")
        L += [f"    d = dprev + (({raw['d_filter']} * dd) >> {fl})"] + _sat("d").rstrip("\n").split("\n")
    terms = [f"{raw['kp']} * e"]
    if p.setpoint_weight != 1.0:
        # θd as a signed 32-bit count with its fraction: the 56-bit reference word itself.
        terms.append(f"- {raw['kp_ref']} * pos")
    if raw["kff_vel"]:
        terms.append(
            f"+ (({raw['kff_vel']} * vel) << {fv - F.COEF_KFF_VEL.frac_bits - F.REF_VELOCITY.frac_bits})"
        )
    if raw["kff_acc"]:
        terms.append(
            f"+ (({raw['kff_acc']} * acc) << {fv - F.COEF_KFF_ACC.frac_bits - F.REF_ACCELERATION.frac_bits})"
        )
    terms.append(f"+ ((integ + d) << {fv - _PU.frac_bits})")
    L += [f"    v = ({' '.join(terms)}) >> {fv - _PU.frac_bits}"] + _sat("v").rstrip("\n").split("\n")
    L += [f"    uv = {lim} if v > {lim} else ({-lim} if v < {-lim} else v)"]
    L += qlaw.command_src("uv", cmd_fmt)
    ki_shift = F.COEF_KI.frac_bits + F.POS_ERROR.frac_bits - _PU.frac_bits
    inc = f"(({raw['ki']} * e) >> {ki_shift})"
    if raw["ki"] == 0:
        pass  # no integral action: I stays 0 (the float adds exact zeros)
    elif p.anti_windup == "none":
        L += [f"    integ += {inc}"] + _sat("integ").rstrip("\n").split("\n")
    elif p.anti_windup == "clamp":
        L += [
            f"    inc = {inc}",
            f"    if not ((v > {lim} and inc > 0) or (v < {-lim} and inc < 0)):",
            "        integ += inc",
        ] + _sat("integ", "        ").rstrip("\n").split("\n")
    else:
        kt_shift = F.COEF_FRACTION.frac_bits
        L += ["    w = uv - v"] + _sat("w").rstrip("\n").split("\n")
        L += [f"    integ += {inc} + (({raw['kt']} * w) >> {kt_shift})"]
        L += _sat("integ").rstrip("\n").split("\n")
    L += ["    return _new(_S, (e, integ, d, True)), cmd"]
    return qlaw.compile_step("\n".join(L) + "\n", "pid_step", QPidState, "qpid")


# --- instrumented variant and cycle cost ----------------------------------------------------------


def _instrumented(
    coeffs: QPid, inst: fx.Instrument, counter: CycleCounter | None, prefix: str
) -> qlaw.StepFn[QPidState]:
    def P(site: str) -> fx.Probe:  # noqa: N802 (reads as a constructor in the site list)
        return inst.probe(f"{prefix}.{site}")

    C = counter  # one letter: every site below takes it
    p, raw, lim, mf = coeffs.params, coeffs.raw, coeffs.limit_raw, coeffs.meas_formats
    sat = fx.SATURATE
    on_meas = p.derivative_on == "measurement"
    e_op = fx.sub_op(F.REF_POSITION, mf.position, F.POS_ERROR, probe=P("e"), counter=C)
    r_op = (
        fx.sub_op(F.REF_VELOCITY, mf.velocity, _CA, probe=P("e_rate"), counter=C)
        if on_meas
        else fx.sub_op(F.POS_ERROR, F.POS_ERROR, _CA, probe=P("e_rate"), counter=C)
    )
    d_op = fx.mul_op(F.COEF_KD, _CA, _PU, overflow=sat, probe=P("d_raw"), counter=C)
    dd_op = fx.sub_op(_PU, _PU, _PU, overflow=sat, probe=P("d-d_prev"), counter=C)
    df_op = fx.mac_op([(F.COEF_FRACTION, _PU)], _PU, overflow=sat, addends=[_PU], probe=P("d"), counter=C)
    prods = [(F.COEF_KP, F.POS_ERROR)]
    if coeffs.weighted:
        prods.append((F.COEF_KP, F.REF_POSITION))
    use_fv, use_fa = bool(raw["kff_vel"]), bool(raw["kff_acc"])
    if use_fv:
        prods.append((F.COEF_KFF_VEL, F.REF_VELOCITY))
    if use_fa:
        prods.append((F.COEF_KFF_ACC, F.REF_ACCELERATION))
    v_op = fx.mac_op(prods, _PU, overflow=sat, addends=[_PU, _PU], probe=P("v"), counter=C)
    cmd_op = fx.cast_op(_PU, coeffs.cmd_fmt, fx.HALF_UP, sat, probe=P("command"), counter=C)
    inc_op = fx.mul_op(F.COEF_KI, F.POS_ERROR, _PU, probe=P("inc"), counter=C)
    i_op = fx.add_op(_PU, _PU, _PU, overflow=sat, probe=P("I"), counter=C)
    w_op = fx.sub_op(_PU, _PU, _PU, overflow=sat, probe=P("aw"), counter=C)
    ib_op = fx.mac_op(
        [(F.COEF_FRACTION, _PU)], _PU, overflow=sat, addends=[_PU, _PU], probe=P("I"), counter=C
    )
    p_uv = P("u_v")
    aw, has_i = p.anti_windup, raw["ki"] != 0
    moves = _moves(coeffs)
    kp, kd, ki = raw["kp"], raw["kd"], raw["ki"]
    kpr, kfv, kfa = raw.get("kp_ref", 0), raw["kff_vel"], raw["kff_acc"]
    lam, kt = raw.get("d_filter", 0), raw.get("kt", 0)

    def pid_step_instrumented(
        state: QPidState, meas: QMeasurement, ref: F.QReference
    ) -> tuple[QPidState, int]:
        ep, integ, dprev, primed = state
        mp, mv = meas
        pos, vel, acc = ref
        qlaw.charge_moves(C, moves)
        e = e_op(pos, mp)
        if on_meas:
            r = r_op(vel, mv)
        else:
            r = r_op(e, ep) if primed else 0
        d = d_op(kd, r)
        if coeffs.filtered:
            d = df_op(lam, dd_op(d, dprev), dprev)
        args = [kp, e]
        if coeffs.weighted:
            args += [-kpr, pos]
        if use_fv:
            args += [kfv, vel]
        if use_fa:
            args += [kfa, acc]
        v = v_op(*args, integ, d)
        p_uv.record(v, _PU)
        uv = fx.iq_sat(v, lim, -lim)
        if uv != v:
            p_uv.saturations += 1
        if C is not None:
            C.charge("sat")
        cmd = cmd_op(uv)
        if has_i:
            inc = inc_op(ki, e)
            if aw == "none":
                integ = i_op(integ, inc)
            elif aw == "clamp":
                if C is not None:
                    C.charge("branch")
                if not ((v > lim and inc > 0) or (v < -lim and inc < 0)):
                    integ = i_op(integ, inc)
            else:
                integ = ib_op(kt, w_op(uv, v), integ, inc)
        return QPidState(e, integ, d, True), cmd

    return pid_step_instrumented


def _moves(coeffs: QPid) -> dict[str, int]:
    # 32-bit words: state (e 2, I 2, d 2, primed 1), reference (2 + 1 + 1), the coefficients in
    # use; stores: the state. Branch: the primed test of the error derivative. (The measurement
    # arrives in registers from the estimator, which keeps its own state.)
    return {
        "load": 7 + 4 + len(coeffs.coefficients),
        "store": 7,
        "branch": 0 if coeffs.params.derivative_on == "measurement" else 1,
    }


def axes_step(laws: list[QPid]) -> AxesStep:
    """One generated function stepping several joints: ``f(states, meass, refs) -> (states,
    commands)`` (tuples, one entry per joint), bit-identical to :meth:`QPid.step` per joint."""
    return fuse_steps([qlaw.source_of(c.step_fn) for c in laws], {"_S": QPidState})
