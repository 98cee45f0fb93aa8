"""The simulator's controlled joints: the command groups' chains, one after the other.

A robot with one arm is one chain; a robot with two arms, or an arm on a lifting torso, has a
command group per chain (ros2_control's JointGroupVelocityControllers), and the simulator's
command order is the chains' joints in turn. :class:`ControlledJoints` holds that order, the
joints' limits (the chains' own, as the controllers see them) and the checks of vectors in it.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.core.robot_model import JointLimits
from trajectory_ik.core.robot_model import RobotModel


def default_positions(chains: Sequence[RobotModel]) -> np.ndarray:
    """Start positions of the chains' joints: a bundled arm's ready pose, else mid-range."""
    poses = []
    for chain in chains:
        ready = bundled.ready_pose(chain.robot_name, chain.dof)
        poses.append(ready if ready is not None else chain.middle_of_range())
    return np.concatenate(poses)


class ControlledJoints:
    """The joints of several chains of one robot, in command order, with their limits.

    Args:
        chains: models of the same robot description, in command order.

    Attributes:
        chains: as given.
        joint_names: the joints, command order; dof: their number.
        limits: their :class:`~trajectory_ik.core.robot_model.JointLimits`.

    Raises:
        SimulationError: chains of different descriptions, or a joint in two chains.
    """

    def __init__(self, chains: Sequence[RobotModel]):
        self.chains = list(chains)
        if any(chain.urdf_xml != self.chains[0].urdf_xml for chain in self.chains):
            raise SimulationError('every chain must be of the same robot description')
        self.joint_names = [name for chain in self.chains for name in chain.joint_names]
        self.dof = len(self.joint_names)
        if len(set(self.joint_names)) != self.dof:
            raise SimulationError(f'a joint is in two chains: {self.joint_names}')
        self.limits = JointLimits(*(
            np.ascontiguousarray(np.concatenate([getattr(chain.limits, field)
                                                 for chain in self.chains]))
            for field in ('lower', 'upper', 'velocity', 'effort')))

    def _shaped(self, values, what: str) -> np.ndarray:
        """``values`` as ``dof`` floats (a new array), or a SimulationError saying why not."""
        try:
            vector = np.array(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise SimulationError(f'{what} must be a list of numbers, got {values!r}') from None
        if vector.shape != (self.dof,):
            raise SimulationError(f'{what} has {vector.size} values but the arm has {self.dof} '
                                  f'joints ({", ".join(self.joint_names)})')
        return vector

    def vector(self, values, what: str) -> np.ndarray:
        """``values`` as ``dof`` finite floats, or a :class:`SimulationError` saying why not."""
        vector = self._shaped(values, what)
        if not np.isfinite(vector).all():
            raise SimulationError(f'{what} has non-finite values: {vector.tolist()}')
        return vector

    def positions(self, positions, what: str) -> np.ndarray:
        """``positions`` checked: ``dof`` finite values within the joint limits.

        Raises:
            SimulationError: one sentence naming the first joint that is wrong.
        """
        q = self._shaped(positions, what)
        bad = [name for name, value in zip(self.joint_names, q) if not math.isfinite(value)]
        if bad:
            raise SimulationError(f'{what} must be finite, but is not for {", ".join(bad)}')
        outside = ~self.limits.contains(q, tolerance=1e-9)
        if np.any(outside):
            i = int(np.flatnonzero(outside)[0])
            raise SimulationError(
                f"{what} puts joint '{self.joint_names[i]}' at {q[i]:.6g}, outside its limits "
                f'[{self.limits.lower[i]:.6g}, {self.limits.upper[i]:.6g}]')
        return q
