"""The model against the Amaranth simulation of ServoCore for the board-safety behaviour: the armed
drive enable, the zeroed command set, the clock watchdog and its lock, the DAC's power-up
sequence and re-init (reads, drive enable, DAC frames/LDACs and PWM pins, clock for clock, through
``test_model.compare``), plus the claims each scenario exists for."""

import random

from test_model import Stimulus, compare

from deltaservo.hdl.dac import init_cycles, init_ldac_cycle
from deltaservo.hdl.model import ServoCoreModel
from deltaservo.hdl.regmap import WRITE_EFFECT_CYCLES
from deltaservo.hdl.safety import ESTOP_RESPONSE_CYCLES
from deltaservo.hdl.top import ServoCore


def _bits(rm, name, word, *fields):
    reg = rm.definition(name)
    return tuple((word & reg.field(f).mask) >> reg.field(f).lsb for f in fields)


def _commit(st, cycle, values):
    c = cycle
    for axis, v in enumerate(values):
        c = st.write(c, "COMMAND", v, axis) + 3
    return st.pulse(c, "commit")


def test_drive_is_off_from_reset_on_after_arm_and_a_fresh_set_and_clear_alone_never_restores_it():
    core, model = ServoCore(n_axes=3), ServoCoreModel(n_axes=3)
    rm = core.regmap
    st = Stimulus(rm)
    c = st.write(1, "WATCHDOG_STROBES", 0)
    c = st.write(c + 3, "PWM_TOP_CYCLES", 300)
    c = _commit(st, init_cycles(3, 0), [8000, -8000, 16000])  # applied (immediate), not armed
    st.read(c + 20, "STATUS")
    arm = st.pulse(c + 40, "arm")
    c = _commit(st, arm + 10, [9000, -9000, 17000])  # the fresh set: drives on
    on_read = st.read(c + 10, "STATUS")
    press = on_read + 1500
    st.estop(press, 0)
    st.estop(press + 30, 1)
    clear = st.pulse(press + 100, "clear_faults")
    c = _commit(st, clear + 10, [1000, 2000, 3000])  # a commit after the clear: still off
    st.read(c + 10, "STATUS")
    arm2 = st.pulse(c + 600, "arm")
    c = _commit(st, arm2 + 10, [-1000, -2000, -3000])
    st.read(c + 10, "STATUS")
    end = c + 2000
    reads, _ = compare(core, model, st, end)
    flags = [_bits(rm, "STATUS", v, "safe", "armed", "drive_enable") for _, _, v in reads]
    assert flags == [(0, 0, 0), (0, 1, 1), (0, 0, 0), (0, 1, 1)]
    ch = model.drive_enable_changes
    assert ch[0] == (0, 0) and [v for _, v in ch] == [0, 1, 0, 1]
    # off in the cycle the e-stop's safe state begins
    assert ch[2][0] == press + ESTOP_RESPONSE_CYCLES
    # nothing reached the DAC while off: only 0 V until the armed set, then 0 V at the fault
    codes = [u.codes for u in model.dac_updates]
    assert codes == [(0, 0, 0), (0, 0, 0), (9000, -9000, 17000), (0, 0, 0), (0, 0, 0), (-1000, -2000, -3000)]


def test_clock_watchdog_trips_with_the_firmware_stopped_from_reset_and_a_lock_keeps_it():
    # 1 MHz clock: the reset WATCHDOG_TIMEOUT_CYCLES (20 ms) is 20000 clocks
    core, model = ServoCore(n_axes=2, clk_hz=1_000_000, output="dac"), ServoCoreModel(2, 1_000_000, "dac")
    rm = core.regmap
    t0 = rm.definition("WATCHDOG_TIMEOUT_CYCLES").reset
    assert t0 == 20_000
    st = Stimulus(rm)
    c = st.pulse(1, "lock_watchdog")
    c = st.write(c + 3, "WATCHDOG_STROBES", 0)  # locked: ignored, flagged
    st.read(c + 3, "WATCHDOG_TIMEOUT_CYCLES")
    st.read(c + 6, "WATCHDOG_STROBES")
    st.read(c + 9, "BUS_ERROR")
    st.read(t0 - 3, "STATUS")
    st.read(t0, "STATUS")
    st.read(t0 + 3, "FAULT_SEQ")
    reads, _ = compare(core, model, st, t0 + 20)
    timeout, strobes, bus_error, before, at, _ = [v for _, _, v in reads]
    assert (timeout, strobes) == (t0, rm.definition("WATCHDOG_STROBES").reset)
    assert _bits(rm, "BUS_ERROR", bus_error, "ro_write") == (1,)
    assert _bits(rm, "STATUS", before, "safe", "watchdog_locked") == (0, 1)
    assert _bits(rm, "STATUS", at, "safe", "fault_watchdog") == (1, 0)  # safe from cycle T


def test_clock_watchdog_restarts_at_each_applied_set():
    core = ServoCore(n_axes=3, watchdog_timeout_cycles=400)
    model = ServoCoreModel(n_axes=3, watchdog_timeout_cycles=400)
    rm = core.regmap
    st = Stimulus(rm)
    c = st.write(1, "WATCHDOG_STROBES", 0)
    c = st.pulse(c + 300, "commit")  # pulse in c + 2, applied in c + 4: trips in c + 4 + 1 + 400
    trip = c + WRITE_EFFECT_CYCLES + 2 + 1 + 400
    st.read(trip - 3, "STATUS")
    st.read(trip, "STATUS")
    reads, _ = compare(core, model, st, trip + 50)
    assert [_bits(rm, "STATUS", v, "safe", "fault_watchdog") for _, _, v in reads] == [(0, 0), (1, 0)]


def test_dac_reinit_sends_the_init_frames_again_and_returns_every_channel_to_0_v():
    core, model = ServoCore(n_axes=3, output="dac"), ServoCoreModel(n_axes=3, output="dac")
    rm = core.regmap
    st = Stimulus(rm)
    c = st.write(1, "WATCHDOG_STROBES", 0)
    c = st.pulse(c + 3, "arm")
    c = _commit(st, c + 3, [5000, -6000, 7000])
    reinit = st.pulse(c + 1200, "dac_reinit")
    end = reinit + init_ldac_cycle(3, 0) + 200
    compare(core, model, st, end)
    codes = [u.codes for u in model.dac_updates]
    assert codes == [(0, 0, 0), (5000, -6000, 7000), (0, 0, 0)]
    assert model.dac_updates[-1].ldac_cycle == reinit + WRITE_EFFECT_CYCLES + 2 + init_ldac_cycle(3, 0)
    assert len(model.dac_frames) == 5 + 3 + 5


def test_random_arm_commit_fault_clear_lock_and_reinit_traffic_matches_amaranth():
    rng = random.Random(1617)
    core = ServoCore(n_axes=3, watchdog_timeout_cycles=1500)
    model = ServoCoreModel(n_axes=3, watchdog_timeout_cycles=1500)
    rm = core.regmap
    st = Stimulus(rm)
    c = st.write(1, "SAMPLE_PERIOD_CYCLES", 700)
    c = st.write(c + 3, "WATCHDOG_STROBES", 3)
    c = st.write(c + 3, "PWM_TOP_CYCLES", 260)
    c = st.write(c + 3, "CONTROL", 1)
    estop = 1
    while c < 14_000:
        c += rng.randint(3, 120)
        r = rng.random()
        if r < 0.3:
            c = _commit(st, c, [rng.randint(-32768, 32767) for _ in range(3)])
        elif r < 0.45:
            c = st.pulse(c, "arm")
        elif r < 0.55:
            c = st.pulse(c, "clear_faults")
        elif r < 0.62:
            estop ^= 1
            st.estop(c, estop)
        elif r < 0.66:
            c = st.pulse(c, "dac_reinit")
        elif r < 0.68:
            c = st.write(c, "WATCHDOG_STROBES", rng.choice([0, 2, 3]))
        elif r < 0.69:
            c = st.pulse(c, "lock_watchdog")
        elif r < 0.72:
            c = st.write(c, "APPLY_DELAY_CYCLES", rng.choice([0, 100, 400]))
        else:
            c = st.read(c, "STATUS")
    compare(core, model, st, c + 500)
    ons = sum(1 for _, v in model.drive_enable_changes if v)
    assert ons >= 3  # the scenario armed and dropped the drive several times


def test_estop_filter_in_the_core_and_the_model_agree_on_random_pulses():
    rng = random.Random(77)
    core = ServoCore(n_axes=3, output="dac", estop_filter_cycles=6)
    model = ServoCoreModel(n_axes=3, output="dac", estop_filter_cycles=6)
    st = Stimulus(core.regmap)
    c = st.write(1, "WATCHDOG_STROBES", 0)
    level, t = 1, c + 10
    while t < 3000:
        t += rng.choice([1, 2, 4, 5, 6, 7, 30])
        level ^= 1
        st.estop(t, level)
    for k in range(40):  # bus actions in cycle order
        if rng.random() < 0.2:
            st.pulse(100 + 75 * k, "clear_faults")
        else:
            st.read(100 + 75 * k, "STATUS")
    reads, _ = compare(core, model, st, 3200)
    assert any(_bits(core.regmap, "STATUS", v, "fault_estop")[0] for _, _, v in reads)


def test_active_low_pwm_pairs_in_the_core_and_the_model_agree_pin_for_pin():
    core = ServoCore(n_axes=3, output="pwm", pwm_active_low=0b110)
    model = ServoCoreModel(n_axes=3, output="pwm", pwm_active_low=0b110)
    st = Stimulus(core.regmap)
    c = st.write(1, "WATCHDOG_STROBES", 0)
    c = st.write(c + 3, "PWM_TOP_CYCLES", 280)
    c = st.write(c + 3, "PWM_CONFIG", 1 | 6 << 8)  # complementary, 6 clocks dead time
    c = st.pulse(c + 3, "arm")
    c = _commit(st, c + 3, [9000, -15000, 30000])
    st.estop(c + 5000, 0)  # the first period at the new top starts within 2500 clocks
    st.estop(c + 5100, 1)
    compare(core, model, st, c + 6000)
    pins = model.pwm_pins(c + 6000)
    assert pins[0] == (0, 0b110, 0b110, 0)  # off levels from reset
    assert any((h & 0b110) != 0b110 for _, h, _, _ in pins)  # the active-low pairs switched
    assert pins[-1][1:3] == (0b110, 0b110)  # and are off after the e-stop
