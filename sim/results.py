"""Typed results of a closed-loop run: :class:`Run` and the metadata of each backend.

Every backend (float, bit-true model, co-simulation) returns a :class:`Run` sampled at the
control instants; its ``meta`` is a :class:`FloatMeta` (float backend) or a
:class:`BitTrueMeta` (model backend and co-simulation, the latter with its
:class:`CosimFigures`). The summaries (``sim/report.py``) take the scalar fields of the metadata,
in their declaration order, through :meth:`FloatMeta.scalars` / :meth:`BitTrueMeta.scalars`.

The co-simulation's test body runs in the simulator process; its metadata crosses to the host as
JSON (:meth:`BitTrueMeta.to_json` / :meth:`BitTrueMeta.from_json`, exact for ints and floats).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Run", "FloatMeta", "BitTrueMeta", "FpgaFaults", "CosimFigures", "FAULT_REGISTERS"]

#: the registers read after a bit-true run, in this order (one bus slot apart), then ENC_ERRORS_i
FAULT_REGISTERS = ("STATUS", "FAULT_SEQ", "LATE_COMMIT_COUNT", "IRQ_OVERRUN_COUNT", "BUS_ERROR")
#: STATUS fields decoded into :class:`FpgaFaults`
_STATUS_FIELDS = ("fault_watchdog", "fault_estop", "safe")


class _Scalars:
    def scalars(self) -> dict[str, int | float | str]:
        """The int, float and str fields, in declaration order (what a summary lists)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (int, float, str)):
                out[f.name] = v
        return out


@dataclass(frozen=True)
class FloatMeta(_Scalars):
    """The float backend's run: rates [Hz] and the latency from sample to plant [plant steps]."""

    plant_rate_hz: int
    control_rate_hz: int
    latency_plant_steps: int


@dataclass(frozen=True)
class FpgaFaults:
    """The FPGA's fault and error registers read after a bit-true run (raw words; the STATUS
    flags ``fault_watchdog``, ``fault_estop``, ``safe`` decoded, 0 or 1; ``enc_errors`` the
    ENC_ERRORS word of each axis)."""

    status: int
    fault_seq: int
    late_commit_count: int
    irq_overrun_count: int
    bus_error: int
    fault_watchdog: int
    fault_estop: int
    safe: int
    enc_errors: list[int]

    @classmethod
    def decode(cls, regmap, words: dict[str, int], enc_errors) -> FpgaFaults:
        """From the words of :data:`FAULT_REGISTERS` (by name) and the per-axis ENC_ERRORS."""
        st = regmap.definition("STATUS")
        flags = {}
        for name in _STATUS_FIELDS:
            fld = st.field(name)
            flags[name] = (words["STATUS"] >> fld.lsb) & ((1 << fld.width) - 1)
        return cls(*(words[name] for name in FAULT_REGISTERS), **flags, enc_errors=list(enc_errors))


@dataclass(frozen=True)
class CosimFigures:
    """What only a co-simulation reports: ``simulator``; ``irq_low_at_isr`` the strobes whose
    interrupt found the irq pin low; cycles simulated in all and from t0; wall times [s] of the
    test body, of its loop part and of the whole host process; cost counters; ``folder`` the test
    folder."""

    simulator: str
    irq_low_at_isr: list[int]
    simulated_cycles: int
    loop_cycles: int
    wall_s: float
    loop_wall_s: float
    python_wakes: int
    bus_accesses: int
    encoder_edges: int
    process_wall_s: float = 0.0
    folder: str = ""


@dataclass(frozen=True)
class BitTrueMeta(_Scalars):
    """A bit-true run (model backend or co-simulation).

    Per interrupt (N,): ``dsp_cycles`` (from the irq request to ``isr_exit``), ``cpu_load``
    (dsp_cycles / DSP cycles per period), ``isr_commands`` (the raw command words, None where no
    interrupt ran). Per plant boundary (N·plant steps per sample): ``plant_voltage_v`` (M, 3),
    ``drive_enable`` (M,). ``t0_cycles``: the first strobe's FPGA cycle; ``ldac_cycles`` the
    cycles LDAC fell, ``latency_plant_steps`` the latencies they give (plant steps after the
    strobe boundary). ``missed_deadlines``: one line each; ``reference_underruns``: strobes;
    ``interrupts``: how many ran. ``fault_record``: what a fault scenario's hooks
    report (:mod:`deltaservo.sim.cosim.faults`). With ``instrument=True``: ``overflows`` (site -> (wraps,
    saturations), sites with any) and ``range_report`` (text)."""

    plant_rate_hz: int
    control_rate_hz: int
    target: str
    clk_hz: int
    t0_cycles: int
    apply_delay_cycles: int
    latency_plant_steps: list[int]
    dsp_cycles: np.ndarray = field(metadata={"dtype": np.int64})
    cpu_load: np.ndarray = field(metadata={"dtype": np.float64})
    dsp_cycles_max: int
    cpu_load_max: float
    missed_deadlines: list[str]
    reference_source: str
    reference_underruns: list[int]
    fpga_faults: FpgaFaults
    plant_voltage_v: np.ndarray = field(metadata={"dtype": np.float64})
    drive_enable: np.ndarray = field(metadata={"dtype": np.int8})
    interrupts: int
    ldac_cycles: list[int]
    isr_commands: list[tuple[int, ...] | None]
    fault_record: dict[str, Any] = field(default_factory=dict)
    overflows: dict[str, tuple[int, int]] | None = None
    range_report: str | None = None
    cosim: CosimFigures | None = None

    def to_json(self) -> dict:
        """JSON-able data (arrays as lists) that :meth:`from_json` turns back into this."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif dataclasses.is_dataclass(v):
                v = dataclasses.asdict(v)
            out[f.name] = v
        return out

    @classmethod
    def from_json(cls, data: dict, **replace) -> BitTrueMeta:
        """Inverse of :meth:`to_json`; ``replace`` sets fields afterwards (``cosim=...``)."""
        kw = {}
        for f in dataclasses.fields(cls):
            v = data[f.name]
            if "dtype" in f.metadata:
                v = np.asarray(v, dtype=f.metadata["dtype"])
            elif f.name == "fpga_faults":
                v = FpgaFaults(**v)
            elif f.name == "cosim" and v is not None:
                v = CosimFigures(**v)
            elif f.name == "isr_commands":
                v = [tuple(c) if c is not None else None for c in v]
            elif f.name == "overflows" and v is not None:
                v = {k: tuple(x) for k, x in v.items()}
            kw[f.name] = v
        return dataclasses.replace(cls(**kw), **replace)


@dataclass
class Run:
    """A closed-loop run sampled at the control instants (arrays (N, 3) unless noted)."""

    experiment: str
    controller: str
    backend: str
    t_s: np.ndarray  # (N,)
    theta_ref_rad: np.ndarray
    theta_rad: np.ndarray  # measured (encoder) angle at the sample instant
    u_v: np.ndarray  # command applied after the sample
    counts: np.ndarray  # encoder counts latched at the sample instant (int64)
    meta: FloatMeta | BitTrueMeta
