"""Fitting a ROS workspace: robot_description topic, position interface, RViz, sim time."""
from nav_msgs.msg import Path
import numpy as np
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from conftest import spin_until
from rig import Rig
from rig import trajectory_message
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.ros.arm_sim import ArmSimNode
from trajectory_ik.ros.controller_messages import PATH_LENGTH
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.ik_controller import IKControllerNode
from trajectory_ik.ros.ik_controller import PATH_EVERY


def test_urdf_from_the_robot_description_topic(ros_context, executor):
    """Both parameters empty: the URDF comes from /robot_description (transient local)."""
    import rclpy
    publisher_node = rclpy.create_node('robot_state_publisher', context=ros_context)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    publisher = publisher_node.create_publisher(String, '/robot_description', latched)
    with open(bundled.urdf_path('planar3')) as handle:
        publisher.publish(String(data=handle.read()))   # before anyone listens: latched
    node = IKControllerNode(context=ros_context, parameter_overrides=[
        Parameter('urdf_path', value='')])
    executor.add_node(node)
    executor.add_node(publisher_node)
    assert node.model.robot_name == 'planar3'
    assert node.model.joint_names == ['joint_1', 'joint_2', 'joint_3']


def test_position_interface_publishes_theta(ros_context, executor):
    import rclpy
    rig = Rig(ros_context, command_interface='position')
    probe = rclpy.create_node('position_probe', context=ros_context)
    executor.add_node(probe)
    received = []
    probe.create_subscription(Float64MultiArray, '/forward_position_controller/commands',
                              lambda m: received.append(np.array(m.data)), 100)
    try:
        assert rig.node.command_pub.topic_name == '/forward_position_controller/commands'
        rig.run(3)
        targets = np.array([rig.hand() + [0.0, -0.02, 0.0]])
        rig.node._on_trajectory(trajectory_message([0.5], targets))
        for _ in range(60):
            before = len(rig.commands)
            rig.node._on_joint_state(rig.joint_state())
            theta = rig.commands[-1]
            assert len(rig.commands) == before + 1
            np.testing.assert_allclose(theta, rig.node.controller.theta)   # θ_{n+1} itself
            rig.sim.reset(theta)      # an ideal position servo
            rig.t += 0.001
        assert np.all(rig.model.limits.contains(theta))
        spin_until(executor, lambda: len(received) > 10)
        # Stopping on a position interface means holding where it is, not "0 rad".
        rig.node.publish_zero()
        np.testing.assert_allclose(rig.commands[-1], rig.node.controller.theta)
    finally:
        rig.close()


def test_rviz_paths_and_waypoint_markers(ros_context, executor):
    import rclpy
    rig = Rig(ros_context)
    probe = rclpy.create_node('rviz_probe', context=ros_context)
    executor.add_node(probe)
    paths, markers = {}, []
    for name in ('reference_path', 'executed_path'):
        probe.create_subscription(Path, f'/ik_controller/{name}',
                                  lambda m, n=name: paths.__setitem__(n, m), 10)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         reliability=ReliabilityPolicy.RELIABLE)
    try:
        rig.run(3)
        targets = np.array([rig.hand() + [0.0, -0.01 * k, 0.0] for k in range(1, 5)])
        rig.node._on_trajectory(trajectory_message([0.2, 0.4, 0.6, 0.8], targets))
        # A late subscriber still gets the waypoints (latched, as RViz expects).
        probe.create_subscription(MarkerArray, '/ik_controller/waypoint_markers',
                                  markers.append, latched)
        rig.run(1000)
        rig.node._publish_paths()
        spin_until(executor, lambda: markers and len(paths) == 2)
        spheres = [m for m in markers[-1].markers if m.type == m.SPHERE_LIST][0]
        np.testing.assert_allclose([[p.x, p.y, p.z] for p in spheres.points], targets)
        assert spheres.header.frame_id == 'base_link'
        for name in ('reference_path', 'executed_path'):
            path = paths[name]
            assert path.header.frame_id == 'base_link'
            # One pose per PATH_EVERY ticks, at most PATH_LENGTH of them.
            assert abs(len(path.poses) - 1000 // PATH_EVERY) <= 1
            assert len(path.poses) <= PATH_LENGTH
        end = paths['executed_path'].poses[-1].pose.position
        np.testing.assert_allclose([end.x, end.y, end.z], targets[-1], atol=1e-3)
    finally:
        rig.close()


def test_rviz_paths_are_built_only_for_subscribers(ros_context):
    """A Path of hundreds of poses costs milliseconds to convert: not for nobody."""
    rig = Rig(ros_context)
    published = []
    try:
        rig.run(100)
        for publisher in (rig.node.reference_path_pub, rig.node.executed_path_pub):
            publisher.publish = published.append
        rig.node._publish_paths()
        assert rig.node._reference_path and rig.node._executed_path   # poses were kept
        assert published == []
    finally:
        rig.close()


def test_use_sim_time_follows_arm_sim_clock(ros_context, executor):
    """With use_sim_time the controller runs on /clock and stamps with it."""
    import rclpy
    sim = ArmSimNode(context=ros_context, parameter_overrides=[
        Parameter('real_time_factor', value=1.0)])
    controller = IKControllerNode(context=ros_context, parameter_overrides=[
        Parameter('use_sim_time', value=True), Parameter('control_rate', value=200.0)])
    probe = rclpy.create_node('clock_probe', context=ros_context)
    for node in (sim, controller, probe):
        executor.add_node(node)
    stamps = []
    probe.create_subscription(Float64MultiArray, '/forward_velocity_controller/commands',
                              lambda m: None, 10)
    from geometry_msgs.msg import PoseStamped
    probe.create_subscription(PoseStamped, '/ik_controller/current_pose',
                              lambda m: stamps.append(time_to_seconds(m.header.stamp)), 100)
    spin_until(executor, lambda: len(stamps) > 20, timeout_s=20.0)
    now_sim = sim.sim.time
    # Stamped in simulation time (seconds since the simulator started), not wall time.
    assert 0.0 < stamps[-1] <= now_sim + 1e-6
    assert now_sim - stamps[-1] < 1.0
    assert controller.get_clock().now().nanoseconds * 1e-9 < 1e6
