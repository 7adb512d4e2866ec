"""The bit-true closed loop (firmware model + hdl.model + plant) against the float loop with the
same latency, its instrumentation, and the watchdog when the firmware stops.

Why the loops can differ at all: the command is quantised to SQ1.15 (305 µV), the fixed-point
controllers quantise coefficients and states, and the bit-true loop applies each command one plant
step (100 µs) after its sample (the LDAC falls ≈ 53 µs after the strobe; the plant sees it from
the next boundary). The zero-latency float run is therefore not the reference; ``run_float_delayed``
with the same one-step latency is.
"""

import dataclasses
import functools
import math

import numpy as np
import pytest

from deltaservo.sim.experiments import EXPERIMENTS
from deltaservo.sim.model_loop import HdlModelPort, ModelLoopError, run_float_delayed, run_model_with
from deltaservo.sim.params import RobotParams

P = RobotParams()
CPR = P.counts_per_rad


def _run(exp, controller, **kw):
    return run_model_with(
        exp, controller, P, fpga_factory=lambda rm, pins: HdlModelPort(rm, pins, 1000), **kw
    )


@functools.cache
def _pair(name, controller):
    exp = EXPERIMENTS[name]
    return name, controller, _run(exp, controller), run_float_delayed(exp, controller, P, 1)


ALL_PAIRS = [("step", "pid-tuned"), ("trajectory", "pid-tuned"), ("step", "mdds"), ("trajectory", "mdds")]


@pytest.fixture(params=ALL_PAIRS, ids="/".join)
def pair(request):
    return _pair(*request.param)


def test_model_run_reports_no_missed_deadline_fault_underrun_or_bus_error(pair):
    _, _, r, _ = pair
    m = r.meta
    assert m.missed_deadlines == [] and m.reference_underruns == []
    f = m.fpga_faults
    assert (
        f.fault_watchdog,
        f.fault_estop,
        f.safe,
        f.late_commit_count,
        f.irq_overrun_count,
        f.bus_error,
    ) == (0, 0, 0, 0, 0, 0)
    assert f.enc_errors == [0, 0, 0]  # no illegal transition or glitch from the schedule
    assert m.interrupts == r.t_s.size
    assert m.latency_plant_steps == [1]  # every LDAC lands in the first plant step


def test_model_run_has_the_float_run_shape(pair):
    _, _, r, f = pair
    assert r.backend == "model"
    for a in ("t_s", "theta_ref_rad", "theta_rad", "u_v", "counts"):
        assert getattr(r, a).shape == getattr(f, a).shape
    assert r.counts.dtype == np.int64
    np.testing.assert_array_equal(r.theta_rad, r.counts / CPR)


@pytest.mark.parametrize("name", ["step", "trajectory"])
def test_pid_joint_error_is_within_one_count_of_the_float_run_every_sample(name):
    _, _, r, f = _pair(name, "pid-tuned")
    assert np.abs(r.counts - f.counts).max() <= 1


def test_mdds_trajectory_error_statistics_are_within_one_count_of_the_float_run():
    """MDDS's one-sample disturbance estimate turns one count of velocity into ≈ 0.15 V: the loop
    dithers by a few counts around the path and any 1-LSB difference reshuffles the dither, so
    the claim is on the error statistics (RMS over the joints, mean per joint)."""
    _, _, r, f = _pair("trajectory", "mdds")
    er = (r.theta_ref_rad - r.theta_rad) * CPR
    ef = (f.theta_ref_rad - f.theta_rad) * CPR
    assert abs(math.sqrt((er**2).mean()) - math.sqrt((ef**2).mean())) <= 1.0
    assert np.abs(er.mean(axis=0) - ef.mean(axis=0)).max() <= 1.0  # bias per joint
    # (the peak of a dither is a tail statistic: it differs by a few counts, not claimed)


def test_mdds_step_stays_within_one_plant_step_of_motion_of_the_float_run():
    """On the saturated step the dither shifts the switching instants by up to a plant step: the
    bound is the float run's own largest motion in one plant step (speed · 100 µs)."""
    _, _, r, f = _pair("step", "mdds")
    per_sample = np.abs(np.diff(f.counts, axis=0)).max()
    one_plant_step = per_sample / P.timing.plant_steps_per_control
    assert np.abs(r.counts - f.counts).max() <= math.ceil(1.5 * one_plant_step)
    # after the transient (t >= 0.5 s, the loop still rings in both runs): the error
    # statistics agree within one count
    er = (r.theta_ref_rad - r.theta_rad)[500:] * CPR
    ef = (f.theta_ref_rad - f.theta_rad)[500:] * CPR
    assert abs(math.sqrt((er**2).mean()) - math.sqrt((ef**2).mean())) <= 1.0
    assert abs(er.mean() - ef.mean()) <= 1.0
    assert abs(np.abs(er).max() - np.abs(ef).max()) <= 1.0


def test_watchdog_trips_and_the_plant_gets_zero_volts_when_the_firmware_stops():
    exp = dataclasses.replace(EXPERIMENTS["step"], duration_s=0.25)
    stop, n_wd = 150, 10
    r = _run(exp, "pid-tuned", stop_after_strobes=stop, watchdog_strobes=n_wd)
    per = P.timing.plant_steps_per_control
    # last commit applied in period stop-1; periods stop .. stop+n_wd-1 are empty, strobe
    # stop+n_wd ends the n_wd-th (hdl/safety.py); safe from the cycle after that strobe, so the
    # plant sees it from the next boundary
    trip_boundary = (stop + n_wd) * per + 1
    en = r.meta.drive_enable
    # off at t0 (armed at configuration, on from the first applied set, before boundary 1)
    assert en[0] == 0 and en[1:trip_boundary].all() and not en[trip_boundary:].any()
    u = r.meta.plant_voltage_v
    assert np.all(u[trip_boundary:] == 0.0)
    assert np.any(u[stop * per : trip_boundary] != 0.0)  # the FPGA held the last command until then
    f = r.meta.fpga_faults
    assert f.fault_watchdog == 1 and f.safe == 1
    assert f.fault_seq == stop + n_wd + 1  # SEQ number of the tripping strobe (index + 1)
    assert r.meta.interrupts == stop


def test_unknown_reference_source_is_refused():
    with pytest.raises(ModelLoopError, match=r"^reference_source must be 'stream' or 'stored', not 'usb'$"):
        _run(EXPERIMENTS["step"], "pid-tuned", reference_source="usb")


def test_controller_without_fixed_point_law_is_refused():
    with pytest.raises(ModelLoopError, match=r"^controller 'tdc' has no fixed-point implementation"):
        _run(EXPERIMENTS["step"], "tdc")


@pytest.mark.parametrize("controller", ["mdds", "pid-tuned"])
def test_instrumented_run_shows_no_wrap_and_saturation_only_at_the_command_limit(controller):
    """The saturated step (the worst case for ranges): every probe of the fixed-point laws is free
    of wraps; the only saturating sites are the intended ±10 V command clamp."""
    exp = dataclasses.replace(EXPERIMENTS["step"], duration_s=0.3)
    r = _run(exp, controller, instrument=True)
    over = r.meta.overflows
    assert all(wraps == 0 for wraps, _ in over.values()), over
    saturating = {name.split(".", 1)[1] for name, (_, sats) in over.items() if sats}
    assert saturating and saturating <= {"u_v", "command"}, over
    assert np.abs(r.u_v).max() == pytest.approx(10.0, abs=1e-3)  # it did saturate
