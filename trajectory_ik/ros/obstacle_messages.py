"""Obstacles from ROS: visualization_msgs/MarkerArray messages and parameter-file values.

:func:`apply_marker_array` applies a MarkerArray to an
:class:`~trajectory_ik.core.collision.obstacles.ObstacleSet` the way RViz 2 applies one to its
display:
markers in order, keyed by ``(ns, id)``; ADD (or MODIFY) adds or replaces, DELETE removes,
DELETEALL removes every marker of its namespace (of every namespace when ``ns`` is empty). Only
CUBE, SPHERE and CYLINDER markers are obstacles; other types, markers with non-finite numbers
(RViz drops those too), sizes that are not positive, spheres that are ellipsoids, elliptic
cylinders and frames the robot does not have are rejected, each with a sentence saying why,
and leave the set as it was. ``lifetime`` is ignored (an obstacle stays until deleted: the safe
reading) and so are colours.

Marker sizes are RViz's: CUBE ``scale`` is the side lengths; SPHERE ``scale`` the diameters
(all three equal); CYLINDER ``scale.x`` = ``scale.y`` the diameter and ``scale.z`` the height.

:func:`obstacles_from_parameters` reads the parameter-file form (see
``docs/collision_avoidance.md``)::

    obstacles:
      names: [table, post]
      table: {type: box, size: [1.0, 0.6, 0.05], position: [0.6, 0.0, -0.03]}
      post: {type: cylinder, size: [0.04, 0.8], position: [0.4, 0.4, 0.4],
             orientation: [0.0, 0.0, 0.0, 1.0], frame_id: base_link}

given as the flat names ROS uses (``obstacles.table.type`` ...). ``size`` is ``[x, y, z]``
for a box, ``[radius]`` for a sphere and ``[radius, length]`` for a cylinder.

:class:`ObstacleInputs` keeps a node's two sources apart: the parameter file's obstacles stay,
the topic's come and go (a DELETEALL there clears only them).
"""
from __future__ import annotations

import math
from typing import Any, Callable, Iterable, List, Mapping, Optional

import numpy as np
from visualization_msgs.msg import Marker

from trajectory_ik.core.collision.obstacles import Obstacle
from trajectory_ik.core.collision.obstacles import ObstacleSet
from trajectory_ik.core.collision.obstacles import SIZE_COUNTS
from trajectory_ik.core.errors import ObstacleError
from trajectory_ik.ros.conversions import pose_arrays
from trajectory_ik.ros.conversions import vector_array

#: Marker types that are obstacles, and the obstacle shape each is.
MARKER_SHAPES = {Marker.CUBE: 'box', Marker.SPHERE: 'sphere', Marker.CYLINDER: 'cylinder'}
_TYPE_NAMES = {value: name for name, value in vars(Marker).items()
               if name.isupper() and isinstance(value, int) and name not in (
                   'ADD', 'MODIFY', 'DELETE', 'DELETEALL')}
# Sizes that differ by less than this (relative) count as equal (a sphere's three diameters).
_EQUAL = 1e-9
#: The parameters of one obstacle named N: obstacles.N.<field>.
PARAMETER_FIELDS = ('type', 'size', 'position', 'orientation', 'frame_id')


def _label(marker) -> str:
    return f"marker '{marker.ns}'/{marker.id}"


def _frame(frame_id: str, base_frame: str) -> str:
    frame = frame_id.lstrip('/')
    return '' if frame == base_frame else frame


def marker_obstacle(marker, base_frame: str = '') -> Obstacle:
    """The obstacle an ADD marker describes.

    Raises:
        ObstacleError: one sentence naming the marker, when it is no obstacle.
    """
    shape = MARKER_SHAPES.get(marker.type)
    if shape is None:
        kind = _TYPE_NAMES.get(marker.type, str(marker.type))
        raise ObstacleError(f'{_label(marker)} is of type {kind}: only CUBE, SPHERE and '
                            'CYLINDER markers are obstacles')
    scale = vector_array(marker.scale).tolist()
    if not all(v > 0.0 for v in scale):
        raise ObstacleError(f'{_label(marker)} has scale {scale}: every size must be '
                            '> 0 m')
    if shape == 'box':
        size = scale
    elif shape == 'sphere':
        if not (math.isclose(scale[0], scale[1], rel_tol=_EQUAL)
                and math.isclose(scale[0], scale[2], rel_tol=_EQUAL)):
            raise ObstacleError(f'{_label(marker)} is an ellipsoid (scale {scale}): a '
                                'SPHERE obstacle needs three equal diameters')
        size = (0.5 * scale[0],)
    else:
        if not math.isclose(scale[0], scale[1], rel_tol=_EQUAL):
            raise ObstacleError(f'{_label(marker)} is an elliptic cylinder (scale.x '
                                f'{scale[0]} and scale.y {scale[1]} differ): a CYLINDER '
                                'obstacle needs one diameter')
        size = (0.5 * scale[0], scale[2])
    try:
        return Obstacle(shape, size, *pose_arrays(marker.pose),
                        _frame(marker.header.frame_id, base_frame), marker.ns, marker.id)
    except ObstacleError as exc:
        raise ObstacleError(f'{_label(marker)}: {exc}') from None


def _finite(marker) -> bool:
    return bool(np.isfinite(np.concatenate([*pose_arrays(marker.pose),
                                            vector_array(marker.scale)])).all())


def apply_marker_array(obstacles: ObstacleSet, message, *, base_frame: str = '',
                       frames: Optional[Iterable[str]] = None) -> List[str]:
    """Apply a MarkerArray to ``obstacles`` (see the module docstring).

    Args:
        obstacles: the set to change.
        message: a visualization_msgs/MarkerArray.
        base_frame: the robot's base frame: a marker in it gets ``frame_id`` ''.
        frames: the frames obstacles may be in (the robot's links); None: any.

    Returns:
        One sentence per rejected marker (empty when every marker was applied).
    """
    allowed = None if frames is None else set(frames) | {'', base_frame}
    rejected = []
    for marker in message.markers:
        if not _finite(marker):
            rejected.append(f'{_label(marker)} has numbers that are not finite (NaN or '
                            'infinite): ignored, as RViz ignores it')
            continue
        if marker.action == Marker.DELETEALL:
            obstacles.delete_all(marker.ns)
        elif marker.action == Marker.DELETE:
            obstacles.delete(marker.ns, marker.id)
        elif marker.action == Marker.ADD:
            try:
                obstacle = marker_obstacle(marker, base_frame)
                if allowed is not None and obstacle.frame_id not in allowed:
                    raise ObstacleError(f'{_label(marker)} is in frame '
                                        f"'{marker.header.frame_id}', which is not a link of "
                                        f"the robot (base_frame '{base_frame}' or below it)")
            except ObstacleError as exc:
                rejected.append(str(exc))
                continue
            obstacles.add(obstacle)
        else:
            rejected.append(f'{_label(marker)} has action {marker.action}, which is none of '
                            'ADD (0), DELETE (2) and DELETEALL (3)')
    return rejected


def obstacles_from_parameters(values: Mapping[str, Any], *,
                              base_frame: str = '') -> List[Obstacle]:
    """The obstacles of a parameter file, from its flat parameter names and values.

    Args:
        values: parameter name -> value, such as ``{'obstacles.names': ['table'],
            'obstacles.table.type': 'box', 'obstacles.table.size': [1.0, 0.6, 0.05], ...}``.
        base_frame: the robot's base frame (an obstacle in it gets ``frame_id`` '').

    Returns:
        The obstacles, in ``names`` order, each keyed ``(name, 0)``.

    Raises:
        ObstacleError: one sentence naming the parameter that is missing or wrong.
    """
    names = values.get('obstacles.names') or []
    if isinstance(names, str) or not all(isinstance(n, str) and n for n in names):
        raise ObstacleError(f'obstacles.names must be a list of obstacle names, got {names!r}')
    if len(set(names)) != len(names):
        raise ObstacleError(f'obstacles.names lists a name twice: {list(names)}')
    out = []
    for name in names:
        key = f'obstacles.{name}'
        shape = values.get(f'{key}.type')
        if shape not in SIZE_COUNTS:
            raise ObstacleError(f"{key}.type must be one of {', '.join(SIZE_COUNTS)}, got "
                                f'{shape!r}')
        size = values.get(f'{key}.size')
        if size is None:
            raise ObstacleError(f'{key}.size is missing')
        try:
            out.append(Obstacle(shape, size, values.get(f'{key}.position', (0.0, 0.0, 0.0)),
                                values.get(f'{key}.orientation', (0.0, 0.0, 0.0, 1.0)),
                                _frame(str(values.get(f'{key}.frame_id', '')), base_frame),
                                name, 0))
        except ObstacleError as exc:
            raise ObstacleError(f'obstacle {key}: {exc}') from None
    return out


def declare_obstacle_parameters(node, *, base_frame: str = '') -> List[Obstacle]:
    """Declare ``obstacles.names`` and each named obstacle's parameters on ``node``; read them.

    The values come from the parameter file (overrides); each obstacle's fields are declared
    once its name is known, read-only.

    Raises:
        ObstacleError: one sentence naming the parameter that is missing or wrong.
    """
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.parameter import Parameter

    fixed = ParameterDescriptor(read_only=True, dynamic_typing=True)
    names = node.declare_parameter('obstacles.names', Parameter.Type.STRING_ARRAY,
                                   ParameterDescriptor(read_only=True)).value or []
    values = {'obstacles.names': list(names)}
    for name in names:
        for field in PARAMETER_FIELDS:
            key = f'obstacles.{name}.{field}'
            parameter = node.declare_parameter(key, None, fixed)
            if parameter.type_ != Parameter.Type.NOT_SET:
                values[key] = parameter.value
    return obstacles_from_parameters(values, base_frame=base_frame)


class ObstacleInputs:
    """A node's obstacles: the parameter file's, fixed, and the obstacle topic's.

    Args:
        fixed: the parameter file's obstacles (from :func:`declare_obstacle_parameters`).
        base_frame: the robot's base frame.
        frames: the frames the topic's obstacles may be in (the robot's links).
        place: called with every obstacle (:attr:`all`) after each message: where they go.
        warnings: a :class:`~trajectory_ik.ros.throttled_log.ThrottledWarnings`, told of
            each marker rejected.

    Attributes:
        fixed: the parameter file's obstacles (a tuple).
        topic: the :class:`~trajectory_ik.core.collision.obstacles.ObstacleSet` of the topic's.
    """

    def __init__(self, fixed: Iterable[Obstacle], base_frame: str, frames: Iterable[str], *,
                 place: Callable[[List[Obstacle]], None], warnings):
        self.fixed = tuple(fixed)
        self.topic = ObstacleSet()
        self._base_frame = base_frame
        self._frames = tuple(frames)
        self._place = place
        self._warnings = warnings

    def take(self, message) -> None:
        """Apply a MarkerArray to the topic's obstacles, then place them all."""
        for reason in apply_marker_array(self.topic, message, base_frame=self._base_frame,
                                         frames=self._frames):
            self._warnings.warn('obstacle_marker', f'obstacle rejected: {reason}')
        self._place(self.all)

    @property
    def all(self) -> List[Obstacle]:
        """Every obstacle: the parameter file's first, then the topic's."""
        return list(self.fixed) + list(self.topic)
