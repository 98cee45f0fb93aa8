"""``arm_view``: the robot in 3-D in a web page, posed live from ``joint_states``.

    arm_view [--ros-args -p port:=8080 -p host:=127.0.0.1 -p urdf_path:=...]

Open ``http://127.0.0.1:8080`` in a browser: the robot's visual geometry (URDF meshes,
``package://`` resolved through the ament index), the controller's reference and executed
paths (``ik_controller/reference_path``, ``ik_controller/executed_path``), its waypoints
(``ik_controller/waypoint_markers``) and the obstacles (``ik_controller/obstacles``,
MarkerArray). Topic names are relative, so a namespace moves the view with its nodes.

Off the control loop: joint states (1 kHz) are taken best effort, one deep, serialized and
without a callback (:mod:`.polled_subscriptions`), so the simulator never waits for the view
and the view wakes up only at ``display_rate``, to decode the newest (as the controller does:
:class:`~trajectory_ik.ros.joint_state_decoding.JointStateDecoder`). While no browser is
connected it decodes nothing, and it listens to the controller's paths (which the controller
builds only for listeners) only while one is. Its process runs only on CPU time the loop leaves
over (Linux's idle scheduling class, else ``nice``): when they compete for the CPU the view
drops a frame, not the loop.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
import sys

from nav_msgs.msg import Path
import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.declarations import setting
from trajectory_ik.core.rotations import pose_matrix
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.ros import names
from trajectory_ik.ros.arm_view.scene import ArmScene
from trajectory_ik.ros.conversions import pose_arrays
from trajectory_ik.ros.joint_state_decoding import JointStateDecoder
from trajectory_ik.ros.joint_state_decoding import JointStateError
from trajectory_ik.ros.obstacle_messages import ObstacleInputs
from trajectory_ik.ros.polled_subscriptions import PolledSubscriptions
from trajectory_ik.ros.process import run_node
from trajectory_ik.ros.robot_description import declare_robot
from trajectory_ik.ros.throttled_log import ThrottledWarnings


@dataclass
class ArmViewOptions:
    """Where the 3-D view is served, and how often it re-poses the robot."""

    port: int = setting(
        8080, 'TCP port of the web page (and its websocket)', read_only=True, low=1,
        high=65535)
    host: str = setting(
        '127.0.0.1', 'address to serve on: 127.0.0.1 is this machine only, 0.0.0.0 every '
        'network it is on', read_only=True)
    display_rate: float = setting(
        30.0, 'how often the robot is re-posed in the view while a browser is connected [Hz]',
        read_only=True, low=1.0, high=120.0)


#: The newest joint state only, and no acknowledgements the simulator would wait on.
LATEST_ONLY = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
LATEST_RELIABLE = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
PATH_KINDS = {'ik_controller/reference_path': 'reference',
              'ik_controller/executed_path': 'executed'}


def finite_rows(points: np.ndarray) -> np.ndarray:
    """The rows of ``points`` (N, 3) whose values are all finite."""
    return points[np.all(np.isfinite(points), axis=1)]


def marker_points(msg: MarkerArray, frame_pose) -> np.ndarray:
    """The points (N, 3) [m, root frame] of a MarkerArray's SPHERE_LIST and POINTS markers.

    ``frame_pose(frame)`` is the root-frame pose (4×4) of a frame, or None if unknown; a
    marker in an unknown frame, and non-finite points, are left out.
    """
    points = []
    for marker in msg.markers:
        if marker.action != Marker.ADD or marker.type not in (Marker.SPHERE_LIST, Marker.POINTS):
            continue
        frame = frame_pose(marker.header.frame_id)
        if frame is None:
            continue
        position, quaternion = pose_arrays(marker.pose)
        if not np.any(quaternion):   # unset: RViz takes it as no rotation
            quaternion = np.array([0.0, 0.0, 0.0, 1.0])
        pose = frame @ pose_matrix(position, rotation_from_quaternion(quaternion))
        local = np.array([[p.x, p.y, p.z] for p in marker.points], dtype=float).reshape(-1, 3)
        points.append(local @ pose[:3, :3].T + pose[:3, 3])
    return finite_rows(np.vstack(points)) if points else np.zeros((0, 3))


def path_points(msg: Path) -> np.ndarray:
    """A nav_msgs/Path's positions (N, 3) [m], non-finite ones left out."""
    return finite_rows(np.array([[pose.pose.position.x, pose.pose.position.y,
                                  pose.pose.position.z] for pose in msg.poses],
                                dtype=float).reshape(-1, 3))


class ArmViewNode(Node):
    """Serves the robot's 3-D view and keeps it posed from the topics.

    Attributes:
        scene: the :class:`ArmScene` served.

    Raises:
        RobotModelError: if the robot cannot be loaded or drawn.
        ParameterError: if the port is in use.
    """

    def __init__(self, **kwargs):
        super().__init__('arm_view', **kwargs)
        parameters, model, directory = declare_robot(self)
        values = parameters.declare(declarations(ArmViewOptions))
        self.scene = ArmScene(model.urdf_xml, host=values['host'], port=values['port'],
                              urdf_directory=directory)
        for note in self.scene.notes:
            self.get_logger().info(note)
        self._warnings = ThrottledWarnings(self.get_logger())
        # The topic's obstacles, by the rules the controller applies.
        self._obstacles = ObstacleInputs(
            (), model.base_frame, model.tree.subtree_links(model.base_frame),
            place=lambda obstacles: self.scene.set_obstacles(obstacles, model.base_frame),
            warnings=self._warnings)
        self._polled = PolledSubscriptions(self)
        self._joint_states = self._polled.add(JointState, names.JOINT_STATES_TOPIC, LATEST_ONLY)
        # Any of the robot's joints a state names poses the view; none is required.
        self._decoder = JointStateDecoder((), self.scene.joint_names)
        self._path_subscriptions: list = []
        self.create_subscription(MarkerArray, 'ik_controller/waypoint_markers',
                                 self._on_waypoints, names.LATCHED)
        self.create_subscription(MarkerArray, 'ik_controller/obstacles', self._obstacles.take,
                                 names.RELIABLE)
        self.create_timer(1.0 / values['display_rate'], self._refresh)
        self.get_logger().info(f'showing {model.robot_name} at {self.scene.url}')

    def _refresh(self) -> None:
        watched = self.scene.clients > 0
        if watched != bool(self._path_subscriptions):
            self._listen_to_paths(watched)
        data = self._joint_states.take_latest()
        if data is None or not watched:
            return
        try:
            reading = self._decoder.decode_bytes(data)
        except JointStateError as exc:   # wait for the next state
            self._warnings.warn('joint_state', str(exc))
            return
        shown = reading.optional or {}
        self.scene.set_joints(list(shown), list(shown.values()))

    def _listen_to_paths(self, listen: bool) -> None:
        """Subscribe to the controller's paths (latest only), or stop."""
        for subscription in self._path_subscriptions:
            self.destroy_subscription(subscription)
        self._path_subscriptions = [self.create_subscription(
            Path, topic, lambda msg, kind=kind: self.scene.set_path(kind, path_points(msg)),
            LATEST_RELIABLE) for topic, kind in PATH_KINDS.items()] if listen else []

    def _on_waypoints(self, msg: MarkerArray) -> None:
        self.scene.set_waypoints(marker_points(msg, self.scene.link_pose))

    def shutdown(self) -> None:
        """Stop serving the page."""
        self.scene.close()
        self._polled.destroy()


#: Where the idle scheduling class is missing, how much lower than the loop's the view's
#: priority is (``nice``).
NICENESS = 10


def yield_to_the_loop() -> str:
    """Run this process (and the threads it starts) only on CPU time the loop leaves over.

    A display drops a frame when it must; the 1 kHz nodes must not miss a period. Linux's
    ``SCHED_IDLE`` class does exactly that (any ordinary process that wakes takes the CPU at
    once) and needs no privilege; elsewhere the view lowers its priority with ``nice``.

    Returns:
        ``'idle'``, ``'nice'`` or ``'normal'``: what the process got.
    """
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        return 'idle'
    except (AttributeError, OSError):
        pass
    try:
        os.nice(NICENESS)
        return 'nice'
    except OSError:   # not allowed here: the view still works, at the usual priority
        return 'normal'


def main(args=None) -> None:
    """Entry point of the ``arm_view`` executable."""
    yield_to_the_loop()   # before rclpy starts its threads, so they inherit it
    sys.exit(run_node(ArmViewNode, args=args))
