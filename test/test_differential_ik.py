"""The IK step of §3–§6: damped inverse, weights, exact null-space pullback, limits."""
import numpy as np
import pytest

from trajectory_ik import bundled
from trajectory_ik.differential_ik import damped_pseudo_inverse
from trajectory_ik.differential_ik import damped_pseudo_inverse_svd
from trajectory_ik.differential_ik import damping_in_use
from trajectory_ik.differential_ik import DampingMode
from trajectory_ik.differential_ik import IKSettings
from trajectory_ik.differential_ik import null_space_projector
from trajectory_ik.differential_ik import position_safe_velocity
from trajectory_ik.differential_ik import scale_to_velocity_limits
from trajectory_ik.differential_ik import solve_step
from trajectory_ik.robot_model import RobotModel

RNG = np.random.default_rng(7)


@pytest.fixture(scope='module')
def arm7():
    return RobotModel.from_file(bundled.urdf_path('arm7'))


def random_poses(model, count):
    lower = np.maximum(model.limits.lower, -2.5)
    upper = np.minimum(model.limits.upper, 2.5)
    return [RNG.uniform(lower, upper) for _ in range(count)]


@pytest.mark.parametrize('rows', [3, 6])
@pytest.mark.parametrize('epsilon', [0.0, 0.02, 0.5])
def test_svd_form_equals_mxm_solve_form(arm7, rows, epsilon):
    for q in random_poses(arm7, 5):
        jacobian = arm7.jacobian(q)[:rows]
        expected = damped_pseudo_inverse_svd(jacobian, epsilon)
        np.testing.assert_allclose(damped_pseudo_inverse(jacobian, epsilon), expected,
                                   atol=1e-9)
        if epsilon > 0:  # and the closed form Jᵀ(JJᵀ + ε²I)⁻¹ written out
            gram = jacobian @ jacobian.T + epsilon ** 2 * np.eye(rows)
            closed = jacobian.T @ np.linalg.inv(gram)
            np.testing.assert_allclose(expected, closed, atol=1e-9)


@pytest.mark.parametrize('rows', [3, 6])
def test_undamped_step_is_exact_for_any_weights(arm7, rows):
    for q in random_poses(arm7, 5):
        jacobian = arm7.jacobian(q)[:rows]
        delta_r = RNG.normal(size=rows) * 1e-3
        weights = RNG.uniform(0.1, 10.0, size=arm7.dof)
        step = solve_step(jacobian, delta_r, q, 0.001,
                          IKSettings(epsilon=0.0, joint_weights=weights))
        np.testing.assert_allclose(jacobian @ step.delta_theta, delta_r, atol=1e-12)
        # ... and equals the weighted minimum-norm solution W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹Δr.
        w_inv = np.diag(1.0 / weights)
        expected = w_inv @ jacobian.T @ np.linalg.solve(jacobian @ w_inv @ jacobian.T, delta_r)
        np.testing.assert_allclose(step.delta_theta, expected, atol=1e-12)


def test_heavier_joint_moves_less(arm7):
    q = np.array(bundled.READY_POSES['arm7'])
    jacobian = arm7.jacobian(q)[:3]
    delta_r = np.array([1e-3, 0.5e-3, -1e-3])
    light = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.0)).delta_theta
    for joint in range(arm7.dof):
        weights = np.ones(arm7.dof)
        weights[joint] = 100.0
        heavy = solve_step(jacobian, delta_r, q, 0.001,
                           IKSettings(epsilon=0.0, joint_weights=weights)).delta_theta
        if abs(light[joint]) > 1e-9:
            assert abs(heavy[joint]) < 0.9 * abs(light[joint])
        np.testing.assert_allclose(jacobian @ heavy, delta_r, atol=1e-12)


@pytest.mark.parametrize('epsilon', [0.0, 0.02, 0.3])
def test_pullback_never_moves_the_hand(arm7, epsilon):
    """J·D·P̃ = 0 even with damping: the pullback term leaves the hand where it is."""
    for q in random_poses(arm7, 5):
        jacobian = arm7.jacobian(q)[:3]
        weights = RNG.uniform(0.5, 5.0, size=arm7.dof)
        rest = random_poses(arm7, 1)[0]
        without = solve_step(jacobian, np.zeros(3), q, 0.01,
                             IKSettings(epsilon=epsilon, joint_weights=weights))
        pulled = solve_step(jacobian, np.zeros(3), q, 0.01, IKSettings(
            epsilon=epsilon, joint_weights=weights, rest_pose=rest, pullback_gain=5.0))
        assert np.allclose(without.delta_theta, 0.0)
        assert np.linalg.norm(pulled.delta_theta) > 1e-4          # it does act (KDL #46)
        np.testing.assert_allclose(jacobian @ pulled.delta_theta, 0.0, atol=1e-12)
        projector = null_space_projector(jacobian)
        np.testing.assert_allclose(jacobian @ projector, 0.0, atol=1e-12)


def test_pullback_brings_redundant_arm_to_rest_pose_with_the_hand_still():
    model = RobotModel.from_file(bundled.urdf_path('planar3'))
    q = np.array(bundled.READY_POSES['planar3'])
    hand = model.forward_kinematics(q).translation.copy()
    rest = np.array([-0.2, 0.4, 1.2])
    settings = IKSettings(epsilon=0.0, rest_pose=rest, pullback_gain=20.0)
    distance0 = np.linalg.norm(q - rest)
    for _ in range(2000):
        jacobian = model.jacobian(q)[[0, 2]]          # the arm's plane: x and z
        delta_r = (hand - model.forward_kinematics(q).translation)[[0, 2]]
        q = q + solve_step(jacobian, delta_r, q, 0.001, settings).delta_theta
    np.testing.assert_allclose(model.forward_kinematics(q).translation, hand, atol=1e-9)
    # It cannot reach the rest pose exactly (the hand is held) but gets much closer.
    assert np.linalg.norm(q - rest) < 0.5 * distance0


def test_rank_deficient_jacobian_is_handled():
    """A planar arm's position Jacobian has a zero row: no NaN, exact in the plane."""
    model = RobotModel.from_file(bundled.urdf_path('planar2'))
    q = np.array(bundled.READY_POSES['planar2'])
    jacobian = model.jacobian(q)[:3]
    delta_r = np.array([1e-3, 5e-3, -1e-3])   # y cannot be reached
    step = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.0))
    assert np.all(np.isfinite(step.delta_theta))
    np.testing.assert_allclose((jacobian @ step.delta_theta)[[0, 2]], delta_r[[0, 2]],
                               atol=1e-12)


def test_damping_modes():
    s = np.array([0.8, 0.3, 0.05])
    assert damping_in_use(DampingMode.CONSTANT, 0.1, s, 0.01) == 0.1
    # Far from singular: no damping at all in the adaptive modes.
    assert damping_in_use(DampingMode.MANIPULABILITY, 0.1, s, 0.01) == 0.0
    assert damping_in_use(DampingMode.SINGULAR_VALUE, 0.1, s, 0.01) == 0.0
    # Near singular: it ramps in, up to ε at σ = 0.
    w = np.prod(s)
    assert damping_in_use(DampingMode.MANIPULABILITY, 0.1, s, 2 * w) == pytest.approx(0.05)
    assert damping_in_use(DampingMode.SINGULAR_VALUE, 0.1, s, 0.1) == pytest.approx(
        0.1 * np.sqrt(1 - 0.25))
    assert damping_in_use(DampingMode.SINGULAR_VALUE, 0.1, np.array([1.0, 0.0]), 0.1) == 0.1


def test_damping_bounds_the_step_at_a_singularity(arm7):
    q = np.zeros(arm7.dof)   # fully stretched upward: singular for position
    jacobian = arm7.jacobian(q)[:3]
    delta_r = np.array([0.0, 0.0, 1e-3])   # further up: impossible
    step = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.02))
    assert np.all(np.isfinite(step.delta_theta))
    assert np.linalg.norm(step.delta_theta) < 1e-2
    assert step.smallest_singular_value < 1e-9


def test_joint_locked_at_limit_and_others_compensate(arm7):
    q = np.array(bundled.READY_POSES['arm7'])
    jacobian = arm7.jacobian(q)[:3]
    delta_r = np.array([2e-3, 1e-3, -1e-3])
    free = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.0)).delta_theta
    joint = int(np.argmax(np.abs(free)))
    lower, upper = arm7.limits.lower.copy(), arm7.limits.upper.copy()
    # Put a limit just beyond the joint's position, in the direction it wants to go.
    if free[joint] > 0:
        upper[joint] = q[joint] + 0.1 * free[joint]
    else:
        lower[joint] = q[joint] + 0.1 * free[joint]
    step = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.0),
                      lower=lower, upper=upper)
    assert step.locked_joints == [joint]
    target = q + step.delta_theta
    assert lower[joint] - 1e-12 <= target[joint] <= upper[joint] + 1e-12
    np.testing.assert_allclose(jacobian @ step.delta_theta, delta_r, atol=1e-12)


def test_velocity_scaling_keeps_direction():
    velocity = np.array([3.0, -1.0, 0.5])
    limits = np.array([1.5, 2.0, np.inf])
    scaled, factor = scale_to_velocity_limits(velocity, limits)
    assert factor == pytest.approx(0.5)
    np.testing.assert_allclose(scaled, velocity * 0.5)
    assert np.all(np.abs(scaled) <= limits)
    same, one = scale_to_velocity_limits(velocity * 0.1, limits)
    assert one == 1.0 and np.array_equal(same, velocity * 0.1)


def test_position_safe_velocity_never_crosses_a_limit():
    lower, upper = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])
    position = np.array([0.999, -0.9995, 1.2])   # the last is already outside
    velocity = np.array([5.0, -5.0, 3.0])
    safe = position_safe_velocity(velocity, position, 0.001, lower, upper)
    after = position + safe * 0.001
    assert after[0] <= upper[0] + 1e-12 and after[1] >= lower[1] - 1e-12
    assert safe[2] == 0.0   # outside: may not go further out
    back = position_safe_velocity(np.array([0.0, 0.0, -3.0]), position, 0.001, lower, upper)
    assert back[2] == -3.0  # but may come back
