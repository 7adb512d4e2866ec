"""Closed loop in co-simulation against the bit-true model backend: sample for sample.

Both loops share the firmware model, plant, controllers and time base; only the FPGA differs
(generated Verilog in Verilator or Icarus here, tests/cosim/conftest.py says which;
``deltaservo.hdl.model`` there). So every latched count,
every command the interrupt computed, every voltage the plant received at each boundary and every
interrupt's DSP cycle count must be identical; a difference is a bug in one of the two FPGAs
or in this harness.
"""

import dataclasses

import numpy as np
import pytest
from bit_exact import assert_same_loop

from deltaservo.sim.cosim.closed_loop import run_cosim
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import HdlModelPort, run_model_with
from deltaservo.sim.params import RobotParams

# simulators and xdist groups: tests/cosim/conftest.py (long windows on Verilator, the rest on Icarus)
pytestmark = [pytest.mark.cosim]

#: long windows (cosim_long: Verilator unless $DELTASERVO_COSIM_SIM says otherwise) cover the step
#: of Experiment 1 at 0.1 s and 50 ms of its response; the short one (Icarus) the first 5 strobes
LONG_WINDOW_S = 0.15
SHORT_WINDOW_S = 0.005


def _model(name, controller, duration_s, **kw):
    params = RobotParams()
    exp = dataclasses.replace(EXPERIMENTS[name], duration_s=duration_s)
    rate = params.timing.control_rate_hz
    return run_model_with(
        exp, controller, params, fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, rate), **kw
    )


def _assert_identical(cos, mod):
    assert_same_loop(cos, mod)
    assert cos.meta.latency_plant_steps == mod.meta.latency_plant_steps
    assert cos.meta.cosim.irq_low_at_isr == []


@pytest.mark.parametrize(
    "window_s",
    [
        pytest.param(LONG_WINDOW_S, marks=pytest.mark.cosim_long, id="long"),
        pytest.param(SHORT_WINDOW_S, id="short"),
    ],
)
@pytest.mark.parametrize("controller", ["mdds", "pid-tuned"])
@pytest.mark.parametrize("experiment", ["step", "trajectory"])
def test_closed_loop_matches_the_model_backend_bit_for_bit(
    experiment, controller, window_s, tmp_path, cosim_cache, cosim_sim
):
    cos = run_cosim(
        experiment,
        controller,
        simulator=cosim_sim,
        duration_s=window_s,
        out_dir=tmp_path,
        cache_dir=cosim_cache,
        pgo=False,
    )
    mod = _model(experiment, controller, window_s)
    _assert_identical(cos, mod)
    assert cos.meta.interrupts == round(window_s * 1000)
    assert np.any(cos.counts != cos.counts[0])  # the robot moved: not a trivial agreement


def test_stopped_firmware_trips_the_watchdog_and_the_plant_gets_0_v(tmp_path, cosim_cache, cosim_sim):
    stop, wd = 5, 10
    cos = run_cosim(
        "trajectory",
        "mdds",
        simulator=cosim_sim,
        duration_s=0.03,
        out_dir=tmp_path,
        cache_dir=cosim_cache,
        pgo=False,
        fault={"kind": "stop", "after_strobes": stop},
        watchdog_strobes=wd,
    )
    mod = _model("trajectory", "mdds", 0.03, stop_after_strobes=stop, watchdog_strobes=wd)
    _assert_identical(cos, mod)
    f = cos.meta.fpga_faults
    assert f.fault_watchdog == 1 and f.safe == 1 and f.fault_estop == 0
    # last commit applied in period `stop` (SEQ stop); `wd` empty periods end at strobe stop + wd + 1
    assert f.fault_seq == stop + wd + 1
    per = 10  # plant steps per sample
    trip_boundary = (stop + wd) * per
    pv, en = cos.meta.plant_voltage_v, cos.meta.drive_enable
    # off at t0: on from the first applied set after the arm (configuration), before boundary 1
    assert en[0] == 0 and np.all(en[1:trip_boundary] == 1) and np.all(en[trip_boundary + 1 :] == 0)
    assert np.all(pv[trip_boundary + 1 :] == 0.0)
    assert np.any(pv[stop * per : trip_boundary] != 0.0)  # the last command was held until the trip
