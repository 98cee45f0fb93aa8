"""The ik_controller node, spun in-process: topics, parameters, stale input, diagnostics."""
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Path
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from rig import ClockedRig
from rig import Rig
from rig import target_pose
from rig import trajectory_message
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.ik_controller import IKControllerNode
from trajectory_ik.ros.ik_controller.node import DIAGNOSTICS_PERIOD_S
from trajectory_ik.ros.ik_controller.outputs import controller_diagnostics
from trajectory_ik.ros.ik_controller.outputs import LISTENERS_CHECK_S
from trajectory_ik.ros.ik_controller.outputs import PATH_EVERY
from trajectory_ik.ros.ik_controller.state import ControllerState

READY = np.array(bundled.READY_POSES['arm7'])
NAMES = [f'joint_a{i}' for i in range(1, 8)]


def line(rig, offset, duration_s):
    """A trajectory of four points along ``offset`` [m] from the hand, over ``duration_s``."""
    start = rig.node.controller.hand_state_now(rig.t).position
    return trajectory_message([duration_s * k / 4 for k in range(1, 5)],
                              [start + np.asarray(offset) * k / 4 for k in range(1, 5)])


def open_loop(rig, q, ticks):
    """Exchange ``ticks`` joint states all at ``q`` (the arm not moving); return the commands."""
    commands = []
    for _ in range(ticks):
        commands.append(rig.exchange(rig.joint_state(q)))
        rig.t += rig.dt
    return np.array(commands)


def test_trajectory_in_gives_finite_commands_in_joints_order(ros_context):
    """Two controllers, the second with the joints listed in reverse: same motion, reversed."""
    shuffled = [3, 0, 6, 1, 5, 2, 4]   # any order: matched by name
    last = {}
    for joints in (NAMES, NAMES[::-1]):
        rig = Rig(ros_context, joints=joints)
        try:
            order = [NAMES.index(name) for name in rig.model.joint_names]
            q = READY[order]
            first = rig.exchange(rig.joint_state(q[shuffled], names=[
                rig.model.joint_names[i] for i in shuffled]))
            np.testing.assert_allclose(first, 0.0, atol=1e-12)        # holding still
            rig.t += rig.dt
            assert rig.send(line(rig, [0.05, 0.0, -0.05], 0.5))['status'] == 'accepted'
            commands = open_loop(rig, q, 38)
            assert commands.shape == (38, 7) and np.all(np.isfinite(commands))
            assert np.max(np.abs(commands)) > 1e-3                     # it is moving
            last[tuple(joints)] = commands[-1]
        finally:
            rig.close()
    np.testing.assert_allclose(last[tuple(NAMES[::-1])], last[tuple(NAMES)][::-1], atol=1e-9)


def test_parameters_applied_or_rejected_with_reason(ros_context):
    rig = Rig(ros_context)
    try:
        ok = rig.set_parameters([Parameter('epsilon', value=0.05),
                                 Parameter('joint_weights', value=[2.0] * 7),
                                 Parameter('damping', value='singular_value')])
        assert all(r.successful for r in ok)
        # Applied between ticks: the next tick uses them.
        rig.run(1)
        settings = rig.node.controller.settings
        assert settings.epsilon == 0.05 and settings.damping == 'singular_value'
        np.testing.assert_array_equal(settings.joint_weights, [2.0] * 7)
        # The first measured pose became the rest pose, visible as the parameter.
        np.testing.assert_allclose(rig.node.get_parameter('rest_pose').value,
                                   rig.sent_at[0])

        rejected = {
            'epsilon': (Parameter('epsilon', value=-1.0), 'out of range Min: 0.0'),
            'epsilon_nan': (Parameter('epsilon', value=math.nan), 'nan'),
            'weights_length': (Parameter('joint_weights', value=[1.0] * 3), '7 values'),
            'weights_zero': (Parameter('joint_weights', value=[1.0] * 6 + [0.0]), '> 0'),
            'weights_type': (Parameter('joint_weights', value=['a'] * 7), 'parameter type'),
            'rest_outside': (Parameter('rest_pose', value=[0.0, 3.0] + [0.0] * 5),
                             'joint_a2'),
            'damping': (Parameter('damping', value='magic'), 'one of'),
            'control_rate': (Parameter('control_rate', value=10.0), 'read-only'),
        }
        for key, (parameter, reason) in rejected.items():
            result, = rig.set_parameters([parameter])
            assert not result.successful, key
            assert reason in result.reason, (key, result.reason)
        # The old values stay in force.
        assert rig.node.get_parameter('epsilon').value == 0.05
        assert list(rig.node.get_parameter('joint_weights').value) == [2.0] * 7
        assert rig.node.get_parameter('damping').value == 'singular_value'
        # Integers for doubles are taken, exactly (users write -p joint_weights:=[1, 2, ...]).
        assert all(r.successful for r in rig.set_parameters(
            [Parameter('joint_weights', value=[1, 2, 3, 4, 5, 6, 7])]))
        # Types are what the contract says.
        future = rig.parameter_client.get_parameters(['epsilon', 'joint_weights',
                                                      'track_orientation'])
        rig.wait(future.done, 'the parameter service answered')
        values = future.result().values
        assert [v.type for v in values] == [ParameterType.PARAMETER_DOUBLE,
                                            ParameterType.PARAMETER_DOUBLE_ARRAY,
                                            ParameterType.PARAMETER_BOOL]
        assert list(values[1].double_array_value) == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
        rig.run(1)
        np.testing.assert_array_equal(rig.node.controller.settings.joint_weights,
                                      [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    finally:
        rig.close()


def test_stale_joint_states_give_zero_commands_within_two_periods(ros_context):
    """On the timer node (200 Hz here): counted in periods of the node's own clock."""
    rig = ClockedRig(ros_context, control_rate=200.0, pullback_gain=0.0)   # nothing but Δr
    try:
        rig.run(3)
        rig.send(line(rig, [0.1, 0.0, -0.1], 2.0))
        rig.run(30)                        # states keep coming while it moves
        assert np.max(np.abs(rig.commands[-1])) > 1e-3
        timeout = 1.0
        assert all(r.successful for r in rig.set_parameters(
            [Parameter('joint_state_timeout', value=timeout)]))
        rig.run(1)                         # applied between ticks
        rig.wait(lambda: rig.node.measured.silence() > timeout, 'the joint states aged')
        # Stale now, and no period has passed since: the next two must stop the arm.
        stopped = [rig.tick() for _ in range(2)]
        assert any(np.array_equal(c, np.zeros(7)) for c in stopped)
        assert rig.node.state == 'stale'
        for _ in range(5):                 # and it stays stopped, period after period
            np.testing.assert_array_equal(rig.tick(), np.zeros(7))
        # States come back, the arm moved meanwhile: it resumes from the measured pose.
        rig.sim.reset(rig.sim.joint_positions() + 0.01)
        q = rig.sim.joint_positions()
        rig.publish_state(rig.joint_state(q))
        resumed = rig.tick()
        np.testing.assert_array_equal(rig.node.last_result.measured_joints, q)   # a real tick
        assert np.max(np.abs(resumed)) < 1e-6                                    # no jump
        rig.run(1)
        assert rig.node.state == 'holding'
    finally:
        rig.close()


@pytest.mark.parametrize('joints', [['joint_a1', 'nope']])
def test_bad_joints_parameter_fails_with_one_sentence(ros_context, joints):
    from trajectory_ik.core import RobotModelError
    with pytest.raises(RobotModelError, match='nope'):
        IKControllerNode(context=ros_context,
                         parameter_overrides=[Parameter('joints', value=joints)])


def until_received(rig, messages, what):
    """Close the loop period by period until ``messages`` is not empty."""
    deadline = time.monotonic() + 30.0
    while not messages:
        assert time.monotonic() < deadline, f'no {what}'
        rig.run(1)


def diagnostics_of_one_tick(rig, diagnostics):
    """Let the diagnostics fall due (wall time, no tick meanwhile), tick once: its message."""
    since = time.monotonic()
    rig.wait(lambda: time.monotonic() > since + DIAGNOSTICS_PERIOD_S + 0.1, 'diagnostics due')
    diagnostics.clear()
    rig.run(1)
    rig.wait(lambda: diagnostics, '/diagnostics')
    return diagnostics[-1].status[0]


def test_diagnostics_and_paths_follow_a_control_tick_one_per_period(ros_context):
    """On the control timer, after the tick: both due at once go out on two periods."""
    rig = ClockedRig(ros_context)
    diagnostics, paths = [], []
    rig.client.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    rig.client.create_subscription(Path, '/ik_controller/executed_path', paths.append, 10)
    try:
        rig.run(3)
        until_received(rig, paths, 'executed path')   # its poses were recorded at ticks...
        recorded = time_to_seconds(paths[-1].poses[-1].header.stamp)
        period = PATH_EVERY * rig.dt                   # ...one every PATH_EVERY

        def recording(t):
            k = (t - recorded) / period
            return abs(k - round(k)) < 1e-6
        # Up to the tick before a recording one, then no tick until both jobs are due.
        while not recording(rig.t + 2 * rig.dt):
            rig.run(1)
        paths.clear()
        status = diagnostics_of_one_tick(rig, diagnostics)   # tick N: built from that tick
        values = {kv.key: kv.value for kv in status.values}
        assert values['timer_ticks'] == str(rig.node.periods.ticks)
        assert values['tracking_error_m'] == f'{rig.node.last_result.tracking_error:.6g}'
        rig.run(1)             # tick N + 1 (a recording one): the path, not stacked onto N
        rig.wait(lambda: paths, 'the executed path')
        assert time_to_seconds(paths[-1].poses[-1].header.stamp) == pytest.approx(rig.t)
        assert len(diagnostics) == 1
    finally:
        rig.close()


def test_optional_topics_find_new_listeners(ros_context):
    """Lock-step looks for listeners every tick; the timer node within LISTENERS_CHECK_S."""
    for make in (Rig, ClockedRig):
        rig = make(ros_context)
        errors = []
        try:
            rig.run(3)
            rig.client.create_subscription(Float64, '/ik_controller/tracking_error',
                                           errors.append, 10)
            publisher = rig.node.outputs.references.tracking_error
            rig.wait(lambda: publisher.get_subscription_count() > 0, 'matched')
            if make is ClockedRig:   # let the node's next look-up be due (wall time)
                since = time.monotonic()
                rig.wait(lambda: time.monotonic() > since + LISTENERS_CHECK_S, 'look-up due')
            rig.run(10)              # a reference_rate period: it publishes to the new listener
            rig.wait(lambda: errors, 'the tracking error')
            assert errors[-1].data == rig.node.last_result.tracking_error
        finally:
            rig.close()


def tick_result():
    model = RobotModel.from_file(bundled.urdf_path('arm7'))
    controller = TrackingController(model, 0.001, ControllerSettings())
    return controller.tick(0.0, READY)


def test_diagnostics_content():
    result = tick_result()
    array = controller_diagnostics(
        ControllerState.TRACKING, 'arm7', stamp=seconds_to_time(12.5), joint_state_timeout=0.1,
        last_warning='trajectory rejected: it has no points', tick_times=(2.5e-5, 1.25e-4),
        timer_ticks=1234, missed_periods=3, result=result, extra={'closest_pair': 'a/b'})
    status, = array.status
    assert (array.header.stamp.sec, array.header.stamp.nanosec) == (12, 500_000_000)
    assert status.hardware_id == 'arm7' and status.level == DiagnosticStatus.OK
    values = {kv.key: kv.value for kv in status.values}
    assert values == {
        'state': 'tracking', 'last_warning': 'trajectory rejected: it has no points',
        'tick_time_mean_ms': '0.0250', 'tick_time_max_ms': '0.1250', 'timer_ticks': '1234',
        'missed_periods': '3',
        'smallest_singular_value': f'{result.smallest_singular_value:.6g}',
        'manipulability': f'{result.manipulability:.6g}',
        'damping_in_use': f'{result.damping:.6g}',
        'tracking_error_m': f'{result.tracking_error:.6g}',
        'velocity_scale': f'{result.velocity_scale:.4f}',
        'reference_residual_m': f'{result.reference_residual:.6g}', 'closest_pair': 'a/b'}
    assert 0.0 < result.smallest_singular_value and 0.0 < result.manipulability
    stale, = controller_diagnostics(
        ControllerState.STALE, 'arm7', stamp=seconds_to_time(0.0), joint_state_timeout=0.1,
        last_warning='', tick_times=(0.0, 0.0), timer_ticks=0, missed_periods=0).status
    assert stale.level == DiagnosticStatus.ERROR and 'no joint state for more than 0.1 s' in (
        stale.message)
    assert {kv.key for kv in stale.values} == {'state', 'last_warning', 'tick_time_mean_ms',
                                               'tick_time_max_ms', 'timer_ticks',
                                               'missed_periods'}


def test_diagnostics_topic_reports_the_node(ros_context):
    rig = ClockedRig(ros_context)
    diagnostics = []
    rig.client.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    try:
        rig.run(3)
        rig.send(trajectory_message([1.0], [[0.0, 0.0, 0.0]], frame_id='map'))   # a warning
        status = diagnostics_of_one_tick(rig, diagnostics)
        values = {kv.key: kv.value for kv in status.values}
        result = rig.node.last_result
        assert status.name == 'ik_controller: tracking' and status.hardware_id == 'arm7'
        assert values['state'] == 'holding' and status.level == DiagnosticStatus.OK
        assert values['last_warning'].startswith("trajectory rejected: frame_id 'map'")
        assert values['timer_ticks'] == str(rig.node.periods.ticks)   # every period counted
        # The rig's /clock advances one period a step: no period is missed, each is one.
        assert values['missed_periods'] == '0' and values['missed_periods_last_s'] == '0'
        assert values['command_period_max_ms'] == '1.000'
        assert values['command_period_p99_ms'] == '1.000'
        assert float(values['tick_time_mean_ms']) > 0.0
        assert float(values['tick_time_max_ms']) >= float(values['tick_time_mean_ms'])
        for key, value in (('smallest_singular_value', result.smallest_singular_value),
                           ('manipulability', result.manipulability),
                           ('damping_in_use', result.damping)):
            assert values[key] == f'{value:.6g}', key
    finally:
        rig.close()


FALLBACK_URDF = """<?xml version="1.0"?>
<robot name="cylindrical">
  <link name="base_link"/>
  <link name="column"><inertial><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="carriage"><inertial><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tool0"><inertial><mass value="0.5"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="turn" type="continuous">
    <parent link="base_link"/><child link="column"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="lift" type="prismatic">
    <parent link="column"/><child link="carriage"/><origin xyz="0 0 0.5"/><axis xyz="0 0 1"/>
    <limit lower="-0.4" upper="0.4" effort="100" velocity="0"/>
  </joint>
  <joint name="reach" type="prismatic">
    <parent link="carriage"/><child link="tool0"/><origin xyz="0.5 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.3" upper="0.3" effort="100" velocity="0"/>
  </joint>
</robot>
"""


def test_joints_without_velocity_limits_get_the_fallback_limits(ros_context, tmp_path):
    """No URDF velocity limit: 2 rad/s for a revolute joint, 0.5 m/s for a prismatic one."""
    urdf = tmp_path / 'cylindrical.urdf'
    urdf.write_text(FALLBACK_URDF)
    rig = Rig(ros_context, urdf_path=str(urdf), max_linear_speed=10.0,
              max_linear_acceleration=1000.0, max_hand_speed=100.0,
              max_hand_acceleration=1000.0, max_joint_acceleration=1000.0)
    try:
        rig.run(3)
        x, _, z = rig.hand()
        # A quarter turn round the column (in a straight line: in, then out), then up: the
        # reference far faster than the joints can go.
        rig.send_target([0.0, x, z])
        rig.run(1500)
        rig.send_target([0.0, x, z + 0.3])
        rig.run(1500)
        commands = np.abs(np.array(rig.commands))
        limits = np.array([2.0, 0.5, 0.5])
        assert np.all(commands <= limits * (1 + 1e-9))
        assert np.all(commands.max(axis=0) > 0.99 * limits)   # each joint ran at its limit
    finally:
        rig.close()


def test_target_pose_streamed_is_followed(ros_context):
    rig = Rig(ros_context)
    try:
        rig.run(3)
        goal = rig.hand() + np.array([0.0, -0.03, 0.02])
        rig.targets.publish(target_pose(goal, frame_id='base_link'))
        rig.wait(lambda: rig.node.state == 'tracking', 'the target taken')
        rig.run(1500)
        assert np.linalg.norm(rig.hand() - goal) < 1e-3
    finally:
        rig.close()
