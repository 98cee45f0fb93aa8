"""The ik_controller node, spun in-process: topics, parameters, stale input."""
import math

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Transform
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory
from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint

from conftest import spin_until
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.ros.ik_controller import IKControllerNode

READY = np.array(bundled.READY_POSES['arm7'])
NAMES = [f'joint_a{i}' for i in range(1, 8)]


class Probe:
    """A test-side node: publishes joint states and trajectories, records commands."""

    def __init__(self, context, executor):
        import rclpy
        self.node = rclpy.create_node('probe', context=context)
        executor.add_node(self.node)
        self.commands = []
        self.states = self.node.create_publisher(JointState, '/joint_states', 10)
        self.trajectories = self.node.create_publisher(MultiDOFJointTrajectory,
                                                       '/ik_controller/trajectory', 10)
        self.node.create_subscription(Float64MultiArray, '/forward_velocity_controller/commands',
                                      lambda m: self.commands.append(np.array(m.data)), 10)

    def publish_state(self, q, names=NAMES, stamp_s=0.0):
        msg = JointState(name=list(names), position=[float(v) for v in q])
        msg.header.stamp.sec = int(stamp_s)
        msg.header.stamp.nanosec = int(round((stamp_s % 1.0) * 1e9))
        self.states.publish(msg)

    def publish_line(self, start, offset, duration_s):
        msg = MultiDOFJointTrajectory()
        for k in range(1, 5):
            point = MultiDOFJointTrajectoryPoint()
            p = start + offset * k / 4
            point.transforms = [Transform()]
            point.transforms[0].translation.x, point.transforms[0].translation.y, \
                point.transforms[0].translation.z = (float(v) for v in p)
            t = duration_s * k / 4
            point.time_from_start = Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
            msg.points.append(point)
        self.trajectories.publish(msg)


def make_controller(executor, context, **overrides):
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    node = IKControllerNode(context=context, parameter_overrides=params)
    executor.add_node(node)
    return node


def hand_of(q):
    return RobotModel.from_file(bundled.urdf_path('arm7')).forward_kinematics(q).translation


def test_trajectory_in_gives_finite_commands_in_joints_order(ros_context, executor):
    """Two controllers, the second with the joints listed in reverse: same motion, reversed."""
    forward = make_controller(executor, ros_context, lockstep=True)
    probe = Probe(ros_context, executor)
    spin_until(executor, lambda: probe.states.get_subscription_count() > 0
               and forward.command_pub.get_subscription_count() > 0)
    shuffled = [NAMES[i] for i in (3, 0, 6, 1, 5, 2, 4)]   # any order: matched by name
    probe.publish_state(READY[[3, 0, 6, 1, 5, 2, 4]], names=shuffled, stamp_s=1.0)
    spin_until(executor, lambda: len(probe.commands) >= 1)
    np.testing.assert_allclose(probe.commands[-1], 0.0, atol=1e-12)   # holding still
    spin_until(executor, lambda: probe.trajectories.get_subscription_count() > 0)
    probe.publish_line(hand_of(READY), np.array([0.05, 0.0, -0.05]), 0.5)
    spin_until(executor, lambda: forward.state == 'tracking')
    for k in range(2, 40):
        probe.publish_state(READY, stamp_s=1.0 + k * 0.001)
        spin_until(executor, lambda: len(probe.commands) >= k)
    commands = np.array(probe.commands[1:])
    assert commands.shape[1] == 7 and np.all(np.isfinite(commands))
    assert np.max(np.abs(commands)) > 1e-3                      # it is moving
    forward_last = commands[-1]
    executor.remove_node(forward)
    forward.destroy_node()

    reverse = make_controller(executor, ros_context, lockstep=True, joints=NAMES[::-1])
    probe.commands.clear()
    spin_until(executor, lambda: reverse.command_pub.get_subscription_count() > 0)
    probe.publish_state(READY, stamp_s=1.0)
    spin_until(executor, lambda: len(probe.commands) >= 1)
    spin_until(executor, lambda: probe.trajectories.get_subscription_count() > 0)
    probe.publish_line(hand_of(READY), np.array([0.05, 0.0, -0.05]), 0.5)
    spin_until(executor, lambda: reverse.state == 'tracking')
    for k in range(2, 40):
        probe.publish_state(READY, stamp_s=1.0 + k * 0.001)
        spin_until(executor, lambda: len(probe.commands) >= k)
    np.testing.assert_allclose(probe.commands[-1], forward_last[::-1], atol=1e-9)


def call_set(executor, client, parameters):
    future = client.set_parameters(parameters)
    spin_until(executor, future.done)
    return future.result().results


def test_parameters_applied_or_rejected_with_reason(ros_context, executor):
    controller = make_controller(executor, ros_context, lockstep=True)
    probe = Probe(ros_context, executor)
    client = AsyncParameterClient(probe.node, 'ik_controller')
    assert client.wait_for_services(timeout_sec=10.0)

    ok = call_set(executor, client, [Parameter('epsilon', value=0.05),
                                     Parameter('joint_weights', value=[2.0] * 7),
                                     Parameter('damping', value='singular_value')])
    assert all(r.successful for r in ok)
    # Applied between ticks: the next tick uses them.
    spin_until(executor, lambda: controller.command_pub.get_subscription_count() > 0)
    probe.publish_state(READY, stamp_s=2.0)
    spin_until(executor, lambda: len(probe.commands) >= 1)
    settings = controller.controller.settings
    assert settings.epsilon == 0.05 and settings.damping == 'singular_value'
    np.testing.assert_array_equal(settings.joint_weights, [2.0] * 7)
    # The first measured pose became the rest pose, visible as the parameter.
    np.testing.assert_allclose(controller.get_parameter('rest_pose').value, READY)

    rejected = {
        'epsilon': (Parameter('epsilon', value=-1.0), ''),
        'epsilon_nan': (Parameter('epsilon', value=math.nan), 'nan'),
        'weights_length': (Parameter('joint_weights', value=[1.0] * 3), '7 values'),
        'weights_zero': (Parameter('joint_weights', value=[1.0] * 6 + [0.0]), '> 0'),
        'weights_type': (Parameter('joint_weights', value=[1, 2, 3, 4, 5, 6, 7]), 'type'),
        'rest_outside': (Parameter('rest_pose', value=[0.0, 3.0] + [0.0] * 5),
                         'joint_a2'),
        'damping': (Parameter('damping', value='magic'), 'one of'),
        'control_rate': (Parameter('control_rate', value=10.0), 'read-only'),
    }
    for key, (parameter, reason) in rejected.items():
        result, = call_set(executor, client, [parameter])
        assert not result.successful, key
        assert result.reason and reason in result.reason, (key, result.reason)
    # The old values stay in force.
    assert controller.get_parameter('epsilon').value == 0.05
    assert controller.get_parameter('joint_weights').value.tolist() == [2.0] * 7
    assert controller.get_parameter('damping').value == 'singular_value'
    # Types are what the contract says.
    future = client.get_parameters(['epsilon', 'joint_weights', 'track_orientation'])
    spin_until(executor, future.done)
    types = [v.type for v in future.result().values]
    assert types == [ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY,
                     ParameterType.PARAMETER_BOOL]


def test_stale_joint_states_give_zero_commands(ros_context, executor):
    controller = make_controller(executor, ros_context, joint_state_timeout=0.05,
                                 control_rate=200.0)
    probe = Probe(ros_context, executor)
    spin_until(executor, lambda: probe.states.get_subscription_count() > 0
               and controller.command_pub.get_subscription_count() > 0
               and probe.trajectories.get_subscription_count() > 0)
    q = READY.copy()
    probe.publish_state(q)
    spin_until(executor, lambda: controller.controller.seeded)
    probe.publish_line(hand_of(READY), np.array([0.1, 0.0, -0.1]), 2.0)
    spin_until(executor, lambda: controller.state == 'tracking')
    for _ in range(30):   # keep states coming while it moves
        probe.publish_state(q)
        executor.spin_once(timeout_sec=0.005)
    assert any(np.max(np.abs(c)) > 1e-3 for c in probe.commands)
    spin_until(executor, lambda: controller.state == 'stale', timeout_s=5.0)
    count = len(probe.commands)
    spin_until(executor, lambda: len(probe.commands) >= count + 5)
    for command in probe.commands[count:]:
        np.testing.assert_array_equal(command, np.zeros(7))
    # States come back: it resumes from the measured pose, without a jump.
    probe.commands.clear()
    probe.publish_state(q)
    spin_until(executor, lambda: controller.state != 'stale' and len(probe.commands) > 0)
    assert np.max(np.abs(probe.commands[0])) < 1e-6


@pytest.mark.parametrize('joints', [['joint_a1', 'nope']])
def test_bad_joints_parameter_fails_with_one_sentence(ros_context, joints):
    from trajectory_ik.core.errors import RobotModelError
    with pytest.raises(RobotModelError, match='not movable joints'):
        IKControllerNode(context=ros_context,
                         parameter_overrides=[Parameter('joints', value=joints)])


def test_diagnostics_and_paths_follow_a_control_tick_one_per_period(ros_context):
    """On the control timer, after the command: never stacked onto one period."""
    node = IKControllerNode(context=ros_context)
    try:
        published = []
        for name, publisher in (('command', node.command_pub),
                                ('diagnostics', node.diagnostics_pub)):
            publisher.publish = lambda msg, name=name: published.append(name)
        paths = []
        node._publish_paths = lambda: paths.append(len(published))
        node._housekeeping[1][2] = node._publish_paths
        node._use_joint_positions(READY.copy(), 0.0)
        for job in node._housekeeping:
            job[0] = 0.0                        # both due now
        node._on_timer()
        assert published == ['command', 'diagnostics'] and paths == []
        node._on_timer()
        assert published == ['command', 'diagnostics', 'command'] and paths == [3]
        node._on_timer()                        # neither is due again for a while
        assert published[3:] == ['command'] and paths == [3]
        assert all(job[0] > 0.0 for job in node._housekeeping)
    finally:
        node.destroy_node()


def test_optional_topics_look_for_listeners_every_tenth_of_a_second_on_the_timer(ros_context):
    """Four lookups a tick cost ~10 µs: the timer looks every 0.1 s (lock-step: every tick)."""
    import time
    from trajectory_ik.ros.ik_controller import LISTENERS_CHECK_S
    node = IKControllerNode(context=ros_context)
    try:
        lookups = []
        count = node.current_pose_pub.get_subscription_count
        node.current_pose_pub.get_subscription_count = lambda: lookups.append(1) or count()
        node._use_joint_positions(READY.copy(), 0.0)
        started = time.monotonic()
        ticks = 0
        while time.monotonic() - started < 0.8 * LISTENERS_CHECK_S:
            node._on_timer()
            ticks += 1
        assert ticks > 20 and len(lookups) == 1
        node._listeners_checked -= LISTENERS_CHECK_S       # a tenth of a second later
        node._on_timer()
        assert len(lookups) == 2
        node.lockstep = True
        for _ in range(3):
            node._publish_reference(0.0, node.last_result)
        assert len(lookups) == 5
    finally:
        node.destroy_node()
