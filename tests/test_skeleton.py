"""The closed-loop skeleton: the float backend's schedule of commands, the typed results, the hooks.

The float backend is checked against a recording fake plant (what reached it, for how many plant
steps); the typed metadata against a short model-backend run (JSON round trip, summary fields).
"""

import dataclasses

import numpy as np
import pytest

from deltaservo.sim.bittrue import LoopHooks, StopAfterStrobes
from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import HdlModelPort, run_model_with
from deltaservo.sim.params import RobotParams
from deltaservo.sim.results import BitTrueMeta, FloatMeta
from deltaservo.sim.skeleton import FloatBackend

P = RobotParams()


class _RecordingPlant:
    """Counts = the number of plant steps taken so far, on every axis; records each advance."""

    def __init__(self):
        self.steps = 0
        self.calls = []

    def encoder_counts(self):
        return (self.steps,) * 3

    @property
    def time_s(self):
        return self.steps * 1e-4

    def advance(self, u_v, n_steps):
        self.calls.append((list(u_v), n_steps))
        self.steps += n_steps


@pytest.mark.parametrize("delay", [0, 1, 4, 10])
def test_float_backend_applies_each_command_delay_steps_late_and_holds_it_to_the_next(delay):
    plant = _RecordingPlant()
    log = FloatBackend(plant, 10, delay).run(3, lambda k, counts: [float(k + 1)] * 3)
    expected = []
    prev = [0.0] * 3
    for k in range(3):
        if delay:
            expected.append((prev, delay))
        expected.append(([float(k + 1)] * 3, 10 - delay))
        prev = [float(k + 1)] * 3
    assert plant.calls == expected
    np.testing.assert_array_equal(log.counts[:, 0], [0, 10, 20])  # read at t_k, before the step
    np.testing.assert_array_equal(log.u_v[:, 2], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(log.time_s, [0.0, 1e-3, 2e-3])


@pytest.mark.parametrize("delay", [-1, 11, 1.0, True])
def test_float_backend_refuses_a_delay_outside_the_sample(delay):
    with pytest.raises(ValueError, match=r"^delay_plant_steps must be an integer in 0\.\.10, not "):
        FloatBackend(_RecordingPlant(), 10, delay)


def test_summary_fields_are_the_scalar_fields_in_declaration_order():
    assert FloatMeta(10000, 1000, 1).scalars() == {
        "plant_rate_hz": 10000,
        "control_rate_hz": 1000,
        "latency_plant_steps": 1,
    }


def _model(duration_s=0.02, **kw):
    exp = dataclasses.replace(EXPERIMENTS["trajectory"], duration_s=duration_s)
    return run_model_with(
        exp, "pid-tuned", P, fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, 1000), **kw
    )


def test_bit_true_metadata_survives_its_json_round_trip_field_for_field():
    meta = _model().meta
    back = BitTrueMeta.from_json(meta.to_json())
    for f in dataclasses.fields(BitTrueMeta):
        a, b = getattr(meta, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), f.name
        else:
            assert a == b, f.name
    assert list(meta.scalars()) == [
        "plant_rate_hz",
        "control_rate_hz",
        "target",
        "clk_hz",
        "t0_cycles",
        "apply_delay_cycles",
        "dsp_cycles_max",
        "cpu_load_max",
        "reference_source",
        "interrupts",
    ]


def test_the_base_hooks_change_nothing_and_a_stop_hook_is_stop_after_strobes():
    plain, hooked = _model(), _model(hooks=LoopHooks())
    np.testing.assert_array_equal(plain.counts, hooked.counts)
    np.testing.assert_array_equal(plain.meta.plant_voltage_v, hooked.meta.plant_voltage_v)
    assert hooked.meta.fault_record == {}
    stop = _model(stop_after_strobes=7)
    by_hook = _model(hooks=StopAfterStrobes(7))
    assert stop.meta.interrupts == by_hook.meta.interrupts == 7
    np.testing.assert_array_equal(stop.meta.plant_voltage_v, by_hook.meta.plant_voltage_v)
    # strobes without an interrupt log the last latched counts and the voltage the plant got
    per = P.timing.plant_steps_per_control
    assert np.all(stop.counts[7:] == stop.counts[6])
    np.testing.assert_array_equal(stop.u_v[7:], stop.meta.plant_voltage_v[7 * per :: per])
    assert stop.meta.isr_commands[6] is not None and stop.meta.isr_commands[7] is None
