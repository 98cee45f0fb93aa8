"""The demo's recordings: what is recorded beside the nodes, read back as arrays afterwards.

The recorder (:mod:`trajectory_ik.ros.recorder.node`) runs as a process of its own, like
``ros2 bag record`` (:func:`.run.start_recorder`). ``--record`` records every topic of the
loop; without it, the demo still records what its animation is drawn from (joint states, the
controller's two paths, the robot), so the animation shows what really ran, rendered after the
run, off the control loop. :class:`RecordedRun` reads a recording (any rosbag2 MCAP with those
topics, so another demo's too).
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import os
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from trajectory_ik.core import RecordingError
from trajectory_ik.demo.motions import WRENCH_TOPIC
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.conversions import vector_array

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
PATH_TYPE = 'nav_msgs/msg/Path'
WRENCH_TYPE = 'geometry_msgs/msg/WrenchStamped'
DESCRIPTION_TOPIC_SUFFIX = 'robot_description'


def animation_topics(controllers: Sequence[str] = ('ik_controller',),
                     pushes: bool = False) -> List[str]:
    """What the animation needs: the robot, its joints, each controller's two paths.

    Args:
        controllers: node names of the controllers, whose reference and executed hand paths
            are drawn.
        pushes: also the pushes on the robot (``arm_sim/external_wrench``).
    """
    topics = ['robot_description', 'joint_states']
    for name in controllers:
        topics += [f'{name}/reference_path', f'{name}/executed_path']
    return topics + ([WRENCH_TOPIC.lstrip('/')] if pushes else [])


def _mcap_file(path: str) -> str:
    """The MCAP file of a recording: the path itself, or the one in a bag directory."""
    if os.path.isdir(path):
        files = sorted(name for name in os.listdir(path) if name.endswith('.mcap'))
        if len(files) != 1:
            raise RecordingError(f'{path} is a folder with {len(files)} .mcap files, not one')
        return os.path.join(path, files[0])
    return path


def add_path(msg, into: dict) -> None:
    """Add a nav_msgs/Path's poses to ``into``: stamp [s, to the µs] -> position (3,) [m]."""
    for pose in msg.poses:
        into[round(time_to_seconds(pose.header.stamp), 6)] = vector_array(pose.pose.position)


@dataclass
class RecordedRun:
    """A run read from a recording, by message stamp (the loop's own time).

    Attributes:
        urdf_xml: the robot (the first ``robot_description`` message).
        joint_times: stamps of the joint states [s], increasing, (N,).
        joint_names: the joint names of each joint state (one list when they never change).
        joint_positions: positions of each joint state [rad or m], (N, J).
        paths: per Path topic (``/ik_controller/reference_path``, a renamed controller's
            too), the union of its poses: (stamps (M,) [s], positions (M, 3) [m]).
        path_frames: per Path topic, the frame its poses are in (a link of the robot).
        pushes: the external wrenches sent, in stamp order: (stamp [s], when it took
            effect, link ('' for arm_sim's tip_frame), force (3,) [N], world axes); a zero
            force ends a push.
    """

    urdf_xml: str
    joint_times: np.ndarray
    joint_names: List[str]
    joint_positions: np.ndarray
    paths: Dict[str, Tuple[np.ndarray, np.ndarray]]
    path_frames: Dict[str, str] = field(default_factory=dict)
    pushes: List[Tuple[float, str, np.ndarray]] = field(default_factory=list)

    @classmethod
    def read(cls, path: str) -> 'RecordedRun':
        """Read a recording (a ``.mcap`` file or a bag directory holding one).

        Decoded with mcap-ros2-support, which, like ROS itself, reads messages followed by
        the few spare bytes rclpy's serializer can leave (rosbags refuses those).

        Raises:
            RecordingError: if it cannot be read or lacks the robot or its joint states.
        """
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        urdf_xml, stamps, names, positions, pushes = None, [], None, [], []
        paths: Dict[str, Dict[float, np.ndarray]] = {}
        frames: Dict[str, str] = {}
        try:
            with open(_mcap_file(path), 'rb') as stream:
                reader = make_reader(stream, decoder_factories=[DecoderFactory()])
                summary = reader.get_summary()
                wanted = [c.topic for c in summary.channels.values()
                          if c.topic.endswith(('joint_states', DESCRIPTION_TOPIC_SUFFIX))
                          or summary.schemas[c.schema_id].name in (PATH_TYPE, WRENCH_TYPE)]
                for schema, channel, _, msg in reader.iter_decoded_messages(topics=wanted):
                    topic, kind = channel.topic, schema.name
                    if kind == JOINT_STATE_TYPE and topic.endswith('joint_states'):
                        if names is None:
                            names = list(msg.name)
                        if list(msg.name) == names and len(msg.position) == len(names):
                            stamps.append(time_to_seconds(msg.header.stamp))
                            positions.append(np.asarray(msg.position, dtype=float))
                    elif kind == WRENCH_TYPE:
                        pushes.append((time_to_seconds(msg.header.stamp), msg.header.frame_id,
                                       vector_array(msg.wrench.force)))
                    elif kind == PATH_TYPE:
                        if msg.poses:
                            frames[topic] = msg.header.frame_id
                        add_path(msg, paths.setdefault(topic, {}))
                    elif topic.endswith(DESCRIPTION_TOPIC_SUFFIX) and urdf_xml is None:
                        urdf_xml = msg.data
        except Exception as exc:   # OSError, the mcap libraries' errors: all unreadable
            raise RecordingError(f'cannot read the recording {path}: {exc}') from None
        if urdf_xml is None or not stamps:
            raise RecordingError(f'{path} holds no robot_description or no joint states: '
                                 'record them to animate the run')
        order = np.argsort(stamps, kind='stable')
        return cls(urdf_xml=urdf_xml, joint_times=np.asarray(stamps)[order], joint_names=names,
                   joint_positions=np.asarray(positions)[order],
                   paths={topic: (np.array(sorted(poses)),
                                  np.array([poses[t] for t in sorted(poses)]).reshape(-1, 3))
                          for topic, poses in paths.items()},
                   path_frames=frames, pushes=sorted(pushes, key=lambda push: push[0]))

    def joints_at(self, t: float) -> Dict[str, float]:
        """The newest joint positions stamped at or before ``t`` [s] (the first, before it)."""
        index = max(int(np.searchsorted(self.joint_times, t, side='right')) - 1, 0)
        return dict(zip(self.joint_names, self.joint_positions[index].tolist()))

    def push_at(self, t: float) -> Optional[Tuple[str, np.ndarray]]:
        """The push in force at ``t`` [s]: (link, force [N]) of the last one sent, or None."""
        now = None
        for stamp, link, force in self.pushes:
            if stamp <= t:
                now = (link, force) if np.any(force) else None
        return now

    def path_between(self, topic: str, start: float, end: float) -> np.ndarray:
        """The poses of a Path topic stamped in [start, end] [s], as positions (K, 3) [m]."""
        stamps, positions = self.paths.get(topic, (np.zeros(0), np.zeros((0, 3))))
        keep = (stamps >= start) & (stamps <= end)
        return positions[keep]
