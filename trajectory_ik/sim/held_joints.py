"""The joints no command group moves, and where the simulator holds them.

A chain in a large tree (one arm of a humanoid, an arm on a mobile base) leaves many movable
joints uncontrolled: the other arm, a torso, the fingers. The simulator holds each of them at a
position the user may set by joint name (default 0, or the nearest limit when 0 is outside its
limits), at most with its URDF effort.
"""
from __future__ import annotations

import math
from typing import List, Mapping, Sequence

from trajectory_ik.core.errors import SimulationError
from trajectory_ik.sim.pybullet_loading import LoadedRobot


class HeldJoints:
    """The held joints of a loaded robot: PyBullet indices, target positions, efforts.

    Args:
        robot: the loaded robot.
        names: the held joints, in the simulator's order.
        positions: target positions [rad or m] by joint name, for some or all of them.
        default_effort: the holding motor's effort where the URDF gives none [N·m or N].

    Attributes:
        names, indices: the held joints and their PyBullet joint indices.
        targets: where each is held [rad or m].
        efforts: the largest torque or force of each holding motor.

    Raises:
        SimulationError: a position for a joint that is not held, not finite, or outside the
            joint's limits (one sentence).
    """

    def __init__(self, robot: LoadedRobot, names: Sequence[str],
                 positions: Mapping[str, float], default_effort: float):
        self.names = list(names)
        unknown = sorted(set(positions) - set(self.names))
        if unknown:
            raise SimulationError(f'held positions are given for {unknown}, which are not held '
                                  f"joints (held: {', '.join(self.names) or 'none'})")
        self.indices: List[int] = []
        self.targets: List[float] = []
        self.efforts: List[float] = []
        for name in self.names:
            info = robot.joint_info(name)
            lower, upper, effort = info[8], info[9], info[10]
            limited = lower <= upper   # PyBullet's way of saying the joint has limits
            target = positions.get(name)
            if target is None:
                target = min(max(0.0, lower), upper) if limited else 0.0
            else:
                target = float(target)
                if not math.isfinite(target):
                    raise SimulationError(f"the held position of '{name}' must be finite, "
                                          f'got {target}')
                if limited and not lower - 1e-9 <= target <= upper + 1e-9:
                    raise SimulationError(f"the held position of '{name}', {target:g}, is "
                                          f'outside its limits [{lower:g}, {upper:g}]')
            self.indices.append(info[0])
            self.targets.append(target)
            self.efforts.append(effort if effort > 0.0 else default_effort)
