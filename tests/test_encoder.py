"""Encoder edges at their physical times (sim/encoder.py): crossings against independent oracles
(closed forms for linear motion, a brute-force scan of the count along the curve, a finer
integration of the plant), imperfections against their closed-form edge pattern, and the
decoder's minimum edge spacing as a checked limit."""

import math
import random

import pytest

from deltaservo.firmware_model.timebase import QUADRATURE_STATES, EncoderTooFastError
from deltaservo.sim.encoder import AxisEncoder, EncoderModel, edge_cycles, edge_events, hermite_theta
from deltaservo.sim.params import RobotParams
from deltaservo.sim.plant import DeltaPlant

PARAMS = RobotParams()
CPR = PARAMS.counts_per_rad
H = PARAMS.plant_step_s
CYCLES = 5000  # 50 MHz / 10 kHz
IDEAL = EncoderModel.from_params(PARAMS)


def _linear(y0_counts, counts_per_step):
    """(θ0, ω, θ1) of motion at constant speed from y0 moving ``counts_per_step`` in one step."""
    th0 = y0_counts / CPR
    return th0, counts_per_step / CPR / H, th0 + counts_per_step / CPR


def test_ideal_count_is_the_plants_floor_of_theta_times_counts_per_rad_plus_offset():
    rng = random.Random(1)
    plant_params = PARAMS
    for _ in range(200):
        th = rng.uniform(-1.5, 1.5)
        offset = rng.randint(-(10**6), 10**6)
        plant = DeltaPlant(plant_params, theta0_rad=(th, 0.0, 0.0), encoder_offset_counts=(offset, 0, 0))
        assert EncoderModel.from_params(plant_params, offset).count(th) == plant.encoder_counts()[0]


def test_linear_motion_crosses_each_count_at_its_closed_form_time():
    th0, w, th1 = _linear(10.3, 2.5)  # counts 10 -> 12: lines 11 at s = 0.28, 12 at s = 0.68
    got = IDEAL.crossings(th0, w, th1, w, H)
    assert [c for _, c in got] == [11, 12]
    assert [s for s, _ in got] == pytest.approx([0.28, 0.68], abs=1e-9)
    th0, w, th1 = _linear(10.3, -1.5)  # down to 8.8: leaves 10 at y = 10 (s = 0.2), 9 at y = 9
    got = IDEAL.crossings(th0, w, th1, w, H)
    assert [c for _, c in got] == [9, 8]
    assert [s for s, _ in got] == pytest.approx([0.2, 1.3 / 1.5], abs=1e-9)


def _scan(model, th0, w0, th1, w1, n=4000):
    """Oracle: the count along the Hermite curve sampled at n + 1 points; (s, count) at changes."""
    out, prev = [], model.count(th0)
    for i in range(1, n + 1):
        s = i / n
        c = model.count(th1 if i == n else hermite_theta(s, th0, w0, th1, w1, H))
        while c != prev:  # one count per edge: a sample may pass several close edges
            prev += 1 if c > prev else -1
            out.append((s, prev))
    return out


@pytest.mark.parametrize(
    "model", [IDEAL, EncoderModel(CPR, 8000, 3, 10.0, 0.05, 1.0)], ids=["ideal", "imperfect"]
)
def test_crossings_walk_one_count_at_a_time_and_agree_with_a_scan_of_the_curve(model):
    rng = random.Random(7)
    for _ in range(60):
        y0 = rng.uniform(-50, 50)
        th0 = y0 / CPR
        w0 = rng.uniform(-4, 4) / CPR / H
        w1 = rng.uniform(-4, 4) / CPR / H  # includes reversals inside the step
        th1 = th0 + rng.uniform(-3, 3) / CPR
        got = model.crossings(th0, w0, th1, w1, H)
        want = _scan(model, th0, w0, th1, w1)
        assert [c for _, c in got] == [c for _, c in want]
        for (s_got, _), (s_want, _) in zip(got, want):
            assert s_want - 1 / 4000 - 1e-9 <= s_got <= s_want + 1e-9
        assert (got[-1][1] if got else model.count(th0)) == model.count(th1)


def test_a_reversal_inside_a_step_gives_two_edges_and_no_net_count():
    # y from 10.9 up past 11 and back to 10.8: the decoder sees 11 then 10
    got = IDEAL.crossings(10.9 / CPR, 2 / CPR / H, 10.8 / CPR, -2 / CPR / H, H)
    assert [c for _, c in got] == [11, 10]
    assert 0 < got[0][0] < got[1][0] < 1


def _fine_path_crossings(theta0, omega0, u_v, axis, fine):
    """Oracle: crossings of integer counts on a ``fine``-times finer integration of the plant from
    the same state with the same voltage, by bisection on each sub-step's Hermite curve."""
    rate = PARAMS.timing.plant_rate_hz * fine
    fp = DeltaPlant(
        PARAMS.with_overrides({"timing": {"plant_rate_hz": rate}}), theta0_rad=theta0, omega0_rad_s=omega0
    )
    hs = 1.0 / rate
    out = []
    th_a, om_a = theta0[axis], omega0[axis]
    for i in range(fine):
        fp.advance(u_v, 1)
        th_b, om_b = float(fp.theta_rad[axis]), float(fp.omega_rad_s[axis])

        def y(s, th_a=th_a, om_a=om_a, th_b=th_b, om_b=om_b):
            return CPR * hermite_theta(s, th_a, om_a, th_b, om_b, hs)

        ya, yb = CPR * th_a, CPR * th_b
        for m in range(math.floor(ya) + 1, math.floor(yb) + 1):  # this test moves upward only
            lo, hi = 0.0, 1.0
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if y(mid) >= m else (mid, hi)
            out.append(((i + hi) / fine, m))
        th_a, om_a = th_b, om_b
    return out


def test_edge_times_from_plant_step_end_states_are_within_a_thousandth_of_a_step_of_a_finer_integration():
    # the hardest case for the interpolation: a saturated +10 V start from rest (the step
    # experiment's acceleration phase), through the first 30 ms; measured max about 3e-4 of a step
    # at the first step out of rest (docs/experiments.md), 1e-6 afterwards
    plant = DeltaPlant(PARAMS)
    worst = 0.0
    n_edges = 0
    for n in range(300):
        th0, om0 = tuple(plant.theta_rad), tuple(plant.omega_rad_s)
        plant.advance((10.0, 0.0, 0.0), 1)
        if n % 10:
            continue
        got = IDEAL.crossings(th0[0], om0[0], plant.theta_rad[0], plant.omega_rad_s[0], H)
        want = _fine_path_crossings(th0, om0, (10.0, 0.0, 0.0), 0, 10)  # 100 kHz, the plant's limit
        assert [c for _, c in got] == [c for _, c in want]
        n_edges += len(got)
        worst = max([worst] + [abs(a - b) for (a, _), (b, _) in zip(got, want)])
    assert n_edges > 500
    assert worst < 1e-3


def test_edge_events_are_the_crossing_times_rounded_up_to_the_clock_inside_the_window():
    crossings = [(0.0, 1), (1e-6, 2), (0.5, 3), (0.5 + 1e-9, 4), (1.0, 5)]
    ev = edge_events(crossings, 1000, CYCLES)
    assert [c for c, _, _ in ev] == [1001, 1001, 3500, 3501, 6000]
    assert [(a, b) for _, a, b in ev] == [QUADRATURE_STATES[c % 4] for _, c in crossings]


def test_the_ideal_schedule_is_a_pure_function_of_the_crossing_times():
    # two different motions with the same crossing times give the same events
    th0, w, th1 = _linear(10.5, 1.0)  # crosses 11 at s = 0.5
    a = AxisEncoder(IDEAL, 3).window(0, CYCLES, th0, w, th1, w, H)
    th0b = 10.75 / CPR
    b = AxisEncoder(IDEAL, 3).window(0, CYCLES, th0b, 0.5 / CPR / H, 11.25 / CPR, 0.5 / CPR / H, H)
    assert a == b == [(2500, 11)]
    assert edge_cycles([(0.5, 11)], 0, CYCLES) == a


def test_edges_closer_than_the_filter_are_a_one_line_error_within_and_across_windows():
    enc = AxisEncoder(IDEAL, 3, axis=2)
    th0, w, th1 = _linear(0.5, 1600)  # 3.1 cycles per count: fits
    assert len(enc.window(0, CYCLES, th0, w, th1, w, H)) == 1600
    th0, w, th1 = _linear(0.5, 1700)  # 2.9 cycles per count
    with pytest.raises(
        EncoderTooFastError,
        match=r"^axis 2: encoder edges at cycles \d+ and \d+, closer "
        r"than the 3 cycles .* filter_cycles=3 ",
    ) as exc:
        AxisEncoder(IDEAL, 3, axis=2).window(0, CYCLES, th0, w, th1, w, H)
    assert "\n" not in str(exc.value)
    # an edge at the very end of one window and one at the start of the next
    enc = AxisEncoder(IDEAL, 3)
    th0, w, th1 = _linear(0.5, 0.5000001)  # crosses 1 at s = 0.9999998: cycle 5000
    enc.window(0, CYCLES, th0, w, th1, w, H)
    assert enc.last_edge_cycle == CYCLES
    th0, w, th1 = _linear(1.9999999, 1.0)  # crosses 2 at s = 1e-7: cycle 5001
    with pytest.raises(EncoderTooFastError, match="cycles 5000 and 5001"):
        enc.window(CYCLES, CYCLES, th0, w, th1, w, H)


def _pattern(model, n_counts=40):
    """Edge positions (in counts of y) at constant speed: crossings of a linear sweep."""
    th0, w, th1 = _linear(0.001, n_counts)
    return [(0.001 + s * n_counts, c) for s, c in model.crossings(th0, w, th1, w, H)]


def test_phase_and_duty_errors_give_the_quadrature_state_widths_of_their_closed_form():
    phase, duty = 10.0, 0.05
    model = EncoderModel(CPR, 8000, 0, phase, duty, 0.0)
    edges = _pattern(model)
    # widths of the states entered: count % 4 = 1 (A high, B low) ... from the edge pattern
    width = {1: 1 + phase / 90, 2: 1 - phase / 90 + 4 * duty, 3: 1 + phase / 90, 0: 1 - phase / 90 - 4 * duty}
    for (y_a, c), (y_b, _) in zip(edges, edges[1:]):
        assert y_b - y_a == pytest.approx(width[c % 4], abs=1e-7)
    # channel A high for (1/2 + duty) of a line period, B lags A by 90° + phase
    rises_a = [y for y, c in edges if c % 4 == 1]
    falls_a = [y for y, c in edges if c % 4 == 3]
    rises_b = [y for y, c in edges if c % 4 == 2]
    assert falls_a[0] - rises_a[0] == pytest.approx(4 * (0.5 + duty))
    assert (rises_b[0] - rises_a[0]) * 90 == pytest.approx(90 + phase)


def test_once_per_rev_error_moves_the_lines_by_its_amplitude_a_quarter_turn_in():
    n_rev = 8000
    model = EncoderModel(CPR, n_rev, 0, 0.0, 0.0, 1.5)
    # at y = N/4 the disc reads y + 1.5: the line of count 2001 lies at y = 2001 - 1.5 (to first order)
    assert model.count(1999.49 / CPR) == 2000
    assert model.count(1999.51 / CPR) == 2001
    # at y = 0 and N/2 the error vanishes
    assert model.count(-0.01 / CPR) == -1 and model.count(0.01 / CPR) == 0
    assert model.count(3999.99 / CPR) == 3999 and model.count(4000.01 / CPR) == 4000


def test_the_imperfect_encoder_still_counts_the_same_motion_over_a_revolution():
    model = EncoderModel.from_params(
        PARAMS.with_overrides(
            {"encoder": {"phase_error_deg": 15, "duty_error": 0.05, "once_per_rev_error_counts": 2.0}}
        )
    )
    for y in (0.5, 123.4, 7999.5, -3000.2):
        assert abs(model.count(y / CPR) - math.floor(y)) <= 3
    assert model.count(8000.5 / CPR) - model.count(0.5 / CPR) == 8000


# --- [encoder] imperfection parameters ----------------------------------------------------------


def test_imperfections_default_to_an_ideal_encoder():
    e = PARAMS.encoder
    assert (e.phase_error_deg, e.duty_error, e.once_per_rev_error_counts) == (0.0, 0.0, 0.0)


_STATE = (
    "encoder.{k} must be small enough to leave every quadrature state >= 10° wide "
    "(90 - |phase_error_deg| - 360·|duty_error| = {w}), not {v}"
)


@pytest.mark.parametrize(
    "values, message",
    [
        ({"phase_error_deg": -90.5}, "encoder.phase_error_deg must be a number in [-90, 90], not -90.5"),
        ({"phase_error_deg": "10"}, "encoder.phase_error_deg must be a number in [-90, 90], not '10'"),
        ({"phase_error_deg": True}, "encoder.phase_error_deg must be a number in [-90, 90], not True"),
        ({"duty_error": 0.3}, "encoder.duty_error must be a number in [-0.25, 0.25], not 0.3"),
        (
            {"duty_error": float("nan")},
            "encoder.duty_error must be a finite number in [-0.25, 0.25], not nan",
        ),
        ({"phase_error_deg": 85}, _STATE.format(k="phase_error_deg", w=5, v=85)),
        ({"duty_error": 0.25}, _STATE.format(k="duty_error", w=0, v=0.25)),
        ({"phase_error_deg": 60, "duty_error": -0.1}, _STATE.format(k="duty_error", w=-6, v=-0.1)),
        (
            {"quadrature": 2, "duty_error": 0.01},
            "encoder.duty_error must be 0 unless quadrature = 4, not 0.01",
        ),
        (
            {"once_per_rev_error_counts": 700},
            "encoder.once_per_rev_error_counts must be within ±636.62 (lines_per_rev·quadrature/4π), not 700",
        ),
    ],
)
def test_a_bad_imperfection_is_a_one_line_error_naming_its_key(values, message):
    from deltaservo.sim.params import ParamsError

    with pytest.raises(ParamsError) as exc:
        PARAMS.with_overrides({"encoder": values})
    assert str(exc.value) == message


def test_the_widest_imperfections_leave_a_10_degree_state_and_are_accepted():
    for values in (
        {"phase_error_deg": 80},
        {"duty_error": -2 / 9},
        {"phase_error_deg": -44, "duty_error": 0.1},
    ):
        e = PARAMS.with_overrides({"encoder": values}).encoder
        assert 90 - abs(e.phase_error_deg) - 360 * abs(e.duty_error) == pytest.approx(10)


def test_imperfections_load_from_toml(tmp_path):
    from deltaservo.sim.params import load_params

    path = tmp_path / "robot.toml"
    path.write_text("[encoder]\nphase_error_deg = 10\nduty_error = 0.05\nonce_per_rev_error_counts = 1\n")
    e = load_params(path).encoder
    assert (e.phase_error_deg, e.duty_error, e.once_per_rev_error_counts) == (10.0, 0.05, 1.0)
    assert isinstance(e.phase_error_deg, float)


def test_edges_split_into_emulator_runs_of_one_direction_and_one_spacing():
    from deltaservo.sim.cosim.encoder_driver import split_runs

    edges = [(10, 5), (20, 6), (30, 7), (35, 8), (40, 7), (45, 6), (60, 5)]
    assert split_runs(edges, 4) == [(10, 10, 30, 7), (35, 1, 35, 8), (40, 5, 45, 6), (60, 1, 60, 5)]
    # a reversal at the first edge: the run's direction is the one into its first edge
    assert split_runs([(10, 5), (20, 4)], 4) == [(10, 1, 10, 5), (20, 1, 20, 4)]
    assert split_runs([], 3) == []


class _EmulatorTb:
    """Python model of the testbench's encoder emulators (tb_top.py's always block): a window
    written in the middle of cycle w is taken on the clock edge ending w; an edge at cycle X
    (``cycle + 1 == next``) is taken on the edge ending X - 1."""

    def __init__(self, n_axes):
        self.now = 0
        self.loads = {}  # cycle -> windows
        self.n = n_axes

    async def wait_cycle(self, cycle):
        assert cycle >= self.now
        self.now = cycle

    def load_encoders(self, windows):
        assert self.now not in self.loads
        self.loads[self.now] = list(windows)

    def edges(self, end):
        cur, tgt, nxt, sp = [0] * self.n, [0] * self.n, [None] * self.n, [0] * self.n
        out = [[] for _ in range(self.n)]
        for c in range(end):
            for a, w in enumerate(self.loads.get(c, [None] * self.n)):
                if w is not None:
                    tgt[a], nxt[a], sp[a] = w.target, w.first_cycle, w.spacing_cycles
            for a in range(self.n):
                if cur[a] != tgt[a] and nxt[a] == c + 1:
                    cur[a] += 1 if tgt[a] > cur[a] else -1
                    nxt[a] += sp[a]
                    out[a].append((c + 1, cur[a]))
        return out


def test_the_edge_loader_reproduces_every_edge_on_the_emulator_model():
    import asyncio

    from deltaservo.sim.cosim.encoder_driver import EdgeLoader

    rng = random.Random(3)
    home = (100, -7, 0)
    tb = _EmulatorTb(3)
    loader = EdgeLoader(tb, home)
    counts = list(home)
    want = [[], [], []]
    for n in range(50):
        t_n = n * CYCLES
        asyncio.run(tb.wait_cycle(t_n))
        for a in range(3):
            k = rng.choice([0, 0, 1, 2, 5, 40])
            cycles = sorted(rng.sample(range(1, CYCLES + 1), k))
            edges = []
            for cyc in cycles:
                counts[a] += rng.choice([1, 1, 1, -1])
                edges.append((t_n + cyc, counts[a]))
            loader.add(a, edges)
            want[a] += [(c, v - home[a]) for c, v in edges]
        asyncio.run(loader.run_until(t_n, t_n + CYCLES))
    assert tb.edges(50 * CYCLES + 1) == want
    assert loader.wakes < sum(map(len, want))


def test_a_robot_faster_than_the_decoder_filter_stops_the_model_backend_with_a_one_line_error():
    import dataclasses

    from deltaservo.sim.experiments import EXPERIMENTS
    from deltaservo.sim.model_loop import HdlModelPort, run_model_with

    # FILTER_CYCLES = 255: edges must be 255 clocks apart; the saturated step moves a joint about
    # 30 counts per plant step (166 clocks apart) soon after t = 0.1 s
    exp = dataclasses.replace(EXPERIMENTS["step"], duration_s=0.125)
    with pytest.raises(
        EncoderTooFastError,
        match=r"^axis \d: encoder edges at cycles \d+ and \d+, closer "
        r"than the 255 cycles .* filter_cycles=255 ",
    ) as exc:
        run_model_with(
            exp,
            "mdds",
            PARAMS,
            filter_cycles=255,
            fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, PARAMS.timing.control_rate_hz),
        )
    assert "\n" not in str(exc.value)
