"""The robot both nodes load: its parameters, and the model built from them.

The URDF comes from ``robot_description`` (the XML text); else from the file ``urdf_path``
(a path or ``package://pkg/path``); else, with both empty, from the ``robot_description``
topic (std_msgs/String, transient local, as robot_state_publisher publishes it; relative, so
it follows the node's namespace and remappings).
"""
from __future__ import annotations

from dataclasses import dataclass
import os
import time
from typing import Optional

import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from std_msgs.msg import String

from trajectory_ik.core import bundled_robots
from trajectory_ik.core.declarations import setting
from trajectory_ik.core.declarations import UNSET
from trajectory_ik.core.resources import resolve_uri
from trajectory_ik.core.robot_model import read_urdf_file
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.ros.process import stop_requested

#: How often the wait for the robot_description topic says so in the log [s].
WAIT_LOG_PERIOD_S = 5.0


@dataclass
class RobotDescription:
    """The robot parameters both nodes share (read-only after start)."""

    robot_description: str = setting(
        '', 'URDF XML of the robot; if empty, urdf_path is read', read_only=True)
    urdf_path: str = setting(
        bundled_robots.urdf_path(), 'URDF file path (or package://pkg/path) used when '
        'robot_description is empty; both empty: wait for the robot_description topic',
        read_only=True, default_text='the bundled 7-DOF arm')
    joints: list = setting(
        UNSET, 'controlled joints in command order; unset: the movable joints from '
        'base_frame to tip_frame, root first (reads back the joints in use)',
        kind='string[]', read_only=True)
    base_frame: str = setting(
        '', 'link the hand poses are expressed in; empty: the URDF root (reads back the '
        'frame in use)', read_only=True)
    tip_frame: str = setting(
        '', 'the hand link; empty: the end of the longest serial chain (reads back the frame '
        'in use)', read_only=True)


def urdf_directory(values: dict) -> Optional[str]:
    """Where relative mesh paths of the URDF start: the URDF file's directory (or None)."""
    if values['robot_description'].strip() or not values['urdf_path']:
        return None
    return os.path.dirname(resolve_uri(values['urdf_path'], what='urdf_path'))


def load_robot_model(node, values: dict) -> RobotModel:
    """Build the :class:`RobotModel` the robot parameter ``values`` describe.

    Raises:
        RobotModelError: a description that cannot be used (one sentence).
    """
    xml = values['robot_description']
    if not xml.strip():
        path = values['urdf_path']
        if path:
            xml = read_urdf_file(resolve_uri(path, what='urdf_path'))
        else:
            xml = wait_for_robot_description(node)
    return RobotModel(xml, base_frame=values['base_frame'], tip_frame=values['tip_frame'],
                      joints=values['joints'] or ())


#: The robot parameters whose values in use the model resolves.
RESOLVED_ROBOT_PARAMETERS = ('joints', 'base_frame', 'tip_frame')


def resolved_robot_values(model: RobotModel) -> dict:
    """The robot parameters as the model resolved them, to read back."""
    return {'joints': list(model.joint_names), 'base_frame': model.base_frame,
            'tip_frame': model.tip_frame}


def within_joint_limits(model: RobotModel):
    """A parameter check: a position for each joint, all within the model's joint limits."""
    def check(positions) -> Optional[str]:
        inside = model.limits.contains(np.asarray(positions, dtype=float), tolerance=1e-9)
        outside = [model.joint_names[i] for i in np.flatnonzero(~inside)]
        return f'outside the joint limits of {outside}' if outside else None
    return check


def wait_for_robot_description(node) -> str:
    """Wait for the URDF on the ``robot_description`` topic and return it.

    Raises:
        KeyboardInterrupt: if the process is asked to stop meanwhile.
    """
    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
    received = []
    subscription = node.create_subscription(String, 'robot_description',
                                            lambda msg: received.append(msg.data), qos)
    topic = subscription.topic_name
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    last_log = -WAIT_LOG_PERIOD_S
    try:
        while not received:
            if stop_requested():
                raise KeyboardInterrupt   # Ctrl-C while waiting: a normal stop
            if time.monotonic() - last_log >= WAIT_LOG_PERIOD_S:
                last_log = time.monotonic()
                node.get_logger().info(f'robot_description and urdf_path are empty: waiting '
                                       f'for the URDF on {topic} (transient local)')
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        node.destroy_subscription(subscription)
    node.get_logger().info(f'robot description received on {topic}')
    return received[-1]
