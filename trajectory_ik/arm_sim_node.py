"""The ``arm_sim`` node: the arm in PyBullet, driven by velocity commands (DESIGN.md §3).

Thin ROS glue around :class:`simulation.ArmSimulation`. Two ways to run:

- paced (default): a wall timer steps the physics at ``time_step / real_time_factor``
  (``real_time_factor: 0`` runs as fast as it can), applying the latest command;
- ``lockstep: true``: one physics step per received command, then the new joint state is
  published. With ``ik_controller``'s ``lockstep`` the loop runs as a ping-pong over topics,
  deterministic whatever the machine's load.
"""
from __future__ import annotations

import math
import os
import sys
import time
from typing import Optional

from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from . import bundled
from . import ros_params
from .node_main import run_node
from .ros_conversions import fill_pose
from .ros_conversions import seconds_to_time
from .ros_conversions import vector_array
from .ros_params import Spec
from .simulation import ArmSimulation
from .simulation import SimulationError

COMMAND_TOPIC = '/forward_velocity_controller/commands'
REFERENCE_TOPIC = '/ik_controller/joint_reference'
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# Lockstep: re-offer the current state this often until the first command comes (start-up
# handshake), and after a long silence (a controller that restarted) [s]. Never sooner: a
# repeated state must not make a working controller answer twice.
HANDSHAKE_PERIOD_S = 0.1
SILENCE_S = 1.0


def sim_specs(dof: int, default_positions) -> dict:
    """The simulator's parameters (after the robot is known)."""
    positive = ros_params.finite_at_least(0.0, strict=True)
    non_negative = ros_params.finite_at_least(0.0)
    return {
        'time_step': Spec(0.001, 'physics time step [s]', read_only=True, low=1e-5, high=0.1,
                          check=positive),
        'real_time_factor': Spec(1.0, 'simulated seconds per wall second; 0: as fast as '
                                 'possible', low=0.0, high=1000.0, check=non_negative),
        'lockstep': Spec(False, 'step once per received command (deterministic closed loops)',
                         read_only=True),
        'solver_iterations': Spec(50, 'constraint solver iterations per step', low=1,
                                  high=10000),
        'solver': Spec('iterative', "iterative (PyBullet's default, solver_iterations apply) | "
                       'direct (exact MLCP solve per step)', read_only=True,
                       check=ros_params.one_of('iterative', 'direct')),
        'gravity': Spec([0.0, 0.0, -9.81], 'gravity [m/s²], world frame',
                        check=ros_params.finite_array(3)),
        'gui': Spec(False, 'open a PyBullet window', read_only=True),
        'publish_clock': Spec(True, 'publish simulation time on /clock', read_only=True),
        'initial_positions': Spec([float(v) for v in default_positions],
                                  'joint positions at start and after ~/reset [rad]',
                                  check=ros_params.finite_array(dof)),
        'command_timeout': Spec(0.1, 'hold still when no command came for this long '
                                '(wall time) [s]', low=0.0, high=3600.0, check=positive),
        'control_mode': Spec('velocity', 'velocity | pliant (pliant: not available yet)',
                             check=ros_params.one_of('velocity'),
                             constraints='velocity (pliant tracking comes later)'),
        'stiffness': Spec(50.0, 'pliant mode: joint spring [N·m/rad]', low=0.0, high=1e6,
                          check=non_negative),
        'damping_gain': Spec(20.0, 'pliant mode: joint damper [N·m·s/rad]', low=0.0,
                             high=1e6, check=non_negative),
        'test_solver_iterations': Spec(100, 'pliant mode: solver iterations of the test '
                                       'simulation', low=1, high=10000),
        'offset_source': Spec('test_simulation', 'pliant mode: test_simulation | '
                              'inverse_dynamics',
                              check=ros_params.one_of('test_simulation', 'inverse_dynamics')),
    }


class ArmSimNode(Node):
    """Simulates the arm in PyBullet and closes the loop over ROS topics."""

    def __init__(self, **kwargs):
        super().__init__('arm_sim', **kwargs)
        ros_params.declare(self, ros_params.robot_specs())
        self.model = ros_params.load_robot_model(self)
        dof = self.model.dof
        ready = bundled.ready_pose(self.model.robot_name, dof)
        default_positions = ready if ready is not None else self.model.middle_of_range()
        self.specs = sim_specs(dof, default_positions)
        self.add_on_set_parameters_callback(ros_params.validator(self.specs, self._check_batch))
        ros_params.declare(self, self.specs)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        value = self.get_parameter
        self.time_step = value('time_step').value
        self.lockstep = value('lockstep').value
        self.sim = ArmSimulation(
            self.model, time_step=self.time_step, gravity=value('gravity').value,
            solver_iterations=value('solver_iterations').value, solver=value('solver').value,
            gui=value('gui').value, urdf_directory=self._urdf_directory(),
            initial_positions=np.array(value('initial_positions').value, dtype=float))
        self._command: Optional[np.ndarray] = None
        self._command_received = -math.inf     # monotonic time of the last command
        self._pending_changes = []
        self._last_log: dict = {}
        self.joint_reference: Optional[JointState] = None

        self.state_pub = self.create_publisher(JointState, '/joint_states', RELIABLE)
        self.clock_pub = (self.create_publisher(Clock, '/clock', 10)
                          if value('publish_clock').value else None)
        self.pose_pub = self.create_publisher(PoseStamped, '~/end_effector_pose', 10)
        self.create_subscription(Float64MultiArray, COMMAND_TOPIC, self._on_command, RELIABLE)
        self.create_subscription(JointState, REFERENCE_TOPIC, self._on_joint_reference, 10)
        self.create_subscription(WrenchStamped, '~/external_wrench', self._on_wrench, 10)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._state_msg = JointState(name=list(self.model.joint_names))
        self._pose_msg = PoseStamped()
        self._pose_msg.header.frame_id = self.model.base_frame
        self._clock_msg = Clock()
        self._wall_start = time.monotonic()
        self._steps_at_start = 0
        # The simulator makes simulated time, so it paces itself by the wall clock, even
        # when use_sim_time is set.
        self._wall_clock = RosClock(clock_type=ClockType.STEADY_TIME)
        if self.lockstep:
            self.create_timer(HANDSHAKE_PERIOD_S, self._offer_state, clock=self._wall_clock)
        else:
            self.timer = self._pacing_timer(value('real_time_factor').value)
        self.publish_state()
        self.get_logger().info(
            f'simulating {self.model.robot_name} ({dof} joints) at '
            f'{1.0 / self.time_step:g} Hz' + (' in lockstep' if self.lockstep else ''))

    def _urdf_directory(self) -> Optional[str]:
        """Where relative mesh paths of a URDF read from a file are resolved."""
        if self.get_parameter('robot_description').value.strip():
            return None
        path = ros_params.resolve_package_uri(self.get_parameter('urdf_path').value)
        return os.path.dirname(os.path.abspath(path))

    # -- parameters -----------------------------------------------------------------------------

    def _check_batch(self, parameters) -> Optional[str]:
        for parameter in parameters:
            if parameter.name == 'initial_positions':
                pose = np.asarray(parameter.value, dtype=float)
                if pose.shape == (self.model.dof,) and not np.all(
                        self.model.limits.contains(pose, tolerance=1e-9)):
                    return 'initial_positions: outside the joint limits'
        return None

    def _on_parameters_set(self, parameters) -> None:
        self._pending_changes.extend(parameters)

    def _apply_changes(self) -> None:
        for parameter in self._pending_changes:
            if parameter.name == 'solver_iterations':
                self.sim.set_solver_iterations(parameter.value)
            elif parameter.name == 'gravity':
                self.sim.set_gravity(parameter.value)
            elif parameter.name == 'real_time_factor' and not self.lockstep:
                self.destroy_timer(self.timer)
                self.timer = self._pacing_timer(parameter.value)
                self._wall_start, self._steps_at_start = time.monotonic(), self.sim.steps
        self._pending_changes = []

    def _pacing_timer(self, real_time_factor: float):
        period = self.time_step / real_time_factor if real_time_factor > 0 else 0.0
        return self.create_timer(period, self._on_timer, clock=self._wall_clock)

    # -- inputs ---------------------------------------------------------------------------------

    def _warn(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._last_log.get(key, -math.inf) >= 2.0:
            self._last_log[key] = now
            self.get_logger().warning(text)

    def _on_command(self, msg: Float64MultiArray) -> None:
        command = np.asarray(msg.data, dtype=float)
        if command.shape != (self.model.dof,) or not np.all(np.isfinite(command)):
            self._warn('command', f'command ignored: need {self.model.dof} finite values in '
                       f'joints order {self.model.joint_names}, got {list(msg.data)}')
            command = None
        self._command = command
        self._command_received = time.monotonic()
        if self.lockstep:
            self.step()

    def _on_joint_reference(self, msg: JointState) -> None:
        self.joint_reference = msg  # used by pliant mode

    def _on_wrench(self, msg: WrenchStamped) -> None:
        link = msg.header.frame_id or self.model.tip_frame
        force = vector_array(msg.wrench.force)
        torque = vector_array(msg.wrench.torque)
        if not (np.all(np.isfinite(force)) and np.all(np.isfinite(torque))):
            self._warn('wrench', 'external wrench ignored: non-finite values')
            return
        try:
            self.sim.set_external_wrench(link, force, torque)
        except SimulationError as exc:
            self._warn('wrench', f'external wrench ignored: {exc}')

    def _on_reset(self, request, response):
        self.sim.reset(np.array(self.get_parameter('initial_positions').value, dtype=float))
        self._command = None
        self._wall_start, self._steps_at_start = time.monotonic(), self.sim.steps
        self.publish_state()
        response.success = True
        response.message = f'reset to {self.get_parameter("initial_positions").value}'
        return response

    # -- stepping -------------------------------------------------------------------------------

    def _active_command(self) -> Optional[np.ndarray]:
        timeout = self.get_parameter('command_timeout').value
        if self._command is None or time.monotonic() - self._command_received > timeout:
            return None
        return self._command

    def step(self) -> None:
        """One physics step with the latest command (or holding still), then publish."""
        self._apply_changes()
        command = self._command if self.lockstep else self._active_command()
        self.sim.step(command)
        self.publish_state()

    def _on_timer(self) -> None:
        rtf = self.get_parameter('real_time_factor').value
        if rtf <= 0.0:
            self.step()
            return
        due = int((time.monotonic() - self._wall_start) * rtf / self.time_step)
        behind = due - (self.sim.steps - self._steps_at_start)
        for _ in range(min(behind, 10)):   # catch up a little, never spiral
            self.step()
        if behind > 10:
            self._wall_start, self._steps_at_start = time.monotonic(), self.sim.steps

    def _offer_state(self) -> None:
        silent = time.monotonic() - self._command_received
        if silent > SILENCE_S or (self._command_received == -math.inf
                                  and silent > HANDSHAKE_PERIOD_S):
            self.publish_state()

    def publish_state(self) -> None:
        """Publish /joint_states, /clock and the tip pose, stamped in simulation time."""
        stamp = seconds_to_time(self.sim.time)
        state = self._state_msg
        state.header.stamp = stamp
        state.position = self.sim.joint_positions().tolist()
        state.velocity = self.sim.joint_velocities().tolist()
        state.effort = self.sim.joint_efforts().tolist()
        if self.clock_pub is not None:
            self._clock_msg.clock = stamp
            self.clock_pub.publish(self._clock_msg)
        self.state_pub.publish(state)
        position, orientation = self.sim.tip_pose()
        self._pose_msg.header.stamp = stamp
        fill_pose(self._pose_msg.pose, position, orientation)
        self.pose_pub.publish(self._pose_msg)

    def shutdown(self) -> None:
        """Hold still and release PyBullet."""
        self.sim.close()


def main(args=None) -> None:
    """Entry point of ``ros2 run trajectory_ik arm_sim``."""
    sys.exit(run_node(ArmSimNode, args))


if __name__ == '__main__':
    main()
