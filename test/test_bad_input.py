"""Bad input and faults, one test each.

Each is rejected or sanitised with a clear reason, the node keeps running, and its commands
stay finite and within the limits.
"""
import math
import threading
import time

import numpy as np
import pytest

from rig import assert_safe
from rig import Rig
from rig import trajectory_message
from trajectory_ik.demo import example_paths as paths


@pytest.fixture
def rig(ros_context):
    r = Rig(ros_context)
    r.run(3)   # seeded, holding
    yield r
    r.close()


def offsets(rig, *deltas):
    """Hand positions displaced from the present hand position by ``deltas`` [m]."""
    start = rig.node.controller.hand_state_now(rig.t).position
    return np.array([start + np.asarray(d) for d in deltas])


def test_good_trajectory_is_tracked(rig):
    targets = offsets(rig, [0, -0.02, 0.01], [0, -0.04, 0.02])
    rig.node._on_trajectory(trajectory_message([0.5, 1.0], targets))
    assert rig.node.state == 'tracking'
    rig.run(1300)
    assert np.linalg.norm(rig.hand() - targets[-1]) < 1e-4
    assert rig.node.state == 'holding'
    assert_safe(rig.model, rig.commands)


@pytest.mark.parametrize('case, reason', [
    ('nan_position', 'non-finite positions'),
    ('inf_position', 'non-finite positions'),
    ('nan_quaternion', 'non-finite orientations'),
    ('no_points', 'no points'),
    ('not_increasing', 'not strictly increasing'),
    ('negative_time', 'negative'),
    ('zero_quaternion', 'zero quaternion'),
    ('wrong_frame', "frame_id 'map'"),
    ('far_future', 'ahead'),
    ('no_transform', 'no transform'),
])
def test_bad_trajectories_are_rejected_with_a_reason(rig, case, reason):
    good = offsets(rig, [0, -0.01, 0], [0, -0.02, 0])
    times = [0.5, 1.0]
    quaternions = None
    kwargs = {}
    if case == 'nan_position':
        good[1, 2] = math.nan
    elif case == 'inf_position':
        good[0, 0] = math.inf
    elif case == 'nan_quaternion':
        quaternions = [[0, 0, 0, 1], [0, math.nan, 0, 1]]
    elif case == 'not_increasing':
        times = [0.5, 0.5]
    elif case == 'negative_time':
        times = [-1.0, 1.0]
    elif case == 'zero_quaternion':
        quaternions = [[0, 0, 0, 1], [0, 0, 0, 0]]
    elif case == 'wrong_frame':
        kwargs['frame_id'] = 'map'
    elif case == 'far_future':
        kwargs['stamp'] = rig.t + 1e4
    msg = trajectory_message(times, good, quaternions=quaternions, **kwargs)
    if case == 'no_points':
        msg.points = []
    if case == 'no_transform':
        msg.points[1].transforms = []
    before = rig.node.controller.reference_source
    rig.node._on_trajectory(msg)
    assert rig.node.controller.reference_source is before       # nothing replaced
    assert 'trajectory rejected' in rig.node.warnings[-1]
    assert reason in rig.node.warnings[-1]
    rig.run(50)                                                  # still running, holding
    assert rig.node.state == 'holding'
    np.testing.assert_allclose(rig.commands[-1], 0.0, atol=1e-6)


def test_non_unit_quaternions_are_normalised(ros_context):
    rig = Rig(ros_context, track_orientation=True)
    try:
        rig.run(3)
        start = rig.node.controller.hand_state_now(rig.t)
        targets = offsets(rig, [0, -0.01, 0], [0, -0.02, 0])
        quaternions = [start.orientation * 3.0, start.orientation * 0.5]
        rig.node._on_trajectory(trajectory_message([0.5, 1.0], targets,
                                                   quaternions=quaternions))
        assert rig.node.state == 'tracking'
        assert 'normalised' in rig.node.warnings[-1]
        rig.run(1200)
        assert np.linalg.norm(rig.hand() - targets[-1]) < 1e-4
    finally:
        rig.close()


def test_start_stamp_in_the_past_starts_now_and_says_so(rig):
    targets = offsets(rig, [0, -0.02, 0])
    rig.node._on_trajectory(trajectory_message([1.0], targets, stamp=rig.t - 5.0))
    assert 'in the past' in rig.node.warnings[-1]
    hands = rig.run(1100)
    # It ran the whole second (no skipping ahead): half way at about half time.
    assert np.linalg.norm(hands[500] - targets[0]) > 0.005
    assert np.linalg.norm(hands[-1] - targets[0]) < 1e-4


def test_future_stamp_waits_then_starts(rig):
    targets = offsets(rig, [0, -0.02, 0])
    hand0 = rig.hand().copy()
    rig.node._on_trajectory(trajectory_message([0.5], targets, stamp=rig.t + 0.3))
    hands = rig.run(1000)
    assert np.linalg.norm(hands[250] - hand0) < 1e-6          # still waiting
    assert np.linalg.norm(hands[-1] - targets[0]) < 1e-4


def test_out_of_reach_goes_as_far_as_it_can_then_resumes(rig):
    hand0 = rig.hand().copy()
    far = hand0 + np.array([1.2, 0.0, 0.0])                   # well beyond reach
    back = hand0 + np.array([0.0, -0.03, 0.0])
    rig.node._on_trajectory(trajectory_message([1.0, 2.5, 4.0], [far, far, back]))
    states = []
    hands = rig.run(4600, on_tick=lambda k: states.append(rig.node.state))
    assert 'out_of_reach' in states
    assert 'out of reach' in ' '.join(rig.node.warnings)
    # As far as it could: much closer to the far point than it started, but not there.
    closest = np.min(np.linalg.norm(hands - far, axis=1))
    assert closest < np.linalg.norm(hand0 - far) - 0.2
    # Back within reach: tracking resumes and it gets there.
    assert np.linalg.norm(hands[-1] - back) < 1e-3
    assert rig.node.state == 'holding'
    assert_safe(rig.model, rig.commands)
    # Smooth: no spikes in the commands.
    assert np.max(np.abs(np.diff(np.array(rig.commands), axis=0))) < 0.2


def test_ten_thousand_points_load_off_the_control_loop(ros_context):
    rig = Rig(ros_context)
    rig.node.lockstep = False   # background conversion is for the timer-driven node
    rig.node._now = lambda: rig.t   # ...whose clock, here, is the rig's simulated time
    try:
        rig.run(3)
        start = rig.node.controller.hand_state_now(rig.t).position
        times, positions, _ = paths.circle(start, radius=0.05, speed=0.05, turns=1.6,
                                           sample_period=0.0006)
        assert len(times) > 10000
        msg = trajectory_message(times, positions)
        started = threading.Event()
        real_submit = rig.node._loader.submit

        def submit(job):
            started.set()
            real_submit(job)
        rig.node._loader.submit = submit
        rig.node._on_trajectory(msg)
        assert started.is_set()                 # handed to the worker...
        ticks_while_loading = 0
        deadline = time.monotonic() + 30.0
        while rig.node.state != 'tracking':     # ...while the loop keeps ticking
            rig.run(1)
            ticks_while_loading += 1
            assert time.monotonic() < deadline
        assert ticks_while_loading >= 1
        rig.run(2000)
        reference = rig.node.controller.hand_state_now(rig.t).position
        assert np.linalg.norm(rig.hand() - reference) < 1e-3
        assert np.linalg.norm(reference - start) > 0.01      # it is following the circle
    finally:
        rig.close()


def test_joint_state_problems(rig):
    names = rig.model.joint_names
    q = rig.sim.joint_positions()
    count = len(rig.commands)
    # Missing a joint: ignored.
    rig.node._on_joint_state(rig.joint_state(q[:-1], names=names[:-1]))
    assert len(rig.commands) == count and 'lacks joints' in rig.node.warnings[-1]
    # NaN: ignored.
    bad = q.copy()
    bad[2] = math.nan
    rig.node._on_joint_state(rig.joint_state(bad))
    assert len(rig.commands) == count and 'non-finite' in rig.node.warnings[-1]
    # Fewer positions than names: ignored.
    msg = rig.joint_state(q)
    msg.position = msg.position[:3]
    rig.node._on_joint_state(msg)
    assert len(rig.commands) == count and '3 positions' in rig.node.warnings[-1]
    # A velocity array of another length: positions still used (sanitised), said once.
    msg = rig.joint_state(q)
    msg.velocity = [0.0, 1.0]
    rig.node._on_joint_state(msg)
    assert len(rig.commands) == count + 1 and 'velocity/effort' in rig.node.warnings[-1]
    rig.t += 0.001
    # Extra joints, any order: matched by name.
    order = [3, 0, 6, 1, 5, 2, 4]
    msg = rig.joint_state(q[order], names=[names[i] for i in order])
    msg.name.append('gripper_finger')
    msg.position.append(0.02)
    rig.node._on_joint_state(msg)
    assert len(rig.commands) == count + 2
    np.testing.assert_allclose(rig.node._q, q)
    rig.t += 0.001
    rig.run(20)
    assert_safe(rig.model, rig.commands)


def test_time_going_backwards_restarts_from_the_measured_pose(rig):
    targets = offsets(rig, [0, -0.03, 0])
    rig.node._on_trajectory(trajectory_message([1.0], targets))
    rig.run(300)
    assert rig.node.state == 'tracking'
    # The simulator is reset: time starts again and the arm is elsewhere.
    rig.sim.reset()
    rig.t = 0.001
    rig.run(5)
    assert rig.node.state == 'holding'
    assert 'went backwards' not in ' '.join(rig.node.warnings)   # said as info, not a fault
    np.testing.assert_allclose(rig.node.controller.theta, rig.sim.joint_positions(), atol=1e-3)
    assert np.max(np.abs(rig.commands[-1])) < 1e-3               # no jump


def test_stale_joint_states_zero_the_command_and_resume_without_a_jump(rig):
    rig.node.lockstep = False          # the timer-driven node, as users run it
    rig.node._now = lambda: rig.t      # (its clock, here, is the rig's simulated time)
    targets = offsets(rig, [0, -0.05, 0])
    rig.node._on_trajectory(trajectory_message([1.0], targets))
    rig.run(200)
    assert np.max(np.abs(rig.commands[-1])) > 1e-3               # moving
    time.sleep(rig.node._joint_state_timeout + 0.02)             # a gap in the states
    rig.node._on_timer()                                         # the next period
    assert rig.node.state == 'stale'
    assert 'no joint state' in rig.node.warnings[-1]
    np.testing.assert_array_equal(rig.commands[-1], np.zeros(rig.model.dof))
    rig.node._publish_diagnostics()
    rig.sim.step(None)   # the arm holds still meanwhile
    rig.run(3)
    assert rig.node.state == 'holding'
    assert np.max(np.abs(rig.commands[-1])) < 1e-3


@pytest.mark.parametrize('damping', ['constant', 'manipulability', 'singular_value'])
def test_through_a_singularity_commands_stay_bounded_and_smooth(ros_context, damping):
    """Up to the fully stretched arm (singular) and beyond, and back."""
    rig = Rig(ros_context, damping=damping, epsilon=0.05, damping_threshold=0.05)
    try:
        rig.run(3)
        hand0 = rig.hand().copy()
        top = np.array([0.0, 0.0, 1.45])        # straight up, beyond full stretch (1.306 m)
        rig.node._on_trajectory(trajectory_message([2.0, 3.0, 5.0], [top, top, hand0]))
        hands = rig.run(5200)
        assert_safe(rig.model, rig.commands)
        commands = np.array(rig.commands)
        assert np.max(np.abs(np.diff(commands, axis=0))) < 0.2   # rad/s per tick: no spike
        assert hands[:, 2].max() > 1.25                           # it did stretch up
        assert np.linalg.norm(hands[-1] - hand0) < 2e-3           # and came back
    finally:
        rig.close()


def test_adaptive_damping_is_exact_away_from_singularities(ros_context):
    """A large ε that only acts near singularities tracks like a tiny constant ε."""
    rms = {}
    for damping, epsilon in [('constant', 0.002), ('constant', 0.2),
                             ('manipulability', 0.2), ('singular_value', 0.2)]:
        rig = Rig(ros_context, damping=damping, epsilon=epsilon, damping_threshold=0.01)
        try:
            rig.run(3)
            start = rig.node.controller.hand_state_now(rig.t).position
            times, positions, _ = paths.circle(start, radius=0.08, speed=0.2)
            rig.node._on_trajectory(trajectory_message(times, positions))
            rig.errors.clear()
            rig.run(int(times[-1] * 1000))
            rms[(damping, epsilon)] = float(np.sqrt(np.mean(np.square(rig.errors))))
        finally:
            rig.close()
    small = rms[('constant', 0.002)]
    assert rms[('constant', 0.2)] > 5 * small + 1e-7           # a big constant ε lags
    assert rms[('manipulability', 0.2)] < 2 * small + 1e-7     # the adaptive ones do not
    assert rms[('singular_value', 0.2)] < 2 * small + 1e-7


def test_bursts_of_joint_states_use_the_latest(rig):
    rig.node.lockstep = False          # the timer-driven node: states and ticks are apart
    rig.node._now = lambda: rig.t
    q = rig.sim.joint_positions()
    count = len(rig.commands)
    for k in range(200):               # a burst between two control ticks
        rig.node._on_joint_state(rig.joint_state(q + 1e-6 * k, stamp=rig.t + 1e-6 * k))
    assert len(rig.commands) == count  # no tick per message
    np.testing.assert_allclose(rig.node._q, q + 1e-6 * 199)
    rig.t += 0.001
    rig.run(5)
    assert len(rig.commands) == count + 5
    assert_safe(rig.model, rig.commands)
