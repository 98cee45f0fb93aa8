"""What clients of a Cartesian servo do: start at the measured pose, jog, wait on a status.

Clients build trajectories from the hand pose they measured, in frames of their own, jog by
twist and wait for completion. The real node in lock-step over topics (test/rig.py).
"""
import math

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
import numpy as np
import pytest
import rclpy

from rig import Rig
from rig import trajectory_message
from rig import wait
from trajectory_ik.core import bundled_robots
from trajectory_ik.core.rotations import angle_between
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.demo import example_paths
from trajectory_ik.ros.ik_controller.status import STATUS_QOS

MAX_JOINT_ACCELERATION = 20.0   # the default of max_joint_acceleration [rad/s²]


@pytest.fixture
def rig(ros_context):
    r = Rig(ros_context)
    r.run(20)
    yield r
    r.close()


def circle_from(start, first_point):
    """A 4 cm circle through ``start`` whose first waypoint, at time 0, is ``first_point``."""
    times, positions, _ = example_paths.circle(start, radius=0.02, speed=0.1)
    return trajectory_message(np.concatenate([[0.0], times]), np.vstack([first_point, positions]))


def assert_no_jump(rig, since: int):
    """Commands change by at most max_joint_acceleration·Δt per tick from ``since`` on."""
    commands = np.array(rig.commands[since - 1:])
    steps = np.abs(np.diff(commands, axis=0)).max()
    assert steps <= MAX_JOINT_ACCELERATION * rig.dt * (1 + 1e-9), steps


def test_a_trajectory_from_the_hand_pose_a_client_measured_is_accepted(rig):
    """The client's own kinematics (PyBullet's, single precision) start the circle at time 0."""
    measured, _ = rig.sim.tip_pose()
    assert 0.0 < np.linalg.norm(measured - rig.node.controller.virtual_hand().position) < 1e-5
    since = len(rig.commands)
    status = rig.send(circle_from(measured, measured))
    assert status['status'] == 'accepted', status
    rig.run(2500)
    assert_no_jump(rig, since)
    assert max(rig.errors[since:]) < 1e-3
    finished = rig.wait_status(1, 'finished')
    assert float(finished['max_tracking_error_m']) < 1e-3


def test_a_first_waypoint_within_start_tolerance_is_folded_in_without_a_jump(rig):
    hand = rig.hand()
    since = len(rig.commands)
    status = rig.send(circle_from(hand, hand + [0.003, -0.002, 0.0]))   # 3.6 mm away
    assert status['status'] == 'accepted', status
    rig.run(400)
    assert_no_jump(rig, since)


def test_a_first_waypoint_beyond_start_tolerance_is_rejected_with_both_distances(rig):
    hand = rig.hand()
    status = rig.send(circle_from(hand, hand + [0.02, 0.0, 0.0]))
    assert status['status'] == 'rejected' and status['level'] == 2
    reason = status['reason']
    assert 'from the reference' in reason and 'from the measured hand' in reason, reason
    assert '20.00 mm' in reason and 'start_tolerance (5 mm, 0.05 rad)' in reason, reason
    before = len(rig.commands)
    rig.run(50)   # and it holds still
    np.testing.assert_allclose(np.array(rig.commands[before:]), 0.0, atol=1e-9)


def test_start_tolerance_is_a_parameter(ros_context):
    rig = Rig(ros_context, start_tolerance=[0.03, 0.1])
    try:
        rig.run(20)
        hand = rig.hand()
        assert rig.send(circle_from(hand, hand + [0.02, 0.0, 0.0]))['status'] == 'accepted'
    finally:
        rig.close()


ARM7_WITH_TABLE = '<link name="table"/><joint name="table_joint" type="fixed">' \
    '<parent link="base_link"/><child link="table"/>' \
    '<origin xyz="0.3 0.1 0.05" rpy="0 0 1.5707963267948966"/></joint></robot>'


def test_waypoints_in_a_frame_fixed_to_the_base_are_transformed(ros_context):
    with open(bundled_robots.urdf_path('arm7'), encoding='utf-8') as handle:
        xml = handle.read().replace('</robot>', ARM7_WITH_TABLE)
    rig = Rig(ros_context, robot_description=xml)
    try:
        rig.run(20)
        hand = rig.hand()
        goal = hand + [0.0, 0.03, -0.02]
        # The goal in the table's frame: rotated 90° about z and offset.
        rotation = rotation_from_quaternion([0.0, 0.0, math.sin(math.pi / 4),
                                             math.cos(math.pi / 4)])
        in_table = rotation.T @ (goal - [0.3, 0.1, 0.05])
        status = rig.send(trajectory_message([1.0], [in_table], frame_id='table'))
        assert status['status'] == 'accepted', status
        rig.run(1500)
        assert np.linalg.norm(rig.hand() - goal) < 1e-4
    finally:
        rig.close()


@pytest.mark.parametrize('frame, words', [
    ('map', "'map' is not a link of the robot"),
    ('link_3', "moves with the controlled joints ['joint_a1', 'joint_a2', 'joint_a3']")])
def test_waypoints_in_unknown_or_moving_frames_are_rejected(rig, frame, words):
    status = rig.send(trajectory_message([1.0], [rig.hand()], frame_id=frame))
    assert status['status'] == 'rejected' and words in status['reason'], status


def jog(rig, ticks, linear=(0.0, 0.0, 0.0), angular=(0.0, 0.0, 0.0), frame_id=''):
    """Stream a twist at 100 Hz for ``ticks`` control periods; return the hand positions."""
    msg = TwistStamped()
    msg.header.frame_id = frame_id
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = linear
    msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z = angular

    def stream(k):
        if k % 10 == 0:
            rig.twists.publish(msg)
    return rig.run(ticks, on_tick=stream)


def test_a_constant_twist_moves_the_hand_in_a_straight_line_at_that_speed(rig):
    velocity = np.array([0.0, 0.08, -0.06])   # 0.1 m/s
    start = rig.hand().copy()
    hands = jog(rig, 1500, linear=velocity)
    cruise = hands[300:1400]   # past the ramp-up, before the end
    direction = velocity / np.linalg.norm(velocity)
    travelled = (cruise[-1] - cruise[0]) @ direction
    expected = np.linalg.norm(velocity) * (len(cruise) - 1) * rig.dt
    assert abs(travelled - expected) < 0.01 * expected, (travelled, expected)
    offsets = hands - start
    across = offsets - np.outer(offsets @ direction, direction)
    assert np.linalg.norm(across, axis=1).max() < 0.01 * expected
    before = len(rig.commands)
    stopping = rig.run(600)   # the twist goes stale: a smooth stop, and the hand stays
    assert_no_jump(rig, before)
    assert np.linalg.norm(stopping[-1] - stopping[-100]) < 1e-5


def test_a_pure_angular_twist_turns_the_hand_in_place(ros_context):
    rig = Rig(ros_context, track_orientation=True)
    try:
        rig.run(20)
        position, orientation = rig.sim.tip_pose()
        turn = 0.5   # rad/s about the tool's own z axis, for π/2
        hands = jog(rig, int(math.pi / 2 / turn / rig.dt), angular=(0.0, 0.0, turn),
                    frame_id='tool0')
        rig.run(400)
        drift = np.linalg.norm(np.vstack([hands, [rig.hand()]]) - position, axis=1).max()
        assert drift < 5e-4, drift
        turned = angle_between(orientation, rig.sim.tip_pose()[1])
        assert abs(turned - math.pi / 2) < 0.1, turned   # plus what the timeout let through
    finally:
        rig.close()


def test_twists_in_other_frames_or_not_finite_are_rejected(rig):
    hand = rig.hand().copy()
    jog(rig, 50, linear=(0.1, 0.0, 0.0), frame_id='link_3')
    assert 'target twist rejected' in rig.node.warnings.latest
    jog(rig, 50, linear=(math.nan, 0.0, 0.0))
    assert 'non-finite' in rig.node.warnings.latest
    assert np.linalg.norm(rig.hand() - hand) < 1e-6


def test_statuses_tell_a_client_what_became_of_each_trajectory(rig):
    hand = rig.hand()
    first = trajectory_message([1.0, 2.0], [hand + [0.0, 0.02, 0.0], hand], stamp=0.0)
    first.header.stamp.sec, first.header.stamp.nanosec = 7, 5
    assert rig.send(first)['stamp'] == '7.000000005'
    rig.run(100)
    second = trajectory_message([0.5], [hand])
    assert rig.send(second)['status'] == 'accepted'
    aborted = rig.wait_status(1, 'aborted')
    assert aborted['reason'] == 'replaced by a newer trajectory' and aborted['level'] == 1
    assert float(aborted['max_tracking_error_m']) < 1e-3
    rig.run(700)
    assert rig.wait_status(2, 'finished')['level'] == 0
    third = trajectory_message([2.0], [hand + [0.0, 0.0, 0.02]])
    assert rig.send(third)['status'] == 'accepted'
    rig.send_target(hand)
    assert rig.wait_status(3, 'aborted')['reason'] == 'replaced by a streamed target pose'


def test_a_client_that_subscribes_late_still_gets_the_statuses(rig, ros_context):
    rig.send(trajectory_message([0.2], [rig.hand()]))
    rig.run(300)
    late = rclpy.create_node('late_client', context=ros_context)
    got = []
    late.create_subscription(DiagnosticStatus, '/ik_controller/trajectory_status',
                             lambda m: got.append(m.message) if m.message != 'running' else None,
                             STATUS_QOS)
    rig.executor.add_node(late)
    try:
        wait(rig.executor, lambda: got[-2:] == ['accepted', 'finished'], 'the late statuses')
    finally:
        rig.executor.remove_node(late)
        late.destroy_node()


def test_joint_states_going_stale_abort_the_trajectory_and_refuse_the_next(ros_context):
    """In lock-step a simulator silent for a second is gone: the client hears it at once."""
    rig = Rig(ros_context, joint_state_timeout=0.1)   # the node's own, not the rig's patience
    try:
        rig.run(20)
        hand = rig.hand()
        assert rig.send(trajectory_message([1.0], [hand + [0.0, 0.02, 0.0]]))['status'] == (
            'accepted')
        rig.run(100)
        aborted = rig.wait_status(1, 'aborted')   # no more joint states: the watchdog
        assert aborted['reason'].startswith('joint states went stale'), aborted
        refused = rig.send(trajectory_message([1.0], [hand]))
        assert refused['status'] == 'rejected' and 'joint states are stale' in refused['reason']
        np.testing.assert_allclose(rig.commands[-1], 0.0)   # and it commanded zero
    finally:
        rig.close()


def test_switching_between_trajectory_target_and_twist_never_makes_the_command_jump(rig):
    hand = rig.hand().copy()
    since = len(rig.commands)
    rig.send(trajectory_message([0.5, 1.0], [hand + [0.0, 0.03, 0.0], hand + [0.0, 0.06, 0.0]]))
    rig.run(300)                                      # mid-way, moving at speed
    jog(rig, 300, linear=(0.05, 0.0, 0.05))           # a twist takes over
    rig.send_target(hand + [0.02, 0.0, -0.02])        # then a target pose
    rig.run(300)
    rig.send(trajectory_message([0.5], [hand]))       # and a trajectory again
    rig.run(800)
    assert_no_jump(rig, since)
    assert np.linalg.norm(rig.hand() - hand) < 1e-4
    assert rig.wait_status(1, 'aborted')['reason'] == 'replaced by jogging'


def test_the_status_names_the_closest_collision_pair_of_the_run(rig):
    """The bundled arm's wrist links are within the influence distance at its ready pose."""
    hand = rig.hand()
    rig.send(trajectory_message([0.3], [hand + [0.0, 0.01, 0.0]]))
    rig.run(500)
    finished = rig.wait_status(1, 'finished')
    assert ' – ' in finished['closest_collision_pair'], finished
    distance = float(finished['closest_collision_distance_m'])
    safety = rig.node.parameters.values['safety_distance']
    assert safety < distance < rig.node.parameters.values['influence_distance']


TORSO = ('<robot name="arm7_on_a_lift"><link name="base"/>'
         '<joint name="torso_lift" type="prismatic"><parent link="base"/>'
         '<child link="base_link"/><axis xyz="0 0 1"/>'
         '<limit lower="0" upper="0.5" effort="1000" velocity="0.2"/></joint>')


def test_the_controller_follows_a_torso_that_another_controller_moves(ros_context):
    """The arm's base rides on a lift it does not command: the measured lift moves the model."""
    with open(bundled_robots.urdf_path('arm7'), encoding='utf-8') as handle:
        xml = handle.read()
    xml = TORSO + xml[xml.index('<link name="base_link">'):]
    joints = [f'joint_a{i}' for i in range(1, 8)]
    rig = Rig(ros_context, robot_description=xml, base_frame='base', joints=joints,
              sim_parameters={'initial_positions': bundled_robots.ready_pose('arm7', 7)})
    try:
        model = rig.model
        assert model.uncontrolled_joint_names == ['torso_lift']
        lift = [0.0]

        def state_with_lift(q=None, **_):
            msg = Rig.joint_state(rig, q)
            msg.name.append('torso_lift')
            msg.position.append(lift[0])
            return msg
        rig.joint_state = state_with_lift
        rig.run(50)
        held = model.forward_kinematics(rig.sim.joint_positions()).translation.copy()
        for k in range(500):            # the lift rises 5 cm in half a second
            lift[0] = 0.05 * min(1.0, k / 400)
            rig.run(1)
        rig.run(1000)
        hand = model.forward_kinematics(rig.sim.joint_positions()).translation
        assert model.uncontrolled_positions[0] == pytest.approx(0.05)
        assert np.linalg.norm(hand - held) < 1e-4   # the hand stayed put in the base frame
    finally:
        rig.close()


def test_a_running_trajectory_reports_how_near_a_singularity_it_goes(rig):
    hand = rig.hand()
    rig.send(trajectory_message([0.6, 1.2], [hand + [0.0, 0.06, 0.0], hand]))
    rig.run(1400)
    running = [s for s in rig.statuses if s['status'] == 'running']
    finished = rig.status_of(1, 'finished')
    assert len(running) >= 2 and finished is not None, rig.statuses
    smallest = [float(s['smallest_singular_value']) for s in running]
    for status in running + [finished]:
        assert float(status['smallest_singular_value']) > 0.0
        assert float(status['manipulability']) > 0.0
        assert float(status['min_smallest_singular_value']) <= float(
            status['smallest_singular_value'])
        assert float(status['min_manipulability']) <= float(status['manipulability'])
    # The least is over the whole run, the ticks between statuses too.
    assert float(finished['min_smallest_singular_value']) <= min(smallest)
    assert len(set(smallest)) > 1          # it changes as the arm moves
