"""The 3-D scene ``arm_view`` serves: the robot, its paths, waypoints and obstacles (viser).

A viser server (a web page with a three.js view, over a websocket) on ``host:port``. The
robot is the URDF's visual geometry (meshes through yourdfpy and trimesh, ``package://`` URIs
resolved through the ament index), posed by joint name; the controller's reference and
executed paths are lines, the waypoints points, the obstacles boxes, spheres and cylinders.
Every call sends only what changed; the browser draws at its own rate. No rclpy here: the
node (:mod:`trajectory_ik.ros.arm_view.node`) feeds it.
"""
from __future__ import annotations

import io
import re
from typing import Dict, Iterable, Optional, Sequence

import numpy as np

from trajectory_ik.core.collision.obstacles import Obstacle
from trajectory_ik.core.description import without_missing_visuals
from trajectory_ik.core.errors import ParameterError
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.errors import TrajectoryIKError
from trajectory_ik.core.rotations import quaternion_from_rotation
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.ros.arm_view.urdf_frames import JointFrames

REFERENCE_RGB = (120, 120, 120)
EXECUTED_RGB = (20, 90, 220)
WAYPOINT_RGB = (150, 60, 200)   # not the bundled arm's orange, which the browser test looks for
LINE_PX = 3.0
WAYPOINT_M = 0.004
#: Obstacles as the controller avoids them, one colour for all (RGB, opacity).
OBSTACLE_RGB = (204, 51, 51)
OBSTACLE_OPACITY = 0.6


def load_visual_urdf(urdf_xml: str, urdf_directory: Optional[str] = None):
    """The URDF with its visual meshes loaded (yourdfpy), as the view draws it.

    Raises:
        RobotModelError: if the URDF cannot be read or a mesh cannot be found (one sentence
            naming the mesh and, for ``package://`` URIs, its package).
    """
    import yourdfpy

    from trajectory_ik.core.resources import resolve_uri

    def resolve(fname: str) -> str:
        return resolve_uri(fname, urdf_directory, what='a visual mesh')

    text = re.sub(r'^\s*<\?xml[^>]*\?>', '', urdf_xml, count=1)   # lxml refuses it in str
    try:
        return yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True, load_meshes=True,
                                  build_collision_scene_graph=False, filename_handler=resolve)
    except TrajectoryIKError as exc:
        raise RobotModelError(str(exc)) from None
    except Exception as exc:   # lxml, yourdfpy and trimesh raise many types
        raise RobotModelError(f'the robot description cannot be drawn: {exc}') from None


class ArmScene:
    """A robot and its paths in a viser web view.

    Args:
        urdf_xml: the robot.
        host: the address to listen on (``127.0.0.1``: this machine only).
        port: the TCP port of the page and its websocket.
        urdf_directory: where relative mesh filenames start.

    Attributes:
        url: where the page is (``http://host:port``).
        notes: what the view leaves out (visuals whose mesh cannot be found), to log once.
        joint_names: the joints the scene poses (the URDF's actuated joints), in its order.
        paths: the paths shown, by kind (``'reference'``, ``'executed'``): (N, 3) [m].
        waypoints: the waypoints shown, (N, 3) [m].
        obstacles: the obstacles shown, by key (namespace, id).

    Raises:
        RobotModelError: if the robot cannot be drawn.
        ParameterError: if the port is taken.
    """

    def __init__(self, urdf_xml: str, *, host: str = '127.0.0.1', port: int = 8080,
                 urdf_directory: Optional[str] = None):
        import viser
        from viser import _messages as viser_messages
        from viser.extras import ViserUrdf

        urdf_xml, self.notes = without_missing_visuals(urdf_xml, urdf_directory)
        urdf = load_visual_urdf(urdf_xml, urdf_directory)
        self._server = viser.ViserServer(host=host, port=port, verbose=False)
        if self._server.get_port() != port:   # viser moves on to the next free port
            self._server.stop()
            raise ParameterError(f'port {port} is in use on {host}: give arm_view another')
        self.url = f'http://{host}:{port}'
        # No share button (it would tunnel the page out through viser's servers), and the
        # control panel folded away: the page is the robot.
        self._server.gui.configure_theme(show_share_button=False)
        self._server.gui.main_panel.minimize()
        self._server.scene.set_up_direction('+z')
        self._server.scene.add_grid('/floor', width=4.0, height=4.0, cell_size=0.1,
                                    section_size=0.5)
        self._urdf = urdf
        self._robot = ViserUrdf(self._server, urdf, root_node_name='/robot')
        self.joint_names = list(self._robot.get_actuated_joint_names())
        self._configuration = np.zeros(len(self.joint_names))
        self._index = {name: k for k, name in enumerate(self.joint_names)}
        self._robot.update_cfg(self._configuration)   # every frame once; then the moved ones
        self._frames = JointFrames(urdf)
        self._orientation_message = viser_messages.SetOrientationMessage
        # ViserUrdf keeps a frame handle per URDF joint, in joint order (viser is pinned).
        self._frame_handles = {joint.name: self._robot._joint_frames[joint.frame]
                               for joint in self._frames.joints}
        self._urdf_posed = True   # whether yourdfpy's own scene has the configuration shown
        self._aim_camera(urdf)
        self.paths: Dict[str, np.ndarray] = {}
        self.waypoints = np.zeros((0, 3))
        self.obstacles: Dict[tuple, Obstacle] = {}
        self._obstacle_handles: Dict[tuple, object] = {}

    def _aim_camera(self, urdf) -> None:
        """Look at the robot from the front right, from about its size away."""
        bounds = urdf.scene.bounds
        if bounds is None:   # nothing to draw (no visuals): the box of its links' frames
            origins = np.array([urdf.get_transform(link)[:3, 3] for link in urdf.link_map])
            bounds = origins.min(axis=0), origins.max(axis=0)
        low, high = np.asarray(bounds, dtype=float)
        size = max(float(np.max(high - low)), 0.3)
        # Below the middle of the zero pose's box: arms are tall at zero and work lower down.
        centre = np.array([0.5 * (low[0] + high[0]), 0.5 * (low[1] + high[1]),
                           low[2] + 0.4 * (high[2] - low[2])])
        camera = self._server.initial_camera
        camera.look_at = tuple(centre)
        camera.position = tuple(centre + size * np.array([0.95, -0.45, 0.3]))

    def set_joints(self, names: Sequence[str], positions: Sequence[float]) -> None:
        """Pose the robot: joints by name [rad or m]; others keep their values.

        Names the robot lacks, and values that are not finite, are left out.
        """
        before = self._configuration.copy()
        for name, value in zip(names, positions):
            index = self._index.get(name)
            if index is not None and np.isfinite(value):
                self._configuration[index] = value
        moved = self._frames.moved(self._configuration, before)   # a still arm costs nothing
        if moved:
            self._urdf_posed = False
            with self._server.atomic():   # one wake-up of the sending thread per pose
                for joint, wxyz, position in moved:
                    handle = self._frame_handles[joint.name]
                    if joint.prismatic:   # a slide moves the frame, a turn turns it
                        handle.position = position
                    else:
                        self._turn(handle, wxyz)

    def _turn(self, handle, wxyz: tuple) -> None:
        """Send a moved frame's new orientation (a unit quaternion, w first)."""
        # viser's setter first compares the value with the last one through NumPy's allclose,
        # most of a frame's cost; a moved joint's frame has turned, so the message goes
        # straight to the queue, as the setter would queue it (viser is pinned).
        impl = handle._impl
        impl.wxyz[:] = wxyz
        impl.api._queue_scene_message(self._orientation_message(impl.name, wxyz))

    def joint_frame(self, joint: str):
        """The viser frame a moving joint turns or slides (its child link hangs under it)."""
        return self._frame_handles[joint]

    @property
    def configuration(self) -> np.ndarray:
        """The joint values shown [rad or m], in :attr:`joint_names` order (a copy)."""
        return self._configuration.copy()

    def link_pose(self, link: str) -> Optional[np.ndarray]:
        """The 4×4 pose of a link ('' is the root) in the root frame as shown, or None."""
        urdf = self._urdf
        if not self._urdf_posed:   # posed on demand: the view itself does not need it
            urdf.update_cfg(self._configuration)
            self._urdf_posed = True
        if not link:
            return np.eye(4)
        if link not in urdf.link_map:
            return None
        return np.asarray(urdf.get_transform(link, urdf.base_link), dtype=float)

    def set_path(self, kind: str, points: np.ndarray) -> None:
        """Draw the ``'reference'`` or ``'executed'`` path (N, 3) [m] (fewer than 2: none)."""
        name = f'/paths/{kind}'
        points = self.paths[kind] = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(points) < 2:
            self._server.scene.remove_by_name(name)
            return
        colour = REFERENCE_RGB if kind == 'reference' else EXECUTED_RGB
        segments = np.stack([points[:-1], points[1:]], axis=1).astype(np.float32)   # (N-1, 2, 3)
        self._server.scene.add_line_segments(name, segments, colour, thickness=LINE_PX,
                                             thickness_units='screen')

    def set_waypoints(self, points: np.ndarray) -> None:
        """Draw the waypoints (N, 3) [m] as points (none: remove them)."""
        self.waypoints = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(points) == 0:
            self._server.scene.remove_by_name('/waypoints')
            return
        self._server.scene.add_point_cloud('/waypoints', np.asarray(points, dtype=np.float32),
                                           WAYPOINT_RGB, point_size=WAYPOINT_M,
                                           point_shape='circle')

    def set_obstacles(self, obstacles: Iterable[Obstacle], base_frame: str = '') -> None:
        """Show exactly ``obstacles``, each posed in its frame ('' is ``base_frame``).

        An obstacle in a frame the view does not know is not shown.
        """
        obstacles = {obstacle.key: obstacle for obstacle in obstacles}
        for key in list(self._obstacle_handles):
            if key not in obstacles:
                self._obstacle_handles.pop(key).remove()
        for key, obstacle in obstacles.items():
            if self.obstacles.get(key) != obstacle:   # new or changed: (re)sent
                frame = self.link_pose(obstacle.frame_id or base_frame)
                handle = self._obstacle_handles.pop(key, None)
                if handle is not None:
                    handle.remove()
                if frame is not None:
                    self._obstacle_handles[key] = self._add_obstacle(
                        f'/obstacles/{key[0] or "_"}/{key[1]}', obstacle, frame)
        self.obstacles = obstacles

    def _add_obstacle(self, name: str, obstacle: Obstacle, frame: np.ndarray):
        rotation = frame[:3, :3] @ rotation_from_quaternion(obstacle.orientation)
        x, y, z, w = quaternion_from_rotation(rotation).tolist()
        pose = dict(color=OBSTACLE_RGB, opacity=OBSTACLE_OPACITY, wxyz=(w, x, y, z),
                    position=tuple(frame[:3, :3] @ np.asarray(obstacle.position) + frame[:3, 3]))
        scene, size = self._server.scene, obstacle.size
        if obstacle.shape == 'box':
            return scene.add_box(name, dimensions=size, **pose)
        if obstacle.shape == 'sphere':
            return scene.add_icosphere(name, radius=size[0], subdivisions=3, **pose)
        # Along its local z, as a ROS CYLINDER marker (and viser's cylinder) is.
        return scene.add_cylinder(name, radius=size[0], height=size[1], radial_segments=32,
                                  **pose)

    @property
    def clients(self) -> int:
        """How many browsers are connected."""
        return len(self._server.get_clients())

    def close(self) -> None:
        """Stop serving."""
        self._server.stop()
