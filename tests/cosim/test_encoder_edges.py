"""Encoder edges at their physical times (sim/encoder.py) in co-simulation: the Verilog core,
driven by the testbench's emulators through EdgeLoader, sees the same edges as the bit-true model
backend, sample for sample, with imperfect encoders and several edges per plant step."""

import dataclasses

import numpy as np
import pytest
from bit_exact import assert_same_loop

from deltaservo.sim.bittrue import LoopHooks
from deltaservo.sim.cosim.closed_loop import run_cosim
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import HdlModelPort, run_model_with
from deltaservo.sim.params import load_params

pytestmark = [pytest.mark.cosim, pytest.mark.xdist_group("cosim-edges")]

WINDOW_S = 0.02
IMPERFECT = "[encoder]\nphase_error_deg = 10\nduty_error = 0.05\nonce_per_rev_error_counts = 1.0\n"


class _CountEdges(LoopHooks):
    """Counts the axis-windows with two or more edges (each a mid-window emulator load)."""

    def __init__(self):
        self.multi, self.prev, self.loop = 0, None, None

    def on_boundary(self, n, ctx):
        self.loop = ctx.loop
        now = [e.edges for e in ctx.loop.encoders]
        if self.prev is not None:
            self.multi += sum(1 for a, b in zip(now, self.prev) if a - b >= 2)
        self.prev = now


def test_imperfect_encoders_on_the_fast_path_match_the_model_backend_bit_for_bit(
    tmp_path, cosim_cache, cosim_sim
):
    config = tmp_path / "robot.toml"
    config.write_text(IMPERFECT)
    cos = run_cosim(
        "trajectory-fast",
        "mdds",
        simulator=cosim_sim,
        duration_s=WINDOW_S,
        config=str(config),
        out_dir=tmp_path / "cosim",
        cache_dir=cosim_cache,
    )
    hooks = _CountEdges()
    exp = dataclasses.replace(EXPERIMENTS["trajectory-fast"], duration_s=WINDOW_S)
    params = load_params(config)
    mod = run_model_with(
        exp,
        "mdds",
        params,
        hooks=hooks,
        fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, params.timing.control_rate_hz),
    )
    assert_same_loop(cos, mod)
    assert cos.meta.cosim.irq_low_at_isr == []
    assert cos.meta.cosim.encoder_edges == sum(e.edges for e in hooks.loop.encoders) > 300
    assert hooks.multi > 50  # the emulators were reloaded inside plant steps
    assert cos.meta.fpga_faults.enc_errors == mod.meta.fpga_faults.enc_errors == [0, 0, 0]
    assert np.any(cos.counts != cos.counts[0])
