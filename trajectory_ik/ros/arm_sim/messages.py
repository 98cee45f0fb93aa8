"""arm_sim's messages in: velocity commands and joint references read.

Commands come as bytes (a subscription with ``raw=True``) and are read straight into arrays
where rclpy agrees with that (:mod:`.cdr`), else through rclpy's deserializer. Joint references
(pliant mode) are matched by name to the command groups whose joints they carry
(:class:`~.joint_state_decoding.JointStateDecoder`, with velocities). Functions and classes
here know messages, not nodes: tests call them directly.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray

from trajectory_ik.ros.cdr import float64_array_reading_agrees
from trajectory_ik.ros.cdr import float64_array_values
from trajectory_ik.ros.joint_state_decoding import JointStateDecoder
from trajectory_ik.ros.joint_state_decoding import JointStateError
from trajectory_ik.sim.command_groups import CommandGroup


class CommandReader:
    """Reads serialized ``std_msgs/Float64MultiArray`` velocity commands.

    Args:
        count: the values a command of this group has (for the fast path's self-check).
    """

    def __init__(self, count: int):
        self._fast = float64_array_reading_agrees(count)

    def read(self, data: bytes) -> Tuple[Sequence[float], Optional[str]]:
        """``(values, None)``, or ``((), why)`` for bytes nobody can read."""
        values = float64_array_values(data) if self._fast else None
        if values is not None:
            return values, None
        try:   # a layout with dimensions, or another wire form
            return deserialize_message(data, Float64MultiArray).data, None
        except Exception as exc:  # bytes nobody can read: a bad command, held still
            return (), f'command ignored: cannot read it ({exc})'


@dataclass(frozen=True)
class GroupReference:
    """A joint reference for one command group.

    Attributes:
        group: the group's index; stamp: the time it is for [s].
        theta, omega: target positions [rad] and velocities [rad/s], the group's joint order.
    """

    group: int
    stamp: float
    theta: np.ndarray
    omega: np.ndarray


class ReferenceReader:
    """Reads ``sensor_msgs/JointState`` joint references for the command groups, by name.

    Args:
        groups: the command groups.
    """

    def __init__(self, groups: Sequence[CommandGroup]):
        self.groups = list(groups)
        self._decoders = [JointStateDecoder(group.joint_names, with_velocities=True)
                          for group in self.groups]

    def read_bytes(self, data: bytes) -> Tuple[List[GroupReference], Optional[str]]:
        """The references a serialized JointState holds, for every group whose joints it names.

        Returns:
            ``(references, problem)``: when there are none, problem says why in one sentence
            (else it is None: a reference for some of the groups is no problem).
        """
        found: List[GroupReference] = []
        problem = None
        for index, decoder in enumerate(self._decoders):
            try:
                reading = decoder.decode_bytes(data)
            except JointStateError as exc:
                problem = problem or str(exc).replace('joint state', 'joint reference')
                continue
            omega = (reading.velocities if reading.velocities is not None
                     else np.zeros(len(reading.positions)))
            if not (np.isfinite(reading.positions).all() and np.isfinite(omega).all()):
                problem = 'joint reference ignored: non-finite values'
                continue
            found.append(GroupReference(index, reading.stamp, reading.positions, omega))
        return found, (None if found else problem or 'joint reference ignored: it names no '
                       'command group')
