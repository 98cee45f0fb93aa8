"""rosbag2 recordings in MCAP storage, written by ``rosbags`` from the bytes DDS delivered.

What ``ros2 bag record -s mcap`` writes, without a ROS install: each message as the CDR bytes
it arrived in (never converted), each topic with its full type name, its message definition
and type hash (from rosbags' Jazzy type store) and the QoS profiles its publishers offered,
so ``ros2 bag play`` can offer the same. ``ros2 bag info``, ``ros2 bag play`` and Foxglove
open the result.

A path ending in ``.mcap`` becomes that one file (the bag's metadata is inside it too, as
rosbag2's own MCAP plugin writes it); any other path becomes a bag directory
(``metadata.yaml`` and ``<name>.mcap``), as ``ros2 bag record -o`` makes.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from typing import Dict, Sequence

from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from rosbags.interfaces import Qos
from rosbags.interfaces import QosDurability
from rosbags.interfaces import QosHistory
from rosbags.interfaces import QosLiveliness
from rosbags.interfaces import QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat
from rosbags.rosbag2.enums import CompressionMode
from rosbags.typesys import get_typestore
from rosbags.typesys import Stores

from trajectory_ik.core.errors import RecordingError

#: rosbag2's bag format version of ROS 2 Jazzy.
BAG_VERSION = 9


def _qos_time(duration: Duration) -> QosTime:
    seconds, nanoseconds = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(seconds, nanoseconds)


def bag_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile in rosbags' form (the policies share rmw's numbering)."""
    return Qos(history=QosHistory(int(profile.history)), depth=int(profile.depth),
               reliability=QosReliability(int(profile.reliability)),
               durability=QosDurability(int(profile.durability)),
               deadline=_qos_time(profile.deadline), lifespan=_qos_time(profile.lifespan),
               liveliness=QosLiveliness(int(profile.liveliness)),
               liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


class BagWriter:
    """A rosbag2 recording (MCAP storage, zstd-compressed chunks) being written.

    Args:
        path: where the recording goes: a ``.mcap`` file, or else a bag directory. Must not
            exist yet.

    Attributes:
        path: as given.
        counts: messages written so far, by topic.

    Raises:
        RecordingError: if ``path`` exists or its folder cannot be written.
    """

    def __init__(self, path: str):
        self.path = os.path.abspath(path)
        self.counts: Dict[str, int] = {}
        if os.path.exists(self.path):
            raise RecordingError(f'cannot record to {path}: it exists already')
        parent = os.path.dirname(self.path)
        self._single_file = self.path.endswith('.mcap')
        try:
            os.makedirs(parent, exist_ok=True)
            # rosbags writes a bag directory; a single file is taken out of it at close().
            self._staging = (tempfile.mkdtemp(prefix='.recording-', dir=parent)
                             if self._single_file else None)
        except OSError as exc:
            raise RecordingError(f'cannot record to {path}: {exc.strerror}') from None
        directory = (os.path.join(self._staging, os.path.basename(self.path)[:-len('.mcap')])
                     if self._single_file else self.path)
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(directory, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        self._file = os.path.join(directory, os.path.basename(directory) + '.mcap')

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[QoSProfile] = ()):
        """Declare a topic; return the handle :meth:`write` takes.

        Args:
            topic: the fully qualified name (``/joint_states``).
            msgtype: the type, as ROS names it (``sensor_msgs/msg/JointState``).
            offered_qos: the QoS profiles of its publishers.

        Raises:
            RecordingError: if the type is not one of ROS 2 Jazzy's.
        """
        if msgtype not in self._typestore.fielddefs:
            raise RecordingError(f'cannot record {topic}: {msgtype} is not a ROS 2 Jazzy type')
        self.counts.setdefault(topic, 0)
        return self._writer.add_connection(
            topic, msgtype, typestore=self._typestore,
            offered_qos_profiles=[bag_qos(profile) for profile in offered_qos])

    def write(self, connection, timestamp_ns: int, data: bytes) -> None:
        """Append one message: its serialized bytes, received at ``timestamp_ns`` [ns]."""
        self._writer.write(connection, timestamp_ns, data)
        self.counts[connection.topic] += 1

    def close(self) -> None:
        """Finish the recording (index, statistics, metadata)."""
        self._writer.close()
        if self._single_file:
            os.replace(self._file, self.path)
            shutil.rmtree(self._staging, ignore_errors=True)
