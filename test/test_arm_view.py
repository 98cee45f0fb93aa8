"""arm_view's node and scene: parameters, the topics it draws, the markers it understands."""
import math
import pathlib
import socket
import subprocess
import sys
import urllib.request

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from viewer_client import free_port
from viewer_client import ViewerClient
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

from conftest import spin_until
from trajectory_ik.core import ObstacleSet
from trajectory_ik.core import ParameterError
from trajectory_ik.ros.arm_view import ArmViewNode
from trajectory_ik.ros.arm_view.node import marker_points
from trajectory_ik.ros.arm_view.urdf_frames import JointFrames
from trajectory_ik.ros.names import LATCHED
from trajectory_ik.ros.names import RELIABLE
from trajectory_ik.ros.obstacle_messages import apply_marker_array

ROOT_FRAME = {'': np.eye(4), 'base_link': np.eye(4)}
HERE = pathlib.Path(__file__).resolve().parent


@pytest.fixture
def view(ros_context, executor):
    node = ArmViewNode(context=ros_context,
                       parameter_overrides=[Parameter('port', value=free_port())])
    executor.add_node(node)
    yield node
    node.shutdown()


@pytest.fixture
def watched(view, executor):
    """The view with a browser (a stand-in: the websocket without the drawing) connected."""
    with ViewerClient(view.get_parameter('port').value):
        spin_until(executor, lambda: view.scene.clients == 1)
        yield view


@pytest.fixture
def talker(ros_context, executor):
    node = rclpy.create_node('view_talker', context=ros_context)
    executor.add_node(node)
    return node


def marker(kind, action=Marker.ADD, ns='box', marker_id=0, scale=(0.2, 0.1, 0.3), frame=''):
    m = Marker(type=kind, action=action, ns=ns, id=marker_id)
    m.header.frame_id = frame
    m.pose.position.x, m.pose.position.y, m.pose.position.z = 0.5, -0.2, 0.1
    m.pose.orientation.z, m.pose.orientation.w = math.sin(0.25), math.cos(0.25)
    m.scale.x, m.scale.y, m.scale.z = scale
    m.color.r, m.color.a = 1.0, 0.5
    return m


def test_parameters_read_back_and_the_page_is_served(view):
    port = view.get_parameter('port').value
    assert view.get_parameter('host').value == '127.0.0.1'
    assert view.get_parameter('display_rate').value == 30.0
    assert view.scene.url == f'http://127.0.0.1:{port}'
    with urllib.request.urlopen(view.scene.url, timeout=30) as response:
        assert response.status == 200 and b'<html' in response.read(4096).lower()
    assert view.scene.joint_names == [f'joint_a{k}' for k in range(1, 8)]


def test_unwatched_view_does_nothing_and_listens_to_no_path(view, talker, executor):
    publisher = talker.create_publisher(JointState, 'joint_states', RELIABLE)
    spin_until(executor, lambda: publisher.get_subscription_count() == 1)
    publisher.publish(JointState(name=['joint_a1'], position=[0.5]))
    deadline = view.get_clock().now().nanoseconds + 300_000_000   # ten display periods
    spin_until(executor, lambda: view.get_clock().now().nanoseconds > deadline)
    assert view.scene.configuration[0] == 0.0
    assert talker.count_subscribers('/ik_controller/executed_path') == 0


def test_joint_states_pose_the_robot_and_bad_ones_are_ignored(watched, talker, executor):
    view = watched
    publisher = talker.create_publisher(JointState, 'joint_states', RELIABLE)
    spin_until(executor, lambda: publisher.get_subscription_count() == 1)
    names = ['joint_a3', 'joint_a1', 'gripper_finger']   # any order, unknown names ignored
    publisher.publish(JointState(name=names, position=[0.3, -0.7, 0.01]))
    spin_until(executor, lambda: view.scene.configuration[0] == pytest.approx(-0.7))
    assert view.scene.configuration[2] == pytest.approx(0.3)
    # NaN positions and name/position mismatches change nothing.
    publisher.publish(JointState(name=['joint_a1'], position=[math.nan]))
    publisher.publish(JointState(name=['joint_a1', 'joint_a2'], position=[0.1]))
    publisher.publish(JointState(name=['joint_a2'], position=[0.4]))
    spin_until(executor, lambda: view.scene.configuration[1] == pytest.approx(0.4))
    assert view.scene.configuration[0] == pytest.approx(-0.7)


def rotation_of(wxyz) -> np.ndarray:
    w, x, y, z = wxyz
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize('path', [HERE.parent / 'urdf' / 'arm7.urdf',
                                  HERE / 'descriptions' / 'my_panda.urdf',
                                  HERE / 'descriptions' / 'my_lift_arm.urdf'],
                         ids=lambda path: path.stem)
def test_joint_frames_pose_each_moving_joint_as_yourdfpy_does(path):
    import yourdfpy
    urdf = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    frames = JointFrames(urdf)
    # Every revolute and prismatic joint is posed, a mimicking finger included.
    moving = [j.name for j in urdf.joint_map.values() if j.type != 'fixed']
    assert [joint.name for joint in frames.joints] == moving
    rng = np.random.default_rng(7)
    before = np.zeros(len(urdf.actuated_joint_names))
    configuration = rng.uniform(-0.04, 0.04, len(before)) if 'panda' in path.stem else \
        rng.uniform(-1.0, 1.0, len(before))
    configuration[0] = 0.0   # an unmoved joint is not sent again
    urdf.update_cfg(configuration)
    moved = frames.moved(configuration, before)
    assert [joint.name for joint, _, _ in moved] == [
        joint.name for joint in frames.joints if configuration[joint.source] != 0.0]
    assert len(moved) == len(frames.joints) - 1
    for joint, wxyz, position in moved:
        expected = urdf.get_transform(urdf.joint_map[joint.name].child,
                                      urdf.joint_map[joint.name].parent)
        np.testing.assert_allclose(rotation_of(wxyz), expected[:3, :3], atol=1e-12)
        np.testing.assert_allclose(position, expected[:3, 3], atol=1e-12)


def test_the_view_sends_the_moved_frames_and_link_poses_follow(watched, talker, executor):
    scene = watched.scene
    scene.set_joints(['joint_a2', 'joint_a4'], [0.5, -1.1])
    assert rotation_of(scene.joint_frame('joint_a2').wxyz) == pytest.approx(
        scene.link_pose('link_1')[:3, :3].T @ scene.link_pose('link_2')[:3, :3], abs=1e-9)
    tip = scene.link_pose('link_7')
    scene.set_joints(['joint_a1'], [0.8])   # the base turns: the tip turns with it about z
    turned = scene.link_pose('link_7')
    c, s = math.cos(0.8), math.sin(0.8)
    np.testing.assert_allclose(turned[:3, 3], [[c, -s, 0], [s, c, 0], [0, 0, 1]] @ tip[:3, 3],
                               atol=1e-9)


def test_paths_waypoints_and_obstacles_are_drawn(watched, talker, executor):
    view = watched
    path_pub = talker.create_publisher(Path, 'ik_controller/executed_path', RELIABLE)
    waypoint_pub = talker.create_publisher(MarkerArray, 'ik_controller/waypoint_markers',
                                           LATCHED)
    obstacle_pub = talker.create_publisher(MarkerArray, 'ik_controller/obstacles', RELIABLE)
    spin_until(executor, lambda: all(p.get_subscription_count() == 1
                                     for p in (path_pub, waypoint_pub, obstacle_pub)))
    path = Path()
    for k in range(5):
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.z = 0.6, 0.3 + 0.01 * k
        path.poses.append(pose)
    path_pub.publish(path)
    points = marker(Marker.SPHERE_LIST, ns='waypoints')
    points.pose.orientation.z, points.pose.orientation.w = 0.0, 1.0
    points.points = [type(points.pose.position)(x=0.1 * k) for k in range(4)]
    waypoint_pub.publish(MarkerArray(markers=[points]))
    # The controller's rules: an ellipsoid, a frame the robot lacks and an arrow are not shown.
    markers = MarkerArray(markers=[
        marker(Marker.CUBE), marker(Marker.CYLINDER, ns='pole', scale=(0.1, 0.1, 0.4)),
        marker(Marker.SPHERE, ns='egg'), marker(Marker.CUBE, ns='far', frame='the_moon'),
        marker(Marker.ARROW, ns='arrow')])
    controller_rules = ObstacleSet()
    rejected = apply_marker_array(controller_rules, markers, base_frame='base_link',
                                  frames=['base_link', 'link_1'])
    assert len(rejected) == 3
    obstacle_pub.publish(markers)
    spin_until(executor, lambda: 'executed' in view.scene.paths
               and len(view.scene.waypoints) == 4 and len(view.scene.obstacles) == 2)
    assert sorted(view.scene.obstacles) == sorted(o.key for o in controller_rules)
    assert view.scene.paths['executed'][:, 2] == pytest.approx([0.3, 0.31, 0.32, 0.33, 0.34])
    assert view.scene.waypoints[:, 0] == pytest.approx([0.5, 0.6, 0.7, 0.8])   # + marker x
    pole = view.scene.obstacles[('pole', 0)]
    assert pole.shape == 'cylinder' and pole.size == pytest.approx((0.05, 0.4))
    obstacle_pub.publish(MarkerArray(markers=[marker(Marker.CUBE, action=Marker.DELETE)]))
    spin_until(executor, lambda: list(view.scene.obstacles) == [('pole', 0)])


def test_a_taken_port_is_refused_with_a_sentence(ros_context):
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ParameterError, match=f'port {port} is in use'):
            ArmViewNode(context=ros_context, parameter_overrides=[Parameter('port', value=port)])


def test_a_missing_visual_mesh_is_left_out_and_named(ros_context):
    urdf = ('<robot name="r"><link name="a"/><link name="b"><visual><geometry>'
            '<mesh filename="package://no_such_package/meshes/b.stl"/></geometry></visual>'
            '</link><joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
            '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
            '</joint></robot>')
    overrides = [Parameter('robot_description', value=urdf),
                 Parameter('port', value=free_port())]
    node = ArmViewNode(context=ros_context, parameter_overrides=overrides)
    try:
        assert node.scene.joint_names == ['j']
        [note] = node.scene.notes
        assert 'on links b' in note and "package 'no_such_package' is not in the ament" in note
    finally:
        node.shutdown()
        node.destroy_node()


def test_marker_points_are_moved_into_the_root_frame():
    shifted = np.eye(4)
    shifted[:3, 3] = (0.0, 0.0, 1.0)
    frames = {'': np.eye(4), 'table': shifted}
    points = marker(Marker.POINTS, frame='table')
    points.pose.orientation.z, points.pose.orientation.w = 0.0, 1.0
    points.points = [type(points.pose.position)(x=1.0), type(points.pose.position)(y=1.0)]
    lines = marker(Marker.LINE_STRIP)   # the same waypoints as a line: not counted twice
    lines.points = list(points.points)
    got = marker_points(MarkerArray(markers=[points, lines]), frames.get)
    assert got == pytest.approx(np.array([[1.5, -0.2, 1.1], [0.5, 0.8, 1.1]]))


YIELDING = """
import os, threading
from trajectory_ik.ros.arm_view.node import yield_to_the_loop
got = yield_to_the_loop()
seen = []
thread = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))
thread.start(); thread.join()
print(got, os.sched_getscheduler(0) == os.SCHED_IDLE, seen[0] == os.SCHED_IDLE)
"""


def test_the_view_process_runs_only_on_cpu_time_the_loop_leaves():
    out = subprocess.run([sys.executable, '-c', YIELDING], capture_output=True, text=True,
                         timeout=120, check=True).stdout.split()
    # Linux lets any process take the idle class; the threads it starts (DDS's, viser's)
    # inherit it.
    assert out == ['idle', 'True', 'True']
