"""sensor_msgs/JointState to arrays in a node's joint order, from bytes or from messages.

Joint states are matched by name, in any order; names a node does not use are ignored. The
1 kHz path reads the bytes DDS delivers (:mod:`.cdr`: stamp and positions straight into an
array) whenever the message has the names and frame of the last one read that way; anything
else goes through rclpy's deserializer, and a reader for the new kind of message is built
once. Either way the arrays pass the same checks.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from trajectory_ik.core.errors import TrajectoryIKError
from trajectory_ik.ros.cdr import joint_state_reader
from trajectory_ik.ros.conversions import time_to_seconds


#: Kinds of message (sets of names) remembered at most.
MAX_KINDS = 64


class JointStateError(TrajectoryIKError):
    """A joint state that cannot be used (it lacks joints, its arrays do not match...)."""


@dataclass
class JointStateReading:
    """What a joint state says about the joints a node uses.

    Attributes:
        positions: positions of the node's joints, in its order [rad or m]; may be non-finite
            (the caller decides what to do with that).
        stamp: the header stamp [s].
        velocities: velocities in the same order [rad/s or m/s], or None if the message has
            none (or they were not asked for).
        optional: positions of the optional joints the message carries, by name.
        note: what was wrong but did not stop the positions being used ('' if nothing).
    """

    positions: np.ndarray
    stamp: float
    velocities: Optional[np.ndarray] = None
    optional: Optional[dict] = None
    note: str = ''


class JointStateDecoder:
    """Reads joint states into arrays in the order of ``joint_names``.

    Args:
        joint_names: the joints every message must carry, in the order wanted.
        optional_names: joints read when present (joints upstream of the chain, say).
        with_velocities: also return velocities.
    """

    def __init__(self, joint_names: Sequence[str], optional_names: Sequence[str] = (),
                 *, with_velocities: bool = False):
        self.joint_names = tuple(joint_names)
        self.optional_names = tuple(optional_names)
        self._with_velocities = with_velocities
        self._orders: dict = {}        # names -> (index array, optional (name, index) pairs)
        self._reader = None            # the CDR reader for the last kind of message
        self._reader_key: Optional[tuple] = None
        self._reader_order = None

    def decode_bytes(self, data: bytes) -> JointStateReading:
        """Read a serialized JointState.

        Raises:
            JointStateError: if it cannot be used (one sentence).
        """
        reader = self._reader
        read = reader.read(data) if reader is not None else None
        if read is not None:
            sec, nanosec, position, velocity, effort_count = read
            return self._reading(self._reader_order, reader.count, sec + nanosec * 1e-9,
                                 position, velocity, effort_count)
        # Another form or other names: the full path.
        try:
            msg = deserialize_message(data, JointState)
        except RuntimeError:   # rclpy's RMWError: bytes from the wire, not our fault
            raise JointStateError('joint state ignored: its bytes are not a sensor_msgs/'
                                  'JointState (they cannot be deserialized)') from None
        reading = self.decode(msg)
        key = (tuple(msg.name), msg.header.frame_id)
        if not reading.note and key != self._reader_key:
            # Once per kind of message: where no reader fits, the full path stays in use.
            self._reader_key = key
            self._reader = joint_state_reader(msg, data)
            self._reader_order = self._order(key[0])
        return reading

    def decode(self, msg: JointState) -> JointStateReading:
        """Read a JointState message.

        Raises:
            JointStateError: if it cannot be used (one sentence).
        """
        names = tuple(msg.name)
        return self._reading(self._order(names), len(names), time_to_seconds(msg.header.stamp),
                             np.asarray(msg.position, dtype=float),
                             np.asarray(msg.velocity, dtype=float), len(msg.effort))

    def _reading(self, order: tuple, count: int, stamp: float, positions: np.ndarray,
                 velocities: np.ndarray, effort_count: int) -> JointStateReading:
        # ``order`` from _order, for a message of ``count`` names; the same checks either way.
        if len(positions) != count:
            raise JointStateError(f'joint state ignored: {count} names but '
                                  f'{len(positions)} positions')
        note = ''
        if not (len(velocities) in (0, count) and effort_count in (0, count)):
            # Only positions are needed; say once in a while that the rest was malformed.
            note = ('joint state velocity/effort arrays do not match its names: ignored '
                    '(positions are used)')
        index, optional = order
        return JointStateReading(
            positions=positions[index], stamp=stamp, note=note,
            velocities=(velocities[index] if self._with_velocities
                        and len(velocities) == count and count else None),
            optional={name: float(positions[i]) for name, i in optional} or None)

    def _order(self, names: tuple) -> tuple:
        found = self._orders.get(names)
        if found is None:
            index = {name: i for i, name in enumerate(names)}
            if len(index) != len(names):
                twice = sorted({name for name in names if names.count(name) > 1})
                raise JointStateError(f'joint state ignored: joint names appear twice: {twice}')
            missing = [name for name in self.joint_names if name not in index]
            if missing:
                raise JointStateError(f'joint state ignored: it lacks joints {missing}')
            if len(self._orders) >= MAX_KINDS:   # names nobody sends twice: do not hoard
                self._orders.clear()
            found = (np.array([index[name] for name in self.joint_names], dtype=int),
                     tuple((name, index[name]) for name in self.optional_names
                           if name in index))
            self._orders[names] = found
        return found
