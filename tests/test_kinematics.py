"""Delta kinematics: closed-form FK/IK round trips, hand-derived poses, Jacobians vs finite
differences, and the workspace error."""

import math

import numpy as np
import pytest

from deltaservo.sim.kinematics import (
    WorkspaceError,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    jacobian_dot_times,
)
from deltaservo.sim.params import Geometry

GEOM = Geometry()
SEED = 20240611


def _workspace_sample(n, seed=SEED):
    """Poses in a box around home that the default geometry reaches (|x|,|y| <= 120 mm,
    z in [-420, -250] mm)."""
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [rng.uniform(-0.12, 0.12, n), rng.uniform(-0.12, 0.12, n), rng.uniform(-0.42, -0.25, n)]
    )


def _joint_sample(n, seed=SEED + 1):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.2, 0.9, size=(n, 3))


def test_home_pose_arms_horizontal_puts_platform_at_hand_derived_height():
    # θ = 0: each elbow sits at radius Lh + La, each C_i at radius Lr from the axis (P on the
    # axis by symmetry), so Lb² = (Lh + La - Lr)² + z²  →  z = -sqrt(0.45² - 0.3²) = -0.3354102 m.
    z_hand = -math.sqrt(0.450**2 - (0.135 + 0.200 - 0.035) ** 2)
    assert z_hand == pytest.approx(-0.3354102, abs=1e-7)
    np.testing.assert_allclose(forward_kinematics(GEOM, [0.0, 0.0, 0.0]), [0.0, 0.0, z_hand], atol=1e-12)
    np.testing.assert_allclose(inverse_kinematics(GEOM, [0.0, 0.0, z_hand]), [0.0] * 3, atol=1e-9)


def test_all_joints_minus_one_radian_lift_platform_to_hand_derived_height():
    # θ = -1 (arms raised): elbow radius Lh + La·cos 1 = 0.243060 m, elbow height
    # +La·sin 1 = 0.168294 m; radial gap to C_i 0.208060 m; forearm drop
    # sqrt(Lb² - gap²) = 0.399012 m  →  z = 0.168294 - 0.399012 = -0.230718 m.
    gap = 0.135 + 0.200 * math.cos(1.0) - 0.035
    z_hand = 0.200 * math.sin(1.0) - math.sqrt(0.450**2 - gap**2)
    assert z_hand == pytest.approx(-0.230718, abs=1e-6)
    np.testing.assert_allclose(forward_kinematics(GEOM, [-1.0] * 3), [0.0, 0.0, z_hand], atol=1e-12)
    np.testing.assert_allclose(inverse_kinematics(GEOM, [0.0, 0.0, z_hand]), [-1.0] * 3, atol=1e-9)


def test_positive_joint_angle_lowers_the_platform():
    z = [forward_kinematics(GEOM, [t] * 3)[2] for t in (-0.2, 0.0, 0.2)]
    assert z[0] > z[1] > z[2]


def test_fk_of_ik_returns_the_pose_over_a_random_workspace_sample():
    p = _workspace_sample(2000)
    err = np.abs(forward_kinematics(GEOM, inverse_kinematics(GEOM, p)) - p)
    assert err.max() <= 1e-9


def test_ik_of_fk_returns_the_joint_angles_over_a_random_sample():
    theta = _joint_sample(2000)
    err = np.abs(inverse_kinematics(GEOM, forward_kinematics(GEOM, theta)) - theta)
    assert err.max() <= 1e-9


def test_kinematics_keep_the_leading_shape_of_their_inputs():
    p = _workspace_sample(20).reshape(4, 5, 3)
    theta = inverse_kinematics(GEOM, p)
    assert theta.shape == (4, 5, 3)
    assert forward_kinematics(GEOM, theta).shape == (4, 5, 3)
    assert jacobian(GEOM, theta).shape == (4, 5, 3, 3)
    assert jacobian_dot_times(GEOM, theta, theta).shape == (4, 5, 3)


def test_ik_rotated_by_120_degrees_permutes_the_limbs():
    # The mechanism is symmetric: turning the pose by +120° about z hands limb 1's angle to limb 2.
    p = np.array([0.06, -0.02, -0.31])
    c, s = math.cos(2 * math.pi / 3), math.sin(2 * math.pi / 3)
    p_rot = np.array([c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]])
    theta = inverse_kinematics(GEOM, p)
    np.testing.assert_allclose(inverse_kinematics(GEOM, p_rot), np.roll(theta, 1), atol=1e-12)


def test_equal_joint_rates_at_home_move_the_platform_straight_down_at_La_per_radian():  # noqa: N802 (L_a)
    # At θ = 0 every elbow moves vertically (-La per rad) and a pure translation of all forearms
    # keeps them closed, so ṗ = J·[1, 1, 1] = [0, 0, -La].
    np.testing.assert_allclose(jacobian(GEOM, [0.0] * 3) @ np.ones(3), [0.0, 0.0, -0.200], atol=1e-12)


def test_jacobian_matches_central_differences_of_fk():
    theta = _joint_sample(50)
    delta = 1e-6
    J = jacobian(GEOM, theta)
    for k in range(3):
        step = np.zeros(3)
        step[k] = delta
        column = (forward_kinematics(GEOM, theta + step) - forward_kinematics(GEOM, theta - step)) / (
            2 * delta
        )
        np.testing.assert_allclose(J[:, :, k], column, atol=1e-8)


def test_jacobian_dot_times_omega_matches_differences_of_the_jacobian_along_omega():
    rng = np.random.default_rng(SEED + 2)
    theta = _joint_sample(50)
    omega = rng.uniform(-5.0, 5.0, size=theta.shape)
    delta = 1e-6
    J_plus = jacobian(GEOM, theta + delta * omega)
    J_minus = jacobian(GEOM, theta - delta * omega)
    expected = np.einsum("nij,nj->ni", (J_plus - J_minus) / (2 * delta), omega)
    np.testing.assert_allclose(jacobian_dot_times(GEOM, theta, omega), expected, atol=1e-6)


def test_second_difference_of_fk_along_a_path_is_j_thetaddot_plus_jdot_thetadot():
    # θ(t) = θ0 + ω t + α t²/2 ;  p̈(0) from FK by central second difference.
    theta0, omega, alpha = (
        np.array([0.1, -0.3, 0.2]),
        np.array([2.0, -1.0, 0.5]),
        np.array([30.0, 10.0, -20.0]),
    )
    dt = 1e-4
    p = [forward_kinematics(GEOM, theta0 + omega * t + 0.5 * alpha * t * t) for t in (-dt, 0.0, dt)]
    p_ddot = (p[0] - 2 * p[1] + p[2]) / dt**2
    model = jacobian(GEOM, theta0) @ alpha + jacobian_dot_times(GEOM, theta0, omega)
    np.testing.assert_allclose(p_ddot, model, atol=1e-5)


def test_unreachable_pose_raises_workspace_error_naming_pose_in_mm_and_limb():
    # Limb 2 (ψ = 120°) sees c = (-0.35, -0.433, -0.335) m: sin θ3 = 0.272 and eq (6) asks for
    # cos θ2 = 3.7, so limb 2 is the first that cannot reach; limb 1 still can.
    with pytest.raises(WorkspaceError) as info:
        inverse_kinematics(GEOM, [0.5, 0.0, -0.335])
    assert str(info.value) == "pose (500.0, 0.0, -335.0) mm is outside the workspace: limb 2 cannot reach it"
    assert isinstance(info.value, ValueError)


def test_pose_in_a_batch_outside_the_workspace_is_the_one_named():
    p = np.array([[0.0, 0.0, -0.33], [0.0, 0.0, -0.10], [0.0, 0.0, -0.30]])
    with pytest.raises(WorkspaceError, match=r"pose \(0\.0, 0\.0, -100\.0\) mm .* limb 1 "):
        inverse_kinematics(GEOM, p)


def test_joint_angles_the_forearms_cannot_close_raise_workspace_error():
    short = Geometry(Lb_m=0.31)  # forearms barely longer than the home reach of 0.3 m
    with pytest.raises(WorkspaceError, match=r"joint angles \(-3\.0000, 0\.0000, 0\.0000\) rad"):
        forward_kinematics(short, [-3.0, 0.0, 0.0])


def test_array_without_three_components_is_rejected():
    with pytest.raises(ValueError, match=r"p_m must have shape \(\.\.\., 3\), not \(2,\)"):
        inverse_kinematics(GEOM, [0.0, -0.3])
