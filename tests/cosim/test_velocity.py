"""The velocity estimators in co-simulation: the estimator named on the host reaches the firmware
model in the simulator's process (through the job), which reads the registers it declares
(EDGE_AGE_CYCLES, ENC_STATUS), and the closed loop with ``mt`` / ``mtdiff`` and imperfect
encoders is the model backend's, sample for sample (counts, commands, plant voltages, DSP
cycles), on Icarus (short windows: mtdiff through ``run_cosim``, mt through the CLI) and on
Verilator (the long tier, both).

Cost: the Icarus windows are a few strobes; the Verilator ones reuse the long tier's build."""

import csv
import dataclasses
import json

import numpy as np
import pytest
from bit_exact import assert_same_loop

from deltaservo.sim import cli
from deltaservo.sim.cosim.closed_loop import CosimJobError, run_cosim
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import run_model
from deltaservo.sim.params import load_params

pytestmark = [pytest.mark.cosim]

#: the issue's imperfect encoder (phase error 10°, duty error 5 %, 1 count once per revolution)
IMPERFECT = "[encoder]\nphase_error_deg = 10\nduty_error = 0.05\nonce_per_rev_error_counts = 1.0\n"
#: the Icarus windows (3 strobes) and the Verilator one (50 strobes of the 4 Hz path)
SHORT_WINDOW_S = 0.003
LONG_WINDOW_S = 0.05


@pytest.fixture
def imperfect(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text(IMPERFECT)
    return path


def _model(name, window_s, config, estimator):
    exp = dataclasses.replace(EXPERIMENTS[name], duration_s=window_s)
    return run_model(exp, "mdds", load_params(config), estimator=estimator)


@pytest.mark.parametrize(
    "estimator, window_s",
    [
        pytest.param("mtdiff", SHORT_WINDOW_S, id="mtdiff-short"),
        pytest.param("mtdiff", LONG_WINDOW_S, marks=pytest.mark.cosim_long, id="mtdiff-long"),
        pytest.param("mt", LONG_WINDOW_S, marks=pytest.mark.cosim_long, id="mt-long"),
    ],
)
def test_mt_estimators_with_imperfect_encoders_match_the_model_backend_bit_for_bit(
    estimator, window_s, imperfect, tmp_path, cosim_cache, cosim_sim
):
    cos = run_cosim(
        "trajectory-fast",
        "mdds",
        simulator=cosim_sim,
        duration_s=window_s,
        config=str(imperfect),
        out_dir=tmp_path / "cosim",
        cache_dir=cosim_cache,
        pgo=False,
        estimator=estimator,
    )
    mod = _model("trajectory-fast", window_s, imperfect, estimator)
    assert_same_loop(cos, mod)
    assert cos.meta.cosim.irq_low_at_isr == []
    assert cos.meta.fpga_faults.enc_errors == mod.meta.fpga_faults.enc_errors == [0, 0, 0]
    # not a trivial agreement: the robot moved, and with backdiff the commands would differ
    assert np.any(cos.counts != cos.counts[0])
    backdiff = _model("trajectory-fast", window_s, imperfect, "backdiff")
    assert not np.array_equal(cos.u_v, backdiff.u_v)


def test_cosim_cli_runs_mt_in_the_simulator_records_it_and_matches_the_model_backend(
    imperfect, tmp_path, cosim_cache, cosim_sim, monkeypatch, capsys
):
    monkeypatch.setenv("DELTASERVO_COSIM_CACHE", str(cosim_cache))
    out, name = tmp_path / "out", "trajectory-fast"
    args = ["cosim", name, "--sim", cosim_sim, "--duration", str(SHORT_WINDOW_S), "--velocity", "mt"]
    args += ["--config", str(imperfect), "--compare", "--keep-logs", "--no-progress", "--out", str(out)]
    assert cli.main(args) == 0  # --compare: 1 if the model backend (run with mt) differs
    text = capsys.readouterr().out
    assert "(velocity mt)" in text and "model backend: identical, sample for sample" in text
    rows = list(csv.reader((out / name / "mdds_cosim.csv").read_text().splitlines()))
    assert rows[0][-1] == "velocity" and {r[-1] for r in rows[1:]} == {"mt"}
    job = json.loads((out / name / "logs" / "cosim_job.json").read_text())
    result = json.loads((out / name / "logs" / "cosim_result.json").read_text())
    assert job["velocity"] == "mt" and result["velocity"] == ["mt"]
    # the commands are mt's, not backdiff's (u_v_j columns, as the CSV writes them)
    cols = [rows[0].index(f"u_v_{j}") for j in (1, 2, 3)]
    u_cosim = [[r[c] for c in cols] for r in rows[1:]]
    backdiff = _model(name, SHORT_WINDOW_S, imperfect, "backdiff")
    assert u_cosim != [[f"{u:.6f}" for u in row] for row in backdiff.u_v]


def test_run_cosim_refuses_an_unknown_estimator_in_one_line_before_building(tmp_path):
    with pytest.raises(
        CosimJobError, match=r"^--velocity must be one of backdiff, mt, mtdiff, not 'nosuch'$"
    ):
        run_cosim(
            "step",
            "mdds",
            duration_s=0.002,
            out_dir=tmp_path,
            cache_dir=tmp_path / "cache",
            estimator="nosuch",
        )
    assert not (tmp_path / "cache").exists()


def test_a_job_without_an_estimator_is_refused_in_the_simulators_process():
    from deltaservo.sim.cosim.build import BuildConfig
    from deltaservo.sim.cosim.closed_loop import loop_setup

    build = dataclasses.asdict(BuildConfig(output="dac", sample_rate_hz=1000.0))
    job = {"experiment": "step", "controller": "mdds", "duration_s": 0.002, "build": build}
    with pytest.raises(CosimJobError, match=r"^the job names no velocity estimator \(its 'velocity' key\)$"):
        loop_setup(job)
    assert loop_setup(job | {"velocity": "mtdiff"}).axes[0].estimator.name == "mtdiff"
