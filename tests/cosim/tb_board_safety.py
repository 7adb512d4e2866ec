"""cocotb bodies of the board-safety checks on the generated Verilog (run by test_board_safety.py).

They act on the pins only (the core's bus and e-stop inputs; the drive enable, DAC SPI and PWM
outputs, watched in the testbench top ``cosim_tb``), record what they saw into
``cosim_result.json`` and leave every judgement to the pytest side. The SPI monitor measures the
AD5754R interface times (t1 .. t11 of the data sheet's Table 4) from the pin edges, knowing
nothing about the master but the pins.
"""

import json
from pathlib import Path

import cocotb
from cocotb.handle import Force, Release
from cocotb.triggers import Edge, First, ReadOnly, Timer
from cocotb.utils import get_sim_time

from deltaservo.hdl.regmap import build_register_map
from deltaservo.sim.cosim.build import JOB_FILE, RESULT_FILE
from deltaservo.sim.cosim.bus import WishboneMaster
from deltaservo.sim.cosim.tb import Testbench


def _setup(dut):
    job = json.loads(Path(JOB_FILE).read_text())
    b = job["build"]
    rm = build_register_map(
        b["n_axes"],
        b["clk_hz"],
        b["output"],
        sample_rate_hz=b["sample_rate_hz"],
        pwm_frequency_hz=b["pwm_frequency_hz"],
    )
    tb = Testbench(dut, rm.n_axes, rm.clk_hz, rm.has_dac, rm.has_pwm)
    return job, rm, tb, WishboneMaster(tb, rm)


def _done(result):
    Path(RESULT_FILE).write_text(json.dumps(result))


class _EnableWatch:
    """Every change of the drive enable level (``cosim_tb.drive_enable`` = ~``drive_enable_n``)."""

    def __init__(self, dut, tb):
        self.changes = []
        self._dut, self._tb = dut, tb
        cocotb.start_soon(self._run())

    async def _run(self):
        sig = self._dut.drive_enable
        self.initial = str(sig.value)
        while True:
            await Edge(sig)
            self.changes.append([get_sim_time("ps"), str(sig.value)])


class SpiMonitor:
    """Table 4 times (ps) measured from the DAC pins of AD5754R 0: the smallest value of each,
    the label (``div``, set by the test) it was seen under, and the frames' bit counts."""

    KEYS = ("t1", "t2", "t3", "t4", "t5", "t6", "t7", "t8", "t9", "t10", "t11")

    def __init__(self, dut):
        self.dut = dut
        self.label = None
        self.min = {}
        self.bits = []
        self.ldacs = 0
        cocotb.start_soon(self._run())

    def _see(self, key, value_ps):
        if key not in self.min or value_ps < self.min[key][0]:
            self.min[key] = [value_ps, self.label]

    async def _run(self):
        d = self.dut
        pins = (d.dac_sclk, d.dac_sdin, d.dac_sync_n, d.dac_ldac_n)
        prev = [int(p.value) & 1 for p in pins]
        last = {
            "sclk_fall": None,
            "sclk_rise": None,
            "sdin": None,
            "sync_fall": None,
            "sync_rise": None,
            "ldac_fall": None,
        }
        falls = 0
        while True:
            await First(*(Edge(p) for p in pins))
            await ReadOnly()  # every pin that changes in this time step has changed now
            t = get_sim_time("ps")
            sclk, sdin, sync_n, ldac_n = now = [int(p.value) & 1 for p in pins]
            p_sclk, p_sdin, p_sync, p_ldac = prev
            framing = p_sync == 0 and sync_n == 0
            if sync_n == 0 and p_sync == 1:  # a frame begins
                if last["sync_rise"] is not None:
                    self._see("t6", t - last["sync_rise"])
                last["sync_fall"], falls = t, 0
                last["sclk_fall"] = last["sdin"] = None
            if framing and sdin != p_sdin:
                last_fall = last["sclk_fall"]
                if last_fall is not None:
                    self._see("t8", t - last_fall)
                last["sdin"] = t
            if framing and p_sclk == 1 and sclk == 0:  # the DAC samples SDIN
                if falls == 0:
                    self._see("t4", t - last["sync_fall"])
                else:
                    self._see("t1", t - last["sclk_fall"])
                if last["sclk_rise"] is not None and last["sclk_rise"] > last["sync_fall"]:
                    self._see("t2", t - last["sclk_rise"])
                self._see("t7", t - max(last["sdin"] or last["sync_fall"], last["sync_fall"]))
                last["sclk_fall"] = t
                falls += 1
            if framing and p_sclk == 0 and sclk == 1:
                self._see("t3", t - last["sclk_fall"])
                last["sclk_rise"] = t
            if sync_n == 1 and p_sync == 0:  # a frame ends
                if last["sclk_fall"] is not None:
                    self._see("t5", t - last["sclk_fall"])
                self.bits.append(falls)
                last["sync_rise"] = t
            if ldac_n == 0 and p_ldac == 1:
                self._see("t9", t - last["sync_rise"])
                self._see("t10", t - last["sync_rise"])
                last["ldac_fall"] = t
                self.ldacs += 1
            if ldac_n == 1 and p_ldac == 0:
                self._see("t11", t - last["ldac_fall"])
            prev = now


@cocotb.test()
async def no_firmware_from_reset(dut):
    """No bus access at all except status reads around the clock watchdog's timeout."""
    job, _rm, tb, bus = _setup(dut)
    watch = _EnableWatch(dut, tb)
    await Timer(1, "ns")
    during_reset = str(dut.drive_enable.value)
    await tb.start()
    at_zero = str(dut.drive_enable.value)
    t = job["timeout_cycles"]
    before = await bus.read("STATUS", cycle=t - 3)
    at = await bus.read("STATUS", cycle=t)
    after = await bus.read("STATUS", cycle=t + 3)
    await tb.wait_cycle(t + 10)
    _done(
        {
            "during_reset": during_reset,
            "at_cycle_0": at_zero,
            "initial": watch.initial,
            "changes": watch.changes,
            "status": [before, at, after],
            "dac": tb.dac_commands(),
            "stats": tb.dac_stats(),
        }
    )


@cocotb.test()
async def dac_zero_after_reset(dut):
    """+6 V on every channel, then a core reset (``rst`` forced for 4 clocks): the DAC pins."""
    job, rm, tb, bus = _setup(dut)
    await tb.start()
    await tb.wait_cycle(job["init_cycles"])
    await bus.write("WATCHDOG_STROBES", 0)
    await bus.write("TRIGGER", bus.field_value("TRIGGER", arm=1))
    for i in range(rm.n_axes):
        await bus.write("COMMAND", job["code"], i)
    await bus.write("TRIGGER", bus.field_value("TRIGGER", commit=1))
    await tb.wait_cycle(tb.cycle() + job["settle_cycles"])
    before = {"dac": tb.dac_commands(), "stats": tb.dac_stats(), "enable": int(dut.drive_enable.value)}
    reset_at = tb.cycle()
    dut.rst.value = Force(1)
    await tb.wait_cycle(reset_at + 4)
    dut.rst.value = Release()
    await tb.wait_cycle(reset_at + 5)
    enable_after = int(dut.drive_enable.value)
    await tb.wait_cycle(reset_at + 5 + job["init_cycles"])
    _done(
        {
            "before": before,
            "reset_released": reset_at + 4,
            "enable_after_reset": enable_after,
            "after": {
                "dac": tb.dac_commands(),
                "stats": tb.dac_stats(),
                "enable": int(dut.drive_enable.value),
            },
        }
    )


@cocotb.test()
async def dac_timing_sweep(dut):
    """One 3-channel update at every DAC_SCLK_DIV in the job, the SPI pins measured throughout."""
    job, rm, tb, bus = _setup(dut)
    mon = SpiMonitor(dut)
    mon.label = "reset"
    await tb.start()
    await tb.wait_cycle(job["init_cycles"])
    await bus.write("WATCHDOG_STROBES", 0)
    await bus.write("TRIGGER", bus.field_value("TRIGGER", arm=1))
    done = []
    for k, div in enumerate(job["divs"]):
        await bus.write("DAC_SCLK_DIV", div)
        mon.label = div
        for i in range(rm.n_axes):  # alternating bit patterns: SDIN changes at many edges
            await bus.write("COMMAND", (0x5555 if (k + i) % 2 else 0xAAAA) ^ k, i)
        ldacs = mon.ldacs
        await bus.write("TRIGGER", bus.field_value("TRIGGER", commit=1))
        await tb.wait_cycle(tb.cycle() + job["update_cycles"][k])
        if mon.ldacs == ldacs + 1:
            done.append(div)
    await tb.wait_cycle(tb.cycle() + 2)
    _done(
        {
            "min_ps": mon.min,
            "bits": mon.bits,
            "divs_done": done,
            "period_ps": 10**12 // rm.clk_hz,
            "bad_frames": tb.dac_stats()["bad_frames"],
        }
    )


@cocotb.test()
async def no_output_after_clear(dut):
    """arm + set A; e-stop; clear; a commit without arm; arm + set C: drive pin, DAC, PWM."""
    job, _rm, tb, bus = _setup(dut)
    await tb.start()
    await tb.wait_cycle(job["init_cycles"])
    await bus.write("WATCHDOG_STROBES", 0)
    snaps = {}

    async def commit(values, arm=False):
        if arm:
            await bus.write("TRIGGER", bus.field_value("TRIGGER", arm=1))
        for i, v in enumerate(values):
            await bus.write("COMMAND", v & 0xFFFF, i)
        await bus.write("TRIGGER", bus.field_value("TRIGGER", commit=1))

    async def snap(name):
        acc0 = tb.pwm_accumulators()
        await tb.wait_cycle(tb.cycle() + job["window_cycles"])
        snaps[name] = {
            "enable": int(dut.drive_enable.value),
            "dac": tb.dac_commands(),
            "pwm": [b - a for a, b in zip(acc0, tb.pwm_accumulators())],
        }

    await commit(job["a"], arm=True)
    await tb.wait_cycle(tb.cycle() + job["settle_cycles"])
    await snap("armed_a")
    dut.estop_n.value = 0
    await tb.wait_cycle(tb.cycle() + 100)
    await snap("estop")
    dut.estop_n.value = 1
    await tb.wait_cycle(tb.cycle() + 10)
    await bus.write("TRIGGER", bus.field_value("TRIGGER", clear_faults=1))
    status = await bus.read("STATUS")
    await snap("cleared")
    await commit(job["b"])
    await tb.wait_cycle(tb.cycle() + job["settle_cycles"])
    await snap("commit_without_arm")
    await commit(job["c"], arm=True)
    await tb.wait_cycle(tb.cycle() + job["settle_cycles"])
    await snap("armed_c")
    await tb.wait_cycle(tb.cycle() + 2)
    _done({"snaps": snaps, "status_after_clear": status})
