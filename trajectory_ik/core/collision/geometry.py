"""Collision shapes as coal geometry: the robot's ``<collision>`` elements and the obstacles.

The robot's shapes are what Pinocchio's ``buildGeomFromUrdfString`` makes of the description
(urdfdom's parse, meshes through coal's assimp loader: STL, OBJ, COLLADA, PLY, glTF...), mesh
filenames resolved first (:func:`.description.with_resolved_meshes`). Each becomes one
:class:`Shape`: its coal geometry, its pose in its link's frame and a bounding capsule for the
broad phase. Boxes, cylinders and spheres are used exactly; a mesh is replaced by its convex
hull (Qhull, through coal), a stated simplification: a concave link (a U-shaped bracket) is
treated as if filled in, so its distances are never overestimated. A hull of more than
:data:`MAX_HULL_VERTICES` vertices (a finely tessellated mesh, all of whose vertices lie on it)
is replaced by a coarser polytope around it (:func:`bounding_polytope`), so that every query on
it stays cheap, still never overestimating a distance.

Units: metres; poses are 4×4 homogeneous matrices.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import re
from typing import Dict, List, Optional

import coal
import numpy as np
import pinocchio as pin

from trajectory_ik.core.collision.obstacles import Obstacle
from trajectory_ik.core.description import urdfdom_text
from trajectory_ik.core.description import with_resolved_meshes
from trajectory_ik.core.errors import MeshError
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.rotations import pose_matrix
from trajectory_ik.core.rotations import rotation_from_quaternion

#: Hulls with more vertices than this are replaced by a polytope around them of about this many
#: (distance queries and support points cost in proportion, or its square root).
MAX_HULL_VERTICES = 400
#: A flat mesh (a plate, an outline) is given this thickness [m], half on each side.
MIN_THICKNESS = 1e-3


@dataclass
class Shape:
    """One convex collision geometry and where it sits.

    Attributes:
        geometry: the coal geometry (centred on its own frame, as URDF shapes are).
        origin: its frame in the frame it is attached to (a link, or an obstacle's frame) (4×4).
        segment: the two ends of the axis of a capsule around it (the broad phase's bound), in
            its own frame [m] (2×3).
        radius: the radius of that capsule [m].
        description: what it is, for messages ('cylinder 0.07 0.2', 'mesh link3.obj').
    """

    geometry: coal.CollisionGeometry
    origin: np.ndarray
    segment: np.ndarray
    radius: float
    description: str


def _axis_segment(axis: int, half_length: float) -> np.ndarray:
    segment = np.zeros((2, 3))
    segment[0, axis], segment[1, axis] = -half_length, half_length
    return segment


def primitive_shape(kind: str, size: tuple, origin: np.ndarray) -> Shape:
    """A box (x, y, z), sphere (r,), cylinder or capsule (r, length) as a :class:`Shape`."""
    if kind == 'box':
        geometry = coal.Box(*size)
        # The capsule along the longest side, as thick as the diagonal of the other two.
        axis = int(np.argmax(size))
        others = [v for k, v in enumerate(size) if k != axis]
        segment, radius = _axis_segment(axis, 0.5 * size[axis]), 0.5 * math.hypot(*others)
    elif kind == 'sphere':
        geometry = coal.Sphere(size[0])
        segment, radius = np.zeros((2, 3)), size[0]
    elif kind in ('cylinder', 'capsule'):
        geometry = (coal.Cylinder if kind == 'cylinder' else coal.Capsule)(size[0], size[1])
        segment, radius = _axis_segment(2, 0.5 * size[1]), size[0]
    else:
        raise RobotModelError(f'unknown collision shape {kind!r}')
    text = ' '.join(f'{v:g}' for v in size)
    return Shape(geometry, origin, segment, radius, f'{kind} {text}')


def points_capsule(points: np.ndarray) -> tuple:
    """``(segment (2×3), radius)`` of a capsule holding ``points``, along their longest extent."""
    low, high = points.min(axis=0), points.max(axis=0)
    axis = int(np.argmax(high - low))
    center = 0.5 * (low + high)
    segment = np.array([center, center])
    segment[0, axis], segment[1, axis] = low[axis], high[axis]
    off_axis = np.delete(points - center, axis, axis=1)
    return segment, float(np.max(np.linalg.norm(off_axis, axis=1)))


def bounding_polytope(points: np.ndarray, count: int = MAX_HULL_VERTICES) -> np.ndarray:
    """The vertices of a convex polytope of about ``count`` vertices holding every point.

    The hull of a spread subset of the points has facets; each is pushed out until no point
    lies beyond it, and the pushed facets, intersected, make the polytope (Qhull, through
    SciPy: only very fine meshes come here, and the controller does not load SciPy
    otherwise). It holds the points' hull, and stands off it by about the sagitta of a facet.
    """
    from scipy.spatial import ConvexHull
    from scipy.spatial import HalfspaceIntersection

    center = points.mean(axis=0)
    # A spread subset: the points farthest along evenly spread directions from the centre.
    golden = math.pi * (3.0 - math.sqrt(5.0))
    k = np.arange(count // 2)
    z = 1.0 - 2.0 * (k + 0.5) / k.size
    directions = np.column_stack([np.sqrt(1.0 - z * z) * np.cos(golden * k),
                                  np.sqrt(1.0 - z * z) * np.sin(golden * k), z])
    subset = np.unique(np.argmax(directions @ (points - center).T, axis=1))
    inner = ConvexHull(points[subset])
    normals = inner.equations[:, :3]
    offsets = -np.max(normals @ points.T, axis=1)   # each facet through the farthest point
    halfspaces = np.column_stack([normals, offsets])
    corners = ConvexHull(HalfspaceIntersection(halfspaces, center).intersections)
    return corners.points[corners.vertices]


def solid(points: np.ndarray) -> np.ndarray:
    """``points``, made :data:`MIN_THICKNESS` thick along any axis they are flatter on.

    A flat cloud (a plate, an outline, a line, a point) has no 3-D hull; Qhull would fail on
    it, and coal's binding of Qhull does not survive that.
    """
    center = points.mean(axis=0)
    _, _, axes = np.linalg.svd(points - center, full_matrices=False)
    axes = np.vstack([axes, np.eye(3)])[:3] if axes.shape[0] < 3 else axes
    extents = np.ptp((points - center) @ axes.T, axis=0)
    for axis, extent in zip(axes, extents):
        if extent < MIN_THICKNESS:
            offset = 0.5 * MIN_THICKNESS * axis
            points = np.vstack([points + offset, points - offset])
    return points


def _qhull(points: np.ndarray) -> coal.ConvexBase:
    corners = coal.StdVec_Vec3s()
    corners.extend(list(np.ascontiguousarray(points, dtype=float)))
    return coal.Convex.convexHull(corners, False, None)


def convex_hull(points: np.ndarray) -> coal.ConvexBase:
    """Qhull's convex hull of ``points`` (n×3), through coal; coarsened if very fine.

    A cloud of many times :data:`MAX_HULL_VERTICES` points goes to :func:`bounding_polytope`
    at once: its exact hull would be thrown away, and costs seconds.
    """
    points = solid(np.asarray(points, dtype=float))
    if points.shape[0] > 10 * MAX_HULL_VERTICES:
        return _qhull(bounding_polytope(points))
    hull = _qhull(points)
    if hull.num_points > MAX_HULL_VERTICES:
        return _qhull(bounding_polytope(np.asarray(hull.points(), dtype=float)))
    return hull


def _mesh_shape(item: pin.GeometryObject, origin: np.ndarray) -> Shape:
    points = np.array(item.geometry.vertices(), dtype=float)
    geometry = convex_hull(points)
    vertices = np.asarray(geometry.points(), dtype=float)
    segment, radius = points_capsule(vertices)
    name = re.split(r'[/\\]', item.meshPath)[-1]
    return Shape(geometry, origin, segment, radius, f'mesh {name} (convex hull)')


def _item_shape(item: pin.GeometryObject, origin: np.ndarray) -> Shape:
    geometry = item.geometry
    if isinstance(geometry, coal.Box):
        return primitive_shape('box', tuple(2.0 * np.asarray(geometry.halfSide)), origin)
    if isinstance(geometry, coal.Sphere):
        return primitive_shape('sphere', (geometry.radius,), origin)
    if isinstance(geometry, coal.Cylinder):
        return primitive_shape('cylinder', (geometry.radius, 2.0 * geometry.halfLength), origin)
    return _mesh_shape(item, origin)


def _load_failure(message: str, urdf_xml: str) -> MeshError:
    """The one sentence for a mesh coal's loader refused (its path and its reason)."""
    lines = [line.strip() for line in message.strip().splitlines() if line.strip()]
    reason = next((line[len('message:'):].strip() for line in lines
                   if line.startswith('message:')), lines[-1] if lines else 'unreadable')
    path = re.search(r'resource (\S+)', reason)
    where = ''
    if path:
        link = re.search(r'<link name="([^"]+)">(?:(?!</link>).)*' + re.escape(path.group(1)),
                         urdf_xml, re.S)
        where = f" of link '{link.group(1)}'" if link else ''
    return MeshError(f'cannot load the collision mesh{where}: {reason}')


def robot_shapes(model, urdf_directory: Optional[str] = None) -> Dict[str, List[Shape]]:
    """The ``<collision>`` shapes of every link of a chain's robot, by link name.

    Args:
        model: the :class:`~.robot_model.RobotModel`; its links below ``base_frame`` count.
        urdf_directory: where relative mesh filenames start.

    Raises:
        MeshError: a mesh that cannot be found or loaded (one sentence, naming it).
    """
    text = urdfdom_text(with_resolved_meshes(model.urdf_xml, urdf_directory,
                                             roles=('collision',))).xml
    try:
        whole = pin.buildGeomFromUrdfString(model.tree.model, text, pin.GeometryType.COLLISION)
    except (ValueError, RuntimeError) as exc:
        raise _load_failure(str(exc), text) from None
    placed = model.chain_geometry(whole)
    below = set(model.tree.subtree_links(model.base_frame))
    frames = model.model.frames
    shapes: Dict[str, List[Shape]] = {}
    for item in placed.geometryObjects:
        link = frames[item.parentFrame]
        if link.name not in below:
            continue
        origin = (link.placement.inverse() * item.placement).homogeneous
        shapes.setdefault(link.name, []).append(_item_shape(item, origin))
    return shapes


def obstacle_shape(obstacle: Obstacle) -> Shape:
    """An :class:`~.obstacles.Obstacle` as a :class:`Shape` posed in its frame."""
    origin = pose_matrix(obstacle.position, rotation_from_quaternion(obstacle.orientation))
    return primitive_shape(obstacle.shape, obstacle.size, origin)
