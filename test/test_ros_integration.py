"""Fitting a ROS workspace: robot_description topic, position interface, RViz, sim time."""
from nav_msgs.msg import Path
import numpy as np
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from rig import Rig
from rig import trajectory_message
from rig import wait
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.ros.arm_sim import ArmSimNode
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.ik_controller import IKControllerNode
from trajectory_ik.ros.ik_controller.outputs import PATH_EVERY
from trajectory_ik.ros.ik_controller.outputs import PATH_LENGTH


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


def test_position_interface_publishes_theta(ros_context):
    rig = Rig(ros_context, command_interface='position')
    try:
        assert rig.node.outputs.command_pub.topic_name == '/forward_position_controller/commands'
        rig.run(3)
        targets = np.array([rig.hand() + [0.0, -0.02, 0.0]])
        assert rig.send(trajectory_message([0.5], targets))['status'] == 'accepted'
        for _ in range(60):
            theta = rig.exchange(rig.joint_state())
            np.testing.assert_allclose(theta, rig.node.controller.theta)   # θ_{n+1} itself
            rig.sim.reset(theta)      # an ideal position servo
            rig.t += rig.dt
        assert np.all(rig.model.limits.contains(theta))
        assert np.linalg.norm(theta - rig.sent_at[0]) > 1e-4                # it moved
        # Stopping on a position interface means holding where it is, not "0 rad".
        rig.node.publish_zero()
        stop, = rig.take_commands(1, 'the stop command')
        np.testing.assert_allclose(stop, rig.node.controller.theta)
    finally:
        rig.close()


LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)


def test_rviz_paths_and_waypoint_markers(ros_context):
    rig = Rig(ros_context)
    paths, markers = {}, []
    for name in ('reference_path', 'executed_path'):
        rig.client.create_subscription(Path, f'/ik_controller/{name}',
                                       lambda m, n=name: paths.__setitem__(n, m), 10)
    try:
        rig.run(3)
        targets = np.array([rig.hand() + [0.0, -0.01 * k, 0.0] for k in range(1, 5)])
        rig.send(trajectory_message([0.2, 0.4, 0.6, 0.8], targets))
        # A late subscriber still gets the waypoints (latched, as RViz expects).
        rig.client.create_subscription(MarkerArray, '/ik_controller/waypoint_markers',
                                       markers.append, LATCHED)
        rig.run(1000)
        poses = (1000 + 3) // PATH_EVERY        # one per PATH_EVERY ticks
        # Published every PATH_PERIOD_S (wall time): wait for one with every pose in it.
        rig.wait(lambda: markers and len(paths) == 2 and all(
            len(path.poses) >= poses for path in paths.values()), 'paths and markers')
        spheres = [m for m in markers[-1].markers if m.type == m.SPHERE_LIST][0]
        np.testing.assert_allclose([[p.x, p.y, p.z] for p in spheres.points], targets)
        assert spheres.header.frame_id == 'base_link'
        for name in ('reference_path', 'executed_path'):
            path = paths[name]
            assert path.header.frame_id == 'base_link'
            assert len(path.poses) == poses and len(path.poses) <= PATH_LENGTH
        end = paths['executed_path'].poses[-1].pose.position
        np.testing.assert_allclose([end.x, end.y, end.z], targets[-1], atol=1e-3)
    finally:
        rig.close()


def test_rviz_paths_keep_their_poses_while_nobody_listens(ros_context):
    """Poses are recorded all along; a Path goes out only to subscribers, who get them all."""
    rig = Rig(ros_context)
    paths = []
    try:
        rig.run(300)
        assert rig.node.outputs.path_pubs[1].get_subscription_count() == 0
        rig.client.create_subscription(Path, '/ik_controller/executed_path', paths.append, 10)
        rig.wait(lambda: paths, 'the executed path')
        assert len(paths[-1].poses) == 300 // PATH_EVERY
    finally:
        rig.close()


def test_use_sim_time_follows_arm_sim_clock(ros_context):
    """With use_sim_time the controller runs on /clock and stamps with it."""
    import rclpy
    executor = EventsExecutor(context=ros_context)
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
    try:
        wait(executor, lambda: len(stamps) > 20, 'poses stamped')
        now_sim = sim.sim.time
        # Stamped in simulation time (seconds since the simulator started), not wall time.
        assert 0.0 < stamps[-1] <= now_sim + 1e-6
        assert controller.get_clock().now().nanoseconds * 1e-9 <= now_sim + 1e-6
    finally:
        executor.shutdown()
        for node in (sim, controller, probe):
            node.destroy_node()
