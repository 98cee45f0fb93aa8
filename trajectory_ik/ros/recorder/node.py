"""A recorder of the loop's topics into a rosbag2 recording (MCAP), for machines without ROS.

    python -m trajectory_ik.ros.recorder --ros-args -p path:=run.mcap [-p topics:=[...]]

What ``ros2 bag record`` would write of the topics of ``ik_controller`` and ``arm_sim``
(docs/topics.md), so ``ros2 bag play``, ``ros2 bag info`` and Foxglove open it on a ROS machine.
It converts no message: every DRAIN_PERIOD_S it takes what each topic's queue holds, as the
CDR bytes DDS delivered (:mod:`trajectory_ik.ros.polled_subscriptions`: no callback per
message, so the 1 kHz topics cost it little and the loop next door one more reader), and
appends them
stamped with their receive time, as ``ros2 bag record`` stamps them. Each topic's connection
is written when its first message comes, with the QoS profiles its publishers offer.
``robot_description`` is the URDF of the recorder's own robot parameters (as
robot_state_publisher would latch it), so a recording shows its robot. A renamed node's or
remapped controller's topics are known by the rest of their name (``left_ik/executed_path`` is
an ``ik_controller/executed_path``, ``left_arm_controller/commands`` a command topic).
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import replace
import time
from typing import Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Path
from rclpy.clock import Clock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.declarations import setting
from trajectory_ik.core.errors import ParameterError
from trajectory_ik.ros import names
from trajectory_ik.ros.parameter_table import ParameterTable
from trajectory_ik.ros.polled_subscriptions import PolledSubscriptions
from trajectory_ik.ros.process import run_node
from trajectory_ik.ros.recorder.bag_writer import BagWriter
from trajectory_ik.ros.robot_description import load_robot_model
from trajectory_ik.ros.robot_description import RobotDescription

#: Reader queue of the recorder's subscriptions: two seconds of a 1 kHz topic, so a slow
#: disk write or a garbage collection loses nothing between two drains.
QUEUE_DEPTH = 2000
DRAIN_PERIOD_S = 0.02
ROBOT_DESCRIPTION = 'robot_description'


@dataclass(frozen=True)
class RecordedTopic:
    """A topic the recorder knows: its message type and whether its publisher latches it.

    Attributes:
        name: relative (resolved in the recorder's namespace) unless it starts with '/'.
        msg_class: the rclpy message class.
        latched: the publisher keeps its last message for late joiners (transient local).
    """

    name: str
    msg_class: type
    latched: bool = False

    @property
    def msgtype(self) -> str:
        """The type as ROS names it: ``sensor_msgs/msg/JointState``."""
        return f"{self.msg_class.__module__.split('.')[0]}/msg/{self.msg_class.__name__}"


#: Every topic of the loop (docs/topics.md), in the order ``ros2 bag info`` lists them.
TOPICS = {topic.name: topic for topic in (
    RecordedTopic(ROBOT_DESCRIPTION, String, latched=True),
    RecordedTopic(names.JOINT_STATES_TOPIC, JointState),
    RecordedTopic(names.COMMAND_TOPIC, Float64MultiArray),
    RecordedTopic('ik_controller/trajectory', MultiDOFJointTrajectory),
    RecordedTopic(names.JOINT_REFERENCE_TOPIC, JointState),
    RecordedTopic('ik_controller/reference_pose', PoseStamped),
    RecordedTopic('ik_controller/current_pose', PoseStamped),
    RecordedTopic('ik_controller/tracking_error', Float64),
    RecordedTopic('ik_controller/reference_path', Path),
    RecordedTopic('ik_controller/executed_path', Path),
    RecordedTopic('ik_controller/waypoint_markers', MarkerArray, latched=True),
    RecordedTopic('ik_controller/obstacles', MarkerArray),
    RecordedTopic('arm_sim/end_effector_pose', PoseStamped),
    RecordedTopic('arm_sim/external_wrench', WrenchStamped),
    RecordedTopic(names.DIAGNOSTICS_TOPIC, DiagnosticArray),
)}


def known_topic(name: str) -> Optional[RecordedTopic]:
    """The topic ``name`` is, or a renamed node's or controller's copy of one (else None)."""
    if name in TOPICS:
        return TOPICS[name]
    node, _, rest = name.partition('/')
    for known in TOPICS.values():
        if node and rest and known.name.partition('/')[2] == rest:
            return replace(known, name=name)
    return None


def subscription_qos(topic: RecordedTopic) -> QoSProfile:
    """Reliable, deep for streams; transient local for latched topics (to get their past)."""
    if topic.latched:
        return names.LATCHED
    return QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)


@dataclass
class RecorderOptions:
    """Where the recording goes and what it holds."""

    path: str = setting(
        '', 'where the recording goes: a .mcap file, else a rosbag2 directory; must not '
        'exist', read_only=True)
    topics: list = setting(
        list(TOPICS), "topics to record, from the loop's own or a renamed node's "
        '(left_ik/executed_path); relative names follow the namespace', kind='string[]',
        read_only=True)


class RecorderNode(Node):
    """Records the loop's topics, as they come, into a rosbag2 MCAP recording.

    Attributes:
        writer: the :class:`BagWriter`; ``writer.counts`` has the messages written by topic.

    Raises:
        ParameterError: on an empty ``path`` or a topic it does not know.
        RecordingError: if the path exists or cannot be written.
        RobotModelError: on an unusable robot description.
    """

    def __init__(self, **kwargs):
        super().__init__('trajectory_ik_recorder', **kwargs)
        parameters = ParameterTable(self)
        robot_values = parameters.declare(declarations(RobotDescription))
        values = parameters.declare(declarations(RecorderOptions))
        path, topics = values['path'], list(values['topics'])
        if not path:
            raise ParameterError('path is empty: give the recording a file (.mcap) or folder')
        unknown = [name for name in topics if known_topic(name) is None]
        if unknown:
            raise ParameterError(f"topics: cannot record {', '.join(unknown)}: the recorder "
                                 f"knows {', '.join(TOPICS)}")
        urdf_xml = (load_robot_model(self, robot_values).urdf_xml
                    if ROBOT_DESCRIPTION in topics else None)
        self.writer = BagWriter(path)
        self._connections: Dict[str, object] = {}
        self._polled = PolledSubscriptions(self)
        self._queues: List[tuple] = []
        for name in topics:
            if name == ROBOT_DESCRIPTION:
                self._write_robot_description(urdf_xml)
                continue
            topic = known_topic(name)
            self._queues.append((topic, self._polled.add(topic.msg_class, name,
                                                         subscription_qos(topic))))
        # On the steady clock: a simulated /clock that stops must not stop the recording.
        self.create_timer(DRAIN_PERIOD_S, self.drain,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'recording {len(topics)} topics to {path}')

    def drain(self) -> None:
        """Write every message waiting, in order of receipt."""
        batch = []
        for topic, queue in self._queues:
            messages = queue.take_all()
            if not messages:
                continue
            connection = self._connections.get(queue.topic)
            if connection is None:   # the first message: its publishers are there to ask
                connection = self._connections[queue.topic] = self.writer.add_topic(
                    queue.topic, topic.msgtype, queue.publisher_qos())
            batch += [(received_ns, index, connection, data)
                      for index, (data, received_ns) in enumerate(messages)]
        batch.sort(key=lambda item: item[:2])
        for received_ns, _, connection, data in batch:
            self.writer.write(connection, received_ns, data)

    def _write_robot_description(self, urdf_xml: str) -> None:
        topic = TOPICS[ROBOT_DESCRIPTION]
        resolved = self.resolve_topic_name(topic.name)
        connection = self.writer.add_topic(resolved, topic.msgtype, [subscription_qos(topic)])
        self.writer.write(connection, time.time_ns(), serialize_message(String(data=urdf_xml)))

    def shutdown(self) -> None:
        """Write what is still waiting, finish the recording and say what it holds."""
        self.drain()
        self.writer.close()
        self._polled.destroy()
        counts = ', '.join(f'{topic} {count}' for topic, count in self.writer.counts.items())
        self.get_logger().info(f'recorded to {self.writer.path}: {counts}')


def main(args=None) -> None:
    """Entry point: ``python -m trajectory_ik.ros.recorder --ros-args -p path:=run.mcap``."""
    import sys
    sys.exit(run_node(RecorderNode, args=args))
