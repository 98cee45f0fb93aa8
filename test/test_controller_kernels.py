"""The tick's compiled loops against the NumPy forms the controller used before them.

Each kernel is checked in the form in use (ahead-of-time, JIT or plain Python: :mod:`.jit`) and
in its plain-Python form, on random inputs with limits hit, infinite limits, NaN and zero limits
mixed in.
"""
import math

import numpy as np
import pytest

from trajectory_ik.core.kernels import jit
from trajectory_ik.core.kernels import tick as controller_kernels

FORMS = ['in use', 'python']


def kernel(name, form):
    function = getattr(controller_kernels, name)
    return function if form == 'in use' else jit.python_form(function)


def scale_to_velocity_limits(velocity, limits):
    """The whole vector scaled so that no |v_k| exceeds its limit (direction kept)."""
    with np.errstate(divide='ignore', invalid='ignore'):
        ratios = np.abs(velocity) / limits
    worst = float(np.max(ratios, initial=0.0))
    if not math.isfinite(float(np.sum(ratios))) or worst <= 1.0:
        return velocity, 1.0
    return velocity / worst, 1.0 / worst


def position_safe_velocity(velocity, position, dt, lower, upper):
    """Each velocity clipped so one period of it does not carry its joint past a limit."""
    return np.clip(velocity, np.minimum(0.0, (lower - position) / dt),
                   np.maximum(0.0, (upper - position) / dt))


def norm(v):
    return math.sqrt(v.dot(v))


def clamp_norm(v, largest):
    n = norm(v)
    if n > largest:
        v *= largest / n


def plain_hand_displacement(reference, previous, hand, dt, max_speed, correction, gain,
                            max_acceleration):
    feedforward = reference - previous
    clamp_norm(feedforward, max_speed * dt)
    if correction:
        error = gain * (previous - hand)
        speed = min(max_speed, math.sqrt(2.0 * max_acceleration * norm(error)))
        clamp_norm(error, speed * dt)
        feedforward = feedforward + error
    return feedforward


def plain_joint_motion(delta_theta, omega_before, theta, q, lower, upper, velocity, dt,
                       max_acceleration, gain, reach, jacobian, theta_measured, lag_gain):
    omega, scale = scale_to_velocity_limits(delta_theta / dt, velocity)
    if not np.isfinite(omega).all():
        omega, scale = np.zeros_like(omega), 0.0
    change = omega - omega_before
    worst = float(np.max(np.abs(change))) / (max_acceleration * dt)
    if worst > 1.0:
        omega = omega_before + change / worst
        scale = min(scale, 1.0 - 1e-12)
    theta_next = np.clip(theta + omega * dt, lower, upper)
    omega = (theta_next - theta) / dt
    residual = norm(reach - jacobian[:3] @ (omega * dt))
    command = omega + lag_gain * (omega - omega_before) + gain * (theta_measured - q)
    command, _ = scale_to_velocity_limits(command, velocity)
    command = position_safe_velocity(command, q, dt, lower, upper)
    if not np.isfinite(command).all():
        command = np.zeros_like(command)
    return omega, theta_next, command, scale, residual


def test_the_kernels_are_compiled_where_they_can_be():
    """Ahead of time where make venv built them, else by Numba's JIT where it is installed."""
    import importlib.util
    import os
    setting = os.environ.get('TRAJECTORY_IK_JIT', '1').strip().lower()
    if setting in ('0', 'false', 'no', 'off'):
        wanted = 'python'
    elif setting != 'jit' and jit.load_aot(jit.AOT_MODULE, jit.SOURCE_HASH)[0] is not None:
        wanted = 'aot'
    else:
        wanted = 'jit' if importlib.util.find_spec('numba') else 'python'
    assert jit.BACKEND == wanted, jit.describe()
    assert jit.AVAILABLE == (wanted != 'python')
    if jit.AVAILABLE:
        python = jit.python_form(controller_kernels.joint_motion)
        assert controller_kernels.joint_motion is not python
        assert controller_kernels.joint_motion.py_func.__code__ is python.__code__


@pytest.mark.parametrize('form', FORMS)
def test_hand_displacement_equals_its_plain_form(form):
    rng = np.random.default_rng(1)
    function = kernel('hand_displacement', form)
    for trial in range(400):
        reference, previous, hand = (rng.normal(size=3) * 10.0 ** rng.uniform(-6, 0)
                                     for _ in range(3))
        args = (0.001, float(rng.choice([0.01, 1.5])), bool(trial % 3), float(rng.uniform(0, 1)),
                float(rng.choice([0.5, 5.0])))
        out = np.empty(6)
        function(reference, previous, hand, *args, out)
        expected = plain_hand_displacement(reference, previous, hand, *args)
        np.testing.assert_allclose(out[:3], expected, rtol=1e-13, atol=1e-18)


@pytest.mark.parametrize('form', FORMS)
def test_step_bounds_brake_before_the_limits(form):
    rng = np.random.default_rng(2)
    function = kernel('step_bounds', form)
    lower = np.array([-1.0, -2.0, -np.inf, 0.0, -0.5])
    upper = np.array([1.0, 2.0, np.inf, 0.3, 0.5])
    for _ in range(200):
        theta = rng.uniform(-2.5, 2.5, 5)
        step_lower, step_upper = np.empty(5), np.empty(5)
        function(theta, lower, upper, 20.0, 0.001, step_lower, step_upper)
        room_up = np.maximum(upper - theta, 0.0)
        room_down = np.maximum(theta - lower, 0.0)
        expected_up = theta + np.minimum(room_up, np.sqrt(40.0 * room_up) * 0.001)
        expected_down = theta - np.minimum(room_down, np.sqrt(40.0 * room_down) * 0.001)
        np.testing.assert_array_equal(step_upper, expected_up)
        np.testing.assert_array_equal(step_lower, expected_down)
        assert np.all(step_lower <= theta) and np.all(step_upper >= theta)


@pytest.mark.parametrize('form', FORMS)
def test_step_shortfall_equals_its_plain_form(form):
    rng = np.random.default_rng(3)
    function = kernel('step_shortfall', form)
    for _ in range(200):
        jacobian = rng.normal(size=(6, 7))
        delta_theta = rng.normal(size=7) * 1e-3
        delta_r = jacobian[:3] @ delta_theta + rng.normal(size=3) * 1e-4
        expected = norm(delta_r - jacobian[:3] @ delta_theta) / norm(delta_r)
        assert function(np.r_[delta_r, 1.0, 2.0, 3.0], jacobian, delta_theta) == pytest.approx(
            expected, rel=1e-12)
    assert function(np.zeros(3), np.ones((3, 7)), np.ones(7)) == 0.0


@pytest.mark.parametrize('form', FORMS)
def test_joint_motion_equals_its_plain_form(form):
    """Velocity, acceleration and position limits hit or not, NaN steps, odd limits."""
    rng = np.random.default_rng(4)
    function = kernel('joint_motion', form)
    n = 7
    limited = {'velocity': 0, 'acceleration': 0, 'position': 0, 'nan': 0}
    for trial in range(1500):
        lower = rng.uniform(-3.0, -0.5, n)
        upper = rng.uniform(0.5, 3.0, n)
        velocity = rng.uniform(0.5, 3.0, n)
        if trial % 7 == 0:
            lower[rng.integers(n)], upper[rng.integers(n)] = -np.inf, np.inf
        if trial % 11 == 0:
            velocity[rng.integers(n)] = rng.choice([0.0, np.inf])
        theta = rng.uniform(lower.clip(-3.0), upper.clip(max=3.0))
        if trial % 5 == 0:   # near a limit
            joint = rng.integers(n)
            theta[joint] = upper[joint] - abs(rng.normal()) * 1e-4 if np.isfinite(
                upper[joint]) else theta[joint]
        q = theta + rng.normal(size=n) * 1e-3
        if trial % 13 == 0:   # the measured arm outside its range
            q[rng.integers(n)] = 3.5
        delta_theta = rng.normal(size=n) * 10.0 ** rng.uniform(-6, -2)
        if trial % 17 == 0:
            delta_theta[rng.integers(n)] = rng.choice([np.nan, np.inf])
        omega_before = rng.normal(size=n) * rng.choice([0.0, 0.5])
        jacobian = rng.normal(size=(6, n))
        reach = rng.normal(size=3) * 1e-3
        theta_measured = theta - rng.choice([0.0, 1.0]) * rng.normal(size=n) * 1e-4
        args = (delta_theta, omega_before, theta, q, lower, upper, velocity, 0.001,
                float(rng.choice([1.0, 20.0, 1e6])), float(rng.choice([0.0, 10.0])), reach,
                jacobian, theta_measured,
                rng.choice([0.0, 2.0, 10.0]) * rng.uniform(0.5, 1.5, n))   # each joint's lag
        omega, theta_next, command = np.empty(n), np.empty(n), np.empty(n)
        scale, residual = function(*args, omega, theta_next, command)
        expected = plain_joint_motion(*args)
        np.testing.assert_allclose(omega, expected[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(theta_next, expected[1], rtol=1e-15, atol=1e-15)
        np.testing.assert_allclose(command, expected[2], rtol=1e-12, atol=1e-12)
        assert scale == pytest.approx(expected[3], rel=1e-13)
        assert residual == pytest.approx(expected[4], rel=1e-9, abs=1e-15)
        assert np.all(np.isfinite(command))
        assert np.all(theta_next >= lower) and np.all(theta_next <= upper)
        limited['velocity'] += 0.0 < scale < 1.0 - 1e-12
        limited['acceleration'] += scale == 1.0 - 1e-12
        limited['position'] += bool(np.any((theta_next == lower) | (theta_next == upper)))
        limited['nan'] += scale == 0.0
    assert min(limited.values()) > 10, limited   # every branch was exercised


def test_a_compiler_failure_leaves_the_plain_function(monkeypatch):
    """No cache directory, a Numba that cannot compile: the package still imports and runs."""
    if jit.BACKEND != 'jit':
        pytest.skip(f'the kernels are not compiled by Numba here ({jit.describe()}); '
                    'test_kernel_backends runs this under TRAJECTORY_IK_JIT=jit')
    attempts = []

    def failing_njit(*args, **kwargs):
        attempts.append(kwargs['cache'])
        raise RuntimeError('cannot cache function: no locator available')
    monkeypatch.setattr(jit.numba, 'njit', failing_njit)

    def plain(x):
        return x + 1.0
    with pytest.warns(RuntimeWarning, match='plain Python'):
        function = jit.compiled('float64(float64)')(plain)
    assert function is plain and function.py_func is plain and function(1.0) == 2.0
    assert attempts == [True, False]   # with the cache, then without it


@pytest.mark.parametrize('form', FORMS)
def test_an_over_limit_step_is_scaled_as_a_whole(form):
    """Direction kept, the worst joint at its limit, the scale returned; none under the limit."""
    function = kernel('joint_motion', form)
    n = 3
    lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
    limits = np.array([1.5, 2.0, np.inf])
    for delta_theta, expected_scale in ((np.array([3.0, -1.0, 0.5]) * 1e-3, 0.5),
                                        (np.array([0.3, -0.1, 0.05]) * 1e-3, 1.0)):
        omega, theta_next, command = np.empty(n), np.empty(n), np.empty(n)
        theta = np.zeros(n)
        scale, _ = function(delta_theta, delta_theta / 0.001, theta, theta, lower, upper, limits,
                            0.001, 1e9, 0.0, np.zeros(3), np.zeros((6, n)), theta, np.zeros(n),
                            omega, theta_next, command)
        assert scale == pytest.approx(expected_scale)
        np.testing.assert_allclose(omega, delta_theta / 0.001 * expected_scale, rtol=1e-12)
        assert np.all(np.abs(omega) <= limits * (1 + 1e-12))


@pytest.mark.parametrize('form', FORMS)
def test_one_period_of_the_command_never_crosses_a_limit(form):
    """Up to a limit and no further; a joint already outside may only come back (or stay)."""
    function = kernel('joint_motion', form)
    rng = np.random.default_rng(5)
    n = 4
    lower, upper = -np.ones(n), np.ones(n)
    outside_seen = 0
    for _ in range(500):
        q = rng.uniform(-1.3, 1.3, n)
        theta = np.clip(q + rng.normal(size=n) * 0.01, lower, upper)
        omega, theta_next, command = np.empty(n), np.empty(n), np.empty(n)
        function(rng.normal(size=n) * 0.01, np.zeros(n), theta, q, lower, upper,
                 np.full(n, 1e6), 0.001, 1e9, float(rng.choice([10.0, 1000.0])), np.zeros(3),
                 np.zeros((6, n)), theta, np.zeros(n), omega, theta_next, command)
        after = q + command * 0.001
        inside = (q >= lower) & (q <= upper)
        assert np.all(after[inside] <= upper[inside] + 1e-12)
        assert np.all(after[inside] >= lower[inside] - 1e-12)
        assert np.all(command[q > upper] <= 0.0) and np.all(command[q < lower] >= 0.0)
        outside_seen += int(np.sum(~inside & (command != 0.0)))
    assert outside_seen > 50   # joints outside their range were commanded back


@pytest.mark.parametrize('form', ['compiled', 'python'])
def test_the_command_rate_limiter_keeps_every_limit_and_reaches_what_is_wanted(form):
    """Random wanted commands, jumps and NaN among them: velocity, acceleration, jerk kept."""
    kernel = controller_kernels.limit_command_rate
    function = kernel if form == 'compiled' else jit.python_form(kernel)
    rng = np.random.default_rng(5)
    n, dt = 7, 0.001
    velocity = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])   # Franka's
    jerk = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
    jerk[6] = 0.0   # off for one joint: passed as it is
    accel = 7.5
    previous, acceleration = np.zeros(n), np.zeros(n)
    sent = [previous.copy()]
    wanted = np.zeros(n)
    passed = []
    for k in range(4000):
        if k % 400 == 0:
            wanted = rng.uniform(-3.0, 3.0, n)   # a jump, some past the velocity limit
        command = wanted.copy()
        if k == 2100:
            command[2] = np.nan
        function(command, previous, acceleration, dt, velocity, accel, jerk)
        assert np.array_equal(command, previous)
        sent.append(command.copy())
        passed.append(command[6] == wanted[6])
    sent = np.array(sent)
    limited = sent[:, :6]
    assert np.all(np.abs(limited) <= velocity[:6] * (1 + 1e-9))
    accelerations = np.diff(limited, axis=0) / dt
    assert np.all(np.abs(accelerations) <= accel * (1 + 1e-9))
    assert np.all(np.abs(np.diff(accelerations, axis=0)) / dt <= jerk[:6] * (1 + 1e-9))
    # Where the wanted command is reachable, it is reached and held (no creeping around it).
    reachable = np.minimum(np.abs(wanted[:6]), velocity[:6]) * np.sign(wanted[:6])
    np.testing.assert_allclose(limited[-1], reachable, atol=1e-9)
    assert all(passed)   # the joint without a jerk limit gets what is wanted


@pytest.mark.parametrize('form', ['compiled', 'python'])
def test_where_the_rate_limits_cannot_all_be_kept_the_velocity_limit_is(form):
    """Jerk limiting met at 20 rad/s² just below the velocity limit (switched on mid-motion).

    Braking from there at 100 rad/s³ would overshoot the limit by 2 rad/s (a²/2j).
    """
    kernel = controller_kernels.limit_command_rate
    function = kernel if form == 'compiled' else jit.python_form(kernel)
    limit = np.array([1.75])
    previous, acceleration = np.array([1.6]), np.array([20.0])
    sent = []
    for _ in range(200):
        command = np.array([5.0])
        function(command, previous, acceleration, 0.001, limit, 20.0, np.array([100.0]))
        sent.append(command[0])
    assert max(sent) <= limit[0] and sent[-1] == limit[0]   # held at the limit, not past it
    assert acceleration[0] == 0.0
    assert np.all(np.diff(sent) >= 0.0)                        # and got there without a dip


@pytest.mark.parametrize('form', FORMS)
def test_the_encoder_step_is_the_smallest_change_seen(form):
    function = kernel('encoder_steps', form)
    step, last = np.zeros(3), np.array([0.0, 1.0, 2.0])
    for q in ([3e-5, 1.0, 2.0], [4e-5, 1.0, 2.0], [2e-5, 1.0, 2.0 + 1e-12]):
        function(np.array(q), last, step)
        np.testing.assert_array_equal(last, q)
    # Steps of 3e-5 then 1e-5 and 2e-5: 1e-5 (up to rounding); joint 2 never moved: unknown.
    assert step[0] == pytest.approx(1e-5, rel=1e-9) and step[1] == 0.0
    assert step[2] == pytest.approx(1e-12, rel=1e-3)


@pytest.mark.parametrize('form', FORMS)
def test_a_joints_offset_is_closed_in_on_through_its_encoders_rounding(form):
    """A joint 0.3 steps ahead of its virtual trajectory, read by a rounding encoder."""
    function = kernel('encoder_offsets', form)
    rng = np.random.default_rng(7)
    resolution, truth = 1e-5, 0.3e-5
    step, offset, out = np.array([resolution, 0.0]), np.zeros(2), np.empty(2)
    theta = np.array([0.4, 0.4])
    raw, kept = [], []
    for _ in range(300):
        theta = theta + rng.uniform(5.0, 25.0, 2) * resolution   # many steps a tick
        q = np.array([np.round((theta[0] + truth) / resolution) * resolution,
                      theta[1] + truth])                        # the second joint: exact
        function(theta, q, step, offset, out)
        raw.append(q[0] - theta[0] - truth)
        kept.append(offset[0] - truth)
        assert abs(offset[0] - (q[0] - theta[0])) <= 0.5 * resolution + 1e-12   # the reading's
        assert out[0] == q[0] - offset[0]
        assert out[1] == theta[1] and offset[1] == pytest.approx(truth)
    # The reading alone is off by up to half a step (0.29 steps RMS); the kept offset closes in.
    assert np.sqrt(np.mean(np.square(raw[100:]))) > 0.2 * resolution
    assert np.max(np.abs(kept[100:])) < 0.03 * resolution
    # A real jump of the offset (two steps) is followed within half a step at the next reading.
    theta = theta + 12.0 * resolution
    q0 = np.round((theta[0] + truth + 2.0 * resolution) / resolution) * resolution
    function(theta, np.array([q0, theta[1]]), step, offset, out)
    assert abs(offset[0] - (q0 - theta[0])) <= 0.5 * resolution + 1e-12


@pytest.mark.parametrize('form', FORMS)
def test_no_joints_offset_is_kept_further_from_its_reading_than_the_finest_step_allows(form):
    """The second joint has only moved fast: its smallest change seen is 20 steps."""
    function = kernel('encoder_offsets', form)
    step, offset, out = np.array([1e-5, 2e-4]), np.zeros(2), np.empty(2)
    theta, q = np.array([0.0, 0.0]), np.array([0.0, 8e-5])
    function(theta, q, step, offset, out)
    assert offset[1] == pytest.approx(8e-5 - 0.5e-5)   # not left at 0, within its 1e-4


@pytest.mark.parametrize('form', FORMS)
def test_the_feedback_rests_within_an_encoder_step_only_while_the_arm_rests(form):
    function = kernel('rest_deadband', form)
    step = np.array([1e-5, 1e-5, 0.0])
    theta_measured = np.array([0.5 + 0.6e-5, 0.5 + 2e-5, 0.5])
    q = np.full(3, 0.5)
    out = np.empty(3)
    gain = 10.0
    # At rest (the third joint's step unknown, its velocity exactly 0): within one step, q;
    # past it, the feedback that pushes a creeping joint on is kept.
    function(theta_measured, q, np.array([0.0, 1e-4, 0.0]), 0.001, step, gain, out)
    np.testing.assert_array_equal(out, [0.5, theta_measured[1], 0.5])
    # A creeping joint two steps ahead is slowed to half its pace, not turned back.
    behind = np.array([0.5, 0.5 - 2e-5, 0.5])
    omega = np.array([0.0, 1e-4, 0.0])
    function(behind, q, omega, 0.001, step, gain, out)
    assert omega[1] + gain * (out[1] - q[1]) == pytest.approx(0.5 * omega[1])
    # A joint with no step seen yet rests by the finest step of the others: its ω at rounding
    # level keeps none of the feedback within a step.
    function(theta_measured, q, np.array([0.0, 0.0, 1e-19]), 0.001, step, gain, out)
    assert out[0] == 0.5
    # Moving (one joint faster than the finest step a period): the feedback keeps all of it.
    function(theta_measured, q, np.array([0.0, 0.0, 0.02]), 0.001, step, gain, out)
    np.testing.assert_array_equal(out, theta_measured)
    function(behind, q, np.array([0.0, 0.02, 0.0]), 0.001, step, gain, out)
    np.testing.assert_array_equal(out, behind)
