"""The nodes' hot messages as bytes (``cdr.py``), used only where rclpy agrees with them.

Each constructor checks its reader or writer against rclpy's own (de)serializer, which is the
RMW's, and returns ``None`` if the two disagree: the node then converts messages the usual way.
So a different RMW or wire form costs speed, never correctness.
"""
from __future__ import annotations

from typing import Optional
from typing import Sequence

import numpy as np
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from trajectory_ik.ros.cdr import clock_message
from trajectory_ik.ros.cdr import float64_array_values
from trajectory_ik.ros.cdr import Float64ArrayWriter
from trajectory_ik.ros.cdr import JointStateReader
from trajectory_ik.ros.cdr import JointStateWriter


def _sample(count: int, offset: float = 0.0) -> np.ndarray:
    # Distinct, non-round values: a misplaced byte cannot go unnoticed.
    return np.linspace(-1.25, 2.75, count) + offset + np.pi * 1e-3


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def float64_array_reading_agrees(count: int) -> bool:
    """Whether ``float64_array_values`` reads rclpy's bytes of ``count`` values as rclpy does."""
    sample = _sample(count)
    try:
        ours = float64_array_values(serialize_message(Float64MultiArray(data=sample.tolist())))
    except Exception:  # whatever the RMW objects to: use its own conversion
        return False
    return ours is not None and _same(ours, sample)


def float64_array_writer(count: int) -> Optional[Float64ArrayWriter]:
    """A writer of ``count``-value commands, if rclpy reads its bytes back as meant."""
    writer = Float64ArrayWriter(count)
    sample = _sample(count)
    try:
        back = deserialize_message(writer.serialize(sample), Float64MultiArray)
    except Exception:  # whatever the RMW objects to: use its own conversion
        return None
    if not _same(back.data, sample) or back.layout.dim or back.layout.data_offset != 0:
        return None
    return writer


def clock_writing_agrees() -> bool:
    """Whether rclpy reads ``clock_message``'s bytes back as the time meant."""
    try:
        back = deserialize_message(clock_message(1234567, 890123456), Clock)
    except Exception:  # whatever the RMW objects to: use its own conversion
        return False
    return (back.clock.sec, back.clock.nanosec) == (1234567, 890123456)


def joint_state_writer(names: Sequence[str]) -> Optional[JointStateWriter]:
    """A writer of joint states for ``names``, if rclpy reads its bytes back as meant."""
    writer = JointStateWriter(names)
    arrays = [_sample(len(names), k) for k in range(3)]
    try:
        back = deserialize_message(writer.serialize(12, 345678901, *arrays), JointState)
    except Exception:  # whatever the RMW objects to: use its own conversion
        return None
    if (list(back.name) != list(names) or back.header.frame_id != ''
            or (back.header.stamp.sec, back.header.stamp.nanosec) != (12, 345678901)
            or not all(_same(got, want) for got, want in
                       zip((back.position, back.velocity, back.effort), arrays))):
        return None
    return writer


def joint_state_reader(msg: JointState, data: bytes) -> Optional[JointStateReader]:
    """A reader for joint states like ``msg``, if it reads ``data`` as rclpy did.

    ``msg`` is rclpy's reading of ``data``.
    """
    reader = JointStateReader(list(msg.name), msg.header.frame_id)
    read = reader.read(data)
    if read is None:
        return None
    sec, nanosec, position, velocity_count, effort_count = read
    if ((sec, nanosec) != (msg.header.stamp.sec, msg.header.stamp.nanosec)
            or not np.array_equal(position, np.asarray(msg.position, dtype=float),
                                  equal_nan=True)
            or (velocity_count, effort_count) != (len(msg.velocity), len(msg.effort))):
        return None
    return reader
