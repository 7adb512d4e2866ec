"""The bit-true closed loop (``--backend model``): firmware model + FPGA model + plant, stepped by
the shared time base (:mod:`deltaservo.firmware_model.timebase`).

Per plant boundary ``n`` (cycle ``t_n``):

1. the FPGA's outputs up to ``t_n`` are collected: the voltage the plant integrates over
   ``[t_n, t_n+1)`` is the DAC code after the last LDAC at or before ``t_n`` (0 V while
   ``drive_enable`` is low, timebase rule 3);
2. the plant advances one step; the encoder pins change at the edges' physical times inside the
   step (:mod:`deltaservo.sim.encoder`, the schedule the co-simulation drives too);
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
one plant step (100 µs) after the sample (``meta.latency_plant_steps`` lists the latencies
observed, in plant steps after the strobe boundary). :func:`run_float_delayed` is the float loop with that
same latency, the fair reference for the bit-true run.

The run's objects are built once by :func:`build_loop` (also for the co-simulation); the plant
step, the logs and the folding of interrupt results are :class:`~deltaservo.sim.bittrue.BitTrueLoop`'s;
this module adds only how the Python FPGA model is stepped.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from deltaservo.dsp.fixed import Instrument
from deltaservo.dsp.formats import QReference
from deltaservo.dsp.measure import MeasurementFormats, fixed_estimator
from deltaservo.dsp.mt import EdgeTiming, min_edge_cycles
from deltaservo.dsp.qlaw import FixedPointLaw
from deltaservo.dsp.target import C28X_150MHZ, Target
from deltaservo.firmware_model.bus import Transaction, drive
from deltaservo.firmware_model.interrupt import AxisController, ServoFirmware
from deltaservo.firmware_model.reference import StoredReference, StreamedReference
from deltaservo.firmware_model.timebase import TimeBase, first_strobe_from_irq, pin_levels
from deltaservo.hdl.formats import COMMAND_FULL_SCALE_V, command_to_volts
from deltaservo.hdl.regmap import (
    BUS_ACCESS_CYCLES,
    DEFAULT_FILTER_CYCLES,
    WRITE_EFFECT_CYCLES,
    build_register_map,
)
from deltaservo.sim import controllers
from deltaservo.sim.bittrue import BitTrueLoop, LoopContext, LoopHooks, StopAfterStrobes
from deltaservo.sim.encoder import pin_events
from deltaservo.sim.experiments import Experiment, ReferenceTrack, reference_track
from deltaservo.sim.loop import run_float
from deltaservo.sim.params import RobotParams
from deltaservo.sim.results import FAULT_REGISTERS, FpgaFaults, Run
from deltaservo.sim.skeleton import Schedule

__all__ = [
    "FpgaPort",
    "ModelLoopError",
    "build_axis_controllers",
    "default_edge_timing",
    "build_loop",
    "run_model",
    "run_model_with",
    "run_float_delayed",
    "HdlModelPort",
    "DEFAULT_APPLY_DELAY_CYCLES",
]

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
    ``faults()``: the fault and error registers (:class:`~deltaservo.sim.results.FpgaFaults`).
    """

    def read(self, address: int, cycle: int) -> int: ...
    def write(self, address: int, value: int, cycle: int) -> None: ...
    def pins(self, axis: int, events: list[tuple[int, int, int]]) -> None: ...
    def outputs_until(self, cycle: int) -> list[tuple[int, str, object]]: ...
    def first_irq_high_cycle(self, after: int) -> int: ...
    def faults(self) -> FpgaFaults: ...


def _fixed_point_law(
    law: controllers.JointLaw[Any, Any], counts_per_rad: float, meas_formats: MeasurementFormats
) -> FixedPointLaw[Any]:
    """The bit-true law of a float design: quantised for the SQ1.15 command of ±10 V full scale."""
    from deltaservo.dsp import mdds, pid, qmdds, qpid
    from deltaservo.dsp.fixed import SQ
    from deltaservo.hdl.formats import COMMAND_BITS, COMMAND_FRAC_BITS

    cmd_fmt = SQ(COMMAND_BITS - COMMAND_FRAC_BITS, COMMAND_FRAC_BITS)
    if isinstance(law.params, mdds.MddsParams):
        return qmdds.coefficients(law.params, counts_per_rad, cmd_fmt, COMMAND_FULL_SCALE_V, meas_formats)
    if isinstance(law.params, pid.PidParams):
        return qpid.coefficients(law.params, counts_per_rad, cmd_fmt, COMMAND_FULL_SCALE_V, meas_formats)
    from deltaservo.dsp import adrc, qadrc

    if isinstance(law.params, adrc.AdrcParams):
        return qadrc.coefficients(law.params, counts_per_rad, cmd_fmt, COMMAND_FULL_SCALE_V, meas_formats)
    raise ModelLoopError(
        f"controller {law.name!r} has no fixed-point implementation (parameters {type(law.params).__name__})"
    )


#: builds an axis's bit-true law from (float design, counts_per_rad, measurement formats)
LawFactory = Callable[[controllers.JointLaw[Any, Any], float, MeasurementFormats], FixedPointLaw[Any]]


def build_axis_controllers(
    controller: str,
    exp: Experiment,
    params: RobotParams,
    counts0: Sequence[int],
    laws: Sequence[LawFactory] | None = None,
    target: Target = C28X_150MHZ,
    timing: EdgeTiming | None = None,
    *,
    estimator: str = controllers.DEFAULT_ESTIMATOR,
) -> tuple[list[AxisController[Any, Any]], ReferenceTrack]:
    """Per axis the bit-true estimator and law for ``controller`` (a name of
    :data:`controllers.CONTROLLERS`), at rest at ``counts0``, and the reference track. The
    estimator is the fixed-point one named ``estimator`` (a name of
    :data:`deltaservo.dsp.measure.ESTIMATORS`; the float design is built with the float one of
    that name); ``laws``: optional
    per-axis factories replacing the qmdds/qpid choice (tests inject fakes). ``target`` is
    accepted for the callers' symmetry; the firmware computes the cycles on its own target.
    ``timing``: the FPGA's edge timing, for an estimator that reads it (``mt``); None: the
    default build's (clock, FILTER_CYCLES reset value, the robot's control rate)."""
    if timing is None:
        timing = default_edge_timing(params)
    ref = reference_track(exp, params)
    designs = controllers.build(controller, exp, params, ref.theta0_rad, estimator=estimator)
    axes: list[AxisController[Any, Any]] = []
    for j, design in enumerate(designs):
        formats = fixed_estimator(design.estimator.name, timing=timing).formats
        make = laws[j] if laws is not None else _fixed_point_law
        law = make(design, params.counts_per_rad, formats)
        est = fixed_estimator(design.estimator.name, velocity=law.uses_velocity, timing=timing)
        axes.append(AxisController.at_rest(law, est, counts0[j]))
    return axes, ref


def default_edge_timing(params: RobotParams) -> EdgeTiming:
    """The edge timing of the default FPGA build (its clock, FILTER_CYCLES' reset value) at the
    robot's control rate: what ``mt`` reads on the model backend, and ``export-coeffs`` exports."""
    rm = build_register_map()
    return EdgeTiming(
        rm.clk_hz // params.timing.control_rate_hz,
        min_edge_cycles(DEFAULT_FILTER_CYCLES),
        rm.definition("ENC_STATUS").field("direction").lsb,
    )


def _host_samples(
    axes: Sequence[AxisController[Any, Any]], ref: ReferenceTrack
) -> list[tuple[QReference, ...]]:
    """The reference quantised by each axis's law, sample by sample (what the host sends)."""
    th, om, al = ref.theta_rad.tolist(), ref.omega_rad_s.tolist(), ref.alpha_rad_s2.tolist()
    return [
        tuple(a.law.reference(th[k][j], om[k][j], al[k][j]) for j, a in enumerate(axes))
        for k in range(len(th))
    ]


def _instrument_axes(axes: Sequence[AxisController[Any, Any]]) -> Instrument:
    """Swap every axis's estimator and law for their instrumented variants (probes
    ``axis<j>.<site>``, bit-identical); returns the instrument holding the probes."""
    inst = Instrument()
    for j, a in enumerate(axes):
        a.estimator = a.estimator.instrumented(inst, prefix=f"axis{j}")
        a.law = a.law.instrumented(inst, prefix=f"axis{j}")
    return inst


def run_model(
    exp: Experiment,
    controller: str,
    params: RobotParams,
    progress=None,
    *,
    estimator: str = controllers.DEFAULT_ESTIMATOR,
) -> Run:
    """Run ``exp`` with ``controller`` on the bit-true backend (C28x at 150 MHz, the
    :mod:`deltaservo.hdl.model` FPGA, reference streamed from the host), every axis measured by
    the bit-true ``estimator`` (a name of :data:`deltaservo.dsp.measure.ESTIMATORS`)."""
    rate = params.timing.control_rate_hz
    return run_model_with(
        exp,
        controller,
        params,
        fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, rate),
        progress=progress,
        estimator=estimator,
    )


class HdlModelPort:
    """:class:`FpgaPort` over :class:`deltaservo.hdl.model.ServoCoreModel` (built for ``regmap``'s
    parameters; ``start_pins``: per axis the resting ``(a, b)`` levels after reset)."""

    def __init__(self, regmap, start_pins, sample_rate_hz: float):
        from deltaservo.hdl.model import ServoCoreModel  # the FPGA engineer's bit-true model

        self.regmap = regmap
        self.model = ServoCoreModel(
            regmap.n_axes, regmap.clk_hz, regmap.output, sample_rate_hz=sample_rate_hz
        )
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
        t = m.next_request_cycle
        words = {}
        for name in FAULT_REGISTERS:
            words[name] = m.read(t, rm.address(name))
            t += BUS_ACCESS_CYCLES
        enc = []
        for i in range(rm.n_axes):
            enc.append(m.read(t, rm.address("ENC_ERRORS", i)))
            t += BUS_ACCESS_CYCLES
        return FpgaFaults.decode(rm, words, enc)


def build_loop(
    exp: Experiment,
    controller: str,
    params: RobotParams,
    *,
    target: Target = C28X_150MHZ,
    clk_hz: int | None = None,
    regmap=None,
    apply_delay_cycles: int = DEFAULT_APPLY_DELAY_CYCLES,
    filter_cycles: int = 3,
    watchdog_strobes: int = 10,
    reference_source: str = "stream",
    modules=None,
    strict: bool = False,
    instrument: bool = False,
    isr_extra_dsp_cycles=None,
    estimator: str = controllers.DEFAULT_ESTIMATOR,
) -> BitTrueLoop:
    """The objects of one bit-true run, built once for the model backend and the co-simulation
    (options as in :func:`run_model_with`; ``regmap``: the FPGA build's map, default a 3-axis DAC
    build at ``clk_hz`` for the control rate)."""
    if reference_source not in ("stream", "stored"):
        raise ModelLoopError(f"reference_source must be 'stream' or 'stored', not {reference_source!r}")
    if regmap is None:
        clk = clk_hz if clk_hz is not None else build_register_map().clk_hz
        regmap = build_register_map(3, clk, "dac", sample_rate_hz=params.timing.control_rate_hz)
    tb = TimeBase(
        clk_hz=regmap.clk_hz,
        plant_rate_hz=params.timing.plant_rate_hz,
        control_rate_hz=params.timing.control_rate_hz,
        dsp_clock_hz=target.clock_hz,
        filter_cycles=filter_cycles,
    )
    schedule = Schedule.build(exp, params)
    counts = list(schedule.counts0)
    enc_status = regmap.definition("ENC_STATUS").field("direction").lsb
    timing = EdgeTiming(tb.sample_period_cycles, min_edge_cycles(filter_cycles), enc_status)
    axes, ref = build_axis_controllers(
        controller, exp, params, counts, modules, target, timing, estimator=estimator
    )
    samples = _host_samples(axes, ref)
    inst = _instrument_axes(axes) if instrument else None
    source = StreamedReference(samples) if reference_source == "stream" else StoredReference(samples)
    fw = ServoFirmware(
        regmap,
        tb,
        target,
        axes,
        source,
        home_counts=counts,
        apply_delay_cycles=apply_delay_cycles,
        watchdog_strobes=watchdog_strobes,
        strict=strict,
        isr_extra_dsp_cycles=isr_extra_dsp_cycles,
    )
    return BitTrueLoop(schedule, controller, regmap, tb, target, axes, fw, source, reference_source, inst)


def run_model_with(
    exp: Experiment,
    controller: str,
    params: RobotParams,
    *,
    fpga_factory,
    target: Target = C28X_150MHZ,
    clk_hz: int | None = None,
    apply_delay_cycles: int = DEFAULT_APPLY_DELAY_CYCLES,
    filter_cycles: int = 3,
    watchdog_strobes: int = 10,
    reference_source: str = "stream",
    stop_after_strobes: int | None = None,
    modules=None,
    strict: bool = False,
    instrument: bool = False,
    progress=None,
    isr_extra_dsp_cycles=None,
    hooks: LoopHooks | None = None,
    loop_hook=None,
    backend: str = "model",
    estimator: str = controllers.DEFAULT_ESTIMATOR,
) -> Run:
    """The bit-true loop with every part chosen: ``fpga_factory(regmap, start_pins) -> FpgaPort``;
    ``target`` the DSP; ``estimator`` the axes' bit-true velocity estimator (a name of
    :data:`deltaservo.dsp.measure.ESTIMATORS`; the firmware reads the registers it declares);
    ``reference_source`` "stream" (host link) or "stored" (DSP RAM);
    ``stop_after_strobes``: the firmware stops servicing interrupts after that many (watchdog
    test; :class:`~deltaservo.sim.bittrue.StopAfterStrobes`, or any ``hooks``);
    ``isr_extra_dsp_cycles``: strobe -> extra DSP cycles of that interrupt (a missed deadline, see
    ``ServoFirmware``); ``instrument``: run the controllers' instrumented (bit-identical, slower)
    steps and report every site's range (``meta.overflows``, ``meta.range_report``). Returns a
    :class:`Run` with ``backend`` (default "model") and a :class:`~deltaservo.sim.results.BitTrueMeta`.
    ``loop_hook(loop)``: called with the built :class:`BitTrueLoop` before it runs (the SIL
    backend, :mod:`deltaservo.sim.sil`, swaps the axes' steps for the generated C there)."""
    loop = build_loop(
        exp,
        controller,
        params,
        target=target,
        clk_hz=clk_hz,
        apply_delay_cycles=apply_delay_cycles,
        filter_cycles=filter_cycles,
        watchdog_strobes=watchdog_strobes,
        reference_source=reference_source,
        modules=modules,
        strict=strict,
        instrument=instrument,
        isr_extra_dsp_cycles=isr_extra_dsp_cycles,
        estimator=estimator,
    )
    if loop_hook is not None:
        loop_hook(loop)
    if hooks is None:
        hooks = StopAfterStrobes(stop_after_strobes) if stop_after_strobes is not None else LoopHooks()
    fw = loop.firmware
    fpga = fpga_factory(loop.regmap, [pin_levels(c) for c in loop.counts0])

    def access(tx: Transaction):
        if tx.kind == "read":
            return fpga.read(tx.address, tx.fpga_cycle)
        fpga.write(tx.address, tx.value, tx.fpga_cycle)
        return None

    # Configuration, then t0 from the irq pin (rule 2).
    enable_cycle = drive(fw.configure(start_cycle=0), access)
    loop.start(first_strobe_from_irq(fpga.first_irq_high_cycle(enable_cycle + WRITE_EFFECT_CYCLES)))
    tb = loop.timebase
    ctx = LoopContext(loop, tb, fpga=fpga)

    per = tb.plant_steps_per_sample
    codes = [0, 0, 0]
    enabled = 1
    u = [0.0, 0.0, 0.0]
    results = []
    gen = pending = None
    queued = []  # strobes whose interrupt waits for the running one
    boundary, pins = loop.boundary, fpga.pins
    for n in range(loop.n_boundaries):
        t_n = tb.boundary_cycle(n)
        hooks.on_boundary(n, ctx)
        changes = fpga.outputs_until(t_n)
        if changes:
            for cyc, kind, value in changes:
                if kind == "dac":
                    codes = list(value)
                    loop.note_ldac(cyc)
                else:
                    enabled = int(value)
            u = [command_to_volts(c) for c in codes] if enabled else [0.0, 0.0, 0.0]
        for j, edges in enumerate(boundary(n, u, enabled)):
            if edges:
                pins(j, pin_events(edges))
        if n % per == 0 and not hooks.skip_interrupt(n // per):
            queued.append(n // per)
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
    faults = fpga.faults()
    return loop.result(results, faults, backend, fault_record=hooks.finish(ctx))


def run_float_delayed(
    exp: Experiment,
    controller: str,
    params: RobotParams,
    delay_plant_steps: int = 1,
    progress=None,
    *,
    estimator: str = controllers.DEFAULT_ESTIMATOR,
) -> Run:
    """The float loop (:func:`deltaservo.sim.loop.run_float`) with the bit-true loop's latency:
    each command reaches the plant ``delay_plant_steps`` plant steps after its sample."""
    try:
        return run_float(
            exp,
            controller,
            params,
            progress=progress,
            delay_plant_steps=delay_plant_steps,
            estimator=estimator,
        )
    except ValueError as exc:
        raise ModelLoopError(str(exc)) from None
