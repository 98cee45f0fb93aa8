"""ik_controller and arm_sim together over real ROS topics, in lock-step (deterministic)."""
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Transform
from geometry_msgs.msg import Twist
import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory
from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint

from conftest import spin_until
from rig import assert_acceleration_bounded
from rig import DEADLINE_S
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.ros.arm_sim import ArmSimNode
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.ik_controller import IKControllerNode


@pytest.fixture
def executor(ros_context):
    """The events executor the shipped nodes spin; nodes added to it are destroyed after."""
    ex = EventsExecutor(context=ros_context)
    yield ex
    nodes = ex.get_nodes()
    ex.shutdown()
    for node in nodes:
        node.destroy_node()


def trajectory_message(times, positions, velocities):
    msg = MultiDOFJointTrajectory()
    for t, p, v in zip(times, positions, velocities):
        point = MultiDOFJointTrajectoryPoint()
        transform = Transform()
        transform.translation.x, transform.translation.y, transform.translation.z = map(float, p)
        point.transforms = [transform]
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.linear.z = map(float, v)
        point.velocities = [twist]
        point.time_from_start = Duration(sec=int(t), nanosec=int(round((t % 1.0) * 1e9)))
        msg.points.append(point)
    return msg


def test_circle_over_ros_topics_in_lockstep(ros_context, executor):
    import rclpy
    sim = ArmSimNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True)])
    controller = IKControllerNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('reference_rate', value=1000.0)])
    probe = rclpy.create_node('probe', context=ros_context)
    for node in (sim, controller, probe):
        executor.add_node(node)
    reference, actual = {}, {}

    def on_reference(msg):
        reference[round(time_to_seconds(msg.header.stamp), 6)] = np.array(
            [msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])

    def on_actual(msg):
        actual[round(time_to_seconds(msg.header.stamp), 6)] = np.array(
            [msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
    probe.create_subscription(PoseStamped, '/ik_controller/reference_pose', on_reference, 100)
    probe.create_subscription(PoseStamped, '/arm_sim/end_effector_pose', on_actual, 100)
    publisher = probe.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory', 10)

    spin_until(executor, lambda: controller.controller.seeded and sim.sim.time > 0.0,
               timeout_s=DEADLINE_S)
    spin_until(executor, lambda: publisher.get_subscription_count() > 0, timeout_s=DEADLINE_S)
    start = controller.controller.hand_state_now(0.0).position
    times, positions, velocities = paths.circle(start, radius=0.1, speed=0.2, ramp=0.3)
    publisher.publish(trajectory_message(times, positions, velocities))
    spin_until(executor, lambda: controller.state == 'tracking', timeout_s=DEADLINE_S)
    begin = sim.sim.time
    spin_until(executor, lambda: sim.sim.time >= begin + times[-1] + 0.1, timeout_s=120.0)

    # Pair each reference r(t) with the hand PyBullet reported at the same simulated time.
    common = sorted(set(reference) & set(actual))
    common = [t for t in common if t >= begin]
    assert len(common) > 0.9 * times[-1] / 0.001
    errors = np.array([np.linalg.norm(reference[t] - actual[t]) for t in common])
    rms = float(np.sqrt(np.mean(errors ** 2)))
    assert rms < 1e-3, rms
    path = np.array([actual[t] for t in common])
    assert np.ptp(path[:, 1]) > 0.19 and np.ptp(path[:, 2]) > 0.19   # it went round

    # Reset the simulator: the controller notices time going back and holds the new pose.
    client = probe.create_client(Trigger, '/arm_sim/reset')
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    spin_until(executor, future.done, timeout_s=DEADLINE_S)
    assert future.result().success
    spin_until(executor, lambda: controller.state == 'holding' and sim.sim.time > 0.05,
               timeout_s=DEADLINE_S)
    assert np.max(np.abs(controller.last_result.command)) < 1e-3   # no jump: it holds


def lockstep_pair(ros_context, executor, **controller_parameters):
    """Both nodes in lock-step and a probe node, all on ``executor``; waits for the loop."""
    import rclpy
    sim = ArmSimNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True)])
    controller = IKControllerNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('reference_rate', value=1000.0)] + [
        Parameter(k, value=v) for k, v in controller_parameters.items()])
    probe = rclpy.create_node('probe', context=ros_context)
    for node in (sim, controller, probe):
        executor.add_node(node)
    spin_until(executor, lambda: controller.controller.seeded and sim.sim.time > 0.0,
               timeout_s=DEADLINE_S)
    return sim, controller, probe


def test_target_pose_is_approached_at_max_linear_speed(ros_context, executor):
    sim, controller, probe = lockstep_pair(ros_context, executor, max_linear_speed=0.1)
    references = []
    probe.create_subscription(PoseStamped, '/ik_controller/reference_pose', lambda m: (
        references.append([m.pose.position.x, m.pose.position.y, m.pose.position.z])), 100)
    publisher = probe.create_publisher(PoseStamped, '/ik_controller/target_pose', 10)
    spin_until(executor, lambda: publisher.get_subscription_count() > 0, timeout_s=DEADLINE_S)
    start = controller.controller.hand_state_now(0.0)
    target = PoseStamped()
    target.header.frame_id = 'base_link'
    goal = start.position + np.array([0.0, -0.06, 0.03])
    target.pose.position.x, target.pose.position.y, target.pose.position.z = map(float, goal)
    (target.pose.orientation.x, target.pose.orientation.y, target.pose.orientation.z,
     target.pose.orientation.w) = map(float, start.orientation)
    publisher.publish(target)
    spin_until(executor, lambda: controller.state == 'tracking', timeout_s=DEADLINE_S)
    begin = sim.sim.time
    spin_until(executor, lambda: sim.sim.time > begin + 1.5, timeout_s=60.0)
    path = np.array(references)
    speeds = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.001
    assert speeds.max() <= 0.1 * (1 + 1e-6)            # never faster than allowed
    assert speeds.max() > 0.09                          # but it does cruise near it
    np.testing.assert_allclose(path[-1], goal, atol=1e-6)
    hand, _ = sim.sim.tip_pose()
    assert np.linalg.norm(hand - goal) < 1e-3


def test_retuning_while_the_arm_moves(ros_context, executor):
    """ε, weights, rest pose, gains and track_orientation change mid-circle: no jump."""
    from rclpy.parameter_client import AsyncParameterClient
    sim, controller, probe = lockstep_pair(ros_context, executor)
    publisher = probe.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory', 10)
    client = AsyncParameterClient(probe, 'ik_controller')
    assert client.wait_for_services(timeout_sec=10.0)
    spin_until(executor, lambda: publisher.get_subscription_count() > 0, timeout_s=DEADLINE_S)
    start = controller.controller.hand_state_now(0.0).position
    times, positions, velocities = paths.circle(start, radius=0.08, speed=0.15, ramp=0.3)
    publisher.publish(trajectory_message(times, positions, velocities))
    spin_until(executor, lambda: controller.state == 'tracking', timeout_s=DEADLINE_S)
    changes = [
        [Parameter('epsilon', value=0.1), Parameter('joint_weights', value=[4.0] + [1.0] * 6)],
        [Parameter('rest_pose', value=[0.3, 0.6, 0.0, 1.5, 0.0, 0.9, 0.0]),
         Parameter('pullback_gain', value=3.0)],
        [Parameter('track_orientation', value=True),
         Parameter('damping', value='manipulability')],
        [Parameter('joint_feedback_gain', value=50.0), Parameter('epsilon', value=0.01)],
    ]
    omegas, errors = {}, []     # ω by the stamp of the period it ends (one message a tick)
    probe.create_subscription(JointState, '/ik_controller/joint_reference', lambda m: (
        omegas.__setitem__(round(time_to_seconds(m.header.stamp), 6), np.array(m.velocity))),
        1000)
    probe.create_subscription(Float64, '/ik_controller/tracking_error',
                              lambda m: errors.append(m.data), 1000)
    begin = sim.sim.time
    for k, change in enumerate(changes):
        future = client.set_parameters(change)
        spin_until(executor, future.done, timeout_s=DEADLINE_S)
        assert all(r.successful for r in future.result().results)
        until = begin + (k + 1) * times[-1] / len(changes)
        spin_until(executor, lambda: sim.sim.time >= until, timeout_s=120.0)
    settings = controller.controller.settings
    assert settings.track_orientation and settings.epsilon == 0.01
    np.testing.assert_allclose(settings.rest_pose, [0.3, 0.6, 0.0, 1.5, 0.0, 0.9, 0.0])
    assert len(errors) > 0.9 * times[-1] / 0.001 and max(errors) < 2e-3
    # No spike when settings change: |Δω| ≤ max_joint_acceleration·Δt, tick after tick.
    stamps = sorted(omegas)
    pairs = [(a, b) for a, b in zip(stamps, stamps[1:]) if abs(b - a - 0.001) < 1e-7]
    assert len(pairs) > 0.9 * times[-1] / 0.001
    for a, b in pairs:
        assert_acceleration_bounded(controller.model, [omegas[a], omegas[b]],
                                    settings.max_joint_acceleration)


@pytest.mark.parametrize('control_rate', [500.0, 1000.0])
def test_on_a_ur_like_drive_the_controller_measures_the_loop_and_keeps_to_the_circle(
        ros_context, executor, control_rate):
    """arm_sim's UR-like drive (500 Hz, late, soft, quantised), the controller at 500 Hz or 1 kHz.

    At 1 kHz, ticked by the drive's states, it plans for the 2 ms its commands are held.

    In lock-step the controller's clock is the stamps', so the state's 2 ms count in the
    delay it measures; the hand is judged on the second of two laps.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    sim = ArmSimNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('drive_preset', value='ur_like')])
    controller = IKControllerNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('control_rate', value=control_rate),
        Parameter('reference_rate', value=control_rate)])
    probe = rclpy.create_node('probe', context=ros_context)
    for node in (sim, controller, probe):
        executor.add_node(node)
    reference, actual, health = {}, {}, []

    def keep(into):
        def on_pose(msg):
            into[round(time_to_seconds(msg.header.stamp), 6)] = np.array(
                [msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        return on_pose

    def on_diagnostics(msg):
        health.extend({kv.key: kv.value for kv in status.values} for status in msg.status
                      if status.name.startswith('ik_controller'))
    probe.create_subscription(PoseStamped, '/ik_controller/reference_pose', keep(reference), 100)
    probe.create_subscription(PoseStamped, '/arm_sim/end_effector_pose', keep(actual), 100)
    probe.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    publisher = probe.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory', 10)
    spin_until(executor, lambda: controller.controller.seeded and sim.sim.time > 0.0
               and publisher.get_subscription_count() > 0, timeout_s=DEADLINE_S)
    start = controller.controller.hand_state_now(0.0).position
    times, positions, velocities = paths.circle(start, radius=0.04, speed=0.1, turns=2)
    publisher.publish(trajectory_message(times, positions, velocities))
    spin_until(executor, lambda: controller.state == 'tracking', timeout_s=DEADLINE_S)
    begin = sim.sim.time
    spin_until(executor, lambda: sim.sim.time >= begin + times[-1] + 0.1, timeout_s=120.0)
    count = len(health)
    spin_until(executor, lambda: len(health) > count, timeout_s=DEADLINE_S)

    second_lap = [t for t in sorted(set(reference) & set(actual))
                  if begin + times[-1] / 2 <= t <= begin + times[-1]]
    assert len(second_lap) > 0.9 * times[-1] / 2 / 0.002
    errors = np.array([np.linalg.norm(reference[t] - actual[t]) for t in second_lap])
    rms = float(np.sqrt(np.mean(errors ** 2)))
    assert rms < 5e-6, rms        # uncompensated: about 0.3 mm (test_loop_compensation)
    figures = health[-1]
    assert float(figures['measured_delay_ms']) == pytest.approx(4.0, abs=0.5)   # 2 + 2 ms
    assert float(figures['measured_lag_ms']) == pytest.approx(10.0, rel=0.1)
    assert float(figures['state_age_ms']) == 0.0          # lock-step: now is the stamp
    # At 1 kHz half its periods pass without a state: missed, as the diagnostics say.
    missed = int(figures['missed_periods_last_s'])
    assert missed == 0 if control_rate == 500.0 else missed == pytest.approx(500, abs=2)
    assert float(figures['command_period_max_ms']) == pytest.approx(2.0, abs=1e-6)
