"""Obstacles for collision avoidance: boxes, spheres and cylinders fixed in a frame of the robot.

An :class:`Obstacle` is one primitive shape, posed in ``frame_id`` (a link of the robot; empty
means ``base_frame``). An obstacle in a link that moves rides with that link. An
:class:`ObstacleSet` holds obstacles keyed by ``(namespace, id)`` with the semantics RViz gives
visualization_msgs/Marker: adding under a key that exists replaces that obstacle, deleting a key
removes it, and deleting "all" removes every obstacle of one namespace, or of every namespace
when the namespace is empty (as RViz 2 does for DELETEALL).

Sizes, as in the parameter file (see ``docs/collision_avoidance.md``):

* ``box``: ``(x, y, z)``, the full side lengths along the frame's axes [m];
* ``sphere``: ``(radius,)`` [m];
* ``cylinder``: ``(radius, length)`` [m], its axis along the frame's z, centred on the origin.

Orientation is a quaternion ``(x, y, z, w)``, normalised on construction.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Iterable, Iterator, Optional, Tuple

from trajectory_ik.core.errors import ObstacleError

#: The shapes an obstacle can have, and how many numbers its ``size`` takes.
SIZE_COUNTS = {'box': 3, 'sphere': 1, 'cylinder': 2}
#: What each size number means, for messages and documentation.
SIZE_NAMES = {'box': ('x', 'y', 'z'), 'sphere': ('radius',), 'cylinder': ('radius', 'length')}


def _finite_tuple(values, count: int, what: str) -> tuple:
    try:
        numbers = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ObstacleError(f'{what} must be {count} numbers, got {values!r}') from None
    if len(numbers) != count:
        raise ObstacleError(f'{what} must be {count} numbers, got {len(numbers)}')
    if not all(math.isfinite(v) for v in numbers):
        raise ObstacleError(f'{what} must be finite, got {list(numbers)}')
    return numbers


@dataclass(frozen=True)
class Obstacle:
    """One obstacle: a primitive shape posed in a frame of the robot.

    Attributes:
        shape: 'box', 'sphere' or 'cylinder'.
        size: the shape's dimensions [m] (see the module docstring), each > 0.
        position: its centre in ``frame_id`` [m].
        orientation: its rotation in ``frame_id``, quaternion (x, y, z, w) (normalised).
        frame_id: the robot link it is fixed in; '' = ``base_frame``.
        namespace: the first half of its key (a marker's ``ns``).
        id: the second half of its key (a marker's ``id``).

    Raises:
        ObstacleError: on an unknown shape, a size that is not positive and finite, a
            position that is not finite, or an orientation that is no rotation.
    """

    shape: str
    size: Tuple[float, ...]
    position: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: Tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    frame_id: str = ''
    namespace: str = ''
    id: int = 0

    def __post_init__(self):
        if self.shape not in SIZE_COUNTS:
            raise ObstacleError(f"obstacle shape must be one of {', '.join(SIZE_COUNTS)}, "
                                f'got {self.shape!r}')
        names = ', '.join(SIZE_NAMES[self.shape])
        size = _finite_tuple(self.size, SIZE_COUNTS[self.shape],
                             f'the size of a {self.shape} ({names})')
        if not all(v > 0.0 for v in size):
            raise ObstacleError(f'the size of a {self.shape} ({names}) must be > 0 m, '
                                f'got {list(size)}')
        position = _finite_tuple(self.position, 3, 'an obstacle position (x, y, z)')
        quaternion = _finite_tuple(self.orientation, 4, 'an obstacle orientation (x, y, z, w)')
        norm = math.sqrt(sum(v * v for v in quaternion))
        if not norm > 1e-9:
            raise ObstacleError(f'an obstacle orientation must be a rotation, got the zero '
                                f'quaternion {list(quaternion)}')
        object.__setattr__(self, 'size', size)
        object.__setattr__(self, 'position', position)
        object.__setattr__(self, 'orientation', tuple(v / norm for v in quaternion))
        object.__setattr__(self, 'frame_id', str(self.frame_id))
        object.__setattr__(self, 'namespace', str(self.namespace))
        object.__setattr__(self, 'id', int(self.id))

    @property
    def key(self) -> Tuple[str, int]:
        """``(namespace, id)``, what identifies it in an :class:`ObstacleSet`."""
        return (self.namespace, self.id)

    @property
    def label(self) -> str:
        """'namespace/id' (or the id alone in the empty namespace), for messages."""
        return f'{self.namespace}/{self.id}' if self.namespace else str(self.id)


def _an_obstacle(value) -> Obstacle:
    """``value``, which must be an :class:`Obstacle` (else ObstacleError)."""
    if not isinstance(value, Obstacle):
        raise ObstacleError(f'an ObstacleSet holds Obstacles, not {type(value).__name__}')
    return value


class ObstacleSet:
    """Obstacles by ``(namespace, id)``, with RViz's ADD / DELETE / DELETEALL semantics.

    Attributes:
        revision: grows by one with every change, so a user can tell cheaply whether the set
            changed since it last looked.
    """

    def __init__(self, obstacles: Iterable[Obstacle] = ()):
        self._obstacles: dict = {}
        self.revision = 0
        for obstacle in obstacles:
            self.add(obstacle)

    def add(self, obstacle: Obstacle) -> None:
        """Add ``obstacle``, replacing the one with the same key if there is one."""
        if self._obstacles.get(_an_obstacle(obstacle).key) != obstacle:
            self._obstacles[obstacle.key] = obstacle
            self.revision += 1

    def delete(self, namespace: str, id: int) -> bool:
        """Remove the obstacle ``(namespace, id)``; returns whether there was one."""
        removed = self._obstacles.pop((str(namespace), int(id)), None) is not None
        if removed:
            self.revision += 1
        return removed

    def delete_all(self, namespace: str = '') -> int:
        """Remove every obstacle of ``namespace``, or every obstacle when it is ''.

        Returns how many were removed.
        """
        doomed = [key for key in self._obstacles if not namespace or key[0] == namespace]
        for key in doomed:
            del self._obstacles[key]
        if doomed:
            self.revision += 1
        return len(doomed)

    def replace_all(self, obstacles: Iterable[Obstacle]) -> None:
        """Make the set exactly ``obstacles`` (one revision step if anything changed)."""
        new = {_an_obstacle(obstacle).key: obstacle for obstacle in obstacles}
        if new != self._obstacles:
            self._obstacles = new
            self.revision += 1

    def get(self, namespace: str, id: int) -> Optional[Obstacle]:
        """The obstacle ``(namespace, id)``, or None."""
        return self._obstacles.get((namespace, id))

    def __iter__(self) -> Iterator[Obstacle]:
        """The obstacles, in the order their keys were first added."""
        return iter(list(self._obstacles.values()))

    def __len__(self) -> int:
        """How many obstacles the set holds."""
        return len(self._obstacles)

    def __contains__(self, key) -> bool:
        """Whether ``(namespace, id)`` is in the set."""
        return key in self._obstacles

    def __repr__(self) -> str:
        return f'ObstacleSet({list(self._obstacles.values())!r})'
