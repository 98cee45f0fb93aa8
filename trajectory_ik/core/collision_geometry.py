"""Collision shapes as coal geometry: a URDF's ``<collision>`` elements and the obstacles.

Each ``<collision>`` element of a link becomes one :class:`Shape`: its coal geometry, its pose in
the link frame (the element's ``<origin>``) and a bounding capsule for the broad phase. Boxes,
cylinders, spheres and capsules are used exactly; meshes are loaded with coal's own loader
(assimp: STL, OBJ, COLLADA with its ``<unit>`` applied, PLY, glTF...) and replaced by their
convex hull (:mod:`.convex_hull`), a stated simplification: a concave link (a U-shaped bracket)
is treated as if filled in, so its distances are never overestimated.

The URDF is read with the standard library's XML parser; mesh filenames are resolved as the
simulator resolves them (:func:`.resources.resolve_uri`).

Units: metres; poses are 4×4 homogeneous matrices.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import re
from typing import Dict, List, Optional
import xml.etree.ElementTree as ElementTree

import coal
import numpy as np
import pinocchio as pin

from trajectory_ik.core.convex_hull import convex_hull
from trajectory_ik.core.errors import MeshError
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.obstacles import Obstacle
from trajectory_ik.core.resources import collada_unit
from trajectory_ik.core.resources import resolve_uri


@dataclass
class Shape:
    """One convex collision geometry and where it sits.

    Attributes:
        geometry: the coal geometry (centred on its own frame, as URDF shapes are).
        origin: its frame in the frame it is attached to (a link, or an obstacle's frame) (4×4).
        segment: the two ends of the axis of a capsule around it (the broad phase's bound), in
            its own frame [m] (2×3).
        radius: the radius of that capsule [m].
        description: what it is, for messages ('cylinder r=0.07 l=0.2', 'mesh link3.obj').
    """

    geometry: coal.CollisionGeometry
    origin: np.ndarray
    segment: np.ndarray
    radius: float
    description: str


def pose_matrix(position=(0.0, 0.0, 0.0), rotation: Optional[np.ndarray] = None) -> np.ndarray:
    """The 4×4 homogeneous matrix of a position [m] and a rotation matrix (None: identity)."""
    matrix = np.eye(4)
    if rotation is not None:
        matrix[:3, :3] = rotation
    matrix[:3, 3] = position
    return matrix


def quaternion_matrix(quaternion) -> np.ndarray:
    """The rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in quaternion)
    return np.asarray(pin.Quaternion(w, x, y, z).normalized().matrix())


def _numbers(text: Optional[str], count: int, default: tuple, what: str) -> tuple:
    if text is None:
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise RobotModelError(f'{what} must be {count} finite numbers, got {text!r}')
    return values


def _positive(element, attribute: str, what: str) -> float:
    value = _numbers(element.get(attribute), 1, (math.nan,), f'{what} {attribute}')[0]
    if not value > 0.0:
        raise RobotModelError(f'{what} needs a {attribute} > 0, got {element.get(attribute)!r}')
    return value


def _tag(element) -> str:
    return element.tag.rsplit('}', 1)[-1] if isinstance(element.tag, str) else ''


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


class MeshHulls:
    """Loads meshes with coal and keeps their convex hulls, each file and scale once."""

    def __init__(self):
        self._loader = coal.MeshLoader()
        self._hulls: Dict[tuple, tuple] = {}

    def shape(self, path: str, scale: tuple, origin: np.ndarray, what: str) -> Shape:
        """The convex hull of the mesh file ``path`` times ``scale``, as a :class:`Shape`."""
        key = (path, scale)
        if key not in self._hulls:
            if path.lower().endswith('.dae'):
                # assimp reads COLLADA vertices as written; <unit meter> is applied here, as RViz
                # and the simulator's conversion apply it (up_axis ignored, as they do).
                scale = tuple(v * collada_unit(path) for v in scale)
            try:
                mesh = self._loader.load(path, np.array(scale, dtype=float))
                points = np.array(mesh.vertices(), dtype=float)
            except (ValueError, RuntimeError) as exc:
                first = str(exc).strip().splitlines()
                reason = next((line for line in first if line.startswith('message:')),
                              first[-1] if first else 'unreadable')
                raise MeshError(f'cannot load {what} from {path}: {reason}') from None
            vertices, triangles = convex_hull(points)
            corners, faces = coal.StdVec_Vec3s(), coal.StdVec_Triangle()
            corners.extend(list(vertices))
            faces.extend([coal.Triangle(*map(int, t)) for t in triangles])
            geometry = coal.Convex(corners, faces)
            self._hulls[key] = (geometry,) + points_capsule(vertices)
        geometry, segment, radius = self._hulls[key]
        name = re.split(r'[/\\]', path)[-1]
        return Shape(geometry, origin, segment, radius, f'mesh {name} (convex hull)')


def urdf_collision_shapes(urdf_xml: str, urdf_directory: Optional[str] = None,
                          meshes: Optional[MeshHulls] = None) -> Dict[str, List[Shape]]:
    """Every link's ``<collision>`` elements as :class:`Shape` lists, by link name.

    Links without collision elements are left out.

    Raises:
        RobotModelError: on a collision element that is malformed (a missing size, a
            non-finite origin, an unknown geometry).
        MeshError: on a collision mesh that cannot be found or loaded (named with its link).
    """
    text = re.sub(r'^\s*<\?xml[^>]*\?>', '', urdf_xml, count=1)
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise RobotModelError(f'the robot description is not valid URDF XML: {exc}') from None
    meshes = meshes or MeshHulls()
    shapes: Dict[str, List[Shape]] = {}
    for link in root:
        if _tag(link) != 'link':
            continue
        name = link.get('name', '')
        for number, element in enumerate(e for e in link if _tag(e) == 'collision'):
            what = f"collision element {number + 1} of link '{name}'"
            origin = element.find('origin')
            xyz = _numbers(None if origin is None else origin.get('xyz'), 3, (0.0,) * 3,
                           f'the origin xyz of {what}')
            rpy = _numbers(None if origin is None else origin.get('rpy'), 3, (0.0,) * 3,
                           f'the origin rpy of {what}')
            placement = pose_matrix(xyz, pin.rpy.rpyToMatrix(*rpy))
            geometry = element.find('geometry')
            kinds = [] if geometry is None else [g for g in geometry if _tag(g)]
            if len(kinds) != 1:
                raise RobotModelError(f'{what} must have one geometry, found {len(kinds)}')
            shapes.setdefault(name, []).append(
                _element_shape(kinds[0], placement, what, urdf_directory, meshes))
    return shapes


def _element_shape(element, placement: np.ndarray, what: str, urdf_directory,
                   meshes: MeshHulls) -> Shape:
    kind = _tag(element)
    if kind == 'box':
        size = _numbers(element.get('size'), 3, (), f'the box size of {what}')
        if not all(v > 0.0 for v in size):
            raise RobotModelError(f'the box size of {what} must be > 0, got {list(size)}')
        return primitive_shape('box', size, placement)
    if kind == 'sphere':
        return primitive_shape('sphere', (_positive(element, 'radius', what),), placement)
    if kind in ('cylinder', 'capsule'):
        return primitive_shape(kind, (_positive(element, 'radius', what),
                                      _positive(element, 'length', what)), placement)
    if kind == 'mesh':
        path = resolve_uri(element.get('filename') or '', urdf_directory,
                           what=f'the mesh of {what}', error=MeshError)
        scale = _numbers(element.get('scale'), 3, (1.0, 1.0, 1.0), f'the mesh scale of {what}')
        return meshes.shape(path, scale, placement, f'the mesh of {what}')
    raise RobotModelError(f'{what} has a geometry <{kind}> this package does not know')


def obstacle_shape(obstacle: Obstacle) -> Shape:
    """An :class:`~.obstacles.Obstacle` as a :class:`Shape` posed in its frame."""
    origin = pose_matrix(obstacle.position, quaternion_matrix(obstacle.orientation))
    return primitive_shape(obstacle.shape, obstacle.size, origin)
