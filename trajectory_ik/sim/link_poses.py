"""Link poses read from PyBullet, expressed in the model's ``base_frame`` in double precision.

PyBullet reports link frames in the world (the URDF root link's frame, where the robot is
loaded) in single precision, about 1e-7 m and rad; the frame algebra here is Pinocchio's SE3 in
double precision (PyBullet's own ``multiplyTransforms`` and ``invertTransform`` would add
single-precision rounding on top). Quaternions are (x, y, z, w), as ROS and PyBullet write them.
"""
from __future__ import annotations

from typing import Dict, Sequence, Tuple

import numpy as np
import pinocchio as pin
import pybullet as p

from trajectory_ik.core.errors import SimulationError

#: ``(position (3,) [m], unit quaternion (x, y, z, w))``.
Pose = Tuple[np.ndarray, np.ndarray]


def se3_of(position: Sequence[float], quaternion: Sequence[float]) -> pin.SE3:
    """The SE3 of a position and a quaternion (x, y, z, w), normalised in double precision."""
    q = np.asarray(quaternion, dtype=float)
    return pin.XYZQUATToSE3(np.concatenate([np.asarray(position, dtype=float),
                                            q / np.linalg.norm(q)]))


def pose_of(placement: pin.SE3) -> Pose:
    """``(position, quaternion (x, y, z, w))`` of an SE3, as numpy arrays."""
    xyzquat = pin.SE3ToXYZQUAT(placement)
    return xyzquat[:3].copy(), xyzquat[3:].copy()


class LinkPoses:
    """Reads link frames of one PyBullet body and expresses them in ``base_frame``.

    Args:
        client, body: the PyBullet client and body.
        link_index: PyBullet link index by name (the root link is −1).
        base_frame: the link poses are expressed in.

    Raises:
        SimulationError: if ``base_frame`` is not a link of the body.
    """

    def __init__(self, client: int, body: int, link_index: Dict[str, int], base_frame: str):
        self._client = client
        self._body = body
        self._link_index = link_index
        if base_frame not in link_index:
            raise SimulationError(f"base_frame '{base_frame}' is not a link PyBullet loaded")
        self._base_index = link_index[base_frame]
        # PyBullet reports the base's inertial frame; the root link frame is that times the
        # inverse of the inertial frame's placement in the link.
        com_position, com_orientation = p.getBasePositionAndOrientation(
            body, physicsClientId=client)
        info = p.getDynamicsInfo(body, -1, physicsClientId=client)
        self._root = (se3_of(com_position, com_orientation)
                      * se3_of(info[3], info[4]).inverse())
        # Poses in the root frame, which is the world's (to rounding): PyBullet's, as they are.
        self._in_world = self._base_index < 0 and self._root.isIdentity(1e-15)

    def world(self, index: int) -> pin.SE3:
        """The URDF frame of link ``index`` in the world."""
        if index < 0:
            return self._root
        state = p.getLinkState(self._body, index, computeForwardKinematics=True,
                               physicsClientId=self._client)
        return se3_of(state[4], state[5])

    def base(self) -> pin.SE3:
        """``base_frame`` in the world."""
        return self.world(self._base_index)

    def pose(self, link_name: str) -> Pose:
        """A link's URDF frame in ``base_frame``.

        Raises:
            SimulationError: if there is no such link.
        """
        index = self._link_index.get(link_name)
        if index is None:
            raise SimulationError(f"the robot has no link '{link_name}'")
        if self._in_world and index >= 0:
            state = p.getLinkState(self._body, index, computeForwardKinematics=True,
                                   physicsClientId=self._client)
            return np.array(state[4]), np.array(state[5])
        return pose_of(self.base().actInv(self.world(index)))
