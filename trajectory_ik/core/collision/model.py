"""The robot's collision bodies and the obstacles, posed by the joints: distances and their rates.

A :class:`CollisionModel` holds one :class:`Body` per ``<collision>`` element of every link of a
:class:`~.robot_model.RobotModel` (links below ``base_frame``), and one per obstacle. Each body
rides on a Pinocchio joint of the model (joint 0: the base, which does not move) at a fixed
placement. :meth:`CollisionModel.update` poses every body at joint angles q (Pinocchio's forward
kinematics); then, for any pair, :meth:`CollisionModel.distance` gives coal's signed distance d
(negative when they overlap), the witness points p_a, p_b and the unit normal n from a to b
(d = n·(p_b − p_a)).

:meth:`CollisionModel.candidates` is the broad phase: the pairs whose bounding capsules come
within a given reach, in one compiled call (:func:`.kernels.pair_bounds.capsule_gaps`), so the
exact distance (coal, through Pinocchio's GeometryModel, whose distance functors keep GJK's last
guess per pair) is only computed where it can matter.

For the controller's tick, the bodies are also a table of support functions
(:attr:`CollisionModel.body_table`, :attr:`CollisionModel.vertex_table`: the shapes coal
measures, as :mod:`.kernels.pair_bounds` takes them), and :meth:`CollisionModel.exact` gives
one exact query at a time without building its result.

Units: metres, radians; everything is expressed in ``base_frame``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, List, Optional, Tuple

import coal
import numpy as np
import pinocchio as pin

from trajectory_ik.core.collision.geometry import obstacle_shape
from trajectory_ik.core.collision.geometry import robot_shapes
from trajectory_ik.core.collision.geometry import Shape
from trajectory_ik.core.collision.obstacles import Obstacle
from trajectory_ik.core.errors import ObstacleError
from trajectory_ik.core.kernels import chain as chain_kernel
from trajectory_ik.core.kernels import pair_bounds
from trajectory_ik.core.robot_model import RobotModel

# GJK stops when its duality gap is below this [m]: coal's default (1e-6) leaves distances off
# by up to ~1.5e-6 m; tighter than ~1e-9 makes its penetration (EPA) step fail now and then.
GJK_TOLERANCE = 1e-9


@dataclass
class Body:
    """One collision geometry on a joint.

    Attributes:
        name: the link's name, or the obstacle's label ('namespace/id').
        link: the link it is fixed to (for an obstacle, its frame).
        joint: the Pinocchio joint it rides on (0: the base).
        placement: its pose in that joint's frame (4×4).
        shape: its :class:`~.geometry.Shape`.
        obstacle: the :class:`~.obstacles.Obstacle` it is, or None for a link's geometry.
    """

    name: str
    link: str
    joint: int
    placement: np.ndarray
    shape: Shape
    obstacle: Optional[Obstacle] = None


@dataclass
class PairDistance:
    """The distance between two bodies at the last :meth:`CollisionModel.update`.

    Attributes:
        distance: signed distance [m] (negative: the bodies overlap by that much).
        point_a, point_b: the witness points on body a and body b [m] (3,).
        normal: the unit vector from a to b along which the distance is measured (3,).
    """

    distance: float
    point_a: np.ndarray
    point_b: np.ndarray
    normal: np.ndarray


class CollisionModel:
    """Collision bodies of a robot and its obstacles (see the module docstring).

    Args:
        model: the robot.
        urdf_directory: where relative mesh filenames start (the URDF file's directory).

    Attributes:
        model: the :class:`RobotModel`.
        levers: per body and joint (command order), how far a point of the body moves at most
            per radian (or metre) of that joint [m] (0: the joint does not carry it).
        bodies: the links' bodies first (:attr:`robot_body_count` of them), then the
            obstacles'.
        robot_body_count: how many bodies are the robot's own.

    Raises:
        RobotModelError, MeshError: on collision geometry that cannot be used.
    """

    def __init__(self, model: RobotModel, *, urdf_directory: Optional[str] = None):
        self.model = model
        pinocchio = model.model
        self._data = pinocchio.createData()
        self.link_names = model.tree.subtree_links(model.base_frame)
        self._links = set(self.link_names)
        shapes = robot_shapes(model, urdf_directory)
        self.bodies: List[Body] = []
        for link in self.link_names:
            joint, placement = self.frame_placement(link)
            for shape in shapes.get(link, []):
                self.bodies.append(Body(link, link, joint, placement @ shape.origin, shape))
        self.robot_body_count = len(self.bodies)
        self._rebuild()

    # -- bodies ---------------------------------------------------------------------------------

    def frame_placement(self, frame: str) -> Tuple[int, np.ndarray]:
        """``(joint, 4×4 pose in that joint's frame)`` of a link ('' = ``base_frame``).

        Raises:
            ObstacleError: if the model has no such link.
        """
        pinocchio = self.model.model
        name = frame or self.model.base_frame
        if name not in self._links:
            raise ObstacleError(f"frame '{frame}' is not a link of the robot below base_frame "
                                f"'{self.model.base_frame}'")
        placed = pinocchio.frames[pinocchio.getFrameId(name, pin.FrameType.BODY)]
        return int(placed.parentJoint), np.asarray(placed.placement.homogeneous)

    def set_obstacles(self, obstacles: Iterable[Obstacle]) -> None:
        """Replace the obstacle bodies by ``obstacles`` (each posed in its ``frame_id``).

        Raises:
            ObstacleError: on an obstacle in a frame the robot does not have (then nothing
                changes).
        """
        added = []
        for obstacle in obstacles:
            joint, placement = self.frame_placement(obstacle.frame_id)
            shape = obstacle_shape(obstacle)
            added.append(Body(obstacle.label, obstacle.frame_id or self.model.base_frame, joint,
                              placement @ shape.origin, shape, obstacle))
        self.bodies = self.bodies[:self.robot_body_count] + added
        self._rebuild()

    def _rebuild(self) -> None:
        """Rebuild Pinocchio's geometry model of the bodies, their levers and support tables.

        Every pair of bodies on different joints is a collision pair.
        """
        geometry = pin.GeometryModel()
        for k, body in enumerate(self.bodies):
            geometry.addGeometryObject(pin.GeometryObject(
                f'{k}:{body.name}', body.joint, pin.SE3(body.placement), body.shape.geometry))
        self._pair_index = {}
        for a in range(len(self.bodies)):
            for b in range(a + 1, len(self.bodies)):
                if self.bodies[a].joint != self.bodies[b].joint:
                    self._pair_index[(a, b)] = len(self._pair_index)
                    geometry.addCollisionPair(pin.CollisionPair(a, b))
        self._geometry = geometry
        self._geometry_data = geometry.createData()
        self._placed = None
        for request in self._geometry_data.distanceRequests:
            request.gjk_tolerance = GJK_TOLERANCE
        count = len(self.bodies)
        # How far from the base any point of a moving body can be: the joint offsets along its
        # chain (and a prismatic joint's travel), then its capsule. The chain table's row
        # j − 1 is Pinocchio joint j (a serial chain), with its command column (−1: not
        # controlled).
        pinocchio = self.model.model
        table = self.model.kinematic_chain[:-1]
        prismatic = table[:, chain_kernel.KIND] == chain_kernel.PRISMATIC
        offsets = np.linalg.norm(table[:, chain_kernel.TRANSLATION:chain_kernel.AXIS], axis=1)
        for row in np.flatnonzero(prismatic):
            k = pinocchio.joints[int(row) + 1].idx_q
            offsets[row] += max(abs(pinocchio.lowerPositionLimit[k]),
                                abs(pinocchio.upperPositionLimit[k]))
        columns = table[:, chain_kernel.COLUMN].astype(int)
        # levers[b, k]: joint k (command order) turning by 1 rad moves no point of body b by
        # more than this [m]: the joint offsets from k down to b's joint, then b's capsule
        # (sliding by 1 m moves it by 1 m); 0 for joints that do not carry b, or that another
        # controller moves (no column of ours).
        self.levers = np.zeros((count, self.model.dof))
        for b, body in enumerate(self.bodies):
            ends = body.shape.segment @ body.placement[:3, :3].T + body.placement[:3, 3]
            extent = float(np.max(np.linalg.norm(ends, axis=1))) + body.shape.radius
            for row in range(body.joint):
                if columns[row] >= 0:
                    self.levers[b, columns[row]] = 1.0 if prismatic[row] else (
                        float(np.sum(offsets[row + 1:body.joint])) + extent)
        self.body_table, self.vertex_table = support_tables(self.bodies)
        self._frames = np.zeros((self.model.kinematic_chain.shape[0], chain_kernel.FRAME_WIDTH))
        self._poses = np.zeros((count, pair_bounds.POSE_WIDTH))

    def pair_levers(self, pairs: Iterable[Tuple[int, int]]) -> np.ndarray:
        """Per pair and joint, how fast the pair's distance can change [m per rad or m] (P×n).

        A joint that carries both bodies moves them rigidly together: it changes nothing. So
        |Δd| ≤ Σ_k levers[k]·|Δθ_k|, whatever the geometry.
        """
        a, b = self.pair_index_arrays(pairs)
        levers_a, levers_b = self.levers[a], self.levers[b]
        return np.where(levers_b > 0.0, 0.0, levers_a) + np.where(levers_a > 0.0, 0.0, levers_b)

    def pair_index_arrays(self, pairs: Iterable[Tuple[int, int]]) -> Tuple[np.ndarray, ...]:
        """``(a, b)`` body index arrays of ``pairs``, as :meth:`candidates` takes them."""
        a, b = np.array(list(pairs), dtype=np.int64).reshape(-1, 2).T
        return a, b

    # -- at a configuration -------------------------------------------------------------------

    def update(self, q: np.ndarray) -> None:
        """Pose every body at the joint angles ``q`` (command order) [rad or m].

        Nothing to do where the bodies are posed at ``q`` already (the uncontrolled joints'
        positions included).
        """
        q = np.array(q, dtype=float).reshape(-1)
        key = q.tobytes() + self.model.kinematic_chain.tobytes()
        if key == self._placed:
            return
        model = self.model.model
        pin.forwardKinematics(model, self._data, self.model.configuration(q))
        pin.updateGeometryPlacements(model, self._data, self._geometry, self._geometry_data)
        self._q_command, self._placed = q, key

    def exact(self, a: int, b: int) -> tuple:
        """``(d, p_a, p_b, n)`` of bodies ``a`` and ``b`` (coal), after :meth:`update`.

        As :meth:`distance`, but the arrays may be views into coal's result: valid until the
        next query.
        """
        index = self._pair_index.get((a, b))
        if index is None:
            d, p_b, p_a, n = self.exact(b, a)
            return d, p_a, p_b, -n
        result = pin.computeDistance(self._geometry, self._geometry_data, index)
        return (result.min_distance, result.getNearestPoint1(), result.getNearestPoint2(),
                result.normal)

    def candidates(self, pair_a: np.ndarray, pair_b: np.ndarray, reach: float) -> tuple:
        """The pairs that may be within ``reach`` [m] at the last :meth:`update`.

        By their bounding capsules. Returns ``(indices into the pair arrays, every pair's lower
        bound of its distance [m])``.
        """
        # The kernel's form (its ahead-of-time one trusts dtypes and strides).
        pair_a, pair_b = (np.ascontiguousarray(p, dtype=np.int64) for p in (pair_a, pair_b))
        count = pair_a.shape[0]
        found = np.empty(count, dtype=np.int64)
        gaps = np.empty(count)
        count = pair_bounds.capsule_gaps(self._q_command, self.model.kinematic_chain,
                                         self.body_table, pair_a, pair_b, float(reach),
                                         self._frames, self._poses, found, gaps)
        return found[:count], gaps

    def close_pairs(self, q: np.ndarray, pairs: np.ndarray,
                    reach: float) -> List[Tuple[int, PairDistance]]:
        """The pairs of ``pairs`` (P×2 body indices) closer than ``reach`` [m] at ``q``.

        Exact queries (coal) of the pairs whose capsules come within reach (:meth:`candidates`),
        as ``(index into pairs, their distance)``. Leaves the bodies posed at ``q``.
        """
        self.update(q)
        found, _ = self.candidates(pairs[:, 0], pairs[:, 1], reach)
        close = []
        for index, (a, b) in zip(found.tolist(), pairs[found].tolist()):
            distance = self.distance(a, b)
            if distance.distance < reach:
                close.append((index, distance))
        return close

    def distance(self, a: int, b: int) -> PairDistance:
        """The signed distance between bodies ``a`` and ``b`` (coal), after :meth:`update`."""
        if (a, b) not in self._pair_index and (b, a) not in self._pair_index:
            raise ValueError(f'bodies {a} and {b} ride on the same joint: their distance '
                             'never changes')
        distance, point_a, point_b, normal = self.exact(a, b)
        # Views into coal's result: copied before the next query.
        return PairDistance(distance, point_a.copy(), point_b.copy(), normal.copy())


def support_tables(bodies: List[Body]) -> Tuple[np.ndarray, np.ndarray]:
    """``(bodies, vertices)``: the support-function table of :mod:`.kernels.pair_bounds`.

    One row per body (its joint, its placement on it, its shape's kind and size, its bounding
    capsule), from the coal geometry coal measures: boxes, cylinders, spheres and capsules
    exactly, convex hulls by their vertices; any other geometry by its bounding capsule
    (around it: its distances are never overestimated).
    """
    table = np.zeros((len(bodies), pair_bounds.BODY_WIDTH))
    vertices = [np.zeros((1, 3))]
    first = 1
    for k, body in enumerate(bodies):
        row = table[k]
        geometry = body.shape.geometry
        row[pair_bounds.B_JOINT] = body.joint
        row[pair_bounds.B_KIND] = pair_bounds.CAPSULE
        if isinstance(geometry, coal.Box):
            row[pair_bounds.B_KIND] = pair_bounds.BOX
            row[pair_bounds.B_SIZE:pair_bounds.B_SIZE + 3] = geometry.halfSide
        elif isinstance(geometry, coal.Cylinder):
            row[pair_bounds.B_KIND] = pair_bounds.CYLINDER
            row[pair_bounds.B_SIZE:pair_bounds.B_SIZE + 2] = (geometry.radius,
                                                              geometry.halfLength)
        elif isinstance(geometry, coal.ConvexBase):
            points = np.asarray(geometry.points(), dtype=float).reshape(-1, 3)
            row[pair_bounds.B_KIND] = pair_bounds.CONVEX
            row[pair_bounds.B_FIRST] = first
            row[pair_bounds.B_COUNT] = points.shape[0]
            vertices.append(points)
            first += points.shape[0]
        row[pair_bounds.B_ROTATION:pair_bounds.B_ROTATION + 9] = body.placement[:3, :3].reshape(-1)
        row[pair_bounds.B_TRANSLATION:pair_bounds.B_TRANSLATION + 3] = body.placement[:3, 3]
        row[pair_bounds.B_SEGMENT:pair_bounds.B_SEGMENT + 6] = np.ravel(body.shape.segment)
        row[pair_bounds.B_RADIUS] = body.shape.radius
    return table, np.ascontiguousarray(np.vstack(vertices))
