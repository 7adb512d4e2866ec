"""``--backend sil``: the generated C firmware, compiled for the host, in place of the Python laws.

The oracle is the model backend itself (same firmware model, FPGA model, plant, timing): every
command word of every interrupt must be identical, sample for sample. The runs are shortened to
0.25 s (250 strobes, through the step at 0.1 s and the start of the trajectory) for speed; the
full runs are in docs/firmware-c.md. A generator with a deliberately wrong rounding must fail the
same comparison, so the comparison can fail.
"""

from __future__ import annotations

import dataclasses
import shutil

import pytest

from deltaservo.dsp import cgen
from deltaservo.sim import cli
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import run_model
from deltaservo.sim.params import RobotParams
from deltaservo.sim.sil import run_sil

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="needs a host C compiler (cc)")

DURATION_S = 0.25


def _short(name):
    return dataclasses.replace(EXPERIMENTS[name], duration_s=DURATION_S)


@pytest.fixture(scope="module")
def model_runs():
    cache = {}

    def get(exp, ctrl):
        if (exp, ctrl) not in cache:
            cache[exp, ctrl] = run_model(_short(exp), ctrl, RobotParams())
        return cache[exp, ctrl]

    return get


@pytest.mark.parametrize("controller", ["mdds", "pid-tuned"])
@pytest.mark.parametrize("experiment", ["step", "trajectory"])
def test_sil_command_words_identical_to_model_backend_sample_for_sample(
    tmp_path, monkeypatch, model_runs, experiment, controller
):
    monkeypatch.setenv("DELTASERVO_SIL_CACHE", str(tmp_path))
    model = model_runs(experiment, controller)
    sil = run_sil(_short(experiment), controller, RobotParams())
    assert sil.backend == "sil"
    n = int(round(DURATION_S * RobotParams().timing.control_rate_hz))
    assert len(model.meta.isr_commands) == len(sil.meta.isr_commands) == n
    assert sum(any(c) for c in model.meta.isr_commands if c) > n // 2  # the laws are working
    for k, (a, b) in enumerate(zip(model.meta.isr_commands, sil.meta.isr_commands)):
        assert a == b, f"strobe {k}: model {a}, sil {b}"
    assert (model.counts == sil.counts).all()


def test_a_generator_rounding_toward_zero_is_caught_by_the_comparison(tmp_path, monkeypatch, model_runs):
    """C's own ``/`` (toward zero) instead of the model's floor shift: a classic port bug."""
    monkeypatch.setenv("DELTASERVO_SIL_CACHE", str(tmp_path))
    floor = cgen.floor_shift_src

    def toward_zero(a, n, wide, nonneg):
        return floor(a, n, wide, nonneg) if wide or nonneg else f"({a} / INT64_C({1 << n}))"

    monkeypatch.setattr(cgen, "floor_shift_src", toward_zero)
    model = model_runs("step", "mdds")
    sil = run_sil(_short("step"), "mdds", RobotParams())
    differ = [k for k, (a, b) in enumerate(zip(model.meta.isr_commands, sil.meta.isr_commands)) if a != b]
    assert differ, "a wrong rounding went unnoticed"


@pytest.mark.parametrize(
    "args, words",
    [
        (["--controller", "tdc"], ["tdc", "no fixed-point implementation"]),
        (["--controller", "nosuch"], ["unknown controller", "nosuch"]),
        (["--controller", "mdds", "--velocity", "mt"], ["--velocity mt", "sil"]),
    ],
    ids=["inexpressible", "unknown", "estimator-not-translated"],
)
def test_sil_refuses_what_the_generator_cannot_run_in_one_line_and_writes_nothing(
    tmp_path, capsys, args, words
):
    out = tmp_path / "out"
    assert cli.main(["experiment", "step", "--backend", "sil", *args, "--no-plots", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and all(w in err for w in words)
    assert not out.exists()
