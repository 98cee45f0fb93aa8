"""Parameter helpers shared by the nodes: declaration with descriptors, checks, URDF loading."""
from __future__ import annotations

from dataclasses import dataclass
import math
import os
from typing import Callable, Optional, Sequence

from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.robot_model import read_urdf_file
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.robot_model import RobotModelError

BIG = 1.0e9


@dataclass
class Spec:
    """One parameter: its default (or type if it has none), description and checks.

    Attributes:
        default: the default value, or a ``Parameter.Type`` for "no default" (unset).
        description: one line for ``ros2 param describe``.
        read_only: fixed after start.
        low, high: a numeric range the descriptor advertises and rclpy enforces.
        check: value -> error text or None; run on every set, before the value is taken.
        constraints: text for the descriptor's additional_constraints.
    """

    default: object
    description: str
    read_only: bool = False
    low: Optional[float] = None
    high: Optional[float] = None
    check: Optional[Callable] = None
    constraints: str = ''


def declare(node, specs: dict) -> None:
    """Declare every parameter of ``specs`` (name -> :class:`Spec`) on ``node``."""
    for name, spec in specs.items():
        descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                                         additional_constraints=spec.constraints)
        if spec.low is not None or spec.high is not None:
            low = spec.low if spec.low is not None else -BIG
            high = spec.high if spec.high is not None else BIG
            if isinstance(spec.default, int) and not isinstance(spec.default, bool):
                descriptor.integer_range = [IntegerRange(from_value=int(low), to_value=int(high),
                                                         step=0)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(low), to_value=float(high), step=0.0)]
        node.declare_parameter(name, spec.default, descriptor)


def value_or_none(node, name: str):
    """A parameter's value, or None when it was declared without a value and never set."""
    try:
        return node.get_parameter(name).value
    except ParameterUninitializedException:
        return None


def validator(specs: dict, extra: Optional[Callable] = None) -> Callable:
    """An on-set-parameters callback running each :class:`Spec` check (and ``extra``).

    ``extra(parameters) -> error or None`` sees the whole batch, for checks across values.
    """
    def on_set(parameters: Sequence[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            spec = specs.get(parameter.name)
            if spec is None or spec.check is None:
                continue
            if parameter.type_ == Parameter.Type.NOT_SET:
                return SetParametersResult(successful=False,
                                           reason=f'{parameter.name} cannot be unset')
            error = spec.check(parameter.value)
            if error:
                return SetParametersResult(successful=False,
                                           reason=f'{parameter.name}: {error}')
        if extra is not None:
            error = extra(parameters)
            if error:
                return SetParametersResult(successful=False, reason=error)
        return SetParametersResult(successful=True)
    return on_set


# -- value checks (return an error sentence or None) --------------------------------------------

def finite_at_least(low: float, *, strict: bool = False) -> Callable:
    """A check: a finite number ≥ low (> low when ``strict``)."""
    def check(value):
        if not math.isfinite(value):
            return f'must be a finite number, not {value}'
        if value < low or (strict and value == low):
            return f"must be {'>' if strict else '≥'} {low}, not {value}"
        return None
    return check


def one_of(*choices: str) -> Callable:
    """A check: one of the given strings."""
    def check(value):
        return None if value in choices else f"must be one of {', '.join(choices)}, not '{value}'"
    return check


def finite_array(length: int, *, positive: bool = False, allow_empty: bool = False) -> Callable:
    """A check: ``length`` finite numbers (each > 0 when ``positive``)."""
    def check(value):
        values = list(value)
        if allow_empty and not values:
            return None
        if len(values) != length:
            return f'needs {length} values (one per joint), got {len(values)}'
        if not all(math.isfinite(v) for v in values):
            return f'values must be finite, got {values}'
        if positive and not all(v > 0.0 for v in values):
            return f'values must all be > 0, got {values}'
        return None
    return check


# -- the robot description, shared by both nodes ------------------------------------------------

def robot_specs() -> dict:
    """The read-only robot-description parameters both nodes share (DESIGN.md §3)."""
    return {
        'robot_description': Spec('', 'URDF XML of the robot; if empty, urdf_path is read',
                                  read_only=True),
        'urdf_path': Spec(bundled.urdf_path(), 'URDF file path (or package://pkg/path) used '
                          'when robot_description is empty; both empty: wait for the '
                          'robot_description topic', read_only=True),
        'joints': Spec(Parameter.Type.STRING_ARRAY, 'controlled joints in command order; '
                       'unset: the movable joints from base_frame to tip_frame, root first',
                       read_only=True),
        'base_frame': Spec('', 'link the hand poses are expressed in; empty: the URDF root',
                           read_only=True),
        'tip_frame': Spec('', 'the hand link; empty: the end of the longest serial chain',
                          read_only=True),
    }


def resolve_package_uri(path: str) -> str:
    """Turn ``package://pkg/rest`` into a file path through the ament index."""
    if not path.startswith('package://'):
        return os.path.expanduser(path)
    package, _, rest = path[len('package://'):].partition('/')
    if package == bundled.PACKAGE:
        return os.path.join(bundled.share_directory(), rest)
    try:
        from ament_index_python.packages import get_package_share_directory
        return os.path.join(get_package_share_directory(package), rest)
    except Exception as exc:
        raise RobotModelError(f"cannot resolve '{path}': package '{package}' is not in the "
                              f'ament index ({exc})') from None


def wait_for_robot_description(node, *, log_period_s: float = 5.0) -> str:
    """Wait for the URDF on the ``robot_description`` topic and return it.

    std_msgs/String, transient-local, as robot_state_publisher publishes it; the name is
    relative, so it follows the node's namespace and remappings.
    """
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from trajectory_ik.ros.process import STOP_REQUESTED

    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                     reliability=ReliabilityPolicy.RELIABLE)
    received = []
    subscription = node.create_subscription(String, 'robot_description',
                                            lambda msg: received.append(msg.data), qos)
    topic = subscription.topic_name
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    last_log = -log_period_s
    try:
        while not received:
            if STOP_REQUESTED:
                raise KeyboardInterrupt
            if time.monotonic() - last_log >= log_period_s:
                last_log = time.monotonic()
                node.get_logger().info(f'robot_description and urdf_path are empty: waiting '
                                       f'for the URDF on {topic} (transient local)')
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        node.destroy_subscription(subscription)
    node.get_logger().info(f'robot description received on {topic}')
    return received[-1]


def load_robot_model(node) -> RobotModel:
    """Build the :class:`RobotModel` the node's robot parameters describe.

    From ``robot_description``; else the file ``urdf_path``; else, when both are empty, the
    ``robot_description`` topic (waiting for it).
    """
    xml = node.get_parameter('robot_description').value
    if not xml.strip():
        path = node.get_parameter('urdf_path').value
        if path:
            xml = read_urdf_file(resolve_package_uri(path))
        else:
            xml = wait_for_robot_description(node)
    return RobotModel(xml, base_frame=node.get_parameter('base_frame').value,
                      tip_frame=node.get_parameter('tip_frame').value,
                      joints=value_or_none(node, 'joints') or ())


def urdf_directory(node) -> Optional[str]:
    """Where relative mesh paths of the robot resolve: the URDF file's folder (None: no file)."""
    if node.get_parameter('robot_description').value.strip():
        return None
    path = node.get_parameter('urdf_path').value
    return os.path.dirname(os.path.abspath(resolve_package_uri(path))) if path else None
