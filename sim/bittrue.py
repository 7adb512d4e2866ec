"""What the two bit-true loops (model backend, co-simulation) share: the run's objects built once,
the per-boundary plant step and logs, the folding of interrupt results into a :class:`Run`, and
the hooks a fault scenario plugs into.

A backend (``sim/model_loop.py`` with the Python FPGA model, ``sim/cosim/closed_loop.py`` with
the Verilog) brings only how the FPGA is stepped and reached:

1. ``model_loop.build_loop(...)`` -> :class:`BitTrueLoop` (schedule, register map, time base,
   fixed-point axes, firmware, reference source);
2. the backend runs ``loop.firmware.configure`` on its FPGA, observes t0 on the irq pin and calls
   :meth:`BitTrueLoop.start`;
3. per plant boundary ``n`` it calls ``hooks.on_boundary(n, ctx)``, reads the voltage the FPGA
   drives and calls :meth:`BitTrueLoop.boundary` (log, one plant step, the new counts), then
   gives the encoder changes to its FPGA; per strobe ``k`` it runs ``firmware.interrupt(k)``
   unless ``hooks.skip_interrupt(k)``; every LDAC it sees goes to :meth:`BitTrueLoop.note_ldac`;
4. after the last boundary it reads :data:`~deltaservo.sim.results.FAULT_REGISTERS` and
   ENC_ERRORS, calls ``hooks.finish(ctx)`` and returns :meth:`BitTrueLoop.result`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from deltaservo.firmware_model.timebase import TimeBase
from deltaservo.hdl.formats import command_to_volts
from deltaservo.sim.encoder import AxisEncoder
from deltaservo.sim.results import BitTrueMeta, CosimFigures, FpgaFaults, Run
from deltaservo.sim.skeleton import Schedule

__all__ = ["BitTrueLoop", "LoopContext", "LoopHooks", "StopAfterStrobes"]


class LoopHooks:
    """The hooks of a bit-true loop, all no-ops: a fault scenario overrides the ones it needs; the
    loops call every one, always (``finish_async`` only in co-simulation)."""

    def on_boundary(self, n: int, ctx: LoopContext) -> None:
        """Called at plant boundary ``n`` before the FPGA's outputs are read and the plant steps."""

    def skip_interrupt(self, k: int) -> bool:
        """True: the firmware does not serve the interrupt of strobe ``k``."""
        return False

    def finish(self, ctx: LoopContext) -> dict[str, Any]:
        """After the fault read-out: the scenario's record (``BitTrueMeta.fault_record``)."""
        return {}

    async def finish_async(self, ctx: LoopContext) -> dict[str, Any]:
        """As :meth:`finish`, for a scenario with cocotb tasks to wait for (merged after it)."""
        return {}


class StopAfterStrobes(LoopHooks):
    """The firmware serves the interrupts of strobes 0 .. ``after_strobes`` - 1, then stops (a
    crashed DSP: the watchdog trips)."""

    def __init__(self, after_strobes: int):
        self.after_strobes = after_strobes

    def skip_interrupt(self, k: int) -> bool:
        return k >= self.after_strobes


@dataclass
class LoopContext:
    """What hooks may reach: the ``loop`` and its ``timebase`` (with t0); on the model backend the
    ``fpga`` port, in co-simulation the testbench ``tb``, the ``bus`` master and the plant
    ``adapter``."""

    loop: BitTrueLoop
    timebase: TimeBase
    fpga: Any = None
    tb: Any = None
    bus: Any = None
    adapter: Any = None


@dataclass
class BitTrueLoop:
    """One bit-true run's objects and logs (built by ``model_loop.build_loop``).

    ``schedule`` (reference, plant, counts0), ``controller`` its name, ``regmap`` the FPGA
    build's map, ``timebase`` (t0 set by :meth:`start`), ``target`` the DSP, ``axes`` the
    fixed-point controllers, ``firmware`` (:class:`~deltaservo.firmware_model.interrupt.
    ServoFirmware`), ``source`` the reference source, ``reference_source`` its kind ("stream" or
    "stored"), ``instrument`` the :class:`~deltaservo.dsp.fixed.Instrument` of an instrumented
    run (else None). Logs per boundary: ``plant_voltage_v`` (M, axes), ``drive_enable`` (M,).
    """

    schedule: Schedule
    controller: str
    regmap: Any
    timebase: TimeBase
    target: Any
    axes: list
    firmware: Any
    source: Any
    reference_source: str
    instrument: Any = None
    counts: tuple[int, ...] = field(init=False)
    n_boundaries: int = field(init=False)
    plant_voltage_v: np.ndarray = field(init=False)
    drive_enable: np.ndarray = field(init=False)
    ldac_cycles: list[int] = field(init=False, default_factory=list)
    encoders: list[AxisEncoder] = field(init=False, default_factory=list)

    def __post_init__(self):
        self.counts = self.schedule.counts0
        self.n_boundaries = self.schedule.n_samples * self.timebase.plant_steps_per_sample
        self.plant_voltage_v = np.zeros((self.n_boundaries, self.regmap.n_axes))
        self.drive_enable = np.zeros(self.n_boundaries, dtype=np.int8)

    @property
    def counts0(self) -> tuple[int, ...]:
        """The plant's counts at rest before boundary 0 (the firmware's home counts)."""
        return self.schedule.counts0

    def start(self, t0_cycles: int) -> None:
        """Boundary 0 and strobe 0 at ``t0_cycles`` (observed on the irq pin, timebase rule 2)."""
        self.timebase = self.timebase.with_t0(t0_cycles)
        self.firmware.timebase = self.timebase
        self.encoders = [
            AxisEncoder(m, self.timebase.filter_cycles, axis=j) for j, m in enumerate(self.schedule.encoders)
        ]
        plant = self.schedule.plant
        self._state = (plant.theta_rad.tolist(), plant.omega_rad_s.tolist())

    def boundary(self, n: int, volts, enabled: int) -> list[list[tuple[int, int]]]:
        """Log boundary ``n`` (``volts`` per axis [V] present at t_n, 0 V while ``enabled`` is
        low), step the plant over ``[t_n, t_n+1)``; returns per axis the encoder edges
        ``(cycle, count)`` of the window at their physical times (:mod:`deltaservo.sim.encoder`:
        the one schedule of both bit-true backends); :attr:`counts` is then ``c_n+1``."""
        self.plant_voltage_v[n] = volts
        self.drive_enable[n] = enabled
        plant = self.schedule.plant
        plant.advance(volts, 1)
        (th0, om0), (th1, om1) = self._state, (plant.theta_rad.tolist(), plant.omega_rad_s.tolist())
        self._state = (th1, om1)
        tb = self.timebase
        t_n, cycles, h = tb.boundary_cycle(n), tb.cycles_per_plant_step, self.schedule.params.plant_step_s
        edges = [
            enc.window(t_n, cycles, th0[j], om0[j], th1[j], om1[j], h) for j, enc in enumerate(self.encoders)
        ]
        self.counts = tuple(e[-1][1] if e else c for e, c in zip(edges, self.counts))
        return edges

    def note_ldac(self, cycle: int) -> None:
        """An LDAC fell in ``cycle`` (the DAC outputs changed)."""
        self.ldac_cycles.append(cycle)

    def result(
        self,
        results,
        fpga_faults: FpgaFaults,
        backend: str,
        *,
        fault_record=None,
        cosim: CosimFigures | None = None,
    ) -> Run:
        """Fold the interrupts' :class:`~deltaservo.firmware_model.interrupt.IsrResult` into the
        per-sample logs: a strobe without one (firmware stopped) logs the previous counts and
        the voltage the plant got at its boundary."""
        s, tb = self.schedule, self.timebase
        per, n = tb.plant_steps_per_sample, s.n_samples
        by_k = {r.strobe: r for r in results}
        counts_log = np.zeros((n, 3), dtype=np.int64)
        u_log = np.zeros((n, 3))
        dsp_cycles = np.zeros(n, dtype=np.int64)
        load = np.zeros(n)
        for k in range(n):
            r = by_k.get(k)
            if r is not None:
                counts_log[k] = r.counts
                u_log[k] = [command_to_volts(c) for c in r.commands]
                dsp_cycles[k] = r.dsp_cycles
                load[k] = r.cpu_load
            else:
                counts_log[k] = counts_log[k - 1] if k else self.counts0
                u_log[k] = self.plant_voltage_v[k * per]
        inst = self.instrument
        meta = BitTrueMeta(
            plant_rate_hz=s.params.timing.plant_rate_hz,
            control_rate_hz=s.params.timing.control_rate_hz,
            target=self.target.name,
            clk_hz=self.regmap.clk_hz,
            t0_cycles=tb.t0_cycles,
            apply_delay_cycles=self.firmware.apply_delay_cycles,
            latency_plant_steps=sorted({tb.first_boundary_at_or_after(c) % per for c in self.ldac_cycles}),
            dsp_cycles=dsp_cycles,
            cpu_load=load,
            dsp_cycles_max=int(dsp_cycles.max()) if results else 0,
            cpu_load_max=float(load.max()) if results else 0.0,
            missed_deadlines=[f"strobe {m.strobe}: {m.kind}: {m.detail}" for r in results for m in r.misses],
            reference_source=self.reference_source,
            reference_underruns=list(self.source.underruns),
            fpga_faults=fpga_faults,
            plant_voltage_v=self.plant_voltage_v,
            drive_enable=self.drive_enable,
            interrupts=len(results),
            ldac_cycles=list(self.ldac_cycles),
            isr_commands=[tuple(by_k[k].commands) if k in by_k else None for k in range(n)],
            fault_record=dict(fault_record or {}),
            overflows=None
            if inst is None
            else {p.name: (p.wraps, p.saturations) for p in inst.probes if p.wraps or p.saturations},
            range_report=None if inst is None else inst.range_report(),
            cosim=cosim,
        )
        return s.run(self.controller, backend, counts_log, u_log, meta)
