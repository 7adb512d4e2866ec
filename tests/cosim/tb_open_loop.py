"""cocotb test bodies of the open-loop harness checks (run by test_harness.py through the runner).

Each body drives the testbench, records what it saw into ``cosim_result.json`` and leaves every
judgement to the pytest side, which holds the independent expectations.
"""

import json
import random
from pathlib import Path

import cocotb

from deltaservo.hdl.regmap import WRITE_EFFECT_CYCLES, build_register_map
from deltaservo.sim.cosim.build import JOB_FILE, RESULT_FILE
from deltaservo.sim.cosim.bus import WishboneMaster
from deltaservo.sim.cosim.tb import EncoderWindow, Testbench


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


@cocotb.test()
async def encoder_snapshots(dut):
    """Random encoder windows between strobes; every strobe's snapshot is read back."""
    job, rm, tb, bus = _setup(dut)
    await tb.start(resting_counts=[job["phase"]] * rm.n_axes)
    period, window, filt = job["period_cycles"], job["window_cycles"], job["filter_cycles"]
    for i in range(rm.n_axes):
        await bus.write("FILTER_CYCLES", filt, i)
    await bus.write("SAMPLE_PERIOD_CYCLES", period)
    enable = bus.free_cycle
    await bus.write("CONTROL", 1, cycle=enable)
    t0 = enable + WRITE_EFFECT_CYCLES  # first strobe: the first cycle enable reads 1
    rng = random.Random(job["seed"])
    counts = [0] * rm.n_axes
    windows, reads = [], []
    per = period // window
    for n in range(job["windows"]):
        t_n = t0 + n * window
        await tb.wait_cycle(t_n)
        if n % per == 0 and n:
            k = n // per
            reads.append({"k": k, "seq": None, "position": [], "age": [], "period": []})
        spec = []
        for i in range(rm.n_axes):
            delta = rng.randint(-job["max_delta"], job["max_delta"])
            target = counts[i] + delta
            if delta:
                spacing = (window - job["guard"]) // abs(delta)
                spec.append(EncoderWindow(target, t_n + spacing, spacing))
            else:
                spec.append(None)
            counts[i] = target
        tb.load_encoders(spec)
        windows.append(
            {
                "t": t_n,
                "targets": list(counts),
                "spec": [[w.first_cycle, w.spacing_cycles] if w else None for w in spec],
            }
        )
        if n % per == 0 and n:
            r = reads[-1]
            r["seq"] = await bus.read("SEQ", cycle=t_n + 1)  # snapshot readable from t_n + 1
            for i in range(rm.n_axes):
                r["position"].append(await bus.read("POSITION", i))
                r["age"].append(await bus.read("EDGE_AGE_CYCLES", i))
                r["period"].append(await bus.read("EDGE_PERIOD_CYCLES", i))
    await tb.wait_cycle(t0 + job["windows"] * window)  # the last window's edges are all out
    _done(
        {
            "t0": t0,
            "windows": windows,
            "reads": reads,
            "emulator": [tb.encoder_count(i) for i in range(rm.n_axes)],
        }
    )


@cocotb.test()
async def dac_commits(dut):
    """Command sets committed in immediate mode; the DAC model's registers after each LDAC."""
    job, rm, tb, bus = _setup(dut)
    await tb.start()
    rng = random.Random(job["seed"])
    sets = [[-32768] * rm.n_axes, [32767] * rm.n_axes]
    sets += [[rng.randint(-32768, 32767) for _ in range(rm.n_axes)] for _ in range(job["sets"])]
    records = []
    await tb.wait_cycle(job["start_cycle"])  # after the DAC's init sequence
    await bus.write("TRIGGER", bus.field_value("TRIGGER", arm=1))  # drives on with the first set
    records.append({"dac": tb.dac_commands(), "stats": tb.dac_stats()})
    for cmds in sets:
        for i, c in enumerate(cmds):
            await bus.write("COMMAND", c & 0xFFFF, i)
        commit = bus.free_cycle
        await bus.write("TRIGGER", bus.field_value("TRIGGER", commit=1), cycle=commit)
        await tb.wait_cycle(commit + job["settle_cycles"])
        records.append(
            {"commands": cmds, "commit_cycle": commit, "dac": tb.dac_commands(), "stats": tb.dac_stats()}
        )
    await tb.wait_cycle(tb.cycle() + 2)
    _done({"records": records})


@cocotb.test()
async def pwm_duty(dut):
    """Command sets committed in immediate mode; the PWM accumulators over whole periods."""
    job, _rm, tb, bus = _setup(dut)
    await tb.start()
    records = []
    top = await bus.read("PWM_TOP_CYCLES")
    await bus.write("TRIGGER", bus.field_value("TRIGGER", arm=1))  # drives on with the first set
    window = job["periods"] * 2 * top
    for cmds in job["sets"]:
        for i, c in enumerate(cmds):
            await bus.write("COMMAND", c & 0xFFFF, i)
        commit = bus.free_cycle
        await bus.write("TRIGGER", bus.field_value("TRIGGER", commit=1), cycle=commit)
        start = commit + job["settle_cycles"]
        await tb.wait_cycle(start)
        acc0 = tb.pwm_accumulators()
        await tb.wait_cycle(start + window)
        acc1 = tb.pwm_accumulators()
        records.append(
            {"commands": cmds, "window_cycles": window, "high_cycles": [b - a for a, b in zip(acc0, acc1)]}
        )
    await tb.wait_cycle(tb.cycle() + 2)
    _done({"top": top, "records": records})
