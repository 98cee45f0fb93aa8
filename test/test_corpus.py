"""Every robot of the corpus, as it ships, in both nodes: started, then drawing a circle.

The corpus (bench/robot_corpus.py) is every arm PyBullet ships in ``pybullet_data`` and the
bundled arms. For each, ``arm_sim`` and ``ik_controller`` start on its description in
lock-step with collision avoidance on (self-collision from its own collision geometry), the
controller builds its collision model, and the hand draws a 4 cm circle over the topics; the
hand PyBullet reports stays on the reference. How long each takes to start is in
``make bench``, not here.
"""
import numpy as np
import pytest
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter

from conftest import spin_until
from rig import DEADLINE_S
from robot_corpus import ROBOTS
from test_ros_closed_loop import trajectory_message
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.ros.arm_sim import ArmSimNode
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.ik_controller import IKControllerNode

RADIUS = 0.04
SPEED = 0.1


@pytest.fixture
def executor(ros_context):
    ex = EventsExecutor(context=ros_context)
    yield ex
    nodes = ex.get_nodes()
    ex.shutdown()
    for node in nodes:
        node.destroy_node()


def parameters(robot, **more):
    """The ROS parameters of both nodes for ``robot``, in lock-step."""
    values = {'urdf_path': robot.urdf_path, 'lockstep': True, **robot.parameters, **more}
    return [Parameter(name, value=value) for name, value in values.items()]


@pytest.mark.parametrize('robot', ROBOTS, ids=[robot.name for robot in ROBOTS])
def test_both_nodes_start_on_it_and_the_hand_draws_a_circle(robot, ros_context, executor):
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    sim = ArmSimNode(context=ros_context, parameter_overrides=parameters(
        robot, initial_positions=[float(v) for v in robot.start]))
    controller = IKControllerNode(context=ros_context, parameter_overrides=parameters(
        robot, collision_avoidance=True, reference_rate=1000.0))   # poses every tick
    probe = rclpy.create_node('probe', context=ros_context)
    for node in (sim, controller, probe):
        executor.add_node(node)
    assert controller.collision.wait(DEADLINE_S)
    reference, actual = {}, {}

    def keep(into):
        def on_pose(msg):
            into[round(time_to_seconds(msg.header.stamp), 6)] = np.array(
                [msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])
        return on_pose
    probe.create_subscription(PoseStamped, '/ik_controller/reference_pose', keep(reference),
                              100)
    probe.create_subscription(PoseStamped, '/arm_sim/end_effector_pose', keep(actual), 100)
    publisher = probe.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory', 10)
    spin_until(executor, lambda: controller.controller.seeded and sim.sim.time > 0.0,
               timeout_s=DEADLINE_S)
    avoidance = controller.collision.avoidance
    assert avoidance is not None and avoidance.settings.collision_avoidance
    assert avoidance.collision.robot_body_count > 0
    left_out = avoidance.self_pairs.disabled(avoidance.settings.safety_distance)
    assert set(left_out.values()) <= {'adjacent', 'rigid', 'always', 'default', 'start'}
    assert len(left_out) + len(avoidance.link_pairs(avoidance.settings)) == len(
        avoidance.self_pairs.samples)
    spin_until(executor, lambda: publisher.get_subscription_count() > 0, timeout_s=DEADLINE_S)
    start = controller.controller.hand_state_now(0.0).position
    times, positions, velocities = paths.circle(start, radius=RADIUS, speed=SPEED, ramp=0.3,
                                                axes=robot.axes)
    publisher.publish(trajectory_message(times, positions, velocities))
    spin_until(executor, lambda: controller.state == 'tracking', timeout_s=DEADLINE_S)
    begin = sim.sim.time
    spin_until(executor, lambda: sim.sim.time >= begin + times[-1] + 0.1, timeout_s=120.0)
    common = [t for t in sorted(set(reference) & set(actual)) if t >= begin]
    assert len(common) > 0.9 * times[-1] / 0.001
    errors = np.array([np.linalg.norm(reference[t] - actual[t]) for t in common])
    assert np.sqrt(np.mean(errors ** 2)) < 2e-4 and errors.max() < 1e-3, robot.name
    path = np.array([actual[t] for t in common])
    spans = np.ptp(path @ np.array(robot.axes).T, axis=0)
    assert np.all(spans > 1.9 * RADIUS), spans   # it went round
