"""The bit-true closed loop (``--backend model``): firmware model + FPGA model + plant, stepped by
the shared time base (:mod:`deltaservo.firmware_model.timebase`).

Per plant boundary ``n`` (cycle ``t_n``):

1. the FPGA's outputs up to ``t_n`` are collected: the voltage the plant integrates over
   ``[t_n, t_n+1)`` is the DAC code after the last LDAC at or before ``t_n`` (0 V while
   ``drive_enable`` is low, timebase rule 3);
2. the plant advances one step; the encoder pins walk to ``c_n+1`` by ``edge_schedule`` (rule 4);
3. on a strobe boundary the firmware's interrupt starts (``ServoFirmware.interrupt``); its bus
   transactions are performed in the FPGA model at their FPGA cycles, window by window (an
   interrupt that runs past ``t_n+1`` simply continues in the next window).

Before boundary 0 the firmware configures the FPGA (plant frozen at rest); t0 is the first strobe,
observed from the irq pin (rule 2).

The FPGA is any object with the small :class:`FpgaPort` interface; :func:`run_model` builds the
bit-true Python model of :mod:`deltaservo.hdl.model` behind it. The controllers are the
fixed-point laws of :mod:`deltaservo.dsp.qmdds` / :mod:`deltaservo.dsp.qpid`, built from the same
float designs as the float backend (:mod:`deltaservo.sim.controllers`).

Latency: with the default apply point (APPLY_DELAY_CYCLES = 2500, 50 µs) the DAC's LDAC falls
about 53 µs after the strobe, so the plant sees a new command from the first boundary after it:
one plant step (100 µs) after the sample (``meta["latency_plant_steps"]`` lists the latencies
observed, in plant steps after the strobe boundary). :func:`run_float_delayed` is the float loop with that
same latency, the fair reference for the bit-true run.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from deltaservo.dsp.target import C28X_150MHZ, Target
from deltaservo.firmware_model.bus import Transaction
from deltaservo.firmware_model.interrupt import AxisController, ServoFirmware
from deltaservo.firmware_model.reference import StoredReference, StreamedReference
from deltaservo.firmware_model.timebase import TimeBase, first_strobe_from_irq, pin_levels
from deltaservo.hdl.formats import COMMAND_FULL_SCALE_V, command_to_volts
from deltaservo.hdl.regmap import BUS_ACCESS_CYCLES, WRITE_EFFECT_CYCLES, build_register_map
from deltaservo.sim import controllers
from deltaservo.sim.experiments import Experiment, Run, reference_track
from deltaservo.sim.loop import run_float
from deltaservo.sim.params import RobotParams
from deltaservo.sim.plant import DeltaPlant

__all__ = ["FpgaPort", "ModelLoopError", "build_axis_controllers", "run_model", "run_model_with",
           "run_float_delayed", "HdlModelPort", "DEFAULT_APPLY_DELAY_CYCLES"]

#: apply point written by the firmware (50 µs at 50 MHz): fixed latency, far beyond the ≈ 20 µs ISR
DEFAULT_APPLY_DELAY_CYCLES = 2500


class ModelLoopError(ValueError):
    """A controller or setting the model backend cannot run (one-line message)."""


class FpgaPort(Protocol):
    """What the loop needs from an FPGA model (cycle = FPGA clock cycle, int, non-decreasing).

    ``read(address, cycle)`` / ``write(address, value, cycle)``: a Wishbone access requested in
    ``cycle`` (read data as the registered bus returns it). ``pins(axis, events)``: encoder pin
    events ``(cycle, a, b)`` (index low), all later than any cycle already simulated.
    ``outputs_until(cycle)``: simulate through ``cycle`` and return the output changes at or
    before it not yet returned, as ``(cycle, "dac", codes)`` (codes: signed command words of every
    axis, ``cycle`` the first cycle LDAC is low) or ``(cycle, "drive_enable", level)``.
    ``first_irq_high_cycle(after)``: first cycle >= ``after`` the irq pin is high.
    ``faults()``: a dict of fault and error indicators (watchdog, e-stop, late commits, overruns).
    """

    def read(self, address: int, cycle: int) -> int: ...
    def write(self, address: int, value: int, cycle: int) -> None: ...
    def pins(self, axis: int, events: list[tuple[int, int, int]]) -> None: ...
    def outputs_until(self, cycle: int) -> list[tuple[int, str, object]]: ...
    def first_irq_high_cycle(self, after: int) -> int: ...
    def faults(self) -> dict: ...


def _q_module(law):
    from deltaservo.dsp import mdds, pid

    if isinstance(law.params, mdds.MddsParams):
        from deltaservo.dsp import qmdds
        return qmdds
    if isinstance(law.params, pid.PidParams):
        from deltaservo.dsp import qpid
        return qpid
    raise ModelLoopError(f"controller {law.name!r} has no fixed-point implementation "
                         f"(parameters {type(law.params).__name__})")


def _step_cycles(mod, law, coeffs, target):
    if mod.__name__.endswith("qmdds"):
        return mod.step_cycles(target, anti_windup=law.params.anti_windup)
    if mod.__name__.endswith("qpid"):
        return mod.step_cycles(target, coeffs)
    return mod.step_cycles(target)


def build_axis_controllers(controller: str, exp: Experiment, params: RobotParams, counts0,
                           modules=None, target: Target = C28X_150MHZ):
    """Fixed-point laws per axis for ``controller`` (a name of :data:`controllers.CONTROLLERS`)
    and the module that quantises references. ``modules``: optional list of per-axis modules
    replacing the qmdds/qpid choice (tests inject fakes)."""
    from deltaservo.dsp.fixed import SQ
    from deltaservo.hdl.formats import COMMAND_BITS, COMMAND_FRAC_BITS

    ref = reference_track(exp, params)
    laws = controllers.build(controller, exp, params, ref.theta0_rad)
    cmd_fmt = SQ(COMMAND_BITS - COMMAND_FRAC_BITS, COMMAND_FRAC_BITS)
    axes = []
    for j, law in enumerate(laws):
        mod = modules[j] if modules is not None else _q_module(law)
        coeffs = mod.coefficients(law.params, params.counts_per_rad, cmd_fmt, COMMAND_FULL_SCALE_V)
        axes.append(AxisController(mod, coeffs, mod.initial_state(coeffs, counts0[j]),
                                   _step_cycles(mod, law, coeffs, target)))
    return axes, ref


def _host_samples(axes, ref):
    th, om, al = ref.theta_rad.tolist(), ref.omega_rad_s.tolist(), ref.alpha_rad_s2.tolist()
    return [tuple(a.module.reference(a.coeffs, th[k][j], om[k][j], al[k][j]) for j, a in enumerate(axes))
            for k in range(len(th))]


class _Instrumented:
    """A controller module whose step is its instrumented variant ``fn(state, counts, ref)``."""

    def __init__(self, module, fn):
        self._module, self._fn = module, fn
        self.__name__ = module.__name__

    def step(self, coeffs, state, counts, ref):
        return self._fn(state, counts, ref)

    def __getattr__(self, name):
        return getattr(self._module, name)


def run_model(exp: Experiment, controller: str, params: RobotParams, progress=None) -> Run:
    """Run ``exp`` with ``controller`` on the bit-true backend (C28x at 150 MHz, the
    :mod:`deltaservo.hdl.model` FPGA, reference streamed from the host)."""
    rate = params.timing.control_rate_hz
    return run_model_with(exp, controller, params,
                          fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, rate), progress=progress)


class HdlModelPort:
    """:class:`FpgaPort` over :class:`deltaservo.hdl.model.ServoCoreModel` (built for ``regmap``'s
    parameters; ``start_pins``: per axis the resting ``(a, b)`` levels after reset)."""

    def __init__(self, regmap, start_pins, sample_rate_hz: float):
        from deltaservo.hdl.model import ServoCoreModel  # the FPGA engineer's bit-true model

        self.regmap = regmap
        self.model = ServoCoreModel(regmap.n_axes, regmap.clk_hz, regmap.output,
                                    sample_rate_hz=sample_rate_hz)
        for axis, (a, b) in enumerate(start_pins):
            self.model.set_encoder(axis, 0, a, b, 0)
        self._dac_ptr = 0
        self._en_ptr = 0  # the (0, 0) reset entry too: the drives are off until armed

    def read(self, address, cycle):
        return self.model.read(cycle, address)

    def write(self, address, value, cycle):
        self.model.write(cycle, address, value)

    def pins(self, axis, events):
        self.model.add_encoder_events(axis, [(c, a, b, 0) for c, a, b in events])

    def outputs_until(self, cycle):
        m = self.model
        if cycle > m.now:
            m.advance(cycle)
        out = []
        ups, ens = m.dac_updates, m.drive_enable_changes
        while self._dac_ptr < len(ups) and ups[self._dac_ptr].ldac_cycle <= cycle:
            u = ups[self._dac_ptr]
            out.append((u.ldac_cycle, "dac", u.codes))
            self._dac_ptr += 1
        while self._en_ptr < len(ens) and ens[self._en_ptr][0] <= cycle:
            out.append((ens[self._en_ptr][0], "drive_enable", ens[self._en_ptr][1]))
            self._en_ptr += 1
        out.sort(key=lambda e: e[0])
        return out

    def first_irq_high_cycle(self, after):
        m = self.model
        m.advance(max(after, m.now))
        strobe = m.next_strobe_cycle()
        if strobe is None:
            raise ModelLoopError("the FPGA timebase is not enabled after configuration")
        return strobe + 1

    def faults(self):
        """Diagnostic reads after the run (one bus slot apart, after everything else)."""
        m, rm = self.model, self.regmap
        t = max(m.now, getattr(m, "_last_req", -BUS_ACCESS_CYCLES) + BUS_ACCESS_CYCLES)
        out = {}
        for name in ("STATUS", "FAULT_SEQ", "LATE_COMMIT_COUNT", "IRQ_OVERRUN_COUNT", "BUS_ERROR"):
            out[name] = m.read(t, rm.address(name))
            t += BUS_ACCESS_CYCLES
        st = rm.definition("STATUS")
        for f in ("fault_watchdog", "fault_estop", "safe"):
            fld = st.field(f)
            out[f] = (out["STATUS"] >> fld.lsb) & ((1 << fld.width) - 1)
        out["ENC_ERRORS"] = []
        for i in range(rm.n_axes):
            out["ENC_ERRORS"].append(m.read(t, rm.address("ENC_ERRORS", i)))
            t += BUS_ACCESS_CYCLES
        return out


def run_model_with(exp: Experiment, controller: str, params: RobotParams, *, fpga_factory,
                   target: Target = C28X_150MHZ, clk_hz: int | None = None,
                   apply_delay_cycles: int = DEFAULT_APPLY_DELAY_CYCLES, filter_cycles: int = 3,
                   watchdog_strobes: int = 10, reference_source: str = "stream",
                   stop_after_strobes: int | None = None, modules=None, strict: bool = False,
                   instrument: bool = False, progress=None, isr_extra_dsp_cycles=None) -> Run:
    """The bit-true loop with every part chosen: ``fpga_factory(regmap, start_pins) -> FpgaPort``;
    ``target`` the DSP; ``reference_source`` "stream" (host link) or "stored" (DSP RAM);
    ``stop_after_strobes``: the firmware stops servicing interrupts after that many (watchdog
    test); ``isr_extra_dsp_cycles``: strobe -> extra DSP cycles of that interrupt (a missed
    deadline, see ``ServoFirmware``); ``instrument``: run the controllers' instrumented (bit-identical, slower) steps and
    report every site's range (``meta["overflows"]``: site -> (wraps, saturations) for sites with
    any, ``meta["range_report"]``). Returns a :class:`Run` with ``backend="model"``; ``meta`` holds ``dsp_cycles``
    (per interrupt), ``cpu_load`` (per interrupt), ``missed_deadlines`` (list of one-line
    strings), ``reference_underruns``, ``fpga_faults``, ``plant_voltage_v`` (per boundary, (M, 3)),
    ``drive_enable`` (per boundary), ``t0_cycles``, ``latency_plant_steps``."""
    if reference_source not in ("stream", "stored"):
        raise ModelLoopError(f"reference_source must be 'stream' or 'stored', not {reference_source!r}")
    clk = clk_hz if clk_hz is not None else build_register_map().clk_hz
    tb = TimeBase(clk_hz=clk, plant_rate_hz=params.timing.plant_rate_hz,
                  control_rate_hz=params.timing.control_rate_hz, dsp_clock_hz=target.clock_hz,
                  filter_cycles=filter_cycles)
    regmap = build_register_map(3, clk, "dac", sample_rate_hz=params.timing.control_rate_hz)
    ref0 = reference_track(exp, params)
    plant = DeltaPlant(params, theta0_rad=ref0.theta0_rad)
    counts = list(plant.encoder_counts())
    axes, ref = build_axis_controllers(controller, exp, params, counts, modules, target)
    samples = _host_samples(axes, ref)
    inst = None
    if instrument:
        from deltaservo.dsp.fixed import Instrument

        inst = Instrument()
        for j, a in enumerate(axes):
            a.module = _Instrumented(a.module, a.module.instrumented(a.coeffs, inst, prefix=f"axis{j}"))
    source = StreamedReference(samples) if reference_source == "stream" else StoredReference(samples)
    fw = ServoFirmware(regmap, tb, target, axes, source, home_counts=counts,
                       apply_delay_cycles=apply_delay_cycles, watchdog_strobes=watchdog_strobes,
                       strict=strict, isr_extra_dsp_cycles=isr_extra_dsp_cycles)
    fpga = fpga_factory(regmap, [pin_levels(c) for c in counts])

    def access(tx: Transaction):
        if tx.kind == "read":
            return fpga.read(tx.address, tx.fpga_cycle)
        fpga.write(tx.address, tx.value, tx.fpga_cycle)
        return None

    # Configuration, then t0 from the irq pin (rule 2).
    from deltaservo.firmware_model.bus import drive
    enable_cycle = drive(fw.configure(start_cycle=0), access)
    t0 = first_strobe_from_irq(fpga.first_irq_high_cycle(enable_cycle + WRITE_EFFECT_CYCLES))
    tb = tb.with_t0(t0)
    fw.timebase = tb

    n_samples = ref.t_s.size
    per = tb.plant_steps_per_sample
    n_bound = n_samples * per
    codes = [0, 0, 0]
    enabled = 1
    u = [0.0, 0.0, 0.0]
    u_plant, en_log = [], []  # per boundary; arrays at the end
    results = []
    gen = pending = None
    ldac_cycles = []
    queued = []  # strobes whose interrupt waits for the running one
    advance, encoder_counts, pins, window_edges = plant.advance, plant.encoder_counts, fpga.pins, tb.window_edges
    counts = tuple(counts)
    for n in range(n_bound):
        t_n = tb.boundary_cycle(n)
        changes = fpga.outputs_until(t_n)
        if changes:
            for cyc, kind, value in changes:
                if kind == "dac":
                    codes = list(value)
                    ldac_cycles.append(cyc)
                else:
                    enabled = int(value)
            u = [command_to_volts(c) for c in codes] if enabled else [0.0, 0.0, 0.0]
        u_plant.append(u)
        en_log.append(enabled)
        advance(u, 1)
        new = encoder_counts()
        if new != counts:
            for j in range(3):
                if new[j] != counts[j]:
                    pins(j, window_edges(n, counts[j], new[j]))
            counts = new
        if n % per == 0:
            k = n // per
            if stop_after_strobes is None or k < stop_after_strobes:
                queued.append(k)
        t_next = t_n + tb.cycles_per_plant_step
        while True:
            if gen is None:
                if not queued:
                    break
                gen = fw.interrupt(queued.pop(0))
                pending = next(gen)
            if pending.fpga_cycle >= t_next:
                break
            try:
                pending = gen.send(access(pending))
            except StopIteration as stop:
                results.append(stop.value)
                gen = pending = None
        if progress is not None and n % (100 * per) == 100 * per - 1:
            progress(100)
    # finish an interrupt still running at the end (its transactions are past the last boundary)
    if gen is not None:
        try:
            while True:
                pending = gen.send(access(pending))
        except StopIteration as stop:
            results.append(stop.value)

    u_plant = np.array(u_plant, dtype=float).reshape(n_bound, 3)
    en_log = np.array(en_log, dtype=np.int8)
    by_k = {r.strobe: r for r in results}
    cpr = params.counts_per_rad
    counts_log = np.zeros((n_samples, 3), dtype=np.int64)
    u_log = np.zeros((n_samples, 3))
    dsp_cycles = np.zeros(n_samples, dtype=np.int64)
    load = np.zeros(n_samples)
    for k in range(n_samples):
        r = by_k.get(k)
        if r is not None:
            counts_log[k] = r.counts
            u_log[k] = [command_to_volts(c) for c in r.commands]
            dsp_cycles[k] = r.dsp_cycles
            load[k] = r.cpu_load
        else:  # firmware stopped: log what the plant got at the strobe
            counts_log[k] = counts_log[k - 1] if k else counts
            u_log[k] = u_plant[k * per]
    misses = [f"strobe {m.strobe}: {m.kind}: {m.detail}" for r in results for m in r.misses]
    meta = {
        "plant_rate_hz": params.timing.plant_rate_hz,
        "control_rate_hz": params.timing.control_rate_hz,
        "target": target.name,
        "clk_hz": clk,
        "t0_cycles": t0,
        "apply_delay_cycles": apply_delay_cycles,
        "latency_plant_steps": sorted({tb.first_boundary_at_or_after(c) % per for c in ldac_cycles}),
        "dsp_cycles": dsp_cycles,
        "cpu_load": load,
        "dsp_cycles_max": int(dsp_cycles.max()) if results else 0,
        "cpu_load_max": float(load.max()) if results else 0.0,
        "missed_deadlines": misses,
        "reference_source": reference_source,
        "reference_underruns": list(source.underruns),
        "fpga_faults": fpga.faults(),
        "plant_voltage_v": u_plant,
        "drive_enable": en_log,
        "interrupts": len(results),
    }
    if inst is not None:
        meta["overflows"] = {p.name: (p.wraps, p.saturations) for p in inst.probes
                             if p.wraps or p.saturations}
        meta["range_report"] = inst.range_report()
    return Run(exp.name, controller, "model", ref.t_s, ref.theta_rad, counts_log / cpr, u_log,
               counts_log, meta=meta)


def run_float_delayed(exp: Experiment, controller: str, params: RobotParams,
                      delay_plant_steps: int = 1, progress=None) -> Run:
    """The float loop (:func:`deltaservo.sim.loop.run_float`) with the bit-true loop's latency:
    each command reaches the plant ``delay_plant_steps`` plant steps after its sample."""
    try:
        return run_float(exp, controller, params, progress=progress, delay_plant_steps=delay_plant_steps)
    except ValueError as exc:
        raise ModelLoopError(str(exc)) from None


