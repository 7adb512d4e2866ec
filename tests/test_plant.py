"""Dynamics and plant: hot path vs reference model, physics sanity (energy, gravity rest pose,
motor steady state, symmetry), encoder, command handling, integrator accuracy."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from deltaservo.sim import dynamics
from deltaservo.sim.kinematics import WorkspaceError, forward_kinematics
from deltaservo.sim.params import Geometry, RobotParams
from deltaservo.sim.plant import DeltaPlant, _make_acceleration

PARAMS = RobotParams()
SEED = 7031


def _run_states(plant, u_v, n_steps):
    """θ, ω after each of ``n_steps`` single steps, shapes (n+1, 3) including the start."""
    thetas, omegas = [plant.theta_rad], [plant.omega_rad_s]
    for _ in range(n_steps):
        plant.step(u_v)
        thetas.append(plant.theta_rad)
        omegas.append(plant.omega_rad_s)
    return np.array(thetas), np.array(omegas)


# ---------------------------------------------------------------- model -----------------------


def test_scalar_hot_path_acceleration_equals_reference_forward_dynamics():
    rng = np.random.default_rng(SEED)
    accel = _make_acceleration(PARAMS)
    for _ in range(50):
        theta = rng.uniform(-1.0, 0.9, 3)
        omega = rng.uniform(-5.0, 5.0, 3)
        u = rng.uniform(-10.0, 10.0, 3)
        tau = dynamics.motor_torque_nm(PARAMS, u, omega)
        expected = dynamics.forward_dynamics(PARAMS, theta, omega, u)
        np.testing.assert_allclose(accel(*theta, *omega, *tau), expected, rtol=1e-10, atol=1e-9)


def test_first_order_model_near_home_reproduces_control_notes():
    # control.md: a ≈ 53.5 1/s, b ≈ 50.8 rad/(s²·V) near home; a/b = D/K_u by the motor equations:
    # D = η·N²·k_t·k_e/R + b_v = 2.02 N·m·s/rad, K_u = η·N·k_t·k_amp/R = 1.92 N·m/V.
    a, b = dynamics.joint_first_order_model(PARAMS)
    np.testing.assert_allclose(a, 53.5, rtol=2e-3)
    np.testing.assert_allclose(b, 50.8, rtol=2e-3)
    np.testing.assert_allclose(a / b, 2.02 / 1.92, rtol=1e-12)


def test_first_order_gain_falls_26_percent_with_payload_and_rises_19_percent_raised():
    _, b0 = dynamics.joint_first_order_model(PARAMS)
    _, b_load = dynamics.joint_first_order_model(PARAMS.with_overrides({"masses": {"payload_kg": 0.5}}))
    _, b_up = dynamics.joint_first_order_model(PARAMS, (-1.0, -1.0, -1.0))
    np.testing.assert_allclose(b_load / b0, 1 - 0.26, atol=0.01)
    np.testing.assert_allclose(b_up / b0, 1 + 0.19, atol=0.01)


def test_joint_inertia_and_platform_mass_follow_codourey_split():
    # I_b = 0.2²·(0.25/3 + 0.03 + 2/3·0.08) + 50²·1e-5 ;  m_nt = 0.15 + 0 + 0.08
    assert dynamics.joint_inertia_kg_m2(PARAMS) == pytest.approx(
        0.04 * (0.25 / 3 + 0.03 + 0.08 * 2 / 3) + 0.025
    )
    assert dynamics.platform_mass_kg(PARAMS) == pytest.approx(0.23)


def test_gravity_pulls_arms_and_platform_toward_positive_theta():
    plant = DeltaPlant(PARAMS.with_overrides({"drive": {"coulomb_nm": 0.0}}))
    plant.step((0.0, 0.0, 0.0))
    assert np.all(plant.omega_rad_s > 0)
    assert np.all(dynamics.gravity_torque_nm(PARAMS, [0.0, 0.3, -0.5]) < 0)


# ------------------------------------------------------------ physics -------------------------


def test_energy_lost_with_zero_command_equals_damping_and_friction_work():
    # u = 0: the shorted motors brake. d/dt (½θ̇ᵀMθ̇ + V) = -θ̇ᵀ(D·θ̇ + τ_c·tanh(θ̇/ω_s)).
    plant = DeltaPlant(PARAMS, theta0_rad=(0.3, -0.2, 0.1), omega0_rad_s=(2.0, -3.0, 1.0), integrator="rk4")
    theta, omega = _run_states(plant, (0.0, 0.0, 0.0), 1500)
    d = PARAMS.drive
    damping = (
        d.gear_efficiency * d.gear_ratio**2 * d.torque_constant_nm_a * d.back_emf_v_s_rad / d.resistance_ohm
        + d.viscous_nm_s_rad
    )
    power_w = np.sum(
        omega * (damping * omega + d.coulomb_nm * np.tanh(omega / d.coulomb_smoothing_rad_s)), axis=1
    )
    h = PARAMS.plant_step_s
    dissipated_j = h * (np.sum(power_w) - 0.5 * (power_w[0] + power_w[-1]))
    energy_j = dynamics.kinetic_energy_j(PARAMS, theta, omega) + dynamics.potential_energy_j(PARAMS, theta)
    assert dissipated_j > 0.05  # the check is not trivially small
    assert energy_j[0] - energy_j[-1] == pytest.approx(dissipated_j, rel=1e-4)


def _hanging_rest_pose(params):
    """Minimum of V(t) = m_nt·g·z_P(t,t,t) - 3·g·La·(m_arm/2 + m_elbow + 2/3·m_forearm)·sin t."""
    m = params.masses
    lever = params.geometry.La_m * (m.upper_arm_kg / 2 + m.elbow_kg + 2 * m.forearm_pair_kg / 3)
    m_nt = m.platform_kg + m.payload_kg + m.forearm_pair_kg
    g = params.gravity_m_s2

    def potential(t):
        return m_nt * g * forward_kinematics(params.geometry, [t] * 3)[2] - 3 * g * lever * math.sin(t)

    return minimize_scalar(potential, bounds=(0.0, 3.0), method="bounded", options={"xatol": 1e-12}).x


def test_zero_command_at_the_gravity_rest_pose_keeps_the_robot_still():
    params = PARAMS.with_overrides({"drive": {"coulomb_nm": 0.0}})
    rest = _hanging_rest_pose(params)
    assert 1.5 < rest < 1.8  # arms hang just past vertical
    plant = DeltaPlant(params, theta0_rad=[rest] * 3)
    plant.advance((0.0, 0.0, 0.0), 2000)
    np.testing.assert_allclose(plant.theta_rad, rest, atol=1e-8)


def test_zero_command_near_the_gravity_rest_pose_moves_toward_it():
    params = PARAMS.with_overrides({"drive": {"coulomb_nm": 0.0}})
    rest = _hanging_rest_pose(params)
    start = rest + np.array([0.05, -0.04, 0.03])
    plant = DeltaPlant(params, theta0_rad=start)
    distance = [np.linalg.norm(start - rest)]
    for _ in range(10):  # the shorted motors make it creep: D/k is several seconds
        plant.advance((0.0, 0.0, 0.0), 300)
        distance.append(np.linalg.norm(plant.theta_rad - rest))
    assert np.all(np.diff(distance) < 0)


def test_decoupled_joint_reaches_the_motor_equations_steady_speed():
    # Massless platform and forearms, no gravity: I_b·θ̈ = η·N·k_t·(k_amp·u - k_e·N·θ̇)/R - b_v·θ̇ - τ_c
    # ⇒ θ̇_ss = (0.8·50·0.05·2.4·u/2.5 - 0.05)/(0.8·2500·0.05·0.05/2.5 + 0.02) = (1.92·u - 0.05)/2.02
    params = PARAMS.with_overrides(
        {"gravity_m_s2": 0.0, "masses": {"platform_kg": 0.0, "forearm_pair_kg": 0.0}}
    )
    u = 2.0
    omega_ss = (1.92 * u - 0.05) / 2.02
    tau_s = dynamics.joint_inertia_kg_m2(params) / 2.02
    plant = DeltaPlant(params)
    n = round(tau_s / params.plant_step_s)
    plant.advance((u, 0.0, -u), n)
    # one time constant (rounded to a step): 1 - e^(-t/τ) of the way
    t = n * params.plant_step_s
    assert plant.omega_rad_s[0] == pytest.approx(omega_ss * (1 - math.exp(-t / tau_s)), rel=1e-4)
    plant.advance((u, 0.0, -u), 3000)
    np.testing.assert_allclose(plant.omega_rad_s, [omega_ss, 0.0, -omega_ss], rtol=1e-9, atol=1e-12)


def test_coupled_joint_steady_speed_is_within_one_percent_of_the_motor_equations():
    plant = DeltaPlant(PARAMS.with_overrides({"gravity_m_s2": 0.0}))
    plant.advance((2.0, 0.0, 0.0), 2000)
    assert plant.omega_rad_s[0] == pytest.approx((1.92 * 2.0 - 0.05) / 2.02, rel=0.01)


def test_same_command_on_all_joints_at_home_keeps_platform_on_the_axis():
    plant = DeltaPlant(PARAMS)
    plant.advance((-4.0, -4.0, -4.0), 2000)
    theta = plant.theta_rad
    assert theta[0] < -0.1
    np.testing.assert_allclose(theta, theta[0], atol=1e-12)
    np.testing.assert_allclose(plant.platform_position_m[:2], 0.0, atol=1e-12)


# ------------------------------------------------------------ interface -----------------------


def test_encoder_counts_are_floor_of_theta_times_counts_per_rad_plus_offset():
    cpr = 400_000 / (2 * math.pi)
    theta0 = (-1.0, -1e-12, 2e-5)
    plant = DeltaPlant(PARAMS, theta0_rad=theta0, encoder_offset_counts=(100, -5, 0))
    counts = plant.encoder_counts()
    # -63661.98 → -63662 ; -6e-8 → -1 ; 1.27 → 1
    assert counts == (math.floor(-cpr) + 100, -1 - 5, 1) == (-63562, -6, 1)
    assert all(type(c) is int for c in counts)


def test_command_beyond_the_limit_is_clamped_to_it():
    a, b = DeltaPlant(PARAMS), DeltaPlant(PARAMS)
    a.advance((50.0, -1e6, 3.0), 200)
    b.advance((10.0, -10.0, 3.0), 200)
    assert np.array_equal(a.theta_rad, b.theta_rad) and np.array_equal(a.omega_rad_s, b.omega_rad_s)


def test_advance_equals_repeated_steps_and_counts_time():
    a, b = DeltaPlant(PARAMS), DeltaPlant(PARAMS)
    a.advance((3.0, -2.0, 1.0), 25)
    for _ in range(25):
        b.step((3.0, -2.0, 1.0))
    assert np.array_equal(a.theta_rad, b.theta_rad)
    assert a.time_s == pytest.approx(25 / PARAMS.timing.plant_rate_hz, rel=1e-12)


def test_disturbance_torque_acts_like_the_equivalent_command_torque():
    a, b = DeltaPlant(PARAMS), DeltaPlant(PARAMS)
    a.disturbance_nm = (1.92 * 2.0, 0.0, -1.92 * 0.5)  # K_u·u
    a.advance((0.0, 0.0, 0.0), 500)
    b.advance((2.0, 0.0, -0.5), 500)
    np.testing.assert_allclose(a.theta_rad, b.theta_rad, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"integrator": "euler"}, ValueError, "integrator must be one of midpoint-rk4, rk4, not 'euler'"),
        ({"theta0_rad": (0.0, 0.0)}, ValueError, "theta0_rad must be three numbers, not (0.0, 0.0)"),
        (
            {"encoder_offset_counts": (0, 0, 0.5)},
            ValueError,
            "encoder_offset_counts must be three ints, not (0, 0, 0.5)",
        ),
    ],
)
def test_bad_constructor_argument_raises_one_line_error(kwargs, error, message):
    with pytest.raises(error) as info:
        DeltaPlant(PARAMS, **kwargs)
    assert str(info.value) == message


def test_unreachable_start_pose_raises_workspace_error():
    params = RobotParams(geometry=Geometry(Lb_m=0.31))
    with pytest.raises(WorkspaceError, match="outside the workspace"):
        DeltaPlant(params, theta0_rad=(-3.0, 0.0, 0.0))


def test_bad_command_and_step_count_are_rejected():
    plant = DeltaPlant(PARAMS)
    with pytest.raises(ValueError, match=r"^u_v must be finite, not \(nan, 0, 0\)$"):
        plant.step((math.nan, 0, 0))
    with pytest.raises(ValueError, match=r"^n_steps must be a non-negative int, not -1$"):
        plant.advance((0, 0, 0), -1)


def test_plant_rate_too_low_for_the_coulomb_layer_is_rejected():
    params = PARAMS.with_overrides(
        {"timing": {"plant_rate_hz": 1000}, "drive": {"coulomb_smoothing_rad_s": 1e-4}}
    )
    with pytest.raises(
        ValueError,
        match=r"^timing.plant_rate_hz = 1000 is too low for "
        r"drive.coulomb_smoothing_rad_s = 0.0001",
    ):
        DeltaPlant(params)


# ------------------------------------------------------------ accuracy ------------------------


def _closed_loop_step(params, integrator, duration_s=0.3, target_rad=(-1.0, -0.6, -0.3)):
    """θ at each 1 kHz sample under u = 100·(θd - θ) - 2·θ̇ (V): saturated at ±10 V for the first
    ~0.1 s of a -1 rad step."""
    plant = DeltaPlant(params, integrator=integrator)
    n = params.timing.plant_steps_per_control
    target = np.array(target_rad)
    out, saturated = [], 0
    for _ in range(round(duration_s * params.timing.control_rate_hz)):
        u = 100.0 * (target - plant.theta_rad) - 2.0 * plant.omega_rad_s
        saturated += abs(u[0]) > params.drive.command_limit_v
        plant.advance(u, n)
        out.append(plant.theta_rad)
    return np.array(out), saturated


def test_default_plant_rate_tracks_a_fine_reference_within_a_tenth_of_a_count():
    # Reference: classical RK4 at 50 kHz. Measured at the default 10 kHz: 0.021 counts (0.024
    # against a 200 kHz reference). The error is first order in h, set by the Coulomb sign
    # change at the start from rest, which no fixed step resolves.
    ref, _ = _closed_loop_step(PARAMS.with_overrides({"timing": {"plant_rate_hz": 50_000}}), "rk4")
    run, saturated = _closed_loop_step(PARAMS, "midpoint-rk4")
    assert saturated >= 50  # really a saturated step
    assert np.abs(run[-1] - [-1.0, -0.6, -0.3]).max() < 0.01  # and it arrived
    assert np.abs(run - ref).max() * PARAMS.counts_per_rad <= 0.1


def _open_loop(params, integrator, rate_hz, n_control=50):
    p = params.with_overrides({"timing": {"plant_rate_hz": rate_hz}})
    plant = DeltaPlant(p, integrator=integrator)
    for k in range(n_control):
        plant.advance((-10.0 if k < 25 else 6.0, -6.0, 3.0), p.timing.plant_steps_per_control)
    return plant.theta_rad


def test_integrators_converge_at_their_orders_without_coulomb_friction():
    # Smooth model (τ_c = 0): halving h divides the error by 2⁴ for RK4 and 2² for the
    # midpoint-configuration scheme.
    params = PARAMS.with_overrides({"drive": {"coulomb_nm": 0.0}})
    ref = _open_loop(params, "rk4", 64_000)
    for integrator, order in (("rk4", 4), ("midpoint-rk4", 2)):
        e1 = np.abs(_open_loop(params, integrator, 2_000) - ref).max()
        e2 = np.abs(_open_loop(params, integrator, 4_000) - ref).max()
        assert 2 ** (order - 0.5) < e1 / e2 < 2 ** (order + 0.5), integrator
