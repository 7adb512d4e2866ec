"""Ad5754Master against an independent model of the AD5754R's serial interface (datasheet facts).

The receiver below knows only the chip: it shifts SDIN in on falling SCLK edges while SYNC is low,
decodes a 24-bit frame {R/W̄, 0, REG[2:0], A[2:0], D[15:0]} when SYNC rises, keeps input registers,
copies them to the outputs when LDAC falls, and converts output codes to volts in the ±10 V range
(two's complement coding). Expected frame words are written out by hand from the datasheet.
"""

import random

import pytest
from amaranth_trace import run_trace, sample

from deltaservo.hdl.dac import (
    TABLE4_MIN_NS,
    Ad5754Master,
    DacConfigError,
    DacTimingError,
    dac_timing,
    init_cycles,
    init_ldac_cycle,
    start_to_ldac_cycles,
)

PINS = ("sclk", "sdin", "sync_n", "ldac_n", "busy", "done")

# Hand-assembled from the datasheet bit fields (REG at DB21..19, A at DB18..16).
RANGE_ALL_PM10V = 0b0_0_001_100 << 16 | 0b100  # output range select, all DACs, ±10 V
POWER_ABCD_REF = 0b0_0_010_000 << 16 | 0b1_1111  # PUref, PUd, PUc, PUb, PUa


def run_dac(n_cycles, stimulus=None, **kwargs):
    """Run the master from reset; ``stimulus(cycle) -> {input: value}``; return per-cycle pins."""
    dut = Ad5754Master(**kwargs)
    return run_trace(
        dut,
        n_cycles,
        stimulus or (lambda cycle: {}),
        lambda ctx: sample(ctx, dut, PINS),
        clock_period_s=20e-9,
    )


class Ad5754rModel:
    """What an AD5754R sees on its pins, one sample per FPGA clock."""

    def __init__(self):
        self.shift = []
        self.frames = []  # (cycle SYNC rose, 24-bit word)
        self.bad_frames = []  # (cycle, bit count) of frames that were not 24 bits
        self.input_reg = [0] * 4
        self.dac_reg = [0] * 4
        self.range_code = [0] * 4  # power-on: 0 V to +5 V
        self.powered = [False] * 4  # power-on: all channels powered down
        self.ref_powered = False
        self.ldac_falls = []
        self.output_changes = []  # (cycle, volts tuple)
        self._prev = None

    @staticmethod
    def _chans(addr):
        return range(4) if addr == 0b100 else [addr] if addr < 4 else []

    def _decode(self, word):
        rw, zero = word >> 23 & 1, word >> 22 & 1
        reg, addr, value = word >> 19 & 0b111, word >> 16 & 0b111, word & 0xFFFF
        assert rw == 0 and zero == 0, f"not a write frame: {word:#08x}"
        for ch in self._chans(addr):
            if reg == 0b000:
                self.input_reg[ch] = value
            elif reg == 0b001:
                self.range_code[ch] = value & 0b111
        if reg == 0b010:
            self.powered = [bool(value >> ch & 1) for ch in range(4)]
            self.ref_powered = bool(value >> 4 & 1)

    def volts(self):
        out = []
        for ch in range(4):
            if not self.powered[ch] or self.range_code[ch] != 0b100:
                out.append(None)  # powered down or not in the ±10 V range
            else:
                code = self.dac_reg[ch]
                signed_code = code - 0x10000 if code & 0x8000 else code
                out.append(10.0 * signed_code / 32768)
        return tuple(out)

    def sample(self, cycle, pins):
        before = self.volts()
        prev = self._prev
        if prev is not None:
            if prev["sync_n"] == 1 and pins["sync_n"] == 0:
                self.shift = []
            falling = prev["sclk"] == 1 and pins["sclk"] == 0
            if falling and pins["sync_n"] == 0 and prev["sync_n"] == 0:
                self.shift.append(prev["sdin"])  # level present up to the edge
            if prev["sync_n"] == 0 and pins["sync_n"] == 1:
                if len(self.shift) == 24:
                    word = int("".join(map(str, self.shift)), 2)
                    self.frames.append((cycle, word))
                    self._decode(word)
                else:
                    self.bad_frames.append((cycle, len(self.shift)))
            if prev["ldac_n"] == 1 and pins["ldac_n"] == 0:
                self.ldac_falls.append(cycle)
                self.dac_reg = list(self.input_reg)
        after = self.volts()
        if after != before:
            self.output_changes.append((cycle, after))
        self._prev = pins


def receive(trace):
    model = Ad5754rModel()
    for cycle, pins in enumerate(trace):
        model.sample(cycle, pins)
    return model


def first(trace, name, value, start=0):
    return next(c for c in range(start, len(trace)) if trace[c][name] == value)


def to_u16(code):
    return code & 0xFFFF


# --- init --------------------------------------------------------------------------------------
T = dac_timing(50_000_000)  # the clock of run_dac (20 ns)
G, W = T.gap_extra_halves, T.power_up_cycles
CLK_NS = 20


def frame_cycles(h):
    """Hand-derived: 48 SCLK half periods with SYNC low, then 2 + G more with SYNC high."""
    return (50 + G) * h


def test_gap_and_power_up_wait_follow_from_the_data_sheet_at_50_mhz():
    # t6 100 ns, t10 130 ns: SYNC high >= 7 clocks of 20 ns at H = 1, so G = 5; 10 µs = 500 clocks
    assert (G, W, T.div_min) == (5, 500, 0)


def test_init_sets_range_powers_up_waits_10_us_then_loads_0_v_on_every_channel():
    h = 1
    ldac = init_ldac_cycle(4, 0)
    trace = run_dac(ldac + 20)
    model = receive(trace)
    words = [w for _, w in model.frames]
    assert words == [RANGE_ALL_PM10V, POWER_ABCD_REF] + [ch << 16 for ch in range(4)]
    assert model.bad_frames == []
    assert model.range_code == [0b100] * 4 and model.powered == [True] * 4 and model.ref_powered
    # one LDAC, at least 10 µs after the power-up frame took effect (its SYNC rise)
    assert model.ldac_falls == [ldac]
    power_rise = model.frames[1][0]
    assert (ldac - power_rise) * CLK_NS >= 10_000
    assert ldac == 1 + 2 * frame_cycles(h) + W + 4 * frame_cycles(h)
    assert model.volts() == (0.0, 0.0, 0.0, 0.0)


def test_a_channel_holding_a_code_is_back_at_0_v_after_reinit():
    h = 1
    t0 = init_cycles(4, 0) + 3
    reinit = t0 + start_to_ldac_cycles(4, 0) + h + 5

    def stimulus(c):
        return {"codes": [12000, -5000, 1, 2], "start": int(c == t0), "reinit": int(c == reinit)}

    trace = run_dac(reinit + init_ldac_cycle(4, 0) + 10, stimulus)
    model = receive(trace)
    changes = [v for _, v in model.output_changes]
    assert changes[-2][0] == pytest.approx(10.0 * 12000 / 32768)
    assert changes[-1] == (0.0, 0.0, 0.0, 0.0)
    assert model.ldac_falls[-1] == reinit + init_ldac_cycle(4, 0)
    words = [w for _, w in model.frames]
    assert words[-6:] == [RANGE_ALL_PM10V, POWER_ABCD_REF] + [ch << 16 for ch in range(4)]


def test_busy_is_high_from_reset_until_init_ends_then_low():
    h = 2
    end = init_cycles(4, h - 1)
    trace = run_dac(end + 10, stimulus=lambda c: {"sclk_div": h - 1})
    assert end == 1 + 2 * frame_cycles(h) + W + 4 * frame_cycles(h) + h
    assert all(trace[c]["busy"] for c in range(end))
    assert not any(trace[c]["busy"] for c in range(end, end + 10))
    assert [c for c, t in enumerate(trace) if t["done"]] == [end]


def test_init_without_internal_reference_leaves_pu_ref_clear_and_powers_only_driven_channels():
    trace = run_dac(130, n_channels=2, internal_reference=False)
    model = receive(trace)
    assert [w for _, w in model.frames] == [RANGE_ALL_PM10V, 0b0_0_010_000 << 16 | 0b0_0011]
    assert model.powered == [True, True, False, False] and not model.ref_powered


# --- updates -----------------------------------------------------------------------------------
INIT_END = init_cycles(4, 0)


def stim_start_at(cycle0, codes, sclk_div=0, later=None):
    """Start once at ``cycle0`` with ``codes``; ``later`` = (cycle, codes) changes codes after."""

    def stimulus(cycle):
        out = {"sclk_div": sclk_div, "start": int(cycle == cycle0)}
        if cycle == 0:
            out["codes"] = codes
        if later is not None and cycle == later[0]:
            out["codes"] = later[1]
        return out

    return stimulus


def test_all_codes_reach_input_registers_and_outputs_change_only_at_ldac_all_at_once():
    rng = random.Random(5754)
    codes = [rng.randrange(-32768, 32768) for _ in range(4)]
    codes[0], codes[1] = -32768, 32767  # both ends of the two's complement range
    t0 = INIT_END + 9
    trace = run_dac(t0 + 4 * frame_cycles(1) + 10, stim_start_at(t0, codes))
    model = receive(trace)
    data_frames = model.frames[6:]
    assert [w for _, w in data_frames] == [ch << 16 | to_u16(code) for ch, code in enumerate(codes)]
    assert len(model.ldac_falls) == 2
    ldac = model.ldac_falls[1]
    assert all(cycle < ldac for cycle, _ in data_frames)  # every frame in before LDAC
    changes = [(c, v) for c, v in model.output_changes if c > t0]
    # One change of all four outputs, in the LDAC cycle, to code * 10 V / 2**15.
    assert changes == [(ldac, tuple(10.0 * code / 32768 for code in codes))]
    assert changes[0][1][0] == -10.0 and changes[0][1][1] == pytest.approx(10.0 - 10.0 / 32768)


@pytest.mark.parametrize("sclk_div", [0, 1, 4])
def test_frame_timing_scales_with_sclk_div_and_meets_every_table_4_minimum(sclk_div):
    h = sclk_div + 1
    t0 = init_cycles(4, sclk_div)
    trace = run_dac(
        t0 + 1 + 4 * frame_cycles(h) + 3 * h, stim_start_at(t0, [0x1234, -2, 77, -30000], sclk_div)
    )
    sclk = [t["sclk"] for t in trace]
    sync_n = [t["sync_n"] for t in trace]
    sdin = [t["sdin"] for t in trace]
    # Every SCLK level lasts exactly H clocks while SYNC is low.
    edges = [c for c in range(1, len(trace)) if sclk[c] != sclk[c - 1]]
    assert all(b - a == h for a, b in zip(edges, edges[1:]) if sync_n[a] == 0 and sync_n[b - 1] == 0)
    assert sclk[0] == 1 and all(sclk[c] for c in range(len(trace)) if sync_n[c])  # idles high
    # SDIN never changes at a falling SCLK edge (stable H clocks before and after it).
    falls = [c for c in edges if sclk[c] == 0]
    for c in falls:
        assert sdin[c - h : c + h] == [sdin[c]] * (2 * h)
    # Each frame: SYNC low 48·H clocks, H before the first fall, H after the 24th.
    sync_falls = [c for c in range(1, len(trace)) if sync_n[c - 1] == 1 and sync_n[c] == 0]
    sync_rises = [c for c in range(1, len(trace)) if sync_n[c - 1] == 0 and sync_n[c] == 1]
    assert sync_falls[0] == 1 and len(sync_falls) == len(sync_rises) == 10
    for fall, rise in zip(sync_falls, sync_rises):
        frame_falls = [c for c in falls if fall < c < rise]
        assert len(frame_falls) == 24
        assert frame_falls[0] - fall == h and rise - frame_falls[-1] == h and rise - fall == 48 * h
    gaps = [nxt - rise for rise, nxt in zip(sync_rises, sync_falls[1:])]
    # within a sequence (2 + G)·H; the power-up wait after the init frames; LDAC and the start later
    gap = (2 + G) * h
    assert gaps[0] == gaps[2] == gaps[3] == gaps[4] == gaps[6] == gaps[7] == gaps[8] == gap
    assert gaps[1] == gap + W
    # LDAC: low for H clocks, falling (2 + G)·H after the last SYNC rise; done in the cycle it rises.
    ldac_n = [t["ldac_n"] for t in trace]
    low = [c for c in range(t0, len(trace)) if ldac_n[c] == 0]
    assert low == list(range(sync_rises[-1] + gap, sync_rises[-1] + gap + h))
    assert [c for c, t in enumerate(trace) if t["done"]][-1] == low[-1] + 1
    # the data-sheet minimums, in ns, from these pin times
    got = {
        "t1": 2 * h,
        "t2": h,
        "t3": h,
        "t4": h,
        "t5": h,
        "t6": min(gaps),
        "t7": h,
        "t8": h,
        "t9": gap,
        "t10": gap,
        "t11": len(low),
    }
    for key, (need_ns, _) in TABLE4_MIN_NS.items():
        assert got[key] * CLK_NS >= need_ns, key


@pytest.mark.parametrize("n_channels, sclk_div", [(4, 0), (3, 1), (1, 2)])
def test_start_to_ldac_latency_is_one_plus_a_frame_per_channel(n_channels, sclk_div):
    h = sclk_div + 1
    t0 = init_cycles(n_channels, sclk_div) + 5
    expected = 1 + n_channels * frame_cycles(h)  # register stage + n frames
    assert expected == start_to_ldac_cycles(n_channels, sclk_div)
    trace = run_dac(
        t0 + expected + 2 * h + 2,
        stim_start_at(t0, list(range(1, n_channels + 1)), sclk_div),
        n_channels=n_channels,
    )
    assert first(trace, "sync_n", 0, t0) == t0 + 1
    assert first(trace, "ldac_n", 0, t0) - t0 == expected
    done = [c for c, t in enumerate(trace) if t["done"] and c > t0]
    assert done == [t0 + expected + h]
    assert all(trace[c]["busy"] for c in range(t0 + 1, done[0])) and not trace[done[0]]["busy"]
    model = receive(trace)
    assert [w >> 16 for _, w in model.frames[2 + n_channels :]] == list(range(n_channels))  # A, B, ...


def test_codes_are_sampled_at_start_and_later_changes_do_not_leak_into_the_update():
    t0 = INIT_END
    trace = run_dac(
        t0 + 4 * frame_cycles(1) + 10,
        stim_start_at(t0, [100, 200, 300, 400], later=(t0 + 1, [-1, -2, -3, -4])),
    )
    model = receive(trace)
    assert [w & 0xFFFF for _, w in model.frames[6:]] == [100, 200, 300, 400]


def test_start_during_init_is_ignored():
    trace = run_dac(INIT_END + 20, stim_start_at(37, [11, -11, 22, -22]))
    model = receive(trace)
    assert [w & 0xFFFF for _, w in model.frames[2:]] == [0, 0, 0, 0]  # only the init's 0 V
    assert len(model.ldac_falls) == 1


def test_start_while_an_update_runs_is_ignored():
    t0 = INIT_END + 1

    def stimulus(cycle):
        out = {
            "start": int(cycle in (t0, t0 + 50)),
            "codes": [1, 2, 3, 4] if cycle < t0 + 50 else [9, 9, 9, 9],
        }
        return out

    trace = run_dac(t0 + 2 * 4 * frame_cycles(1) + 20, stimulus)
    model = receive(trace)
    assert len(model.frames) == 2 + 4 + 4 and len(model.ldac_falls) == 2
    assert [w & 0xFFFF for _, w in model.frames[6:]] == [1, 2, 3, 4]


def test_back_to_back_starts_each_give_one_ldac_with_their_own_codes():
    t0 = INIT_END + 1
    period = start_to_ldac_cycles(4, 0) + 1  # start .. done, then the next start in the done cycle

    def stimulus(cycle):
        k, phase = divmod(cycle - t0, period)
        if cycle >= t0 and phase == 0 and k < 3:
            return {"start": 1, "codes": [k, -k, 1000 * k, -1000 * k]}
        return {"start": 0}

    trace = run_dac(t0 + 3 * period + 5, stimulus)
    model = receive(trace)
    assert [c for c, t in enumerate(trace) if t["done"] and c > t0] == [
        t0 + period * (k + 1) for k in range(3)
    ]
    assert len(model.ldac_falls) == 1 + 3
    assert model.output_changes[-1][1] == tuple(10.0 * c / 32768 for c in [2, -2, 2000, -2000])


@pytest.mark.parametrize("bad", [0, 5, -1, 2.0, True, "4"])
def test_constructor_rejects_channel_counts_the_chip_does_not_have(bad):
    with pytest.raises(DacConfigError, match=r"^n_channels must be an integer in 1\.\.4, not "):
        Ad5754Master(bad)
    assert issubclass(DacConfigError, ValueError)


def test_a_sync_gap_too_short_for_t6_is_a_one_line_build_error_naming_it():
    with pytest.raises(
        DacTimingError,
        match=r"^AD5754R t6 \(minimum SYNC high time\) needs >= 100 ns, "
        r"the master gives 40 ns at clk_hz=50000000, DAC_SCLK_DIV=0$",
    ):
        Ad5754Master(gap_extra_halves=0)


@pytest.mark.parametrize("clk_hz", [12_000_000, 50_000_000, 100_000_000, 200_000_000])
def test_every_sclk_div_meets_table_4_at_every_clock_and_slow_divs_are_clamped(clk_hz):
    t = dac_timing(clk_hz)
    for div in range(256):
        for key, got in t.pin_times_ns(div).items():
            assert got >= TABLE4_MIN_NS[key][0], (div, key)
    # 100 MHz: t1 33 ns needs 2·H >= 4 clocks, so DAC_SCLK_DIV 0 runs as 1 (25 MHz)
    if clk_hz == 100_000_000:
        assert t.div_min == 1 and t.half_cycles(0) == 2
