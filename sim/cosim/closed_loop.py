"""The closed loop in co-simulation: plant + firmware model around the generated Verilog core.

Same time base as the bit-true model backend (:mod:`deltaservo.sim.model_loop`, rules in
:mod:`deltaservo.firmware_model.timebase`), same firmware, plant, controllers and reference, only
the FPGA differs: here it is the Verilog of :mod:`deltaservo.hdl.generate` in Icarus or Verilator.

* Configuration: ``ServoFirmware.configure`` from cycle 0 (the first cycle after reset), its
  writes issued on the Wishbone bus at their FPGA cycles; then t0 is observed on the ``irq`` pin
  (the first cycle it reads high, minus 1).
* Plant task, every boundary ``n`` (cycle ``t_n``): read the DAC registers of the testbench's
  AD5754R model and ``drive_enable`` (0 V while low), step the plant, load the encoder emulators
  with the window's edges (:class:`~deltaservo.sim.cosim.encoder_driver.EdgeLoader`).
* Firmware task, every strobe ``k``: ``ServoFirmware.interrupt(k)``; each transaction is
  performed by the :class:`~deltaservo.sim.cosim.bus.WishboneMaster` in exactly the FPGA cycle the
  firmware model stamped on it (any other cycle is an error), and the ``irq`` pin must be high at
  the interrupt's first access.

The set-up (:func:`~deltaservo.sim.model_loop.build_loop`), the plant step and logs, the fault
read-out and the folding of interrupt results are the model backend's
(:class:`~deltaservo.sim.bittrue.BitTrueLoop`); this module adds only how the Verilog is stepped.

:func:`run_cosim` (host side) builds the testbench, runs the cocotb test body :func:`cosim_job`
in a simulator process, and returns a :class:`~deltaservo.sim.results.Run` with
``backend="cosim"`` whose ``meta`` is a :class:`~deltaservo.sim.results.BitTrueMeta` with its
``cosim`` figures.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import threading
import time
import traceback
from pathlib import Path

import numpy as np

from deltaservo.common.numbers import require_number
from deltaservo.hdl.regmap import BUS_ACCESS_CYCLES
from deltaservo.sim.controllers import DEFAULT_ESTIMATOR
from deltaservo.sim.cosim.build import JOB_FILE, RESULT_FILE

__all__ = [
    "CosimJobError",
    "run_cosim",
    "run_from_record",
    "cosim_job",
    "run_job",
    "loop_setup",
    "closed_loop",
    "PROGRESS_FILE",
    "read_progress",
]

#: written by the test body every PROGRESS_EVERY strobes: "strobes_done strobes_total"
PROGRESS_FILE = "cosim_progress"
PROGRESS_EVERY = 10


def _write_progress(done: int, total: int) -> None:
    tmp = Path(PROGRESS_FILE + ".tmp")
    tmp.write_text(f"{done} {total}\n")
    tmp.replace(PROGRESS_FILE)  # atomic: the host never reads half a line


def read_progress(folder) -> tuple[int, int] | None:
    """``(strobes done, strobes total)`` of a running co-simulation in ``folder`` (None before
    the first report)."""
    try:
        done, total = (int(x) for x in (Path(folder) / PROGRESS_FILE).read_text().split())
    except (FileNotFoundError, ValueError):
        return None
    return done, total


class CosimJobError(ValueError):
    """A bad co-simulation job parameter (one-line message)."""


# --- set-up: the model backend's (deltaservo.sim.model_loop.build_loop) -----------------------
def _experiment(name: str, duration_s: float | None):
    from deltaservo.sim.experiments import EXPERIMENTS

    if name not in EXPERIMENTS:
        raise CosimJobError(f"unknown experiment {name!r}; choose from {', '.join(EXPERIMENTS)}")
    exp = EXPERIMENTS[name]
    if duration_s is not None:
        require_number("duration_s", duration_s, 0, lo_open=True, error=CosimJobError)
        exp = dataclasses.replace(exp, duration_s=float(duration_s))
    return exp


def _params(config: str | None):
    from deltaservo.sim.params import RobotParams, load_params

    return load_params(config) if config else RobotParams()


def _estimator(name) -> str:
    """``name`` if it is an estimator of ``dsp.measure.ESTIMATORS``, else a one-line
    :class:`CosimJobError` naming ``--velocity``."""
    from deltaservo.dsp.measure import ESTIMATORS

    if not isinstance(name, str) or name not in ESTIMATORS:
        raise CosimJobError(f"--velocity must be one of {', '.join(ESTIMATORS)}, not {name!r}")
    return name


def loop_setup(job: dict):
    """The :class:`~deltaservo.sim.bittrue.BitTrueLoop` of ``job``, built by the model backend's
    :func:`~deltaservo.sim.model_loop.build_loop` for the job's FPGA build (t0 not yet known),
    with the job's ``"velocity"`` estimator (required: the simulator's process has no default of
    its own, so a job that forgets it cannot silently run another estimator than the host's)."""
    from deltaservo.hdl.regmap import build_register_map
    from deltaservo.sim import model_loop

    b = job["build"]
    regmap = build_register_map(
        b["n_axes"],
        b["clk_hz"],
        b["output"],
        sample_rate_hz=b["sample_rate_hz"],
        pwm_frequency_hz=b["pwm_frequency_hz"],
    )
    extra = {int(k): v for k, v in (job.get("isr_extra_dsp_cycles") or {}).items()}  # JSON keys are str
    if "velocity" not in job:
        raise CosimJobError("the job names no velocity estimator (its 'velocity' key)")
    return model_loop.build_loop(
        _experiment(job["experiment"], job.get("duration_s")),
        job["controller"],
        _params(job.get("config")),
        estimator=_estimator(job["velocity"]),
        regmap=regmap,
        filter_cycles=job.get("filter_cycles", 3),
        apply_delay_cycles=job.get("apply_delay_cycles", model_loop.DEFAULT_APPLY_DELAY_CYCLES),
        watchdog_strobes=job.get("watchdog_strobes", 10),
        reference_source=job.get("reference_source", "stream"),
        isr_extra_dsp_cycles=extra,
    )


# --- cocotb side ------------------------------------------------------------------------------
class _Driver:
    """Performs firmware transactions on the Wishbone master at their stamped cycles."""

    def __init__(self, tb, bus):
        self.tb = tb
        self.bus = bus
        self.irq_low_at_isr = []

    async def perform(self, tx):
        if tx.kind == "read":
            word = await self.bus.access(tx.address, cycle=tx.fpga_cycle)
        else:
            word = await self.bus.access(tx.address, tx.value, cycle=tx.fpga_cycle)
        rec_cycle = self.bus.free_cycle - BUS_ACCESS_CYCLES
        if rec_cycle != tx.fpga_cycle:
            raise RuntimeError(f"{tx.label} stamped for cycle {tx.fpga_cycle} was issued in {rec_cycle}")
        return word if tx.kind == "read" else None

    async def run(self, program, on_first=None):
        try:
            tx = next(program)
            first = True
            while True:
                if first and on_first is not None:
                    await self.tb.wait_cycle(max(tx.fpga_cycle, self.bus.free_cycle))
                    on_first()
                first = False
                tx = program.send(await self.perform(tx))
        except StopIteration as stop:
            return stop.value


async def closed_loop(dut, job: dict, hooks=None, testbench_cls=None) -> dict:
    """Run the closed loop of ``job`` on ``dut`` (a ``cosim_tb``); returns the JSON-able record
    (``counts``, ``u_v`` and ``meta``, a :meth:`~deltaservo.sim.results.BitTrueMeta.to_json`).

    ``hooks``: a :class:`~deltaservo.sim.bittrue.LoopHooks` (see :mod:`deltaservo.sim.cosim.faults`;
    default none). ``testbench_cls`` replaces :class:`~deltaservo.sim.cosim.tb.Testbench` (same
    constructor; :mod:`deltaservo.sim.cosim.naive` passes its Python-clocked one)."""
    import cocotb
    from cocotb.triggers import RisingEdge

    from deltaservo.firmware_model.timebase import first_strobe_from_irq
    from deltaservo.hdl.formats import command_to_volts
    from deltaservo.sim.bittrue import LoopContext, LoopHooks
    from deltaservo.sim.cosim.bus import WishboneMaster
    from deltaservo.sim.cosim.encoder_driver import EdgeLoader
    from deltaservo.sim.cosim.tb import Testbench
    from deltaservo.sim.results import FAULT_REGISTERS, CosimFigures, FpgaFaults

    wall0 = time.perf_counter()
    hooks = hooks if hooks is not None else LoopHooks()
    loop = loop_setup(job)
    rm, fw = loop.regmap, loop.firmware
    n_ax = rm.n_axes
    tb = (testbench_cls or Testbench)(dut, n_ax, rm.clk_hz, rm.has_dac, rm.has_pwm)
    await tb.start(resting_counts=loop.counts0)
    bus = WishboneMaster(tb, rm, keep_records=False)
    drv = _Driver(tb, bus)

    enable_cycle = await drv.run(fw.configure(start_cycle=0))
    acked = enable_cycle + BUS_ACCESS_CYCLES - 1
    await tb.wait_cycle(acked)  # the master has been here already: no wake
    if tb.irq():
        raise RuntimeError(f"irq already high in cycle {acked}, the ack of the enable write")
    await RisingEdge(dut.irq)
    t0 = first_strobe_from_irq(tb.cycle() + 1)  # woken at the edge that starts the irq-high cycle
    loop.start(t0)
    tbase = loop.timebase
    adapter = EdgeLoader(tb, home_counts=loop.counts0)

    n_samples = loop.schedule.n_samples
    per = tbase.plant_steps_per_sample
    results = []
    ctx = LoopContext(loop, tbase, tb=tb, bus=bus, adapter=adapter)
    wall_loop0 = time.perf_counter()

    async def plant_task():
        last_ldac = tb.dac_stats()["ldac_count"] if rm.has_dac else 0
        for n in range(loop.n_boundaries):
            await tb.wait_cycle(tbase.boundary_cycle(n))
            hooks.on_boundary(n, ctx)
            en = tb.drive_enable()
            if en:
                u = [command_to_volts(c) if c is not None else 0.0 for c in tb.dac_commands()]
            else:
                u = [0.0] * n_ax
            for j, edges in enumerate(loop.boundary(n, u, en)):
                adapter.add(j, edges)
            if n % per == 1:  # LDAC records are updated on the edge ending its cycle: read later
                st = tb.dac_stats()
                if st["ldac_count"] != last_ldac:
                    loop.note_ldac(st["ldac_cycle"])
                    last_ldac = st["ldac_count"]
            t_n = tbase.boundary_cycle(n)
            await adapter.run_until(t_n, t_n + tbase.cycles_per_plant_step)

    async def firmware_task():
        for k in range(n_samples):
            if hooks.skip_interrupt(k):
                continue

            def check_irq(k=k):
                if not tb.irq():
                    drv.irq_low_at_isr.append(k)

            results.append(await drv.run(fw.interrupt(k), on_first=check_irq))
            if k % PROGRESS_EVERY == PROGRESS_EVERY - 1 or k == n_samples - 1:
                _write_progress(k + 1, n_samples)

    ptask = cocotb.start_soon(plant_task())
    await firmware_task()
    await ptask
    wall_loop = time.perf_counter() - wall_loop0
    end_cycle = tb.cycle()

    words = {name: await bus.read(name) for name in FAULT_REGISTERS}
    faults = FpgaFaults.decode(rm, words, [await bus.read("ENC_ERRORS", i) for i in range(n_ax)])
    record = hooks.finish(ctx)
    record |= await hooks.finish_async(ctx)
    await tb.wait_cycle(tb.cycle() + 2)  # end on an await after the last write (Icarus 2.1.0 crash)

    figures = CosimFigures(
        simulator=job["build"]["simulator"],
        irq_low_at_isr=drv.irq_low_at_isr,
        simulated_cycles=end_cycle,
        loop_cycles=end_cycle - t0,
        wall_s=time.perf_counter() - wall0,
        loop_wall_s=wall_loop,
        python_wakes=tb.wakes,
        bus_accesses=bus.count,
        encoder_edges=sum(e.edges for e in loop.encoders),
    )
    run = loop.result(results, faults, "cosim", fault_record=record, cosim=figures)
    return {
        "experiment": run.experiment,
        "controller": run.controller,
        # what the firmware model here ran (the host checks it against the job's)
        "velocity": sorted({a.estimator.name for a in loop.axes}),
        "counts": run.counts.tolist(),
        "u_v": run.u_v.tolist(),
        "meta": run.meta.to_json(),
    }


async def free_run(dut, job: dict) -> dict:
    """The same build free-running for ``job["cycles"]`` cycles with one Python wake (the
    reference of the speed figures); ``job["wakes"]`` > 1 splits it into that many waits."""
    from deltaservo.sim.cosim.tb import Testbench

    b = job["build"]
    tb = Testbench(dut, b["n_axes"], b["clk_hz"], b["output"] != "pwm", b["output"] != "dac")
    await tb.start()
    n, wakes = job["cycles"], job.get("wakes", 1)
    t = time.perf_counter()
    for i in range(1, wakes + 1):
        await tb.wait_cycle(n * i // wakes)
    wall = time.perf_counter() - t
    await tb.wait_cycle(n + 2)
    return {"cycles": n, "wall_s": wall, "cycles_per_s": n / wall}


def _read_job() -> dict:
    return json.loads(Path(JOB_FILE).read_text())


def _write_result(result: dict) -> None:
    Path(RESULT_FILE).write_text(json.dumps(result))


try:
    import cocotb as _cocotb
except ImportError:  # pragma: no cover - cocotb is a dependency
    _cocotb = None


async def run_job(dut, testbench_cls=None, faults: bool = True) -> None:
    """Read the job in the working directory, run it (a free run or a closed loop, with the
    job's fault hooks if ``faults``) and write its result, or the error that stopped it."""
    job = _read_job()
    try:
        if job.get("kind") == "free_run":
            result = await free_run(dut, job)
        else:
            hooks = None
            if job.get("fault"):
                if not faults:
                    raise ValueError("this testbench runs fault-free loops only")
                from deltaservo.sim.cosim import faults as scenarios

                hooks = scenarios.make_hooks(job["fault"])
            result = await closed_loop(dut, job, hooks, testbench_cls)
    except Exception as exc:
        _write_result({"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()})
        raise
    _write_result(result)


if _cocotb is not None:

    @_cocotb.test()
    async def cosim_job(dut):
        """The cocotb test body: runs the job in the working directory, writes its result."""
        await run_job(dut)


# --- host side ----------------------------------------------------------------------------------
def run_cosim(
    experiment: str,
    controller: str,
    *,
    simulator: str = "icarus",
    duration_s: float | None = None,
    config: str | None = None,
    out_dir=None,
    waves: bool = False,
    fault: dict | None = None,
    cache_dir=None,
    progress=None,
    pgo: bool = True,
    estimator: str = DEFAULT_ESTIMATOR,
    **loop_options,
):
    """Run ``experiment`` with ``controller`` in co-simulation and return its
    :class:`~deltaservo.sim.experiments.Run` (``backend="cosim"``).

    ``estimator``: every axis's bit-true velocity estimator (a name of
    ``dsp.measure.ESTIMATORS``), carried to the simulator's process in the job (``"velocity"``);
    the firmware model there reads the registers it declares, and the test body's record says
    which one it ran (checked here).

    ``duration_s`` shortens the experiment; ``config`` a robot TOML; ``out_dir`` the test folder
    (default: a fresh temporary one); ``waves`` writes ``waves.fst`` there; ``fault`` a fault
    scenario of :mod:`deltaservo.sim.cosim.faults`; ``progress(done_s, total_s)`` is called about
    twice a second from a helper thread with the simulated seconds done (polled from the test
    body's :data:`PROGRESS_FILE`); ``pgo=False`` builds Verilator without profile-guided
    optimisation (``BuildConfig.pgo``: a shorter build for short runs, such as the tests'; Icarus
    ignores it and keeps its one build); ``loop_options``: ``apply_delay_cycles``,
    ``watchdog_strobes``, ``filter_cycles``, ``reference_source``, ``isr_extra_dsp_cycles`` (as in
    ``run_model_with``).
    """
    import tempfile

    from deltaservo.sim import controllers as ctl
    from deltaservo.sim.cosim.build import BuildConfig, build

    exp = _experiment(experiment, duration_s)
    _estimator(estimator)
    if controller not in ctl.CONTROLLERS:
        raise CosimJobError(f"unknown controller {controller!r}; choose from {', '.join(ctl.CONTROLLERS)}")
    known = {
        "apply_delay_cycles",
        "watchdog_strobes",
        "filter_cycles",
        "reference_source",
        "isr_extra_dsp_cycles",
    }
    for key in loop_options:
        if key not in known:
            raise CosimJobError(f"unknown loop option {key!r}; choose from {', '.join(sorted(known))}")
    params = _params(config)
    cfg = BuildConfig(
        n_axes=3,
        output="dac",
        sample_rate_hz=float(params.timing.control_rate_hz),
        simulator=simulator,
        waves=waves,
        pgo=pgo or simulator != "verilator",
    )
    b = build(cfg, cache_dir)
    folder = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="deltaservo-cosim-"))
    job = {
        "experiment": experiment,
        "controller": controller,
        "duration_s": duration_s,
        "config": str(Path(config).absolute()) if config else None,
        "fault": fault,
        "velocity": estimator,
        **loop_options,
    }
    t_wall = time.perf_counter()
    with contextlib.suppress(FileNotFoundError):
        (folder / PROGRESS_FILE).unlink()
    stop = threading.Event()
    poller = None
    if progress is not None:
        rate = float(_params(config).timing.control_rate_hz)

        def poll():
            last = None
            while not stop.wait(0.5):
                p = read_progress(folder)
                if p is not None and p != last:
                    progress(p[0] / rate, p[1] / rate)
                    last = p

        poller = threading.Thread(target=poll, daemon=True)
        poller.start()
    try:
        res = b.run(
            "deltaservo.sim.cosim.closed_loop",
            folder,
            job,
            waves_path=folder / "waves.fst" if waves else None,
        )
    finally:
        stop.set()
        if poller is not None:
            poller.join()
    if progress is not None:
        p = read_progress(folder)
        if p is not None:
            progress(p[0] / rate, p[1] / rate)
    wall = time.perf_counter() - t_wall
    if res.get("velocity") != [estimator]:
        raise CosimJobError(
            f"the co-simulation ran the estimator {res.get('velocity')!r}, not the job's {estimator!r}"
        )
    return run_from_record(res, exp, params, process_wall_s=wall, folder=str(folder))


def run_from_record(record: dict, exp, params, **figures):
    """The :class:`~deltaservo.sim.results.Run` (``backend="cosim"``) of a test body's record;
    ``figures`` replace fields of its :class:`~deltaservo.sim.results.CosimFigures`."""
    from deltaservo.sim.experiments import reference_track
    from deltaservo.sim.results import BitTrueMeta
    from deltaservo.sim.skeleton import make_run

    meta = BitTrueMeta.from_json(record["meta"])
    meta = dataclasses.replace(meta, cosim=dataclasses.replace(meta.cosim, **figures))
    return make_run(
        exp,
        params,
        reference_track(exp, params),
        record["controller"],
        "cosim",
        np.asarray(record["counts"], dtype=np.int64),
        np.asarray(record["u_v"]),
        meta,
    )
