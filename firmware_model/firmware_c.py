"""The servo firmware in C99, generated from the bit-true model the model backend runs.

:func:`generate` takes the axes of a :class:`~deltaservo.firmware_model.interrupt.ServoFirmware`
(each an estimator and a law) and returns ``deltaservo_control.h`` / ``deltaservo_control.c``
(plus the coefficient header they include, :func:`deltaservo.dsp.cheader.c_header`). Each law's
and estimator's step is translated from its own source by :mod:`deltaservo.dsp.cgen`, so the C
computes what the model computes, bit for bit; the interrupt body ``ds_control_isr`` follows
:meth:`ServoFirmware.interrupt`'s sequence over ``ds_read(addr)`` / ``ds_write(addr, value)``,
with the addresses and fields of ``deltaservo_regs.h`` (:func:`deltaservo.hdl.export.c_header`).

The C is C99 with ``stdint.h`` only: no floating point, no dynamic memory, no library calls.
The integrator provides ``ds_read``, ``ds_write`` and ``ds_reference`` (the host's reference
sample for a strobe and axis). Per axis one state struct ``ds_axis<i>_t`` (estimator + law).

Not bit-exact by construction in one case: the homed count (home + POSITION) is kept in an
``int32_t`` and wraps like the counter; the model would carry a count beyond the int32 range on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from deltaservo.dsp import cgen, cheader, coeffs, qmdds, qpid
from deltaservo.dsp import fixed as fx
from deltaservo.dsp import formats as F
from deltaservo.dsp.cgen import Arg, CGenError, Field, Out
from deltaservo.dsp.measure import QBackDiff
from deltaservo.hdl.formats import COMMAND_BITS, POSITION_BITS
from deltaservo.hdl.regmap import RegisterMap

__all__ = ["FirmwareConfig", "generate", "CGenError", "HEADER", "SOURCE", "COEFFS"]

HEADER = "deltaservo_control.h"
SOURCE = "deltaservo_control.c"
COEFFS = "deltaservo_coeffs.h"

#: law state class -> (C type name, set name in the coefficient header, field formats in order;
#: None for a flag). The formats are the ones the state NamedTuples document.
_LAW_STATES: dict[type, tuple[str, str, tuple[Any, ...]]] = {
    qmdds.QMddsState: ("ds_mdds_state_t", "mdds", (F.COUNTS_ACC, F.PU_ACC, F.PU_ACC, None)),
    qpid.QPidState: ("ds_pid_state_t", "pid", (F.POS_ERROR, F.PU_ACC, F.PU_ACC, None)),
}
#: estimator class -> (C type name, state field, its format)
_ESTIMATORS: dict[type, tuple[str, str, Any]] = {
    QBackDiff: ("ds_backdiff_state_t", "prev", F.POSITION),
}


@dataclass(frozen=True)
class FirmwareConfig:
    """What ``ds_configure`` writes (as :meth:`ServoFirmware.configure`): FPGA cycles per sample,
    the apply point [FPGA cycles after the strobe], the watchdog [strobes], the encoder glitch
    filter [cycles]; and how often the interrupt reads ENC_ERRORS [strobes]."""

    sample_period_cycles: int
    apply_delay_cycles: int
    watchdog_strobes: int
    filter_cycles: int
    encoder_check_period: int


def _law_kind(law: Any) -> tuple[str, str, tuple[Any, ...], tuple[str, ...]]:
    state = law.initial_state()
    spec = _LAW_STATES.get(type(state))
    if spec is None:
        raise CGenError(
            f"law {type(law).__name__} has no C state layout (supported: "
            f"{', '.join(c.__name__ for c in _LAW_STATES)})"
        )
    return (*spec, type(state)._fields)


def _coefficient_set(law: Any, j: int) -> coeffs.CoefficientSet:
    if isinstance(law, qmdds.QMdds):
        return coeffs.mdds_set(law.params, j, law.counts_per_rad, law.cmd_fmt, law.full_scale_v)
    if isinstance(law, qpid.QPid):
        return coeffs.pid_set(law.params, j, law.counts_per_rad, law.cmd_fmt, law.full_scale_v)
    raise CGenError(f"law {type(law).__name__} has no coefficient set for the C header")


def _step_fn(obj: Any, attr: str, what: str) -> Any:
    fn = getattr(obj, attr, None)
    if fn is None or getattr(fn, "__name__", "").endswith("_instrumented"):
        raise CGenError(f"{what} {type(obj).__name__} has no plain generated step (instrumented?)")
    return fn


def _params_of(src: str) -> list[str]:
    import ast

    fn = next(n for n in ast.parse(src).body if isinstance(n, ast.FunctionDef))
    return [a.arg for a in fn.args.args if not a.arg.startswith("_")]


def _axis_functions(
    i: int, law: Any, est: Any, names: dict[int, str], coef: dict[int, str]
) -> tuple[list[str], list[str]]:
    """(typedef lines, function lines) of axis ``i``."""
    ltype, _, lfmts, lfields = _law_kind(law)
    espec = _ESTIMATORS.get(type(est))
    if espec is None:
        raise CGenError(
            f"the {getattr(est, 'name', type(est).__name__)!r} estimator cannot be "
            "generated to C "
            f"(supported: {', '.join(getattr(c, 'name', c.__name__) for c in _ESTIMATORS)})"
        )
    etype, efield, efmt = espec
    types = [
        f"/* axis {i}: {est.name} estimator, {type(law).__name__} law */",
        f"typedef struct {{ {etype} est; {ltype} law; }} ds_axis{i}_t;",
    ]
    # estimator: (state, word0, word1, ...) -> (state, QMeasurement)
    esrc = cgen.step_source(_step_fn(est, "_step", "estimator"))
    eparams = _params_of(esrc)
    if len(eparams) != 1 + len(est.registers):
        raise CGenError(f"estimator {est.name} step takes {eparams}, not state + {est.registers}")
    word_fmts = [F.POSITION if r == "POSITION" else fx.UQ(32, 0) for r in est.registers]
    eargs = [Arg(eparams[0], (Field(f"ds_s->est.{efield}", efmt),))]
    eargs += [Arg(p, (Field(f"ds_w[{n}]", f),)) for n, (p, f) in enumerate(zip(eparams[1:], word_fmts))]
    mf = est.formats
    eouts = [
        Out((Field(f"ds_s->est.{efield}", efmt),)),
        Out((Field("ds_m->position", mf.position), Field("ds_m->velocity", mf.velocity))),
    ]
    ebody = cgen.translate(esrc, eargs, eouts)
    # law: (state, meas, ref) -> (state, command)
    lsrc = cgen.step_source(_step_fn(law, "step_fn", "law"))
    p_state, p_meas, p_ref = _params_of(lsrc)[:3]
    if law.meas_formats != mf:
        raise CGenError(f"axis {i}: the law reads {law.meas_formats}, the estimator gives {mf}")
    largs = [
        Arg(p_state, tuple(Field(f"ds_s->law.{n}", f) for n, f in zip(lfields, lfmts))),
        Arg(p_meas, (Field("ds_m->position", mf.position), Field("ds_m->velocity", mf.velocity))),
        Arg(
            p_ref,
            (
                Field("ds_r->position", F.REF_POSITION),
                Field("ds_r->velocity", F.REF_VELOCITY),
                Field("ds_r->acceleration", F.REF_ACCELERATION),
            ),
        ),
    ]
    louts = [
        Out(tuple(Field(f"ds_s->law.{n}", f) for n, f in zip(lfields, lfmts))),
        Out(return_fmt=law.cmd_fmt),
    ]
    lbody = cgen.translate(lsrc, largs, louts, names, coef)
    fns = [
        f"/* axis {i} estimator step, translated from {est.name}'s bit-true step */",
        f"static void ds_axis{i}_estimate(ds_axis{i}_t *ds_s, const int64_t ds_w[], ds_meas_t *ds_m) {{",
        "    (void)ds_w;",
        *ebody.lines,
        "}",
        "",
        f"/* axis {i} law step, translated from the model's generated step: command {law.cmd_fmt.name} */",
        (
            f"static int32_t ds_axis{i}_law(ds_axis{i}_t *ds_s, const ds_meas_t *ds_m, "
            "const ds_ref_t *ds_r) {"
        ),
        "    (void)ds_m;",
        "    (void)ds_r;",
        *lbody.lines,
        "}",
        "",
    ]
    return types, fns


def _init_lines(i: int, law: Any, est: Any) -> list[str]:
    _, _, _, lfields = _law_kind(law)
    _, efield, _ = _ESTIMATORS[type(est)]
    if est.initial_state(12345) != 12345 or est.initial_state(-7) != -7:
        raise CGenError(f"estimator {est.name}: its reset state is not the homed count")
    out = [f"    fw->axis{i}.est.{efield} = home_counts[{i}];"]
    for n, v in zip(lfields, law.initial_state()):
        out.append(f"    fw->axis{i}.law.{n} = {int(v)};")
    return out


def generate(axes: Sequence[Any], regmap: RegisterMap, config: FirmwareConfig) -> dict[str, str]:
    """File name -> text of the firmware for ``axes`` (objects with ``law`` and ``estimator``,
    e.g. :class:`~deltaservo.firmware_model.interrupt.AxisController`): the control header and
    source and the coefficient header. :class:`CGenError` (one line) for what C cannot express."""
    n = regmap.n_axes
    if POSITION_BITS != 32:
        raise CGenError(f"POSITION must be a 32-bit word for the C firmware, not {POSITION_BITS} bits")
    if len(axes) != n:
        raise CGenError(f"one axis per FPGA axis ({n}) expected, not {len(axes)}")
    sets = [_coefficient_set(a.law, j) for j, a in enumerate(axes)]
    macros = cheader.macro_names(sets)
    checks, defines, types, fns, inits = [], [], [], [], []
    k = 0
    for j, (a, s) in enumerate(zip(axes, sets)):
        names: dict[int, str] = {}
        coef: dict[int, str] = {}
        for _ in s.coefficients:
            macro, raw = macros[k]
            k += 1
            if raw:
                coef.setdefault(raw, f"((int64_t){macro})")
            checks.append(
                f"typedef char ds_check_{macro.lower()}[({macro} == {cgen.int_literal(raw)}) ? 1 : -1];"
            )
        lim_name = f"DS_AXIS{j}_U_LIMIT_PU_ACC"
        lim_macro = next(m for m, _ in macros[k - len(s.coefficients) : k] if m.endswith("_U_LIMIT"))
        shift = F.PU_ACC.frac_bits - F.COEF_LIMIT.frac_bits
        defines.append(f"#define {lim_name} (((int64_t){lim_macro}) << {shift})  /* u_limit in PU_ACC */")
        checks.append(
            f"typedef char ds_check_axis{j}_limit"
            f"[({lim_name} == {cgen.int_literal(a.law.limit_raw)}) ? 1 : -1];"
        )
        names[a.law.limit_raw] = lim_name
        t, f = _axis_functions(j, a.law, a.estimator, names, coef)
        types += t
        fns += f
        inits += _init_lines(j, a.law, a.estimator)
    return {
        HEADER: _header(axes, types, config, n),
        SOURCE: _source(axes, regmap, checks, defines, fns, inits, n),
        COEFFS: cheader.c_header(sets),
    }


def _header(axes: Sequence[Any], types: list[str], cfg: FirmwareConfig, n: int) -> str:
    state_types = []
    seen: set[str] = set()
    for a in axes:
        ltype, _, lfmts, lfields = _law_kind(a.law)
        if ltype not in seen:
            seen.add(ltype)
            body = " ".join(f"{cgen.c_type(f)} {name};" for name, f in zip(lfields, lfmts))
            state_types.append(f"typedef struct {{ {body} }} {ltype};")
        etype, efield, efmt = _ESTIMATORS[type(a.estimator)]
        if etype not in seen:
            seen.add(etype)
            state_types.append(f"typedef struct {{ {cgen.c_type(efmt)} {efield}; }} {etype};")
    axes_fields = " ".join(f"ds_axis{i}_t axis{i};" for i in range(n))
    return "\n".join(
        [
            "/* deltaservo servo firmware: control laws, estimators and the control interrupt.",
            " * Generated by `deltaservo export-firmware` from the bit-true model; do not edit.",
            " * C99, <stdint.h> only. Provide ds_read, ds_write, ds_reference (docs/firmware-c.md). */",
            "#ifndef DELTASERVO_CONTROL_H",
            "#define DELTASERVO_CONTROL_H",
            "",
            "#include <stdint.h>",
            "",
            f"#define DS_N_AXES {n}u",
            f"#define DS_SAMPLE_PERIOD_CYCLES {cfg.sample_period_cycles}u",
            f"#define DS_APPLY_DELAY_CYCLES {cfg.apply_delay_cycles}u",
            f"#define DS_WATCHDOG_STROBES {cfg.watchdog_strobes}u",
            f"#define DS_FILTER_CYCLES {cfg.filter_cycles}u",
            f"#define DS_ENCODER_CHECK_PERIOD {cfg.encoder_check_period}u",
            "",
            "/* a measurement: position (counts), velocity (counts/sample), estimator's formats */",
            "typedef struct { int64_t position; int64_t velocity; } ds_meas_t;",
            (
                f"/* a reference sample: position {F.REF_POSITION.name} counts, "
                f"velocity {F.REF_VELOCITY.name} "
                f"counts/sample, acceleration {F.REF_ACCELERATION.name} counts/sample^2 */"
            ),
            "typedef struct { int64_t position; int32_t velocity; int32_t acceleration; } ds_ref_t;",
            "",
            *state_types,
            *types,
            "",
            "typedef struct {",
            f"    {axes_fields}",
            "    int32_t home_counts[DS_N_AXES];  /* the count at POSITION == 0 (homing) */",
            "    uint32_t strobe;                 /* index k of the next interrupt (0 after ds_init) */",
            "    uint32_t seq, status;            /* SEQ and STATUS read by the last interrupt */",
            "    uint32_t enc_errors[DS_N_AXES];  /* the last ENC_ERRORS words read */",
            "    uint32_t seq_misses;             /* interrupts whose SEQ was not k + 1 (a missed strobe) */",
            "    int32_t commands[DS_N_AXES];     /* the last commands written (SQ1.15) */",
            "} ds_firmware_t;",
            "",
            "/* provided by the integrator: register access (word addresses of deltaservo_regs.h) and the",
            " * host's reference sample of strobe k for an axis */",
            "uint32_t ds_read(uint32_t addr);",
            "void ds_write(uint32_t addr, uint32_t value);",
            "void ds_reference(uint32_t strobe, uint32_t axis, ds_ref_t *ref);",
            "",
            "void ds_init(ds_firmware_t *fw, const int32_t home_counts[]);  /* reset states, at rest */",
            "void ds_configure(ds_firmware_t *fw);    /* once after reset: rates, apply, watchdog, arm */",
            "void ds_control_isr(ds_firmware_t *fw);  /* the control interrupt of strobe fw->strobe */",
            "/* one axis's steps (what the interrupt runs; SIL calls them directly) */",
            "void ds_estimate(ds_firmware_t *fw, uint32_t axis, const int64_t words[], ds_meas_t *m);",
            "int32_t ds_law(ds_firmware_t *fw, uint32_t axis, const ds_meas_t *m, const ds_ref_t *r);",
            "uint32_t ds_firmware_size(void);",
            "",
            "#endif /* DELTASERVO_CONTROL_H */",
            "",
        ]
    )


def _source(
    axes: Sequence[Any],
    rm: RegisterMap,
    checks: list[str],
    defines: list[str],
    fns: list[str],
    inits: list[str],
    n: int,
) -> str:
    order: list[str] = []
    for a in axes:
        order += [r for r in a.estimator.registers if r not in order]
    reads = [
        f"    w[{i}][{a.estimator.registers.index(r)}] = "
        f"{'ds_homed(fw, ' + str(i) + ', ' if r == 'POSITION' else '(int64_t)('}"
        f"ds_read(DELTASERVO_{r}_{i}_ADDR));"
        for r in order
        for i, a in enumerate(axes)
        if r in a.estimator.registers
    ]
    wmax = max(len(a.estimator.registers) for a in axes)
    cmd_mask = (1 << COMMAND_BITS) - 1
    steps = [f"    case {i}u: ds_axis{i}_estimate(&fw->axis{i}, words, m); return;" for i in range(n)]
    laws = [f"    case {i}u: return ds_axis{i}_law(&fw->axis{i}, m, r);" for i in range(n)]
    return "\n".join(
        [
            "/* deltaservo servo firmware; generated by `deltaservo export-firmware`, do not edit. */",
            f'#include "{HEADER}"',
            f'#include "{COEFFS}"',
            '#include "deltaservo_regs.h"',
            cgen.RUNTIME,
            "/* the coefficient header holds the words this code was generated (and range-checked) for */",
            *defines,
            *checks,
            "",
            *fns,
            f"/* homed count: home + POSITION, a signed {POSITION_BITS}-bit word; wraps like the counter */",
            "static int64_t ds_homed(const ds_firmware_t *fw, uint32_t axis, uint32_t word) {",
            "    uint32_t c = (uint32_t)fw->home_counts[axis] + word;",
            "    return c <= (uint32_t)INT32_MAX ? (int64_t)c : -(int64_t)(~c) - 1;",
            "}",
            "",
            "void ds_estimate(ds_firmware_t *fw, uint32_t axis, const int64_t words[], ds_meas_t *m) {",
            "    switch (axis) {",
            *steps,
            "    default: return;",
            "    }",
            "}",
            "",
            "int32_t ds_law(ds_firmware_t *fw, uint32_t axis, const ds_meas_t *m, const ds_ref_t *r) {",
            "    switch (axis) {",
            *laws,
            "    default: return 0;",
            "    }",
            "}",
            "",
            "uint32_t ds_firmware_size(void) { return (uint32_t)sizeof(ds_firmware_t); }",
            "",
            "void ds_init(ds_firmware_t *fw, const int32_t home_counts[]) {",
            "    uint32_t i;",
            "    for (i = 0u; i < DS_N_AXES; i++) {",
            "        fw->home_counts[i] = home_counts[i];",
            "        fw->enc_errors[i] = 0u;",
            "        fw->commands[i] = 0;",
            "    }",
            *inits,
            "    fw->strobe = 0u;",
            "    fw->seq = 0u;",
            "    fw->status = 0u;",
            "    fw->seq_misses = 0u;",
            "}",
            "",
            "void ds_configure(ds_firmware_t *fw) {",
            "    uint32_t i;",
            "    (void)fw;",
            "    ds_write(DELTASERVO_SAMPLE_PERIOD_CYCLES_ADDR, DS_SAMPLE_PERIOD_CYCLES);",
            "    ds_write(DELTASERVO_APPLY_DELAY_CYCLES_ADDR, DS_APPLY_DELAY_CYCLES);",
            "    ds_write(DELTASERVO_WATCHDOG_STROBES_ADDR, DS_WATCHDOG_STROBES);",
            "    for (i = 0u; i < DS_N_AXES; i++) {",
            "        ds_write(DELTASERVO_FILTER_CYCLES_ADDR(i), DS_FILTER_CYCLES);",
            "    }",
            "    /* arm the drives: they turn on with the first command set applied after it */",
            "    ds_write(DELTASERVO_TRIGGER_ADDR, 1u << DELTASERVO_TRIGGER_ARM_SHIFT);",
            "    ds_write(DELTASERVO_CONTROL_ADDR, 1u << DELTASERVO_CONTROL_ENABLE_SHIFT);",
            "}",
            "",
            "/* The control interrupt (firmware_model/interrupt.py's sequence): SEQ, STATUS, the registers",
            " * the estimators declare, ENC_ERRORS every DS_ENCODER_CHECK_PERIOD strobes, the reference,",
            " * per axis estimator then law, COMMAND_i, then TRIGGER = irq_ack | commit. */",
            "void ds_control_isr(ds_firmware_t *fw) {",
            "    uint32_t k = fw->strobe, i;",
            f"    int64_t w[DS_N_AXES][{wmax}];",
            "    ds_ref_t ref[DS_N_AXES];",
            "    ds_meas_t m;",
            "    fw->seq = ds_read(DELTASERVO_SEQ_ADDR);",
            "    fw->status = ds_read(DELTASERVO_STATUS_ADDR);",
            *reads,
            "    if (k % DS_ENCODER_CHECK_PERIOD == 0u) {",
            "        for (i = 0u; i < DS_N_AXES; i++) {",
            "            fw->enc_errors[i] = ds_read(DELTASERVO_ENC_ERRORS_ADDR(i));",
            "        }",
            "    }",
            "    for (i = 0u; i < DS_N_AXES; i++) ds_reference(k, i, &ref[i]);",
            "    for (i = 0u; i < DS_N_AXES; i++) {",
            "        ds_estimate(fw, i, w[i], &m);",
            "        fw->commands[i] = ds_law(fw, i, &m, &ref[i]);",
            "    }",
            "    for (i = 0u; i < DS_N_AXES; i++) {",
            f"        ds_write(DELTASERVO_COMMAND_ADDR(i), (uint32_t)fw->commands[i] & 0x{cmd_mask:X}u);",
            "    }",
            "    ds_write(DELTASERVO_TRIGGER_ADDR, (1u << DELTASERVO_TRIGGER_IRQ_ACK_SHIFT) |",
            "                                      (1u << DELTASERVO_TRIGGER_COMMIT_SHIFT));",
            "    if (fw->seq != k + 1u) fw->seq_misses++;",
            "    fw->strobe = k + 1u;",
            "}",
            "",
        ]
    )
