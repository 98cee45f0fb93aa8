"""The serialized (CDR) forms of the messages a 1 kHz loop exchanges, read and written directly.

Each period, ``ik_controller`` takes a ``sensor_msgs/JointState`` and sends a
``std_msgs/Float64MultiArray``, and ``arm_sim`` the other way round; to listeners, the
controller also sends its joint reference every tick (a JointState) and its paths
(``nav_msgs/Path``, 500 poses) twice a second (``arm_sim``'s ``/clock``, two integers and
sent only to listeners, is rclpy's own message). rclpy turns every message into a Python
object field by field and back, which costs more than the IK step; these readers and writers
go straight between the bytes DDS carries and NumPy arrays. They handle the common form only
(little-endian plain CDR, the layout ROS 2 sends) and say so by returning ``None`` for
anything else, so the caller falls back to rclpy's own conversion: they are a shortcut, never
a second parser to trust.

Each ``*_messages``/``*_agrees``/``*_reader`` constructor below checks its shortcut against
rclpy's own (de)serializer, which is the RMW's, and where the two disagree gives rclpy's own
conversion instead (:func:`checked`), or False or ``None``: the node then converts messages
the usual way.

The form (OMG XCDR version 1, as Fast DDS and Cyclone DDS send ROS 2 messages): a 4-byte
encapsulation header, then the fields in order, each aligned to its size counted from the end
of the header; a string is a uint32 length (with the terminating NUL) and its bytes; a sequence
is a uint32 count and its elements; an empty sequence of doubles is not aligned. Padding bytes
may hold anything, and the serializer may leave a few bytes after the message.
"""
from __future__ import annotations

import struct
from typing import Callable
from typing import Optional
from typing import Sequence

from builtin_interfaces.msg import Time
import numpy as np
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from trajectory_ik.ros.conversions import path_message

#: The encapsulation header of little-endian plain CDR (kind CDR_LE, no options).
CDR_LE = b'\x00\x01\x00\x00'
HEADER_BYTES = len(CDR_LE)

_UINT32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')        # builtin_interfaces/Time: int32 sec, uint32 nanosec
_FLOAT64 = np.dtype('<f8')


def _padding(offset: int, size: int) -> int:
    """Bytes to skip at ``offset`` (counted from the buffer start) to align to ``size``."""
    return -(offset - HEADER_BYTES) % size


def _string(text: str) -> bytes:
    encoded = text.encode('utf-8') + b'\x00'
    return _UINT32.pack(len(encoded)) + encoded


class _Builder:
    """Appends CDR fields with their alignment (zero padding); records value offsets.

    Attributes:
        fields: ``(start, end)`` of the bytes the integers and strings took, fields with no
            padding between them as one.
    """

    def __init__(self):
        self.buffer = bytearray(CDR_LE)
        self.fields: list = []

    def align(self, size: int) -> None:
        self.buffer += bytes(_padding(len(self.buffer), size))

    def uint32(self, value: int) -> None:
        self.align(4)
        self._field(_UINT32.pack(value))

    def string(self, text: str) -> None:
        self.align(4)
        self._field(_string(text))

    def _field(self, data: bytes) -> None:
        start = len(self.buffer)
        self.buffer += data
        if self.fields and self.fields[-1][1] == start:
            start = self.fields.pop()[0]
        self.fields.append((start, len(self.buffer)))

    def doubles(self, count: int) -> int:
        """Append a sequence of ``count`` zero floats; return the offset of the first."""
        self.uint32(count)
        if count:
            self.align(8)
        offset = len(self.buffer)
        self.buffer += bytes(8 * count)
        return offset


# -- std_msgs/Float64MultiArray -------------------------------------------------------------------

class Float64ArrayWriter:
    """Serialized ``std_msgs/Float64MultiArray`` messages of ``count`` values, empty layout.

    ``serialize(values)`` returns the bytes ``Publisher.publish`` sends as they are.
    """

    def __init__(self, count: int):
        builder = _Builder()
        builder.uint32(0)            # layout.dim: no dimensions
        builder.uint32(0)            # layout.data_offset
        self._values_at = builder.doubles(count)
        self.count = count
        self._prefix = bytes(builder.buffer[:self._values_at])

    def serialize(self, values: np.ndarray) -> bytes:
        """The message carrying ``values`` (``count`` floats) [bytes]."""
        values = np.asarray(values, dtype=_FLOAT64)
        if values.shape != (self.count,):
            raise ValueError(f'need {self.count} values, got shape {values.shape}')
        return self._prefix + values.tobytes()


def float64_array_values(data: bytes) -> Optional[np.ndarray]:
    """The values of a serialized ``std_msgs/Float64MultiArray`` with an empty layout.

    A read-only view into ``data``; ``None`` when the message is in another form (a layout with
    dimensions, another encapsulation, too short), which rclpy's deserializer then reads.
    """
    if len(data) < 16 or not data.startswith(CDR_LE):
        return None
    dimensions, = _UINT32.unpack_from(data, 4)
    if dimensions != 0:
        return None
    count, = _UINT32.unpack_from(data, 12)
    start = 16 + (_padding(16, 8) if count else 0)
    if start + 8 * count > len(data):
        return None
    return np.frombuffer(data, dtype=_FLOAT64, count=count, offset=start)


# -- nav_msgs/Path -------------------------------------------------------------------------------

class PathWriter:
    """Serialized ``nav_msgs/Path`` messages whose poses all share one ``frame_id``.

    The controller's RViz paths are hundreds of poses; rclpy takes milliseconds to build and
    convert them (5 Python objects a pose), and that was a stall of the 1 kHz tick whenever
    someone listened. All poses but the first have one layout, so they are written as one NumPy
    record array. The path's own header is its newest pose's.
    """

    def __init__(self, frame_id: str):
        self.frame_id = frame_id
        self._text = _string(frame_id)
        builder = _Builder()
        builder.buffer += bytes(_STAMP.size)     # header.stamp: the newest pose's
        builder.string(frame_id)
        builder.uint32(0)                        # the pose count, filled per message
        self._prefix = builder.buffer
        self._count_at = len(self._prefix) - 4
        # A pose that starts 8-aligned (all after the first) and the first, which may not.
        self._rest = self._pose_layout(0)
        self._first = self._pose_layout(len(self._prefix) - HEADER_BYTES)

    def _pose_layout(self, start: int) -> np.dtype:
        """The record of one PoseStamped starting ``start`` bytes after the header."""
        text_at = _STAMP.size
        pose_at = text_at + len(self._text)
        pose_at += -(start + pose_at) % 8
        return np.dtype({'names': ['sec', 'nanosec', 'text', 'pose'],
                         'formats': ['<i4', '<u4', f'V{len(self._text)}', ('<f8', (7,))],
                         'offsets': [0, 4, text_at, pose_at], 'itemsize': pose_at + 56})

    def serialize(self, stamps: np.ndarray, positions: np.ndarray,
                  orientations: np.ndarray) -> bytes:
        """The path of these poses, serialized [bytes].

        Args:
            stamps: (N,) [s, ≥ 0].
            positions: (N, 3) [m].
            orientations: (N, 4) xyzw quaternions.
        """
        stamps = np.asarray(stamps, dtype=float)
        count = len(stamps)
        nanoseconds = np.round(np.maximum(stamps, 0.0) * 1e9).astype(np.int64)
        records = [np.zeros(min(count, 1), self._first), np.zeros(max(count - 1, 0), self._rest)]
        poses = np.concatenate([np.asarray(positions, dtype=float).reshape(-1, 3),
                                np.asarray(orientations, dtype=float).reshape(-1, 4)], axis=1)
        start = 0
        for array in records:
            end = start + len(array)
            array['sec'] = nanoseconds[start:end] // 1_000_000_000
            array['nanosec'] = nanoseconds[start:end] % 1_000_000_000
            array['text'] = np.void(self._text)
            array['pose'] = poses[start:end]
            start = end
        prefix = bytearray(self._prefix)
        if count:
            _STAMP.pack_into(prefix, HEADER_BYTES, *divmod(int(nanoseconds[-1]), 1_000_000_000))
        _UINT32.pack_into(prefix, self._count_at, count)
        return bytes(prefix) + records[0].tobytes() + records[1].tobytes()


# -- sensor_msgs/JointState -----------------------------------------------------------------------

def _joint_state_header(names: Sequence[str], frame_id: str) -> _Builder:
    """A JointState up to its arrays: a zero stamp (filled per message), the frame, the names."""
    builder = _Builder()
    builder.buffer += bytes(_STAMP.size)
    builder.string(frame_id)
    builder.uint32(len(names))
    for name in names:
        builder.string(name)
    return builder


class JointStateWriter:
    """Serialized ``sensor_msgs/JointState`` messages for fixed joint names and frame.

    The arrays carry one value per joint (the effort none, unless ``effort``). ``serialize``
    fills a buffer built once and returns a copy of it.
    """

    def __init__(self, names: Sequence[str], frame_id: str = '', *, effort: bool = True):
        builder = _joint_state_header(names, frame_id)
        count = len(names)
        offsets = [builder.doubles(count) for _ in range(3 if effort else 2)]
        if not effort:
            builder.doubles(0)
        self.count = count
        self._buffer = builder.buffer
        self._arrays = [np.frombuffer(self._buffer, dtype=_FLOAT64, count=count, offset=at)
                        for at in offsets]

    def serialize(self, sec: int, nanosec: int, position, velocity, effort=()) -> bytes:
        """The message with this stamp and these arrays (one value per joint each) [bytes]."""
        _STAMP.pack_into(self._buffer, HEADER_BYTES, sec, nanosec)
        for array, values in zip(self._arrays, (position, velocity, effort)):
            array[:] = values
        return bytes(self._buffer)


class JointStateReader:
    """Reads the stamp, positions, velocities and effort count of serialized JointStates.

    Only messages with exactly this ``frame_id`` and these joint names, in this order, are
    read (compared byte for byte, padding excepted); for any other, ``read`` returns ``None``
    and the caller deserializes the message the usual way.
    """

    def __init__(self, names: Sequence[str], frame_id: str = ''):
        self.names = tuple(names)
        self.frame_id = frame_id
        self.count = len(self.names)
        # The bytes that must match (the frame, the names): (start, end, bytes) between padding.
        builder = _joint_state_header(self.names, frame_id)
        self._pieces = tuple((start, end, bytes(builder.buffer[start:end]))
                             for start, end in builder.fields)
        builder.align(4)
        self._arrays_at = len(builder.buffer)   # where the position count sits

    def read(self, data: bytes):
        """Read the stamp, positions and velocities; ``None`` for a message of another form.

        Returns ``(sec, nanosec, position, velocity, effort_count)``.

        ``position`` and ``velocity`` are read-only views into ``data`` of the message's
        lengths (the caller checks the three lengths against the names).
        """
        if not data.startswith(CDR_LE):
            return None
        for start, end, piece in self._pieces:
            if data[start:end] != piece:
                return None
        size = len(data)
        offset = self._arrays_at
        if offset + 4 > size:
            return None
        count, = _UINT32.unpack_from(data, offset)
        offset += 4
        if count:
            offset += _padding(offset, 8)
        if offset + 8 * count + 4 > size:
            return None
        position = np.frombuffer(data, dtype=_FLOAT64, count=count, offset=offset)
        offset += 8 * count
        velocity_count, = _UINT32.unpack_from(data, offset)
        offset += 4
        if velocity_count:
            offset += _padding(offset, 8)
        if offset + 8 * velocity_count + 4 > size:
            return None
        velocity = np.frombuffer(data, dtype=_FLOAT64, count=velocity_count, offset=offset)
        offset += 8 * velocity_count
        effort_count, = _UINT32.unpack_from(data, offset)
        offset += 4
        if effort_count:
            offset += _padding(offset, 8) + 8 * effort_count
        if offset > size:
            return None
        sec, nanosec = _STAMP.unpack_from(data, HEADER_BYTES)
        return sec, nanosec, position, velocity, effort_count


# -- checked against rclpy ------------------------------------------------------------------------

def _sample(count: int, offset: float = 0.0) -> np.ndarray:
    # Distinct, non-round values: a misplaced byte cannot go unnoticed.
    return np.linspace(-1.25, 2.75, count) + offset + np.pi * 1e-3


def _reads_back(data: bytes, expected) -> bool:
    """Whether rclpy reads ``data`` as the message ``expected``, field by field."""
    try:
        return deserialize_message(data, type(expected)) == expected
    except Exception:  # whatever the RMW objects to: use its own conversion
        return False


def checked(write: Callable, build: Callable, samples: Sequence[tuple]) -> Callable:
    """What to publish a kind of message with: ``write`` if rclpy agrees with it, else ``build``.

    Args:
        write: the shortcut: arguments -> the serialized message [bytes].
        build: rclpy's message of the same arguments.
        samples: argument tuples; ``write`` is used only if rclpy reads its bytes of every
            one back as ``build`` makes that message.

    Returns:
        ``write`` or ``build``: arguments -> what ``Publisher.publish`` takes.
    """
    agrees = all(_reads_back(write(*sample), build(*sample)) for sample in samples)
    return write if agrees else build


def float64_array_reading_agrees(count: int) -> bool:
    """Whether ``float64_array_values`` reads rclpy's bytes of ``count`` values as rclpy does."""
    sample = _sample(count)
    ours = float64_array_values(serialize_message(Float64MultiArray(data=sample.tolist())))
    return ours is not None and np.array_equal(ours, sample)


def float64_array_messages(count: int) -> Callable:
    """``values`` (``count`` floats) -> a Float64MultiArray to publish (see :func:`checked`)."""
    def build(values) -> Float64MultiArray:
        return Float64MultiArray(data=np.asarray(values, dtype=float).tolist())
    return checked(Float64ArrayWriter(count).serialize, build, [(_sample(count),)])


def path_messages(frame_id: str) -> Callable:
    """``(stamps, positions, orientations)`` -> a Path in ``frame_id`` (see :func:`checked`).

    The arguments are :meth:`PathWriter.serialize`'s.
    """
    samples = [(1e3 * _sample(count, 1.5),
                np.stack([_sample(count, k) for k in range(3)], axis=1),
                np.stack([_sample(count, k) for k in range(3, 7)], axis=1))
               for count in (1, 2, 3)]   # the first pose has its own layout, the rest one more
    return checked(PathWriter(frame_id).serialize,
                   lambda *poses: path_message(frame_id, *poses), samples)


def joint_state_messages(names: Sequence[str], *, effort: bool = True) -> Callable:
    """``(sec, nanosec, position, velocity[, effort])`` -> a JointState of ``names`` to publish.

    The arguments are :meth:`JointStateWriter.serialize`'s (see :func:`checked`).
    """
    def build(sec: int, nanosec: int, position, velocity, efforts=()) -> JointState:
        msg = JointState(name=list(names), position=np.asarray(position, dtype=float).tolist(),
                         velocity=np.asarray(velocity, dtype=float).tolist(),
                         effort=np.asarray(efforts, dtype=float).tolist())
        msg.header.stamp = Time(sec=sec, nanosec=nanosec)
        return msg
    arrays = [_sample(len(names), k) for k in range(3 if effort else 2)]
    return checked(JointStateWriter(names, effort=effort).serialize, build,
                   [(12, 345678901, *arrays)])


def joint_state_reader(msg: JointState, data: bytes) -> Optional[JointStateReader]:
    """A reader for joint states like ``msg``, if it reads ``data`` as rclpy did.

    ``msg`` is rclpy's reading of ``data``.
    """
    reader = JointStateReader(list(msg.name), msg.header.frame_id)
    read = reader.read(data)
    if read is None:
        return None
    sec, nanosec, position, velocity, effort_count = read
    if ((sec, nanosec) != (msg.header.stamp.sec, msg.header.stamp.nanosec)
            or not np.array_equal(position, np.asarray(msg.position, dtype=float),
                                  equal_nan=True)
            or not np.array_equal(velocity, np.asarray(msg.velocity, dtype=float),
                                  equal_nan=True)
            or effort_count != len(msg.effort)):
        return None
    return reader
