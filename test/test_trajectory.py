"""Tests of core.trajectory: waypoint interpolation and the streamed-target follower."""
import math
import time

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import Slerp

from trajectory_ik.core import HandReference
from trajectory_ik.core import HandState
from trajectory_ik.core import HandTrajectory
from trajectory_ik.core import PoseTargetFollower
from trajectory_ik.core import TrajectoryError
from trajectory_ik.core import TwistJog

DELTA = 1e-6   # [s] finite-difference step


def random_quaternions(rng, count):
    """Return ``count`` random unit quaternions (xyzw)."""
    q = rng.normal(size=(count, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def matrix(q):
    """Return the rotation matrix of an xyzw quaternion."""
    q = np.asarray(q, dtype=float)
    return pin.Quaternion(q / np.linalg.norm(q)).toRotationMatrix()


def angle_between(q1, q2):
    """Return the rotation angle [rad] from q1 to q2 (sign-independent)."""
    return float(np.linalg.norm(pin.log3(matrix(q1).T @ matrix(q2))))


def world_rate(traj, t, delta=DELTA):
    """Return the forward finite-difference angular velocity [rad/s], world frame, at t."""
    r0, r1 = traj.sample(t).rotation(), traj.sample(t + delta).rotation()
    return r0 @ pin.log3(r0.T @ r1) / delta


def example(rng=None, *, start=None, start_time=0.5, **kwargs):
    """Return a trajectory through 5 random waypoints at non-uniform times, and its inputs."""
    rng = rng or np.random.default_rng(7)
    if start is None:
        start = HandState(rng.normal(size=3), random_quaternions(rng, 1)[0],
                          rng.normal(size=3), rng.normal(size=3))
    times = np.array([0.3, 0.5, 1.4, 1.6, 2.5])
    positions = rng.normal(size=(5, 3))
    # Keep each segment's rotation well below π so the short way is unambiguous.
    orientations = [start.orientation]
    for _ in range(5):
        step = Rotation.from_rotvec(rng.normal(size=3) * 0.6)
        orientations.append((Rotation.from_quat(orientations[-1]) * step).as_quat())
    orientations = np.array(orientations[1:])
    traj = HandTrajectory(start, start_time, times, positions, orientations, **kwargs)
    return traj, start, start_time + times, positions, orientations


def one_sided_derivatives(function, t, delta=DELTA):
    """Return second-order backward and forward difference derivatives of ``function`` at t."""
    f0, f1, f2 = function(t), function(t - delta), function(t - 2 * delta)
    g1, g2 = function(t + delta), function(t + 2 * delta)
    return (3 * f0 - 4 * f1 + f2) / (2 * delta), (-3 * f0 + 4 * g1 - g2) / (2 * delta)


def knot_times(traj):
    """Return the interior knot times [s] of the example trajectory (the waypoints but last)."""
    return traj.start_time + np.array([0.3, 0.5, 1.4, 1.6])


# ---------------------------------------------------------------------------------------------
# HandState


def test_hand_state_copies_normalises_and_checks():
    position = np.array([1.0, 2.0, 3.0])
    state = HandState(position, [0.0, 0.0, 0.0, 2.0], np.zeros(3), np.zeros(3))
    position[0] = 9.0
    assert state.position[0] == 1.0
    np.testing.assert_allclose(state.orientation, [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(TrajectoryError):
        HandState([0.0, 0.0], [0, 0, 0, 1], np.zeros(3), np.zeros(3))
    with pytest.raises(TrajectoryError):
        HandState.at_rest([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(TrajectoryError):
        HandState([0.0, np.nan, 0.0], [0, 0, 0, 1], np.zeros(3), np.zeros(3))


def test_hand_state_at_rest_and_rotation():
    q = random_quaternions(np.random.default_rng(1), 1)[0]
    state = HandState.at_rest([1.0, 0.0, 0.0], q)
    assert np.all(state.linear_velocity == 0.0) and np.all(state.angular_velocity == 0.0)
    np.testing.assert_allclose(state.rotation(), pin.Quaternion(q).toRotationMatrix(),
                               atol=1e-12)


# ---------------------------------------------------------------------------------------------
# HandTrajectory: position


def test_passes_through_every_waypoint_at_its_time():
    traj, start, times, positions, orientations = example()
    for t, p, q in zip(times, positions, orientations):
        state = traj.sample(t)
        np.testing.assert_allclose(state.position, p, atol=1e-12)
        assert angle_between(state.orientation, q) < 1e-9
    np.testing.assert_allclose(traj.sample(traj.start_time).position, start.position)
    assert traj.end_time == pytest.approx(times[-1])
    assert traj.duration == pytest.approx(2.5)


def test_velocity_is_the_derivative_of_position():
    traj = example()[0]
    for t in np.linspace(traj.start_time, traj.end_time - 2 * DELTA, 97):
        derivative = (traj.sample(t + DELTA).position - traj.sample(t - DELTA).position) / (
            2 * DELTA) if t > traj.start_time else (
            traj.sample(t + DELTA).position - traj.sample(t).position) / DELTA
        np.testing.assert_allclose(traj.sample(t).linear_velocity, derivative, atol=1e-4)


def test_position_and_velocity_are_continuous_at_knots():
    traj = example()[0]
    for t in knot_times(traj):
        left, right = one_sided_derivatives(lambda x: traj.sample(x).position, t)
        np.testing.assert_allclose(left, right, atol=1e-6)
        np.testing.assert_allclose(traj.sample(t).linear_velocity, right, atol=1e-6)
        np.testing.assert_allclose(traj.sample(t - 1e-9).position,
                                   traj.sample(t + 1e-9).position, atol=1e-7)
        np.testing.assert_allclose(traj.sample(t - 1e-9).linear_velocity,
                                   traj.sample(t + 1e-9).linear_velocity, atol=1e-6)


def test_given_velocities_are_honoured_at_knots():
    rng = np.random.default_rng(3)
    linear = rng.normal(size=(5, 3))
    angular = rng.normal(size=(5, 3))
    traj, start, times, _, _ = example(linear_velocities=linear, angular_velocities=angular)
    for t, v, w in zip(times[:-1], linear, angular):
        state = traj.sample(t)
        np.testing.assert_allclose(state.linear_velocity, v, atol=1e-9)
        np.testing.assert_allclose(state.angular_velocity, w, atol=1e-9)
    # The last knot is honoured from the left; after it the reference holds.
    state = traj.sample(times[-1] - 1e-9)
    np.testing.assert_allclose(state.linear_velocity, linear[-1], atol=1e-6)
    np.testing.assert_allclose(state.angular_velocity, angular[-1], atol=1e-6)
    state = traj.sample(traj.start_time + 1e-12)
    np.testing.assert_allclose(state.linear_velocity, start.linear_velocity, atol=1e-9)
    np.testing.assert_allclose(state.angular_velocity, start.angular_velocity, atol=1e-9)


def test_estimated_velocities_follow_the_three_point_rule():
    # Quadratic motion (position, and angle about a fixed axis) is reproduced exactly by the
    # non-uniform three-point rule at the interior knots; the last knot stops.
    times = np.array([0.2, 0.5, 1.3, 1.5])
    c0, c1, c2 = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.1, -0.4]), np.array([-1., .3, .7])
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    q0 = Rotation.from_rotvec([0.2, -0.1, 0.4])

    def orientation(t):
        return (Rotation.from_rotvec(axis * (0.3 * t + 0.4 * t * t)) * q0).as_quat()

    start = HandState(c0, orientation(0.0), c1, axis * 0.3)
    positions = c0 + np.outer(times, c1) + np.outer(times ** 2, c2)
    orientations = np.array([orientation(t) for t in times])
    traj = HandTrajectory(start, 0.0, times, positions, orientations)
    for t in times[:-1]:
        state = traj.sample(t)
        np.testing.assert_allclose(state.linear_velocity, c1 + 2 * t * c2, atol=1e-12)
        np.testing.assert_allclose(state.angular_velocity, axis * (0.3 + 0.8 * t), atol=1e-12)
    state = traj.sample(times[-1] - 1e-9)
    assert np.linalg.norm(state.linear_velocity) < 1e-6
    assert np.linalg.norm(state.angular_velocity) < 1e-6


# ---------------------------------------------------------------------------------------------
# HandTrajectory: orientation


def test_orientation_is_unit_and_angular_velocity_matches_finite_differences():
    traj = example()[0]
    near_knots = [t + offset for t in knot_times(traj)
                  for offset in (-1e-4, -2 * DELTA, -DELTA / 2, 0.0, DELTA / 2, 1e-4)]
    grid = np.linspace(traj.start_time, traj.end_time - 2 * DELTA, 151)
    for t in np.concatenate([grid, near_knots]):
        state = traj.sample(t)
        assert np.linalg.norm(state.orientation) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(state.angular_velocity, world_rate(traj, t), atol=2e-4)


def test_angular_velocity_is_continuous_at_knots():
    traj = example()[0]
    for t in knot_times(traj):
        left = traj.sample(t - 1e-9).angular_velocity
        right = traj.sample(t + 1e-9).angular_velocity
        np.testing.assert_allclose(left, right, atol=1e-6)
        np.testing.assert_allclose(world_rate(traj, t - DELTA), world_rate(traj, t), atol=2e-4)


def test_zero_velocities_give_slerp_with_smoothstep_timing():
    rng = np.random.default_rng(11)
    start = HandState.at_rest(np.zeros(3), random_quaternions(rng, 1)[0])
    orientations = random_quaternions(rng, 3)
    times = np.array([1.0, 1.5, 3.0])
    traj = HandTrajectory(start, 2.0, times, np.zeros((3, 3)), orientations,
                          angular_velocities=np.zeros((3, 3)))
    knots = np.concatenate([[0.0], times])
    keys = np.vstack([start.orientation, orientations])
    for i in range(3):
        slerp = Slerp([0.0, 1.0], Rotation.from_quat(keys[i:i + 2]))
        for tau in (0.1, 0.25, 0.5, 0.8, 0.95):
            t = 2.0 + knots[i] + tau * (knots[i + 1] - knots[i])
            expected = slerp(3 * tau ** 2 - 2 * tau ** 3).as_quat()
            assert angle_between(traj.sample(t).orientation, expected) < 1e-9


def test_quaternion_sign_flip_takes_the_short_way():
    start = HandState.at_rest(np.zeros(3), [0.0, 0.0, 0.0, 1.0])
    q = Rotation.from_rotvec([0.0, 0.0, math.radians(170.0)]).as_quat()
    plus = HandTrajectory(start, 0.0, [1.0], [[1.0, 0.0, 0.0]], [q])
    minus = HandTrajectory(start, 0.0, [1.0], [[1.0, 0.0, 0.0]], [-q])
    halfway = Rotation.from_quat(minus.sample(0.5).orientation).as_rotvec()
    np.testing.assert_allclose(halfway, [0.0, 0.0, math.radians(85.0)], atol=1e-12)
    for t in (0.2, 0.5, 0.9):
        a, b = plus.sample(t), minus.sample(t)
        np.testing.assert_allclose(a.rotation(), b.rotation(), atol=1e-12)
        np.testing.assert_allclose(a.angular_velocity, b.angular_velocity, atol=1e-12)


def test_any_signs_of_many_waypoints_give_the_same_motion_and_continuous_quaternions():
    rng = np.random.default_rng(13)
    traj, start, times, positions, orientations = example(rng)
    signs = np.array([1.0, -1.0, -1.0, 1.0, -1.0])
    flipped = HandTrajectory(start, traj.start_time, times - traj.start_time, positions,
                             orientations * signs[:, None])
    for t in np.linspace(traj.start_time, traj.end_time, 41):
        a, b = traj.sample(t), flipped.sample(t)
        np.testing.assert_allclose(a.rotation(), b.rotation(), atol=1e-12)
        np.testing.assert_allclose(a.angular_velocity, b.angular_velocity, atol=1e-9)
    for t in knot_times(traj):   # the output quaternion itself has no q/-q jumps
        np.testing.assert_allclose(flipped.sample(t - 1e-9).orientation,
                                   flipped.sample(t + 1e-9).orientation, atol=1e-6)


def test_orientation_none_keeps_the_start_orientation():
    q = random_quaternions(np.random.default_rng(5), 1)[0]
    traj = HandTrajectory(HandState.at_rest(np.zeros(3), q), 0.0, [1.0, 2.0],
                          [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    for t in (0.3, 1.0, 1.7, 5.0):
        state = traj.sample(t)
        assert angle_between(state.orientation, q) < 1e-12
        assert np.linalg.norm(state.angular_velocity) < 1e-12


# ---------------------------------------------------------------------------------------------
# HandTrajectory: switching, holding, validation, size


def test_new_trajectory_from_current_sample_does_not_jump():
    old = example()[0]
    switch = 1.37
    now = old.sample(switch)
    rng = np.random.default_rng(19)
    new = HandTrajectory(now, switch, [0.4, 1.1], rng.normal(size=(2, 3)),
                         random_quaternions(rng, 2))
    before, after = old.sample(switch - 1e-9), new.sample(switch + 1e-9)
    np.testing.assert_allclose(new.sample(switch).position, now.position, atol=1e-12)
    np.testing.assert_allclose(after.position, before.position, atol=1e-7)
    np.testing.assert_allclose(after.linear_velocity, before.linear_velocity, atol=1e-6)
    np.testing.assert_allclose(after.angular_velocity, before.angular_velocity, atol=1e-6)

    def position(t):
        return (old if t < switch else new).sample(t).position

    left, right = one_sided_derivatives(position, switch)
    np.testing.assert_allclose(left, right, atol=1e-6)
    np.testing.assert_allclose(world_rate(old, switch - DELTA), world_rate(new, switch),
                               atol=2e-4)


def test_before_start_is_the_start_state_and_after_end_holds_at_rest():
    linear = np.ones((5, 3))
    traj, start, times, positions, orientations = example(linear_velocities=linear)
    for t in (traj.start_time - 3.0, traj.start_time - 0.01):
        early = traj.sample(t)
        np.testing.assert_allclose(early.position, start.position)
        np.testing.assert_allclose(early.linear_velocity, start.linear_velocity)
    for t in (traj.end_time, traj.end_time + 1e-9, traj.end_time + 100.0):
        state = traj.sample(t)
        np.testing.assert_allclose(state.position, positions[-1], atol=1e-12)
        assert angle_between(state.orientation, orientations[-1]) < 1e-9
        assert np.all(state.linear_velocity == 0.0) and np.all(state.angular_velocity == 0.0)
    assert traj.contains(traj.start_time) and traj.contains(traj.end_time)
    assert not traj.contains(traj.end_time + 1e-6) and not traj.contains(traj.start_time - 1)
    assert traj.finished(traj.end_time) and not traj.finished(traj.end_time - 1e-6)


def test_samples_do_not_alias_internal_state():
    traj = example()[0]
    state = traj.sample(1.0)
    state.position[:] = 100.0
    state.orientation[:] = 0.5
    assert np.all(traj.sample(1.0).position != 100.0)
    late = traj.sample(traj.end_time + 1.0)
    late.linear_velocity[:] = 1.0
    assert np.all(traj.sample(traj.end_time + 1.0).linear_velocity == 0.0)


START = HandState.at_rest([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
GOOD_Q = [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]]


@pytest.mark.parametrize('times, positions, orientations, extra', [
    ([1.0, 1.0], [[0, 0, 1], [0, 0, 2]], None, {}),                     # not increasing
    ([2.0, 1.0], [[0, 0, 1], [0, 0, 2]], None, {}),                     # decreasing
    ([0.0, 0.0], [[0, 0, 0], [0, 0, 0]], None, {}),                     # not increasing at 0
    ([-1.0, 1.0], [[0, 0, 1], [0, 0, 2]], None, {}),                    # negative
    ([0.0, 1.0], [[0, 0, 1], [0, 0, 2]], None, {}),                     # 0 but not the start
    ([0.0], [[0, 0, 0]], None, {}),                                     # nothing after 0
    ([], np.zeros((0, 3)), None, {}),                                   # empty
    ([1.0, np.nan], [[0, 0, 1], [0, 0, 2]], None, {}),                  # NaN time
    ([1.0, np.inf], [[0, 0, 1], [0, 0, 2]], None, {}),                  # Inf time
    ([1.0, 2.0], [[0, 0, 1], [0, np.nan, 2]], None, {}),                # NaN position
    ([1.0, 2.0], [[0, 0, 1], [0, 0, 2]], [[0, 0, 0, 1], [0, 0, 0, 0]], {}),      # zero q
    ([1.0, 2.0], [[0, 0, 1], [0, 0, 2]], [[0, 0, 0, 1], [0, 0, np.nan, 1]], {}),  # NaN q
    ([1.0, 2.0], [[0, 0, 1]], None, {}),                                # length mismatch
    ([1.0, 2.0], [[0, 0, 1], [0, 0, 2]], [[0, 0, 0, 1]], {}),           # length mismatch
    ([1.0, 2.0], [[0, 0, 1], [0, 0, 2]], GOOD_Q, {'linear_velocities': np.zeros((3, 3))}),
    ([1.0, 2.0], [[0, 0, 1], [0, 0, 2]], GOOD_Q, {'angular_velocities': np.zeros((2, 2))}),
    ([1.0, 2.0], [[0, 0, 1], [0, 0, 2]], GOOD_Q, {'linear_velocities': [[0, 0, np.nan]] * 2}),
    ([[1.0, 2.0]], [[0, 0, 1], [0, 0, 2]], None, {}),                   # 2-D times
    ([[1.0], [2.0, 3.0]], [[0, 0, 1], [0, 0, 2]], None, {}),            # ragged times
])
def test_rejects_bad_input(times, positions, orientations, extra):
    with pytest.raises(TrajectoryError) as caught:
        HandTrajectory(START, 0.0, times, positions, orientations, **extra)
    assert str(caught.value).endswith('.')
    assert isinstance(caught.value, ValueError)


def test_rejects_a_non_finite_start_time_and_a_non_state_start():
    with pytest.raises(TrajectoryError):
        HandTrajectory(START, math.nan, [1.0], [[0.0, 0.0, 1.0]])
    with pytest.raises(TrajectoryError):
        HandTrajectory(([0, 0, 0], [0, 0, 0, 1]), 0.0, [1.0], [[0.0, 0.0, 1.0]])


def test_first_point_at_zero_equal_to_start_is_dropped():
    q = Rotation.from_rotvec([0.1, 0.2, 0.3]).as_quat()
    start = HandState([1.0, 2.0, 3.0], q, [0.1, 0.0, 0.0], [0.0, 0.2, 0.0])
    with_zero = HandTrajectory(start, 4.0, [0.0, 1.0], [[1.0, 2.0, 3.0], [1.0, 0.0, 0.0]],
                               [-q, [0.0, 0.0, 0.0, 1.0]])   # -q: the same pose
    without = HandTrajectory(start, 4.0, [1.0], [[1.0, 0.0, 0.0]], [[0.0, 0.0, 0.0, 1.0]])
    for t in (4.2, 4.6):
        a, b = with_zero.sample(t), without.sample(t)
        np.testing.assert_allclose(a.position, b.position, atol=1e-12)
        np.testing.assert_allclose(a.linear_velocity, b.linear_velocity, atol=1e-12)
        np.testing.assert_allclose(a.angular_velocity, b.angular_velocity, atol=1e-12)
    with pytest.raises(TrajectoryError):
        HandTrajectory(start, 4.0, [0.0, 1.0], [[1.0, 2.0, 3.0], [1.0, 0.0, 0.0]],
                       [[0.0, 0.0, 0.0, 1.0]] * 2)   # at 0, but another orientation


def test_ten_thousand_points_construct_and_sample_in_logarithmic_time():
    rng = np.random.default_rng(23)
    count = 10_000
    times = np.cumsum(rng.uniform(0.005, 0.02, size=count))
    positions = np.cumsum(rng.normal(scale=0.01, size=(count, 3)), axis=0)
    orientations = (Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.02, size=(count, 3)),
                                                   axis=0))).as_quat()
    start = HandState.at_rest(np.zeros(3), [0.0, 0.0, 0.0, 1.0])
    big = HandTrajectory(start, 0.0, times, positions, orientations)
    small = HandTrajectory(start, 0.0, times[:10], positions[:10], orientations[:10])
    for i in rng.integers(0, count, size=50):
        np.testing.assert_allclose(big.sample(times[i]).position, positions[i], atol=1e-12)

    def cost(traj):
        grid = rng.uniform(traj.start_time, traj.end_time, size=500).tolist()
        best = math.inf
        for _ in range(5):
            begin = time.perf_counter()
            for t in grid:
                traj.sample(t)
            best = min(best, time.perf_counter() - begin)
        return best

    # A ratio measured side by side, not a time: a linear scan would be ~1000 times slower.
    assert cost(big) < 4.0 * cost(small)


# ---------------------------------------------------------------------------------------------
# PoseTargetFollower


def run(follower, t0, steps, rng=None, dt=0.001):
    """Sample ``follower`` ``steps`` times from t0 (random dt in [0.2, 5] ms when rng given)."""
    times, states, t = [], [], t0
    for _ in range(steps):
        t += rng.uniform(0.0002, 0.005) if rng is not None else dt
        times.append(t)
        states.append(follower.sample(t))
    return np.array(times), states


def check_limits(follower, t0, first, times, states, *, straight=True):
    """Assert speed, acceleration and angular limits; with ``straight``, no overshoot."""
    vmax, amax = follower.max_linear_speed, follower.max_linear_acceleration
    wmax = follower.max_angular_speed
    previous_time, previous = t0, first
    target = follower.target_position
    for t, state in zip(times, states):
        dt = t - previous_time
        assert np.linalg.norm(state.linear_velocity) <= vmax * (1 + 1e-12)
        change = np.linalg.norm(state.linear_velocity - previous.linear_velocity)
        assert change <= amax * dt * (1 + 1e-9) + 1e-15
        assert np.linalg.norm(state.angular_velocity) <= wmax * (1 + 1e-12)
        assert angle_between(previous.orientation, state.orientation) <= wmax * dt * (1 + 1e-9)
        # The reported velocities are those of the motion over the step, except on the step
        # that snaps onto the target (at most a·dt²/2 away), which reports rest.
        displacement = state.position - previous.position
        if np.all(state.linear_velocity == 0.0) and np.all(state.position == target):
            assert np.linalg.norm(displacement) <= 0.5 * amax * dt * dt * (1 + 1e-9)
        else:
            np.testing.assert_allclose(displacement / dt, state.linear_velocity, atol=1e-9)
        turn = pin.log3(matrix(state.orientation) @ matrix(previous.orientation).T)
        np.testing.assert_allclose(turn / dt, state.angular_velocity, atol=1e-7)
        if straight:
            assert (np.linalg.norm(target - state.position)
                    <= np.linalg.norm(target - previous.position) + 1e-12)
        previous_time, previous = t, state


def test_follower_respects_limits_and_arrives_without_overshoot():
    rng = np.random.default_rng(29)
    q0 = Rotation.from_rotvec([0.3, 0.0, 0.0]).as_quat()
    start = HandState.at_rest([0.1, 0.2, 0.3], q0)
    follower = PoseTargetFollower(start, 10.0, max_linear_speed=0.5,
                                  max_linear_acceleration=2.0, max_angular_speed=1.0)
    target_p = np.array([0.6, -0.3, 0.8])
    target_q = Rotation.from_rotvec([0.0, 1.2, 0.5]).as_quat()
    follower.set_target(target_p, target_q)
    times, states = run(follower, 10.0, 2000, rng)
    check_limits(follower, 10.0, start, times, states)
    speeds = [np.linalg.norm(s.linear_velocity) for s in states]
    assert max(speeds) == pytest.approx(0.5)          # it does use the speed it is allowed
    assert follower.reached()
    final = states[-1]
    assert np.all(final.position == target_p) and np.all(final.linear_velocity == 0.0)
    assert angle_between(final.orientation, target_q) < 1e-12
    # Distances to the target never increase, in position and in orientation.
    angles = [angle_between(s.orientation, target_q) for s in states]
    assert all(b <= a + 1e-12 for a, b in zip(angles, angles[1:]))
    # Once there, it holds.
    later = follower.sample(times[-1] + 1.0)
    assert np.all(later.position == target_p) and np.all(later.linear_velocity == 0.0)


@pytest.mark.parametrize('velocity', [[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.4, 0.3, 0.0]])
def test_follower_short_hops_and_a_moving_start_stay_within_limits(velocity):
    for distance in (1e-7, 1e-4, 0.02, 0.2):
        start = HandState([0.0, 0.0, 0.0], [0, 0, 0, 1], velocity, np.zeros(3))
        follower = PoseTargetFollower(start, 0.0, max_linear_speed=0.5)
        follower.set_target([distance, 0.0, 0.0])
        times, states = run(follower, 0.0, 900)
        check_limits(follower, 0.0, start, times, states, straight=not any(velocity))
        assert follower.reached(tolerance=1e-12)


def test_follower_retargeting_mid_motion_is_continuous_in_velocity():
    rng = np.random.default_rng(31)
    start = HandState.at_rest(np.zeros(3), [0.0, 0.0, 0.0, 1.0])
    follower = PoseTargetFollower(start, 0.0, max_linear_speed=0.4,
                                  max_linear_acceleration=1.5, max_angular_speed=0.8)
    follower.set_target([1.0, 0.0, 0.0])
    t0, previous = 0.0, start
    for target in ([0.0, 0.5, 0.0], [-0.3, 0.0, 0.2], [0.2, 0.2, 0.2]):
        times, states = run(follower, t0, 300, rng)
        check_limits(follower, t0, previous, times, states, straight=False)
        t0, previous = times[-1], states[-1]
        assert np.linalg.norm(previous.linear_velocity) > 0.05   # really mid-motion
        follower.set_target(target, Rotation.from_rotvec(target).as_quat())
    times, states = run(follower, t0, 4000, rng)
    check_limits(follower, t0, previous, times, states, straight=False)
    assert follower.reached()


def test_follower_same_time_returns_the_same_state_and_time_must_not_decrease():
    start = HandState([0.0, 0.0, 0.0], [0, 0, 0, 1], [0.1, 0.0, 0.0], [0.0, 0.0, 0.2])
    follower = PoseTargetFollower(start, 1.0, max_linear_speed=0.5)
    first = follower.sample(1.0)
    np.testing.assert_array_equal(first.position, start.position)
    np.testing.assert_array_equal(first.linear_velocity, start.linear_velocity)
    follower.set_target([1.0, 0.0, 0.0])
    a = follower.sample(1.01)
    b = follower.sample(1.01)
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.linear_velocity, b.linear_velocity)
    with pytest.raises(TrajectoryError, match='follower time must not decrease'):
        follower.sample(1.0)


def test_a_jog_sampled_back_in_time_is_refused():
    start = HandState.at_rest([0.0, 0.0, 0.0], [0, 0, 0, 1])
    jog = TwistJog(start, 1.0, max_linear_speed=0.5, max_angular_speed=1.0,
                   max_linear_acceleration=1.0, max_angular_acceleration=1.0, timeout=0.5)
    assert jog.sample(1.01).position.shape == (3,)
    with pytest.raises(TrajectoryError, match='jog time must not decrease'):
        jog.sample(1.0)


def test_a_jog_held_back_holds_while_pushed_on_and_turns_back_at_once():
    """Against a hand that cannot follow: taken back the way it came, then it holds."""
    start = HandState.at_rest([0.0, 0.0, 0.0], [0, 0, 0, 1])
    jog = TwistJog(start, 0.0, max_linear_speed=0.5, max_angular_speed=1.0,
                   max_linear_acceleration=2.0, max_angular_acceleration=1.0, timeout=0.5)
    edge = np.array([0.05, 0.001, 0.0])   # the hand follows to here, a little aside, and stops

    def jogged(linear, ticks, start_tick):
        states = []
        for k in range(start_tick, start_tick + ticks):
            t = 0.001 * k
            jog.set_twist(t, linear, [0.0, 0.0, 0.0])
            states.append(jog.sample(t))
            hand = states[-1].position if states[-1].position[0] < edge[0] else edge
            jog.restrain(hand, 0.002)
        return states
    out = jogged([0.3, 0.0, 0.0], 1000, 1)
    held = out[-500:]
    # Held on the jog's line, 2 mm from the hand, not re-centred on it (which kept its drift).
    assert {tuple(state.position) for state in held} == {tuple(held[0].position)}
    assert np.abs(held[0].position[1:]).max() < 1e-12
    assert np.linalg.norm(held[0].position - edge) == pytest.approx(0.002, rel=1e-6)
    assert all(state.resting for state in held)
    # Turned back, it goes at once, and is not held on the way back.
    back = jogged([-0.3, 0.0, 0.0], 100, 1001)
    assert back[-1].position[0] < held[0].position[0] - 0.005
    assert back[-1].linear_velocity[0] < 0.0


def test_a_jog_ahead_of_a_slower_hand_keeps_its_pace():
    """Taken back to a hand that follows slower, the jog goes on at the hand's pace.

    Stopped dead each time instead, it went on in jerks, speeding up from rest each time.
    """
    jog = TwistJog(HandState.at_rest([0.0, 0.0, 0.0], [0, 0, 0, 1]), 0.0,
                   max_linear_speed=0.5, max_angular_speed=1.0, max_linear_acceleration=2.0,
                   max_angular_acceleration=1.0, timeout=0.5)
    velocities = []
    for k in range(1, 1001):
        t = 0.001 * k
        jog.set_twist(t, [0.3, 0.0, 0.0], [0.0, 0.0, 0.0])
        velocities.append(jog.sample(t).linear_velocity[0])
        jog.restrain(np.array([0.1 * t, 0.0, 0.0]), 0.002)   # the hand: 0.1 m/s
    assert jog.sample(1.0).position[0] == pytest.approx(0.1 + 0.002, abs=5e-4)
    # Once the hand is 2 mm behind, the jog keeps its pace and never stops.
    assert np.asarray(velocities[200:]) == pytest.approx(0.1, abs=0.002 + 1e-9)


def test_a_jog_predicted_ahead_is_not_moved_on():
    """A look ahead extrapolates a jog; it moved the jog on and froze it till then."""
    reference = HandReference(0.001)
    reference.hold(0.0, HandState.at_rest([0.1, 0.0, 0.0], [0, 0, 0, 1]))
    limits = dict(max_linear_speed=0.5, max_angular_speed=1.0, max_linear_acceleration=2.0,
                  max_angular_acceleration=1.0, timeout=0.5)
    positions = []
    for k in range(1, 201):
        t = 0.001 * k
        reference.jog(t, [0.2, 0.0, 0.0], [0.0, 0.0, 0.0], limits)
        now = reference.sample(t)
        ahead = reference.predict(t + 0.05)
        np.testing.assert_allclose(ahead.position, now.position + 0.05 * now.linear_velocity,
                                   rtol=0.0, atol=1e-15)
        positions.append(now.position[0])
    steps = np.diff(positions)
    assert np.all(steps > 0.0)                                        # never frozen
    assert steps[-1] == pytest.approx(0.2 * 0.001, rel=1e-9)          # at the jog's speed


def test_follower_orientation_none_keeps_the_orientation_target():
    start = HandState.at_rest(np.zeros(3), [0.0, 0.0, 0.0, 1.0])
    follower = PoseTargetFollower(start, 0.0, max_linear_speed=1.0, max_angular_speed=2.0)
    target_q = Rotation.from_rotvec([0.0, 0.0, -2.5]).as_quat()
    follower.set_target([0.1, 0.0, 0.0], -target_q)   # either sign: the short way
    follower.set_target([0.2, 0.0, 0.0])
    times, states = run(follower, 0.0, 2000)
    check_limits(follower, 0.0, start, times, states)
    assert angle_between(states[-1].orientation, target_q) < 1e-12
    assert states[200].angular_velocity[2] < 0.0          # turned the short way (about -z)
    assert follower.reached()


def test_follower_lowered_speed_limit_brakes_at_the_acceleration_limit():
    start = HandState.at_rest(np.zeros(3), [0.0, 0.0, 0.0, 1.0])
    follower = PoseTargetFollower(start, 0.0, max_linear_speed=0.5, max_linear_acceleration=2.)
    follower.set_target([2.0, 0.0, 0.0])
    times, states = run(follower, 0.0, 500)
    assert np.linalg.norm(states[-1].linear_velocity) == pytest.approx(0.5)
    follower.set_limits(max_linear_speed=0.1)
    previous = states[-1]
    times, states = run(follower, times[-1], 400)
    speeds = [np.linalg.norm(s.linear_velocity) for s in [previous] + states]
    steps = np.diff(speeds)
    assert np.all(steps <= 1e-12) and np.all(steps >= -2.0 * 0.001 * (1 + 1e-9))
    assert speeds[-1] == pytest.approx(0.1)


def test_follower_rejects_bad_limits_and_targets():
    start = HandState.at_rest(np.zeros(3), [0.0, 0.0, 0.0, 1.0])
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(TrajectoryError):
            PoseTargetFollower(start, 0.0, max_linear_speed=bad)
    follower = PoseTargetFollower(start, 0.0, max_linear_speed=0.5)
    with pytest.raises(TrajectoryError):
        follower.set_limits(max_linear_speed=0.2, max_angular_speed=-1.0)
    assert follower.max_linear_speed == 0.5   # nothing changed on a rejected call
    with pytest.raises(TrajectoryError):
        follower.set_target([0.0, math.nan, 0.0])
    with pytest.raises(TrajectoryError):
        follower.set_target([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(TrajectoryError):
        follower.sample(math.inf)


@pytest.mark.parametrize('form', ['compiled', 'python'])
def test_segment_sample_equals_the_pinocchio_form(form):
    """The compiled sample against p, φ from the polynomial and exp3/Jexp3 from Pinocchio."""
    from trajectory_ik.core.kernels.trajectory_sample import sample_segment
    function = sample_segment if form == 'compiled' else sample_segment.py_func
    rng = np.random.default_rng(9)
    for trial in range(600):
        # Tangents from 0 (exactly) through the series ranges up to large angles.
        scale = 0.0 if trial == 0 else 10.0 ** rng.uniform(-9, 0.3)
        coefficients = rng.normal(size=(4, 6))
        coefficients[:, 3:] *= scale
        tau = float(rng.uniform())
        h = float(rng.uniform(0.01, 2.0))
        rotation = pin.exp3(rng.normal(size=3))
        quaternion = np.array(pin.Quaternion(rotation).coeffs())
        out = np.empty(13)
        function(coefficients, tau, h, rotation, quaternion, out)
        basis = np.array([[1.0, tau, tau ** 2, tau ** 3],
                          [0.0, 1.0 / h, 2 * tau / h, 3 * tau ** 2 / h]])
        values = basis @ coefficients
        tangent, tangent_rate = values[0, 3:], values[1, 3:]
        expected_omega = rotation @ pin.exp3(tangent) @ (pin.Jexp3(tangent) @ tangent_rate)
        expected_q = (pin.Quaternion(quaternion)
                      * pin.Quaternion(pin.exp3_quat(tangent))).coeffs()
        np.testing.assert_allclose(out[0:3], values[0, :3], rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out[7:10], values[1, :3], rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out[3:7], expected_q, rtol=0, atol=1e-14)
        size = np.abs(expected_omega).max() + np.abs(tangent_rate).max() * 1e-3
        np.testing.assert_allclose(out[10:13], expected_omega, rtol=0, atol=1e-12 * size)
