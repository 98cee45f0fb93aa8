"""The obstacles in the simulator: static PyBullet bodies the simulated arm really collides with.

:class:`SimulatedObstacles` keeps one fixed (mass 0) PyBullet body per
:class:`~trajectory_ik.core.collision.obstacles.Obstacle` in an
:class:`~.arm_simulation.ArmSimulation`'s world, so that an arm whose controller fails hits
them, and so that tests judge clearance and contact from PyBullet
(:meth:`SimulatedObstacles.closest` and :meth:`SimulatedObstacles.contacts`), not from the
controller's own collision model.

Obstacles are posed in a link of the robot (``frame_id``; '' is ``base_frame``). The simulator's
world is the URDF root link's frame (the arm is loaded there). An obstacle in a link that moves
is carried along by :meth:`SimulatedObstacles.follow`, called after each step, and never
collides with the link carrying it or the links next to it.

Units: metres; quaternions (x, y, z, w).
"""
from __future__ import annotations

from typing import Dict, Iterable, List, Optional, Tuple

import numpy as np
import pybullet as p

from trajectory_ik.core.collision.obstacles import Obstacle
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.sim.arm_simulation import ArmSimulation
from trajectory_ik.sim.pybullet_loading import Pose
from trajectory_ik.sim.pybullet_loading import pose_of
from trajectory_ik.sim.pybullet_loading import se3_of

_RGBA = (0.85, 0.2, 0.2, 0.6)


class SimulatedObstacles:
    """Obstacles as static bodies in ``sim``'s PyBullet world (see the module docstring).

    Args:
        sim: the simulation to add them to.

    Attributes:
        bodies: PyBullet body id of each obstacle, by ``(namespace, id)``.
    """

    def __init__(self, sim: ArmSimulation):
        self._sim = sim
        self.bodies: Dict[Tuple[str, int], int] = {}
        self._obstacles: Dict[Tuple[str, int], Obstacle] = {}
        self._carried: List[Tuple[str, int]] = []   # obstacles in links other than the base

    def _world_pose(self, obstacle: Obstacle) -> Pose:
        """Where an obstacle is in the world (the root link's frame), as its link is now.

        Raises:
            SimulationError: if the robot has no link ``obstacle.frame_id``.
        """
        sim = self._sim
        root_in_base = se3_of(*sim.link_pose(sim.link_names[0]))
        frame_in_base = se3_of(*sim.link_pose(obstacle.frame_id or sim.model.base_frame))
        return pose_of(root_in_base.actInv(frame_in_base)
                       * se3_of(obstacle.position, obstacle.orientation))

    def _create(self, obstacle: Obstacle) -> int:
        client = self._sim.client
        if obstacle.shape == 'box':
            options = {'halfExtents': [0.5 * v for v in obstacle.size]}
            kind = p.GEOM_BOX
        elif obstacle.shape == 'sphere':
            options = {'radius': obstacle.size[0]}
            kind = p.GEOM_SPHERE
        else:
            options = {'radius': obstacle.size[0], 'height': obstacle.size[1]}
            kind = p.GEOM_CYLINDER
        collision = p.createCollisionShape(kind, physicsClientId=client, **options)
        # (A visual cylinder's height is its "length".)
        visual = p.createVisualShape(kind, rgbaColor=_RGBA, physicsClientId=client, **{
            'length' if name == 'height' else name: value for name, value in options.items()})
        position, orientation = self._world_pose(obstacle)
        body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=collision,
                                 baseVisualShapeIndex=visual, basePosition=position,
                                 baseOrientation=orientation, physicsClientId=client)
        if obstacle.frame_id and obstacle.frame_id != self._sim.model.base_frame:
            # Part of the link that carries it (a tool, a held part): never in contact with it
            # or the links next to it, as the controller does not check those pairs.
            tree, names = self._sim.model.tree, self._sim.link_names
            above = tree.parent_joint(obstacle.frame_id)
            for link in ([obstacle.frame_id] + ([above.parent] if above else [])
                         + [joint.child for joint in tree.child_joints(obstacle.frame_id)]):
                p.setCollisionFilterPair(self._sim.body, body, names.index(link) - 1, -1, 0,
                                         physicsClientId=client)
        return body

    def set_obstacles(self, obstacles: Iterable[Obstacle]) -> List[Tuple[Obstacle, str]]:
        """Make the simulated obstacles exactly ``obstacles``: add, move, reshape, remove.

        Returns the obstacles left out (a frame the robot does not have), with the reason.
        """
        client = self._sim.client
        wanted, rejected = {}, []
        for obstacle in obstacles:
            try:
                self._world_pose(obstacle)
            except SimulationError as exc:
                rejected.append((obstacle, str(exc)))
                continue
            wanted[obstacle.key] = obstacle
        for key in [k for k in self.bodies if k not in wanted]:
            p.removeBody(self.bodies.pop(key), physicsClientId=client)
            del self._obstacles[key]
        for key, obstacle in wanted.items():
            old = self._obstacles.get(key)
            if old == obstacle:
                continue
            if old is not None and (old.shape, old.size) == (obstacle.shape, obstacle.size):
                position, orientation = self._world_pose(obstacle)
                p.resetBasePositionAndOrientation(self.bodies[key], position, orientation,
                                                  physicsClientId=client)
            else:
                if old is not None:
                    p.removeBody(self.bodies[key], physicsClientId=client)
                self.bodies[key] = self._create(obstacle)
            self._obstacles[key] = obstacle
        base = self._sim.model.base_frame
        self._carried = [key for key, o in self._obstacles.items()
                         if o.frame_id and o.frame_id != base]
        return rejected

    def follow(self) -> None:
        """Move the obstacles fixed in links other than the base to where those links are now."""
        if not self._carried:
            return
        client = self._sim.client
        for key in self._carried:
            position, orientation = self._world_pose(self._obstacles[key])
            p.resetBasePositionAndOrientation(self.bodies[key], position, orientation,
                                              physicsClientId=client)

    def closest(self, within: float = 1.0) -> Optional[Tuple[float, Tuple[str, int], str]]:
        """The smallest distance PyBullet finds between the arm and any obstacle.

        Returns ``(distance [m], obstacle key, arm link name)`` of the closest pair within
        ``within`` [m], or None when nothing is that close.
        """
        client = self._sim.client
        best = None
        names = self._sim.link_names
        for key, body in self.bodies.items():
            for point in p.getClosestPoints(self._sim.body, body, within, physicsClientId=client):
                if best is None or point[8] < best[0]:
                    best = (float(point[8]), key, names[point[3] + 1])
        return best

    def contacts(self) -> List[Tuple[Tuple[str, int], str, float]]:
        """The contacts of the last step between the arm and the obstacles.

        Returns ``(obstacle key, arm link name, contact distance [m])`` for each contact point
        PyBullet's solver used (distance ≤ 0: touching or penetrating).
        """
        client = self._sim.client
        names = self._sim.link_names
        out = []
        for key, body in self.bodies.items():
            for point in p.getContactPoints(self._sim.body, body, physicsClientId=client):
                if point[8] <= 0.0:
                    out.append((key, names[point[3] + 1], float(point[8])))
        return out

    def clear(self) -> None:
        """Remove every obstacle from the simulation."""
        self.set_obstacles(())

    def positions(self) -> Dict[Tuple[str, int], np.ndarray]:
        """Each obstacle body's position in the world [m], as PyBullet has it."""
        client = self._sim.client
        return {key: np.array(p.getBasePositionAndOrientation(body, physicsClientId=client)[0])
                for key, body in self.bodies.items()}
