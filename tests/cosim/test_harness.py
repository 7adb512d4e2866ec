"""Open-loop checks of the co-simulation harness itself (Icarus; a few seconds each).

Expectations come from the cores' documented contracts, not from a run: the decoder latency
``3 + max(filter, 1)`` (hdl/quadrature.py), the immediate-mode commit path (hdl/command.py: commit
pulse t -> applied t + 2; the pulse WRITE_EFFECT_CYCLES after the TRIGGER write), the top's
applied -> DAC start of 2 clocks (hdl/top.py) and the DAC's ``start_to_ldac_cycles`` (hdl/dac.py).
"""

import pytest

from deltaservo.hdl.dac import init_cycles, init_ldac_cycle, start_to_ldac_cycles
from deltaservo.hdl.regmap import WRITE_EFFECT_CYCLES
from deltaservo.sim.cosim.build import BuildConfig, build

pytestmark = [pytest.mark.cosim]


@pytest.fixture(scope="module")
def icarus_dac(cosim_cache):
    return build(BuildConfig(output="dac", simulator="icarus"), cosim_cache)


def test_dac_receiver_shows_each_committed_set_after_one_ldac_at_the_documented_cycle(icarus_dac, tmp_path):
    res = icarus_dac.run(
        "tb_open_loop",
        tmp_path,
        {"seed": 7, "sets": 4, "start_cycle": init_cycles(3, 0) + 20, "settle_cycles": 300},
        testcase="dac_commits",
    )
    first, *recs = res["records"]
    # after reset: the two init frames (range, power-up), the power-up wait, then 0 V on every
    # channel with one LDAC
    assert first["dac"] == [0, 0, 0]
    assert first["stats"] == {
        "ldac_count": 1,
        "ldac_cycle": init_ldac_cycle(3, 0),
        "frames": 2 + 3,
        "bad_frames": 0,
    }
    for i, r in enumerate(recs, start=1):
        assert r["dac"] == r["commands"]
        assert r["stats"]["ldac_count"] == 1 + i
        assert r["stats"]["frames"] == 5 + 3 * i and r["stats"]["bad_frames"] == 0
        # TRIGGER write in n -> pulse n + WRITE_EFFECT_CYCLES = p -> applied p + 2 -> DAC start p + 4
        assert r["stats"]["ldac_cycle"] == r["commit_cycle"] + WRITE_EFFECT_CYCLES + 4 + start_to_ldac_cycles(
            3, 0
        )


@pytest.mark.parametrize("filter_cycles,phase", [(3, 0), (0, 2)])
def test_encoder_emulator_snapshot_equals_target_at_every_strobe(icarus_dac, tmp_path, filter_cycles, phase):
    window, period = 500, 2000
    latency = 3 + max(filter_cycles, 1)
    job = {
        "seed": 11 + filter_cycles,
        "phase": phase,
        "period_cycles": period,
        "window_cycles": window,
        "filter_cycles": filter_cycles,
        "guard": latency,
        "windows": 40,
        "max_delta": (window - latency) // max(filter_cycles, 1) - 1,
    }
    res = icarus_dac.run("tb_open_loop", tmp_path, job, testcase="encoder_snapshots")
    wins, per = res["windows"], period // window
    assert res["emulator"] == wins[-1]["targets"]
    assert len(res["reads"]) == job["windows"] // per - 1
    for r in res["reads"]:
        n = r["k"] * per  # the strobe on boundary n latched the count reached in window n - 1
        assert r["seq"] == r["k"] + 1
        assert r["position"] == wins[n - 1]["targets"]
        for axis in range(3):
            # every edge cycle scheduled before boundary n, from the window specs
            edges = []
            for j, w in enumerate(wins[:n]):
                spec = w["spec"][axis]
                if spec:
                    prev = wins[j - 1]["targets"][axis] if j else 0
                    first, spacing = spec
                    edges += [first + e * spacing for e in range(abs(w["targets"][axis] - prev))]
            t_n = res["t0"] + n * window
            assert r["age"][axis] == t_n - edges[-1] - latency
            assert r["period"][axis] == edges[-1] - edges[-2]


def test_pwm_high_time_over_whole_periods_equals_the_compare_of_the_duty_fraction(cosim_cache, tmp_path):
    from math import floor

    from deltaservo.hdl.formats import pwm_duty_fraction
    from deltaservo.hdl.regmap import build_register_map

    b = build(BuildConfig(output="pwm", simulator="icarus"), cosim_cache)
    sets = [[0, 32767, -32768], [16384, -16384, 1], [-1, 12345, -23456], [100, -7, 32000]]
    periods = 4
    top = build_register_map(3, b.config.clk_hz, "pwm").definition("PWM_TOP_CYCLES").reset
    # a new duty reaches the pins within 3·top + 2 clocks (hdl/pwm.py); the bus adds a few
    res = b.run(
        "tb_open_loop",
        tmp_path,
        {"sets": sets, "periods": periods, "settle_cycles": 3 * top + 10},
        testcase="pwm_duty",
    )
    assert res["top"] == top
    for r in res["records"]:
        assert r["window_cycles"] == periods * 2 * top
        for cmd, high in zip(r["commands"], r["high_cycles"]):
            duty, direction = pwm_duty_fraction(cmd)
            # compare c = floor(duty·top), high 2·c clocks per period, counted -1 per clock with DIR 1
            assert high == (-1 if direction else 1) * periods * 2 * floor(duty * top)
            assert abs(abs(high) / r["window_cycles"] - duty) < 1 / top
