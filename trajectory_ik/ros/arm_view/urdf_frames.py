"""Where each moving URDF joint puts its child link, relative to its parent, as the view draws it.

The view poses the robot one joint frame at a time (each link hangs under its parent joint's
frame), so a new configuration needs only the local transform of the joints that moved: a
revolute joint turns its frame about its axis (a new orientation, the same position), a
prismatic one slides it (a new position, the same orientation). Computing those few from
each joint's origin and axis is what the view does 30 times a second; a whole-scene forward
kinematics pass (yourdfpy's ``update_cfg``) and a pose message for every frame, moved or not,
were most of the view's CPU while the arm moved. Mimic joints follow their leader as yourdfpy
has them follow it (``multiplier · q + offset``). No rclpy and no viser here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np

from trajectory_ik.core.description import MOVABLE_TYPES
from trajectory_ik.core.rotations import quaternion_from_rotation


@dataclass(frozen=True)
class MovingJoint:
    """One joint whose child frame a configuration moves.

    Attributes:
        frame: the joint's position in the URDF's joint list (the view's frame order).
        name: the joint's name.
        source: the index, in the actuated joints, of the value that drives it.
        multiplier, offset: q = multiplier · value + offset (1 and 0 unless it mimics).
        prismatic: whether it slides (else it turns).
        rotation: the origin's rotation (3×3); translation: its translation (3,) [m].
        axis: the joint axis in the joint frame (unit for a turning joint) (3,).
    """

    frame: int
    name: str
    source: int
    multiplier: float
    offset: float
    prismatic: bool
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray


def _moving_joint(frame: int, joint, actuated: dict) -> Optional[MovingJoint]:
    if joint.type not in MOVABLE_TYPES:
        return None
    multiplier, offset, source = 1.0, 0.0, actuated.get(joint.name)
    if joint.mimic is not None:
        source = actuated.get(joint.mimic.joint)
        multiplier = 1.0 if joint.mimic.multiplier is None else float(joint.mimic.multiplier)
        offset = 0.0 if joint.mimic.offset is None else float(joint.mimic.offset)
    if source is None:   # mimics a joint nobody drives: it stays where it is
        return None
    origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
    axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=float)
    prismatic = joint.type == 'prismatic'
    if not prismatic:
        axis = axis / np.linalg.norm(axis)
    return MovingJoint(frame, joint.name, source, multiplier, offset, prismatic,
                       origin[:3, :3].copy(), origin[:3, 3].copy(), axis)


class JointFrames:
    """The local poses of a URDF's moving joint frames for given actuated joint values.

    All joints at once, in NumPy: a frame of the view costs tens of microseconds, not a
    rotation matrix and a quaternion conversion per joint.

    Args:
        urdf: a ``yourdfpy.URDF``; its ``actuated_joint_names`` order the configuration, its
            ``joint_map`` order the frames.

    Attributes:
        joints: the :class:`MovingJoint` s, in frame order.
    """

    def __init__(self, urdf):
        actuated = {name: k for k, name in enumerate(urdf.actuated_joint_names)}
        self.joints: List[MovingJoint] = [
            moving for moving in (_moving_joint(frame, joint, actuated)
                                  for frame, joint in enumerate(urdf.joint_map.values()))
            if moving is not None]
        joints = self.joints
        self._sources = np.array([j.source for j in joints], dtype=int)
        self._multipliers = np.array([j.multiplier for j in joints])
        self._offsets = np.array([j.offset for j in joints])
        self._prismatic = np.array([j.prismatic for j in joints], dtype=bool)
        self._axes = np.array([j.axis for j in joints]).reshape(-1, 3)
        self._rotations = np.array([j.rotation for j in joints]).reshape(-1, 3, 3)
        self._translations = np.array([j.translation for j in joints]).reshape(-1, 3)
        self._origin_wxyz = np.array([np.roll(quaternion_from_rotation(j.rotation), 1)
                                      for j in joints]).reshape(-1, 4)   # w first, as viser

    def poses(self, configuration, which=None) -> Tuple[np.ndarray, np.ndarray]:
        """The joints' child frames in their parents for ``configuration``.

        Args:
            configuration: the actuated joint values [rad or m].
            which: indices into :attr:`joints` (default: all).

        Returns:
            (wxyz (M, 4), positions (M, 3) [m]), one row per joint asked for.
        """
        which = np.arange(len(self.joints)) if which is None else np.asarray(which, dtype=int)
        q = (self._multipliers[which] * np.asarray(configuration, dtype=float)[
            self._sources[which]] + self._offsets[which])
        prismatic = self._prismatic[which]
        half = np.where(prismatic, 0.0, 0.5 * q)   # a slide does not turn its frame
        turn = np.concatenate([np.cos(half)[:, None],
                               np.sin(half)[:, None] * self._axes[which]], axis=1)
        wxyz = _multiply(self._origin_wxyz[which], turn)
        positions = self._translations[which]
        if prismatic.any():
            slide = np.where(prismatic, q, 0.0)[:, None] * self._axes[which]
            positions = positions + np.einsum('kij,kj->ki', self._rotations[which], slide)
        return wxyz, positions

    def moved(self, configuration, before) -> List[Tuple[MovingJoint, tuple, tuple]]:
        """The joints whose value differs between ``before`` and ``configuration``, posed.

        Returns:
            (joint, wxyz, position [m]) for each joint ``configuration`` moved, in frame order.
        """
        configuration = np.asarray(configuration, dtype=float)
        which = np.flatnonzero(configuration[self._sources]
                               != np.asarray(before, dtype=float)[self._sources])
        if not len(which):
            return []
        wxyz, positions = self.poses(configuration, which)
        return [(self.joints[k], tuple(w), tuple(p))
                for k, w, p in zip(which.tolist(), wxyz.tolist(), positions.tolist())]


def _multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise quaternion products a ⊗ b, w first: (M, 4) each."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=1)
