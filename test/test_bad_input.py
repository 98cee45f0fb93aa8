"""Bad input and faults, one test each, through the node's topics and parameters.

Each is rejected or sanitised with a clear reason, the node keeps running, and its commands
stay finite and within the limits.
"""
import math
import threading
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from rig import assert_acceleration_bounded
from rig import assert_safe
from rig import ClockedRig
from rig import DEADLINE_S
from rig import Rig
from rig import target_pose
from rig import trajectory_message
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.ros.ik_controller.trajectory_intake import BACKGROUND_MARGIN_S
from trajectory_ik.ros.ik_controller.trajectory_intake import TrajectoryIntake


@pytest.fixture
def rig(ros_context):
    r = Rig(ros_context)
    r.run(3)   # seeded, holding
    yield r
    r.close()


@pytest.fixture
def clocked(ros_context):
    """The timer-driven node, as users run it, on a /clock the rig publishes."""
    r = ClockedRig(ros_context)
    r.run(3)
    yield r
    r.close()


def offsets(rig, *deltas):
    """Hand positions displaced from the present hand position by ``deltas`` [m]."""
    start = rig.node.controller.hand_state_now(rig.t).position
    return np.array([start + np.asarray(d) for d in deltas])


def test_good_trajectory_is_tracked(rig):
    targets = offsets(rig, [0, -0.02, 0.01], [0, -0.04, 0.02])
    status = rig.send(trajectory_message([0.5, 1.0], targets))
    assert status['status'] == 'accepted' and status['points'] == '2'
    assert rig.node.state == 'tracking'
    rig.run(1300)
    assert np.linalg.norm(rig.hand() - targets[-1]) < 1e-4
    assert rig.node.state == 'holding'
    finished = rig.status_of(1, 'finished')
    assert finished is not None and 0.0 < float(finished['max_tracking_error_m']) < 1e-3
    assert_safe(rig.model, rig.commands, rig.sent_at)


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
    status = rig.send(msg)
    assert status['status'] == 'rejected' and reason in status['reason'], status
    assert rig.node.controller.reference_source is before       # nothing replaced
    assert 'trajectory rejected' in rig.node.warnings.latest
    assert reason in rig.node.warnings.latest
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
        status = rig.send(trajectory_message([0.5, 1.0], targets, quaternions=quaternions))
        assert status['status'] == 'accepted'
        assert rig.node.state == 'tracking'
        assert 'normalised' in rig.node.warnings.latest
        rig.run(1200)
        assert np.linalg.norm(rig.hand() - targets[-1]) < 1e-4
    finally:
        rig.close()


def test_start_stamp_in_the_past_starts_now_and_says_so(rig):
    targets = offsets(rig, [0, -0.02, 0])
    rig.send(trajectory_message([1.0], targets, stamp=rig.t - 5.0))
    assert 'in the past' in rig.node.warnings.latest
    hands = rig.run(1100)
    # It ran the whole second (no skipping ahead): half way at about half time.
    assert np.linalg.norm(hands[500] - targets[0]) > 0.005
    assert np.linalg.norm(hands[-1] - targets[0]) < 1e-4


def test_future_stamp_waits_then_starts(rig):
    targets = offsets(rig, [0, -0.02, 0])
    hand0 = rig.hand().copy()
    status = rig.send(trajectory_message([0.5], targets, stamp=rig.t + 0.3))
    assert abs(float(status['start_time']) - (rig.t + 0.3)) < 1e-6
    hands = rig.run(1000)
    assert np.linalg.norm(hands[250] - hand0) < 1e-6          # still waiting
    assert np.linalg.norm(hands[-1] - targets[0]) < 1e-4


def test_out_of_reach_goes_as_far_as_it_can_then_resumes(rig):
    hand0 = rig.hand().copy()
    far = hand0 + np.array([1.2, 0.0, 0.0])                   # well beyond reach
    back = hand0 + np.array([0.0, -0.03, 0.0])
    rig.send(trajectory_message([1.0, 2.5, 4.0], [far, far, back]))
    states = []
    hands = rig.run(4600, on_tick=lambda k: states.append(rig.node.state))
    assert 'out_of_reach' in states
    assert 'out of reach' in ' '.join(rig.node.warnings.recent)
    # As far as it could: much closer to the far point than it started, but not there.
    closest = np.min(np.linalg.norm(hands - far, axis=1))
    assert closest < np.linalg.norm(hand0 - far) - 0.2
    # Back within reach: tracking resumes and it gets there.
    assert np.linalg.norm(hands[-1] - back) < 1e-3
    assert rig.node.state == 'holding'
    assert_safe(rig.model, rig.commands, rig.sent_at)
    # Smooth: the velocity targets change by at most max_joint_acceleration·Δt a tick.
    assert_acceleration_bounded(rig.model, rig.omegas,
                                rig.node.controller.settings.max_joint_acceleration)


def test_held_out_of_reach_the_node_says_so_and_the_arm_rests(rig):
    far = rig.hand() + np.array([1.2, 0.0, 0.0])
    rig.send(trajectory_message([1.0], [far]))
    states = []
    hands = rig.run(2500, on_tick=lambda k: states.append(rig.node.state))
    assert set(states[-1000:]) == {'out_of_reach'}
    assert np.abs(np.diff(hands[-1000:], axis=0)).sum() < 1e-6


class GatedController(TrackingController):
    """A TrackingController whose background preparation waits until the test says go."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.preparing, self.go = threading.Event(), threading.Event()

    def prepare_trajectory(self, *args, **kwargs):
        self.preparing.set()
        assert self.go.wait(DEADLINE_S)
        return super().prepare_trajectory(*args, **kwargs)


def test_ten_thousand_points_load_off_the_control_loop():
    """The intake converts big messages in a worker; the loop ticks on until it is done."""
    model = RobotModel.from_file(bundled.urdf_path('arm7'))
    q = bundled.ready_pose('arm7', model.dof)
    controller = GatedController(model, 0.001, ControllerSettings())
    controller.tick(0.0, q)
    start = controller.hand_state_now(0.0).position
    times, positions, _ = paths.circle(start, radius=0.05, speed=0.05, turns=1.6,
                                       sample_period=0.0006)
    assert len(times) > 10000
    intake = TrajectoryIntake(controller)
    holding = controller.reference_source
    assert intake.receive(trajectory_message(times, positions), 0.001,
                          max_start_delay=60.0, q=q) is None   # handed to the worker...
    assert controller.preparing.wait(DEADLINE_S)
    t = 0.0
    for _ in range(100):     # ...while it works, the loop ticks on, holding
        t += 0.001
        assert intake.collect() is None
        result = controller.tick(t, q)
        q = q + result.command * 0.001
        assert controller.reference_source is holding
        assert np.abs(result.command).max() < 1e-6
    controller.go.set()
    outcome, deadline = None, time.monotonic() + DEADLINE_S
    while outcome is None:
        assert time.monotonic() < deadline, 'the worker did not finish'
        time.sleep(0.001)   # a tick a millisecond, as on the node's timer
        t += 0.001
        outcome = intake.collect()
        result = controller.tick(t, q)
        q = q + result.command * 0.001
    assert outcome.error is None and outcome.start >= 0.001 + BACKGROUND_MARGIN_S
    assert len(outcome.trajectory.waypoints.times) == len(times)
    hands = []
    for _ in range(2000):
        t += 0.001
        result = controller.tick(t, q)
        q = q + result.command * 0.001
        hands.append(result.measured_pose.translation)
    reference = controller.hand_state_now(t).position
    assert np.linalg.norm(hands[-1] - reference) < 1e-3
    # It follows the circle on the circle's own clock (a late start switches in mid-circle).
    into = t - outcome.start
    assert 2.0 <= into < times[-1]
    on_circle = [np.interp(into, times, positions[:, k]) for k in range(3)]
    assert np.linalg.norm(reference - on_circle) < 1e-5


def test_ten_thousand_points_on_the_timer_node_get_their_verdict_from_a_later_tick(clocked):
    rig = clocked
    start = rig.node.controller.hand_state_now(rig.t).position
    times, positions, _ = paths.circle(start, radius=0.05, speed=0.05, turns=1.6,
                                       sample_period=0.0006)
    rig.trajectories.publish(trajectory_message(times, positions))
    rig.wait(lambda: rig.node.progress.received == 1, 'the trajectory received')
    assert rig.statuses == []        # converted off the loop: no verdict in the callback
    deadline = time.monotonic() + DEADLINE_S
    while rig.verdict(1) is None:    # each tick answered meanwhile (take_commands checks)
        rig.run(1)
        assert time.monotonic() < deadline, 'no verdict'
    assert rig.verdict(1)['status'] == 'accepted'
    rig.run(2000)
    reference = rig.node.controller.hand_state_now(rig.t).position
    assert np.linalg.norm(rig.hand() - reference) < 1e-3
    # On the circle where its own clock says (not "away from the start": a turn comes back).
    into = rig.t - float(rig.verdict(1)['start_time'])
    assert 2.0 <= into < times[-1]
    on_circle = [np.interp(into, times, positions[:, k]) for k in range(3)]
    assert np.linalg.norm(reference - on_circle) < 1e-5


def test_joint_state_problems(rig):
    names = rig.model.joint_names
    q = rig.sim.joint_positions()
    # Missing a joint: ignored.
    assert 'lacks joints' in ' '.join(rig.publish_ignored(
        rig.joint_state(q[:-1], names=names[:-1])))
    # NaN: ignored.
    bad = q.copy()
    bad[2] = math.nan
    assert 'non-finite' in ' '.join(rig.publish_ignored(rig.joint_state(bad)))
    # Fewer positions than names: ignored.
    msg = rig.joint_state(q)
    msg.position = msg.position[:3]
    assert '3 positions' in ' '.join(rig.publish_ignored(msg))
    # Every joint, one of them twice: ignored.
    msg = rig.joint_state(list(q) + [0.3], names=list(names) + [names[2]])
    assert f"appear twice: ['{names[2]}']" in ' '.join(rig.publish_ignored(msg))
    # A velocity array of another length: positions still used (sanitised), said.
    rig.t += rig.dt
    msg = rig.joint_state(q)
    msg.velocity = [0.0, 1.0]
    assert 'velocity/effort' in ' '.join(rig.state_warnings(msg))
    rig.take_answer(msg)
    rig.t += rig.dt
    # Extra joints, any order: matched by name.
    order = [3, 0, 6, 1, 5, 2, 4]
    msg = rig.joint_state(q[order], names=[names[i] for i in order])
    msg.name.append('gripper_finger')
    msg.position.append(0.02)
    rig.exchange(msg)
    np.testing.assert_allclose(rig.node.measured.q, q)
    rig.t += rig.dt
    rig.run(20)
    assert_safe(rig.model, rig.commands, rig.sent_at)   # every answer, bad input between


def test_time_going_backwards_restarts_from_the_measured_pose(rig):
    targets = offsets(rig, [0, -0.03, 0])
    rig.send(trajectory_message([1.0], targets))
    rig.run(300)
    assert rig.node.state == 'tracking'
    # The simulator is reset: time starts again and the arm is elsewhere.
    rig.sim.reset()
    rig.t = 0.001
    rig.run(5)
    assert rig.node.state == 'holding'
    assert 'went backwards' not in ' '.join(rig.node.warnings.recent)   # info, not a fault
    aborted = rig.status_of(1, 'aborted')
    assert aborted is not None and 'went backwards' in aborted['reason']
    np.testing.assert_allclose(rig.node.controller.theta, rig.sim.joint_positions(), atol=1e-3)
    assert np.max(np.abs(rig.commands[-1])) < 1e-3               # no jump


def test_stale_joint_states_zero_the_command_and_resume_without_a_jump(clocked):
    rig = clocked
    targets = offsets(rig, [0, -0.05, 0])
    rig.send(trajectory_message([1.0], targets))
    rig.run(200)
    assert np.max(np.abs(rig.commands[-1])) > 1e-3               # moving
    timeout = 1.0
    assert all(r.successful for r in rig.set_parameters(
        [Parameter('joint_state_timeout', value=timeout)]))
    rig.run(1)                                                   # applied between ticks
    # A gap in the states: no period passes until they are older than the timeout.
    rig.wait(lambda: rig.node.measured.silence() > timeout, 'the joint states aged')
    rig.tick()                                                   # the next period
    assert rig.node.state == 'stale'
    assert 'no joint state' in rig.node.warnings.latest
    np.testing.assert_array_equal(rig.commands[-1], np.zeros(rig.model.dof))
    aborted = rig.status_of(1, 'aborted')
    assert aborted is not None and 'stale' in aborted['reason']
    rig.sim.step(None)   # the arm holds still meanwhile
    assert all(r.successful for r in rig.set_parameters(
        [Parameter('joint_state_timeout', value=600.0)]))
    rig.run(3)
    assert rig.node.state == 'holding'
    assert np.max(np.abs(rig.commands[-1])) < 1e-3


def test_older_joint_states_are_ignored_on_the_timer_node(clocked):
    rig = clocked
    q = rig.sim.joint_positions()
    rig.publish_state(rig.joint_state(q))
    older = rig.joint_state(q + 0.01, stamp=rig.t - 0.1)
    assert 'older than the last one' in ' '.join(rig.state_warnings(older))
    np.testing.assert_array_equal(rig.node.measured.q, q)
    assert rig.node.measured.stamp == pytest.approx(rig.t)
    rig.tick()
    np.testing.assert_array_equal(rig.node.last_result.measured_joints, q)


@pytest.mark.parametrize('damping', ['constant', 'manipulability', 'singular_value'])
def test_through_a_singularity_commands_stay_bounded_and_smooth(ros_context, damping):
    """Up to the fully stretched arm (singular) and beyond, and back."""
    rig = Rig(ros_context, damping=damping, epsilon=0.05, damping_threshold=0.05)
    try:
        rig.run(3)
        hand0 = rig.hand().copy()
        top = np.array([0.0, 0.0, 1.45])        # straight up, beyond full stretch (1.306 m)
        rig.send(trajectory_message([2.0, 3.0, 5.0], [top, top, hand0]))
        hands = rig.run(5200)
        assert_safe(rig.model, rig.commands, rig.sent_at)
        assert_acceleration_bounded(rig.model, rig.omegas,
                                    rig.node.controller.settings.max_joint_acceleration)
        assert hands[:, 2].max() > 1.25                           # it did stretch up
        assert np.linalg.norm(hands[-1] - hand0) < 2e-3           # and came back
    finally:
        rig.close()


def test_velocity_targets_change_at_most_max_joint_acceleration_a_tick(ros_context):
    """At the bound: a sudden far target makes ω ramp at exactly max_joint_acceleration."""
    acceleration = 2.0
    rig = Rig(ros_context, max_joint_acceleration=acceleration, max_linear_speed=2.0,
              max_linear_acceleration=100.0)
    try:
        rig.run(3)
        rig.send_target(rig.hand() + np.array([0.0, -0.15, -0.1]))
        rig.run(600)
        largest = assert_acceleration_bounded(rig.model, rig.omegas, acceleration)
        assert largest > 1 - 1e-6          # the bound was reached: it is what held ω back
        assert_safe(rig.model, rig.commands, rig.sent_at)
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
            times, positions, _ = paths.circle(start, radius=0.08, speed=0.2, turns=0.5)
            rig.send(trajectory_message(times, positions))
            rig.errors.clear()
            rig.run(int(times[-1] * 1000))
            rms[(damping, epsilon)] = float(np.sqrt(np.mean(np.square(rig.errors))))
        finally:
            rig.close()
    small = rms[('constant', 0.002)]
    assert rms[('constant', 0.2)] > 5 * small + 1e-7           # a big constant ε lags
    assert rms[('manipulability', 0.2)] < 2 * small + 1e-7     # the adaptive ones do not
    assert rms[('singular_value', 0.2)] < 2 * small + 1e-7


def test_bursts_of_joint_states_use_the_latest(clocked):
    rig = clocked
    q = rig.sim.joint_positions()
    before = len(rig.commands)
    for k in range(200):               # a burst between two control ticks
        rig.states.publish(rig.joint_state(q + 1e-6 * k, stamp=rig.t + 1e-6 * k))
    rig.wait(lambda: rig.node.measured.stamp == pytest.approx(rig.t + 1e-6 * 199),
             'the burst taken')
    assert len(rig.commands) == before   # no tick per message: only the timer ticks
    rig.tick()
    np.testing.assert_allclose(rig.node.last_result.measured_joints, q + 1e-6 * 199)
    rig.run(5)
    assert len(rig.commands) == before + 6
    assert_safe(rig.model, rig.commands[-5:], rig.sent_at[-5:])


# -- streamed target poses --------------------------------------------------------------------

@pytest.mark.parametrize('case, reason', [
    ('wrong_frame', "frame_id 'map' is not base_frame 'base_link'"),
    ('tip_frame', "frame_id 'tool0' is not base_frame"),
    ('nan_position', 'non-finite position or zero quaternion'),
    ('inf_orientation', 'non-finite position or zero quaternion'),
    ('zero_quaternion', 'non-finite position or zero quaternion'),
])
def test_bad_target_poses_are_rejected_with_a_reason(rig, case, reason):
    position, orientation, frame = rig.hand() + [0.0, -0.02, 0.0], [0.0, 0.0, 0.0, 1.0], ''
    if case == 'wrong_frame':
        frame = 'map'
    elif case == 'tip_frame':
        frame = 'tool0'      # a pose is in the base frame; only twists may be in the tip's
    elif case == 'nan_position':
        position[1] = math.nan
    elif case == 'inf_orientation':
        orientation = [0.0, math.inf, 0.0, 1.0]
    elif case == 'zero_quaternion':
        orientation = [0.0, 0.0, 0.0, 0.0]
    before = rig.node.controller.reference_source
    warnings = rig.target_warnings(target_pose(position, orientation, frame))
    assert len(warnings) == 1 and reason in warnings[0], warnings
    assert rig.node.controller.reference_source is before
    rig.run(20)
    assert rig.node.state == 'holding'
    np.testing.assert_allclose(rig.commands[-1], 0.0, atol=1e-6)


def test_target_pose_before_any_joint_state_is_ignored(ros_context):
    rig = Rig(ros_context)
    try:
        warnings = rig.target_warnings(target_pose([0.4, 0.0, 0.6]))
        assert warnings == ['target pose ignored: no joint state received yet']
        assert not rig.node.controller.seeded and rig.node.state == 'waiting'
        rig.run(5)                          # then it starts holding where the arm is
        assert rig.node.state == 'holding'
        np.testing.assert_allclose(rig.commands[-1], 0.0, atol=1e-6)
    finally:
        rig.close()
