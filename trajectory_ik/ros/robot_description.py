"""The robot both nodes load: its parameters, and the model built from them.

The URDF comes from ``robot_description`` (the XML text); else from the file ``urdf_path``
(a path or ``package://pkg/path``; a ``.xacro`` file is expanded with ``xacro_args``); else,
with both empty, from the ``robot_description`` topic (std_msgs/String, transient local, as
robot_state_publisher publishes it; relative, so it follows the node's namespace and
remappings).
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from typing import Optional, Tuple

import numpy as np
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from trajectory_ik.core import bundled_robots
from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.declarations import setting
from trajectory_ik.core.declarations import UNSET
from trajectory_ik.core.resources import resolve_uri
from trajectory_ik.core.robot_model import read_urdf_file
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.xacro_description import expand_xacro
from trajectory_ik.core.xacro_description import is_xacro
from trajectory_ik.ros import names
from trajectory_ik.ros.parameter_table import ParameterTable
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
    xacro_args: list = setting(
        [], 'arguments (name:=value) of the xacro file urdf_path names', kind='string[]',
        read_only=True)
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


def robot_xml(node, values: dict) -> str:
    """The URDF text the robot parameter ``values`` name (a xacro file expanded).

    Raises:
        RobotModelError: a file that cannot be read or expanded (one sentence).
    """
    xml = values['robot_description']
    if xml.strip():
        return xml
    path = values['urdf_path']
    if not path:
        return wait_for_robot_description(node)
    path = resolve_uri(path, what='urdf_path')
    if is_xacro(path):
        return expand_xacro(path, values['xacro_args'])
    return read_urdf_file(path)


def load_robot_model(node, values: dict) -> RobotModel:
    """Build the :class:`RobotModel` the robot parameter ``values`` describe.

    Raises:
        RobotModelError: a description that cannot be used (one sentence).
    """
    return RobotModel(robot_xml(node, values), base_frame=values['base_frame'],
                      tip_frame=values['tip_frame'], joints=values['joints'] or ())


def robot_parameters(node) -> ParameterTable:
    """The node's parameter table, the robot parameters declared; its ``values`` the user's.

    ``joints``, ``base_frame`` and ``tip_frame`` become read-only once the node resolves them
    (``resolve``), to read back the values in use.

    Raises:
        ParameterError: a value that cannot be used (one sentence).
    """
    table = ParameterTable(node)
    table.declare(declarations(RobotDescription),
                  resolved_later=('joints', 'base_frame', 'tip_frame'))
    return table


def declare_robot(node) -> Tuple[ParameterTable, RobotModel, Optional[str]]:
    """Declare the robot parameters, load the model, read back the joints and frames in use.

    Returns:
        The node's parameter table (:func:`robot_parameters`), the model, and where the URDF's
        relative mesh paths start (:func:`urdf_directory`).

    Raises:
        ParameterError, RobotModelError: a parameter or description that cannot be used.
    """
    table = robot_parameters(node)
    values = dict(table.values)
    model = load_robot_model(node, values)
    table.resolve({'joints': list(model.joint_names), 'base_frame': model.base_frame,
                   'tip_frame': model.tip_frame})
    return table, model, urdf_directory(values)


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
    received = []
    subscription = node.create_subscription(String, 'robot_description',
                                            lambda msg: received.append(msg.data),
                                            names.LATCHED)
    topic = subscription.topic_name
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not received:
            if stop_requested():
                raise KeyboardInterrupt   # Ctrl-C while waiting: a normal stop
            node.get_logger().info(f'robot_description and urdf_path are empty: waiting for '
                                   f'the URDF on {topic} (transient local)',
                                   throttle_duration_sec=WAIT_LOG_PERIOD_S)
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        node.destroy_subscription(subscription)
    node.get_logger().info(f'robot description received on {topic}')
    return received[-1]
