"""Pushes on the robot's links that last until changed (a hand pushed aside, a load).

PyBullet clears external forces after every step, so :class:`ExternalWrenches` keeps them and
applies them again before each one. Forces act at the origin of the link's URDF frame; forces
and torques are in world axes (the URDF root link's frame). A wrench can also be scheduled to
take effect at a simulated time (as Gazebo's apply-wrench service takes a start time), so a
push over topics lands on the same step in every lock-step run.
"""
from __future__ import annotations

import itertools
from typing import Dict, List, Sequence, Tuple

import numpy as np
import pybullet as p

from trajectory_ik.core.errors import SimulationError
from trajectory_ik.sim.pybullet_loading import LoadedRobot


def finite_vector3(value, what: str) -> np.ndarray:
    """``value`` as three finite floats, or a :class:`SimulationError` saying why not."""
    try:
        vector = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SimulationError(f'{what} must be three numbers, got {value!r}') from None
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise SimulationError(f'{what} must be three finite numbers, got {value!r}')
    return vector


class ExternalWrenches:
    """The wrenches in force on the links of one body.

    Args:
        link_index: PyBullet link index by link name.

    Attributes:
        active: ``(force, torque)`` lists [N, N·m], world axes, by link name; empty when none.
    """

    def __init__(self, link_index: Dict[str, int]):
        self._link_index = link_index
        self.active: Dict[str, Tuple[list, list]] = {}
        self._scheduled: List[tuple] = []   # (time, order, link, force, torque), by time
        self._received = itertools.count()   # the order of receipt: equal times keep it

    def set(self, link_name: str, force: Sequence[float],
            torque: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Push on ``link_name`` from now on; a zero force and torque removes its wrench.

        Raises:
            SimulationError: if the link is unknown or the vectors are not three finite numbers.
        """
        force, torque = self._checked(link_name, force, torque)
        if not force.any() and not torque.any():
            self.active.pop(link_name, None)
        else:
            self.active[link_name] = (force.tolist(), torque.tolist())

    def schedule(self, start_time: float, link_name: str, force: Sequence[float],
                 torque: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """As :meth:`set`, once :meth:`start_due` reaches ``start_time`` [s].

        Raises:
            SimulationError: at once, if the link is unknown or the vectors are not three
                finite numbers.
        """
        force, torque = self._checked(link_name, force, torque)
        self._scheduled.append((float(start_time), next(self._received), link_name, force,
                                torque))
        self._scheduled.sort(key=lambda entry: entry[:2])

    def _checked(self, link_name: str, force, torque) -> Tuple[np.ndarray, np.ndarray]:
        """``(force, torque)`` for a link of the robot, or a SimulationError saying why not."""
        if link_name not in self._link_index:
            raise SimulationError(f"cannot apply a wrench to '{link_name}': the robot has no "
                                  f'such link (links: {", ".join(self._link_index)})')
        return (finite_vector3(force, 'the external force'),
                finite_vector3(torque, 'the external torque'))

    def start_due(self, time: float) -> None:
        """Put in force, in time order, the scheduled wrenches due by ``time`` [s]."""
        while self._scheduled and self._scheduled[0][0] <= time:
            _, _, link, force, torque = self._scheduled.pop(0)
            self.set(link, force, torque)

    def clear(self) -> None:
        """Remove every wrench, in force or scheduled."""
        self.active.clear()
        self._scheduled.clear()

    def apply(self, robot: LoadedRobot) -> None:
        """Apply the wrenches to ``robot`` for the coming step."""
        for link, (force, torque) in self.active.items():
            index = self._link_index[link]
            p.applyExternalForce(robot.body, index, force, robot.world(index).translation,
                                 p.WORLD_FRAME, physicsClientId=robot.client)
            p.applyExternalTorque(robot.body, index, torque, p.WORLD_FRAME,
                                  physicsClientId=robot.client)
