"""The user references in co-simulation (docs/paths.md): a pick-place cycle time and a CSV path
travel to the simulator's process in the job (``"reference"``) and the loop there matches the
model backend sample for sample (Icarus, a few milliseconds; tests/cosim/conftest.py)."""

import dataclasses

import numpy as np
import pytest
from bit_exact import assert_same_loop

from deltaservo.sim import cli
from deltaservo.sim.cosim.closed_loop import run_cosim
from deltaservo.sim.experiments import resolve
from deltaservo.sim.model_loop import HdlModelPort, run_model_with
from deltaservo.sim.params import RobotParams

pytestmark = [pytest.mark.cosim]

PARAMS = RobotParams()


def test_pick_place_with_its_cycle_time_matches_the_model_backend_bit_for_bit(
    tmp_path, cosim_cache, cosim_sim
):
    window_s = 0.003
    exp = resolve("pick-place", PARAMS, cycle_s=1.0)  # not the default: the job must carry it
    cos = run_cosim(
        exp,
        "mdds",
        simulator=cosim_sim,
        duration_s=window_s,
        out_dir=tmp_path,
        cache_dir=cosim_cache,
        pgo=False,
    )
    rate = PARAMS.timing.control_rate_hz
    mod = run_model_with(
        dataclasses.replace(exp, duration_s=window_s),
        "mdds",
        PARAMS,
        fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, rate),
    )
    assert_same_loop(cos, mod)
    assert cos.experiment == "pick-place"
    np.testing.assert_array_equal(cos.theta_ref_rad, mod.theta_ref_rad)
    assert np.any(cos.counts != cos.counts[0])  # the lift has begun: not a trivial agreement


def test_the_cosim_command_runs_a_csv_path_identical_to_the_model_backend(
    tmp_path, cosim_sim, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    t = np.arange(6) * 0.001
    x = 20 * t**2 * 1e3  # mm: from rest at 40 m/s²
    rows = "\n".join(f"{a!r},{b!r},0,-335" for a, b in zip(t.tolist(), x.tolist()))
    (tmp_path / "p.csv").write_text("t_s,x_mm,y_mm,z_mm\n" + rows + "\n")
    argv = ["cosim", "path", "--path", "p.csv", "--sim", cosim_sim, "--duration", "0.001"]
    status = cli.main([*argv, "--compare", "--no-progress", "--out", "out"])
    out = capsys.readouterr().out
    assert status == 0, out
    assert "model backend: identical, sample for sample" in out
    assert (tmp_path / "out" / "path" / "mdds_cosim.csv").is_file()
