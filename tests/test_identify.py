"""Servo identification: analytic first-order step data (seeded noise, quantisation), the simulated
robot against its linearised model, every bad-data case, the CSV loader and the CLI."""

import math
import subprocess
import sys

import numpy as np
import pytest

from deltaservo.sim import identify
from deltaservo.sim.identify import IdentificationError

H_S = 1e-3
CPR = 400_000 / (2.0 * math.pi)  # the project's encoder, counts per joint radian


def synthetic(
    a, b, *, step_v=2.0, u0_v=0.0, t_step=0.02, duration_s=0.2, noise_counts=0.0, seed=0, cpr=CPR, dt=H_S
):
    """Exact response of θ̈ = -aθ̇ + bu, in steady motion at u0 before a step to u0 + step_v at
    t_step: θ = ω0·t + K·ΔU·[t' - τ(1 - e^(-t'/τ))], counts = floor(θ·cpr + noise)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, t_step + duration_s, dt)
    k, tau = b / a, 1.0 / a
    tp = np.clip(t - t_step, 0.0, None)
    theta = k * u0_v * t + k * step_v * (tp - tau * (1.0 - np.exp(-tp / tau)))
    u = np.where(t >= t_step - 1e-12, u0_v + step_v, u0_v)
    counts = np.floor(theta * cpr + noise_counts * rng.standard_normal(t.size))
    return t, u, counts


@pytest.mark.parametrize(
    "a, b, step_v, u0_v",
    [(53.5, 50.8, 2.0, 0.0), (53.5, 50.8, -1.0, 0.0), (21.0, 37.0, 1.5, 0.5), (80.0, 120.0, 3.0, -1.0)],
)
def test_quantised_noisy_first_order_step_recovers_a_and_b(a, b, step_v, u0_v):
    data = synthetic(a, b, step_v=step_v, u0_v=u0_v, duration_s=8.0 / a, noise_counts=3.0, seed=1)
    r = identify.identify_step(*data, CPR)
    # least squares on position: within 1 %; two-index (63.2 % crossing): within 4 %.
    assert r.a_1_s == pytest.approx(a, rel=0.01) and r.b_rad_s2_v == pytest.approx(b, rel=0.01)
    assert r.two_index.a_1_s == pytest.approx(a, rel=0.04)
    assert r.two_index.b_rad_s2_v == pytest.approx(b, rel=0.04)
    assert r.step_v == pytest.approx(step_v) and r.omega0_rad_s == pytest.approx(b / a * u0_v, abs=0.05)
    # The residuals are the injected noise (σ² = 3² + 1/12 counts² with floor quantisation):
    # position RMS ≈ σ, interval velocity RMS ≈ √2·σ/h, so the model leaves nothing else.
    sigma_counts = math.sqrt(3.0**2 + 1.0 / 12.0)
    assert r.least_squares.rms_residual_rad * CPR == pytest.approx(sigma_counts, rel=0.15)
    assert r.least_squares.rms_residual_rad_s * CPR * H_S == pytest.approx(
        math.sqrt(2) * sigma_counts, rel=0.15
    )
    assert r.least_squares.r_squared > 0.85 and r.noise_ratio < 0.05


def test_coarse_encoder_still_identified_by_position_fit():
    # 4000 counts/rev: one count per sample is 1.6 rad/s of velocity, the position fit copes.
    cpr = 4000 / (2.0 * math.pi)
    r = identify.identify_step(*synthetic(53.5, 50.8, step_v=5.0, cpr=cpr, duration_s=0.2), cpr)
    assert r.a_1_s == pytest.approx(53.5, rel=0.05) and r.b_rad_s2_v == pytest.approx(50.8, rel=0.05)


def test_simulated_robot_is_identified_within_3_percent_of_its_linearised_model():
    from deltaservo.sim.dynamics import joint_first_order_model
    from deltaservo.sim.params import RobotParams

    params = RobotParams()
    a_model, b_model = joint_first_order_model(params)
    r = identify.identify_joint(params, joint=0, step_v=2.0, duration_s=0.15)
    # Residual causes: pose change during the ±0.15 rad moves, Coulomb friction, coupling.
    assert r.a_1_s == pytest.approx(a_model[0], rel=0.03)
    assert r.b_rad_s2_v == pytest.approx(b_model[0], rel=0.03)
    assert r.two_index_a_1_s == pytest.approx(a_model[0], rel=0.05)
    assert r.two_index_b_rad_s2_v == pytest.approx(b_model[0], rel=0.05)
    assert r.positive.step_v == pytest.approx(2.0) and r.negative.step_v == pytest.approx(-2.0)


def _good():
    return [np.array(x) for x in synthetic(53.5, 50.8)]


def _with(index, fn):
    data = _good()
    data[index] = fn(data[index])
    return data


@pytest.mark.parametrize(
    "data, message",
    [
        (_with(1, lambda u: np.full_like(u, 1.5)), r"^no voltage step in the command: it stays at 1.5 V$"),
        (
            _with(1, lambda u: np.where(np.arange(u.size) > 150, 0.0, u)),
            r"^command must hold one step, not 2 changes \(at t = 0.02, 0.151 s\)$",
        ),
        ([x[:15] for x in _good()], r"^record too short: 15 samples \(need >= 20\)$"),
        (
            [x[:60] for x in _good()],
            r"^record too short: 0.039 s after the step is less than 5 tau = 0.0\d+ s$",
        ),
        (
            [x[:30] for x in _good()],
            r"^record too short: 10 samples after the step at t = 0.02 s \(need >= 20\)$",
        ),
        (
            _with(2, lambda c: (c + 20_000 + 32768) % 65536 - 32768),
            r"^encoder_counts jump by 65\d{3} counts at t = 0.\d+ s \(counter wrapped\?\)$",
        ),
        (
            _with(2, lambda c: np.minimum(c + 20_000, 32767)),
            r"^encoder_counts stuck at 32767 from t = 0.\d+ s while driven \(counter saturated\?\)$",
        ),
        (_with(2, lambda c: np.full_like(c, 7.0)), r"^no motion after the step: encoder_counts stay at 7$"),
        (
            _with(2, lambda c: -c),
            (
                r"^the joint moved against the step \(gain -0.9\d+ rad/\(s·V\)\): "
                r"check the signs of command and encoder$"
            ),
        ),
        (
            _with(0, lambda t: np.where(np.arange(t.size) == 50, t[49], t)),
            r"^t_s must increase strictly, not 0.049 s after 0.049 s \(sample 50\)$",
        ),
        (_with(2, lambda c: c[:-1]), r"^t_s, u_v and counts must have equal lengths, not 220, 220, 219$"),
        (
            _with(2, lambda c: np.where(np.arange(c.size) == 9, np.nan, c)),
            r"^counts\[9\] must be finite, not nan$",
        ),
    ],
)
def test_bad_data_raises_one_line_identification_error(data, message):
    with pytest.raises(IdentificationError, match=message):
        identify.identify_step(*data, CPR)


def test_too_noisy_record_is_rejected_naming_the_ratio():
    # 300 counts RMS ≈ 4.7 mrad against a lag K·ΔU·τ ≈ 35 mrad: about 13 %, over a 10 % limit.
    data = synthetic(53.5, 50.8, noise_counts=300.0, seed=3)
    with pytest.raises(
        IdentificationError,
        match=r"^too noisy: position residual 0.00\d+ rad is 1\d % of the step's lag "
        r"0.03\d+ rad \(max 10 %\)$",
    ):
        identify.identify_step(*data, CPR, max_noise_ratio=0.1)


def test_command_at_the_amplifier_limit_is_rejected():
    with pytest.raises(
        IdentificationError,
        match=r"^command 10 V reaches the amplifier limit ±10 V: the applied voltage is unknown$",
    ):
        identify.identify_step(*synthetic(53.5, 50.8, step_v=10.0), CPR, u_limit_v=10.0)


def _write_csv(path, t, u, c, header="time_s,command_v,encoder_counts"):
    lines = [header] + [f"{a:.6f},{b:.6f},{int(x)}" for a, b, x in zip(t, u, c)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_csv_round_trip_identifies_like_the_arrays(tmp_path):
    t, u, c = synthetic(53.5, 50.8, noise_counts=2.0, seed=5)
    data = identify.load_step_csv(_write_csv(tmp_path / "step.csv", t, u, c))
    np.testing.assert_allclose(data.t_s, t, atol=1e-6)
    np.testing.assert_array_equal(data.counts, c)
    assert identify.identify_step(*data, CPR).a_1_s == pytest.approx(53.5, rel=0.01)


def test_csv_columns_may_come_in_any_order_with_extras(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("encoder_counts,note,time_s,command_v\n5,x,0.0,1.0\n7,y,0.001,2.0\n")
    data = identify.load_step_csv(path)
    assert data.counts.tolist() == [5.0, 7.0] and data.u_v.tolist() == [1.0, 2.0]


@pytest.mark.parametrize(
    "text, message",
    [
        ("", r": empty file, expected a header time_s,command_v,encoder_counts$"),
        (
            "time_s,command_v\n0,1\n",
            r" line 1: missing column 'encoder_counts' \(header: time_s,command_v\)$",
        ),
        (
            "time_s,command_v,encoder_counts\n0,1,2\n0.001,abc,3\n",
            r" line 3: command_v 'abc' is not a number$",
        ),
        ("time_s,command_v,encoder_counts\n0,1\n", r" line 2: 2 cells, the header has 3$"),
        ("time_s,command_v,encoder_counts\n", r": no data rows after the header$"),
    ],
)
def test_bad_csv_raises_one_line_error_naming_file_and_line(tmp_path, text, message):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(
        IdentificationError, match=r"^" + str(path).replace("\\", "\\\\").replace(".", r"\.") + message
    ):
        identify.load_step_csv(path)


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "deltaservo.sim", "identify", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_cli_bad_csv_prints_one_line_and_exits_2(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time_s,command_v,encoder_counts\n0,1,2\n0.001,1,x\n")
    result = _cli(str(path))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("deltaservo identify: error: ")
    assert "line 3: encoder_counts 'x' is not a number" in lines[0]
    assert result.stdout == ""


def test_cli_identifies_a_csv_and_prints_both_methods(tmp_path):
    path = _write_csv(tmp_path / "step.csv", *synthetic(53.5, 50.8, seed=2))
    result = _cli(str(path), "--counts-per-rad", repr(CPR))
    assert result.returncode == 0, result.stderr
    ls = next(line for line in result.stdout.splitlines() if "least squares" in line)
    assert float(ls.split("a =")[1].split()[0]) == pytest.approx(53.5, rel=0.01)
    assert "two-index" in result.stdout and "R2(velocity)" in result.stdout


def test_cli_needs_exactly_one_source():
    result = _cli()
    assert result.returncode == 2
    assert (
        result.stderr.strip() == "deltaservo identify: error: give either FILE.csv or --simulate, not neither"
    )
