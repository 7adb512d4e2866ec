"""Firmware model: bus by register name, the control interrupt's transactions and cycles (by hand),
missed deadlines provoked and reported, reference sources; run against the bit-true FPGA model."""

from types import SimpleNamespace

import pytest

from deltaservo.dsp import mdds, qmdds
from deltaservo.dsp.control import Reference
from deltaservo.dsp.fixed import SQ
from deltaservo.dsp.measure import Measurement, QBackDiff
from deltaservo.dsp.target import C28X_150MHZ, CycleCounter
from deltaservo.firmware_model.bus import Bus, BusError, drive
from deltaservo.firmware_model.interrupt import (
    AxisController,
    DeadlineMissedError,
    FirmwareError,
    ServoFirmware,
)
from deltaservo.firmware_model.reference import HostLink, ReferenceError, StoredReference, StreamedReference
from deltaservo.firmware_model.timebase import TimeBase
from deltaservo.hdl.formats import volts_to_command
from deltaservo.hdl.model import ServoCoreModel
from deltaservo.hdl.regmap import build_register_map


class FakeLaw:
    """A stand-in with the fixed-point law interface over a float law: counts in, SQ1.15 out."""

    uses_velocity = True

    def __init__(self, law_module, params, counts_per_rad=1000.0, cycles=400):
        self.law, self.params, self.cpr, self.cycles = law_module, params, counts_per_rad, cycles

    def initial_state(self):
        return self.law.initial_state(self.params)

    def step(self, state, meas, ref):
        m = Measurement(meas.position / self.cpr, meas.velocity / (self.cpr * self.params.h_s))
        state, u = self.law.step(self.params, state, m, ref)
        return state, volts_to_command(u)

    def step_cycles(self, target):
        return self.cycles

    def reference(self, theta_rad, omega_rad_s=0.0, alpha_rad_s2=0.0):
        return Reference(theta_rad, omega_rad_s, alpha_rad_s2)


class RecordingEstimator(QBackDiff):
    """backdiff that also reads EDGE_AGE_CYCLES and records every word it is handed."""

    def __init__(self):
        super().__init__()
        object.__setattr__(self, "registers", ("POSITION", "EDGE_AGE_CYCLES"))
        object.__setattr__(self, "seen", [])

    def step(self, state, counts, edge_age):
        self.seen.append((counts, edge_age))
        return super().step(state, counts)


RM = build_register_map(3, output="dac")
MDDS = mdds.MddsParams(c1_1_s=20.0, b_bar=-100.0, a_1_s=53.5, h_s=1e-3)


def make_firmware(target=C28X_150MHZ, cycles=400, reference=None, estimator=QBackDiff, **kw):
    # step_cycles: the whole axis (estimator and law) costs ``cycles``
    axes = [
        AxisController.at_rest(FakeLaw(mdds, MDDS, cycles=cycles), estimator(), 0, step_cycles=cycles)
        for _ in range(3)
    ]
    ref = reference or StoredReference([(Reference(0.0),) * 3] * 20)
    return ServoFirmware(RM, TimeBase(dsp_clock_hz=target.clock_hz), target, axes, ref, **kw)


def run_strobes(fw, n):
    model = ServoCoreModel(3, RM.clk_hz, "dac")

    def access(tx):
        if tx.kind == "read":
            return model.read(tx.fpga_cycle, tx.address)
        model.write(tx.fpga_cycle, tx.address, tx.value)

    enable_cycle = drive(fw.configure(0), access)
    model.advance(enable_cycle + 1)
    fw.timebase = fw.timebase.with_t0(model.next_strobe_cycle())
    return model, [drive(fw.interrupt(k), access) for k in range(n)], access


# -- bus ----------------------------------------------------------------------------------------


def test_bus_resolves_names_through_the_register_map():
    bus = Bus(RM, TimeBase(), CycleCounter(C28X_150MHZ), 0)
    assert bus.read("POSITION", axis=2).address == RM.address("POSITION", 2)
    assert bus.write("COMMAND", -1, axis=1).value == 0xFFFF  # SQ1.15 two's complement
    assert [t.label for t in bus.log] == ["POSITION_2", "COMMAND_1"]


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda b: b.read("NOPE"), r"^no register 'NOPE' with axis=None in the register map$"),
        (lambda b: b.read("POSITION"), r"^no register 'POSITION' with axis=None"),
        (lambda b: b.write("SEQ", 1), r"^SEQ is read-only; the firmware never writes it$"),
        (
            lambda b: b.write("COMMAND", 70000, axis=0),
            r"^value for COMMAND_0 must be in -32768..65535, not 70000$",
        ),
        (
            lambda b: b.write("WATCHDOG_STROBES", -1),
            r"^value for WATCHDOG_STROBES must be in 0..65535, not -1$",
        ),
        (lambda b: b.pack("TRIGGER", commit=2), r"^field TRIGGER.commit must be in 0..1, not 2$"),
    ],
)
def test_bus_refuses_bad_names_and_values_with_one_line(call, message):
    bus = Bus(RM, TimeBase(), CycleCounter(C28X_150MHZ), 0)
    with pytest.raises(BusError, match=message):
        call(bus)


def test_back_to_back_accesses_stall_to_the_three_cycle_wishbone_slot():
    bus = Bus(RM, TimeBase(), CycleCounter(C28X_150MHZ), 1000)
    a, b = bus.read("SEQ"), bus.read("STATUS")
    # read at DSP 0 -> FPGA 1000; its data is back at the end of its ack cycle 1002, i.e. at the
    # start of 1003 = DSP 3·3 - 2 = 7 (the access itself costs 5), so the second read starts at
    # DSP 7 -> ceil(7/3) = 3 -> FPGA 1003, the first free slot.
    assert (a.fpga_cycle, b.fpga_cycle) == (1000, 1003)
    assert (a.dsp_cycle, b.dsp_cycle) == (0, 7)
    w1, w2 = bus.write("COMMAND", 0, axis=0), bus.write("COMMAND", 0, axis=1)
    assert w2.fpga_cycle - w1.fpga_cycle == 3 and w2.stall_dsp_cycles > 0


# -- the interrupt --------------------------------------------------------------------------------


def test_interrupt_issues_the_snapshot_reads_then_commands_then_one_commit():
    fw = make_firmware()
    _model, (r,), _ = run_strobes(fw, 1)
    names = [t.label for t in r.transactions]
    assert names == [
        "SEQ",
        "STATUS",
        "POSITION_0",
        "POSITION_1",
        "POSITION_2",
        "ENC_ERRORS_0",
        "ENC_ERRORS_1",
        "ENC_ERRORS_2",
        "COMMAND_0",
        "COMMAND_1",
        "COMMAND_2",
        "TRIGGER",
    ]
    trig = RM.definition("TRIGGER")
    assert r.transactions[-1].value == trig.field("irq_ack").mask | trig.field("commit").mask
    assert r.seq == 1 and r.misses == []
    assert all(tx.address == RM.address(tx.name, tx.axis) for tx in r.transactions)


def test_interrupt_reads_exactly_the_registers_the_estimator_declares_and_hands_it_their_words():
    fw = make_firmware(estimator=RecordingEstimator, home_counts=(10, -20, 30))
    model = ServoCoreModel(3, RM.clk_hz, "dac")
    for axis, counts in enumerate((5, -7, 0)):  # walk the encoders (x4: one count per edge)
        for n in range(abs(counts)):
            step = (n + 1) * (1 if counts > 0 else -1)
            model.set_encoder(axis, 200 + 300 * n, *[(0, 0), (1, 0), (1, 1), (0, 1)][step % 4], 0)
    read = {}

    def access(tx):
        if tx.kind == "read":
            read[tx.label] = model.read(tx.fpga_cycle, tx.address)
            return read[tx.label]
        model.write(tx.fpga_cycle, tx.address, tx.value)

    drive(fw.configure(0), access)
    model.advance(20_000)
    fw.timebase = fw.timebase.with_t0(model.next_strobe_cycle())
    r = drive(fw.interrupt(0), access)
    assert [t.label for t in r.transactions][:8] == [
        "SEQ",
        "STATUS",
        "POSITION_0",
        "POSITION_1",
        "POSITION_2",
        "EDGE_AGE_CYCLES_0",
        "EDGE_AGE_CYCLES_1",
        "EDGE_AGE_CYCLES_2",
    ]
    for i, ctl in enumerate(fw.controllers):
        word = read[f"POSITION_{i}"]
        homed = (10, -20, 30)[i] + (word - (1 << 32) if word >> 31 else word)
        assert ctl.estimator.seen == [(homed, read[f"EDGE_AGE_CYCLES_{i}"])]
        assert r.counts[i] == homed
    assert r.counts[:2] != (10, -20)  # the encoders did move
    assert read["EDGE_AGE_CYCLES_2"] > read["EDGE_AGE_CYCLES_0"]  # axis 2 never had an edge


@pytest.mark.parametrize(
    "registers, message",
    [
        (("EDGE_AGE_CYCLES",), r"^axis 0 estimator 'backdiff' must read POSITION, not only EDGE_AGE_CYCLES$"),
        (
            ("POSITION", "SEQ"),
            r"^axis 0 estimator 'backdiff' reads 'SEQ', not a per-axis register of the map$",
        ),
    ],
)
def test_estimator_declaring_registers_the_firmware_cannot_serve_is_refused(registers, message):
    class Odd(QBackDiff):
        def __init__(self):
            super().__init__()
            object.__setattr__(self, "registers", registers)

    with pytest.raises(FirmwareError, match=message):
        make_firmware(estimator=Odd)


def test_interrupt_cycles_follow_the_target_costs_by_hand():
    # C28x: isr_entry 14, xbus_read 5, xbus_write 4, load 1, branch 4, isr_exit 8; 3 DSP/FPGA.
    # FPGA cycle m after the irq is DSP cycle 3·m - 2. 8 reads from DSP 14 (FPGA +5): each waits
    # for its data, back at the start of FPGA m + 3 (3 FPGA cycles = 9 DSP cycles): the first at
    # 3·8 - 2 = 22, the last at 22 + 7·9 = 85; stored reference: 3 axes x 3 words = 9 loads -> 94;
    # 3 steps x 400 -> 1294; writes: the first at 1294 (FPGA +432), then each in the next 3-cycle
    # slot m = 435, 438, 441 (DSP 3·m - 2) -> last write at 1321 + 4 = 1325; isr_exit -> 1333.
    fw = make_firmware()
    _model, (r,), _ = run_strobes(fw, 1)
    assert r.dsp_cycles == 1333
    irq = fw.timebase.irq_cycle(0)
    assert [t.fpga_cycle - irq for t in r.transactions] == [5, 8, 11, 14, 17, 20, 23, 26, 432, 435, 438, 441]
    assert r.cpu_load == pytest.approx(1333 / 150_000)


def test_commit_feeds_the_watchdog_in_the_fpga_model():
    fw = make_firmware(watchdog_strobes=2)
    model, results, access = run_strobes(fw, 8)
    assert all(not r.misses for r in results)
    status = access(SimpleNamespace(kind="read", fpga_cycle=model.now + 2, address=RM.address("STATUS")))
    st = RM.definition("STATUS")
    assert status & st.field("fault_watchdog").mask == 0 and status & st.field("drive_enable").mask


def test_commit_after_the_apply_point_is_recorded_and_the_fpga_counts_it_late():
    fw = make_firmware(apply_delay_cycles=300)  # the commit comes at ≈ 430 cycles
    model, results, access = run_strobes(fw, 3)
    assert [m.kind for r in results for m in r.misses] == ["late_commit"] * 3
    late = access(
        SimpleNamespace(kind="read", fpga_cycle=model.now + 2, address=RM.address("LATE_COMMIT_COUNT"))
    )
    assert late == 3


def test_interrupt_still_running_at_the_next_strobe_is_an_overrun():
    fw = make_firmware(cycles=60_000)  # 3 x 60 000 DSP cycles = 60 000 FPGA cycles > 50 000
    _, results, _ = run_strobes(fw, 2)
    assert "overrun" in [m.kind for m in results[0].misses]
    assert results[1].start_cycle == results[0].end_cycle  # the next one waits for it


def test_strict_firmware_raises_on_the_first_missed_deadline():
    fw = make_firmware(apply_delay_cycles=300, strict=True)
    with pytest.raises(DeadlineMissedError, match=r"^strobe 0: late_commit: commit written in cycle"):
        run_strobes(fw, 1)


def test_slow_target_bus_misses_the_apply_point():
    slow = C28X_150MHZ.with_costs(name="slow-xintf", xbus_read=1000, xbus_write=1000)
    fw = make_firmware(target=slow)
    _, (r,), _ = run_strobes(fw, 1)
    assert [m.kind for m in r.misses] == ["late_commit"]


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"apply_delay_cycles": 50_000}, r"^apply_delay_cycles must be an integer in 0..49999, not 50000$"),
        ({"watchdog_strobes": -1}, r"^watchdog_strobes must be an integer in 0..65535, not -1$"),
    ],
)
def test_bad_firmware_parameters_are_refused(kw, message):
    with pytest.raises(FirmwareError, match=message):
        make_firmware(**kw)


def test_three_axis_mdds_interrupt_fits_3000_dsp_cycles():
    law = qmdds.coefficients(MDDS, 63_662.0, SQ(1, 15), 10.0)
    per_step = law.step_cycles(C28X_150MHZ) + QBackDiff().step_cycles(C28X_150MHZ)
    fw = make_firmware(cycles=per_step)
    _, (r,), _ = run_strobes(fw, 1)
    assert r.dsp_cycles <= 3000, f"{r.dsp_cycles} DSP cycles ({per_step} per controller step)"


# -- reference sources -----------------------------------------------------------------------------


def test_streamed_reference_underruns_on_a_slow_link_and_holds_the_last_sample():
    samples = [(Reference(k * 1.0),) * 3 for k in range(10)]
    link = HostLink(bit_rate_bps=1e5, preload_samples=1)  # 3·3·40 bits = 3.6 ms per 1 ms sample
    src = StreamedReference(samples, link)
    bus = Bus(RM, TimeBase(), CycleCounter(C28X_150MHZ), 0)
    got = [src.take(k, bus, k * 1e-3)[0].theta_rad for k in range(5)]
    # sample i arrives at i·3.6 ms: sample 0 at 0, sample 1 at 3.6 ms
    assert got == [0.0, 0.0, 0.0, 0.0, 1.0]
    assert src.underruns == [1, 2, 3]


def test_fast_link_never_underruns_and_costs_one_load_per_word():
    samples = [(Reference(0.0),) * 3] * 5
    src = StreamedReference(samples, HostLink())
    bus = Bus(RM, TimeBase(), CycleCounter(C28X_150MHZ), 0)
    for k in range(5):
        src.take(k, bus, k * 1e-3)
    assert src.underruns == [] and bus.counter.counts == {"branch": 5, "load": 45}


def test_bad_link_parameters_are_refused():
    with pytest.raises(ReferenceError, match=r"^bit_rate_bps must be > 0, not 0$"):
        HostLink(bit_rate_bps=0)
    with pytest.raises(ReferenceError, match=r"^reference table must hold at least one sample"):
        StoredReference([])
