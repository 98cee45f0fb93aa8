"""The ``arm_sim`` node: the arm in PyBullet, driven by velocity commands (DESIGN.md §3).

Thin ROS glue around :class:`simulation.ArmSimulation`. Two ways to run:

- paced (default): a wall timer steps the physics at ``time_step / real_time_factor``
  (``real_time_factor: 0`` runs as fast as it can), applying the latest command;
- ``lockstep: true``: one physics step per received command, then the new joint state is
  published. With ``ik_controller``'s ``lockstep`` the loop runs as a ping-pong over topics,
  deterministic whatever the machine's load.

Two control modes (``control_mode``, switchable at run time):

- ``velocity``: stiff velocity servos take ``/forward_velocity_controller/commands``;
- ``pliant`` (the note's §7, :mod:`.pliant`): soft joints (``stiffness``, ``damping_gain``)
  follow the latest ``/ik_controller/joint_reference`` (θ and ω, matched by joint name) plus
  an offset torque from a test simulation (``test_solver_iterations``, ``test_warm_start``)
  or from RNEA (``offset_source``). The reference's acceleration is taken from consecutive
  messages. A missing or stale reference (none for ``command_timeout``), or a first one
  further than 0.5 rad from the arm, makes the arm hold still pliantly where its target last
  was. In lockstep, a pliant step is taken per received reference (stamped for the end of the
  step), so that it uses the reference of the same controller tick; a command and a reference
  of one tick never make two steps, also while the mode changes.

Switching modes or resetting never makes a torque spike: pliant mode starts holding the arm's
present pose, with no acceleration fed forward, and both modes apply at most the URDF effort
limits.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Optional

from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.ros import names
from trajectory_ik.ros.arm_sim_options import ArmSimOptions
from trajectory_ik.ros.cdr import clock_message
from trajectory_ik.ros.cdr import clock_writing_agrees
from trajectory_ik.ros.cdr import float64_array_reading_agrees
from trajectory_ik.ros.cdr import float64_array_values
from trajectory_ik.ros.cdr import joint_state_writer
from trajectory_ik.ros.conversions import fill_pose
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.conversions import vector_array
from trajectory_ik.ros.parameters import ParameterTable
from trajectory_ik.ros.process import run_node
from trajectory_ik.ros.robot_description import load_robot_model
from trajectory_ik.ros.robot_description import RESOLVED_ROBOT_PARAMETERS
from trajectory_ik.ros.robot_description import resolved_robot_values
from trajectory_ik.ros.robot_description import RobotDescription
from trajectory_ik.ros.robot_description import urdf_directory
from trajectory_ik.ros.robot_description import within_joint_limits
from trajectory_ik.sim.arm_simulation import ArmSimulation
from trajectory_ik.sim.pliant_drive import PliantDrive

# Lockstep: re-offer the current state this often until the first command comes (start-up
# handshake), and after a long silence (a controller that restarted) [s]. Never sooner: a
# repeated state must not make a working controller answer twice.
HANDSHAKE_PERIOD_S = 0.1
SILENCE_S = 1.0
# Pliant mode: a first joint reference further than this from the arm is not followed (it
# belongs to a controller that has not yet noticed a reset) [rad].
REFERENCE_JUMP_RAD = 0.5
# The reference's acceleration (from consecutive messages) is fed forward only up to this
# many times each joint's velocity limit per second: a jump in ω is not a real acceleration.
MAX_ACCELERATION_PER_VELOCITY_LIMIT = 50.0
# Consecutive references further apart than this are not differentiated [s].
MAX_REFERENCE_GAP_S = 0.1


class JointReference:
    """A joint reference received in pliant mode, in command order.

    Attributes:
        theta, omega: target positions [rad] and velocities [rad/s].
        acceleration: from this and the previous message [rad/s²], or None.
        stamp: the message's stamp [s]; received: monotonic time of receipt [s].
    """

    def __init__(self, theta, omega, acceleration, stamp, received):
        self.theta = theta
        self.omega = omega
        self.acceleration = acceleration
        self.stamp = stamp
        self.received = received


class ArmSimNode(Node):
    """Simulates the arm in PyBullet and closes the loop over ROS topics."""

    def __init__(self, **kwargs):
        super().__init__('arm_sim', **kwargs)
        robot = ParameterTable(self, declarations(RobotDescription),
                               resolved_later=RESOLVED_ROBOT_PARAMETERS)
        robot_values = robot.declare()
        self.model = load_robot_model(self, robot_values)
        robot.resolve(resolved_robot_values(self.model))
        dof = self.model.dof
        ready = bundled.ready_pose(self.model.robot_name, dof)
        default_positions = ready if ready is not None else self.model.middle_of_range()
        self.parameters = ParameterTable(
            self, declarations(ArmSimOptions), dof,
            checks={'initial_positions': within_joint_limits(self.model)})
        self.parameters.declare({'initial_positions': [float(v) for v in default_positions]})
        self.add_post_set_parameters_callback(self._on_parameters_set)
        values = self.parameters.values
        self.time_step = values['time_step']
        self.lockstep = values['lockstep']
        self.sim = ArmSimulation(
            self.model, time_step=self.time_step, gravity=values['gravity'],
            solver_iterations=values['solver_iterations'],
            solver=values['solver'], gui=values['gui'],
            urdf_directory=urdf_directory(robot_values),
            initial_positions=np.array(values['initial_positions'], dtype=float))
        self.drive = PliantDrive(
            self.sim, stiffness=values['stiffness'], damping=values['damping_gain'],
            offset_source=values['offset_source'],
            test_iterations=values['test_solver_iterations'],
            warm_start=values['test_warm_start'])
        self.drive.prepare()     # the test client: loaded now, not in the first pliant step
        self.control_mode = 'velocity'
        self._command: Optional[np.ndarray] = None
        self._command_received = -math.inf     # monotonic time of the last command
        self._pending_changes = []
        self._last_log: dict = {}
        self.joint_reference: Optional[JointReference] = None   # the latest, command order
        self._ever_referenced = False
        self._reference_order: dict = {}       # tuple of names -> index array
        self._hold_theta = self.sim.joint_positions()
        self._following = False                # pliant: following a reference (not holding)
        self._reference_checked = False        # the present stream's first reference was near
        self.pliant_steps = 0
        # Lockstep bookkeeping for the state last published: which of its answers came.
        self._command_seen = False
        self._reference_seen = False
        self._command_owed = False

        self.state_pub = self.create_publisher(JointState, names.JOINT_STATES_TOPIC,
                                               names.RELIABLE)
        self.clock_pub = (self.create_publisher(Clock, names.CLOCK_TOPIC, 10)
                          if values['publish_clock'] else None)
        self.pose_pub = self.create_publisher(PoseStamped, '~/end_effector_pose', 10)
        # Commands and states go as bytes, read and written straight from and into arrays
        # (ros.cdr), where rclpy agrees with that; otherwise through rclpy's conversion.
        self._read_commands_fast = float64_array_reading_agrees(self.model.dof)
        self._state_writer = joint_state_writer(self.model.joint_names)
        self._clock_bytes = clock_writing_agrees()
        self.create_subscription(Float64MultiArray, names.COMMAND_TOPIC,
                                 self._on_serialized_command, names.RELIABLE, raw=True)
        # The joint reference only matters in pliant mode: subscribed on first use, so that in
        # velocity mode the controller's 1 kHz reference costs neither process anything.
        self._reference_subscription = None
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
            self.timer = self._pacing_timer(values['real_time_factor'])
        if values['control_mode'] == 'pliant':
            self._switch_mode('pliant')
        self.publish_state()
        self.get_logger().info(
            f'simulating {self.model.robot_name} ({dof} joints) at '
            f'{1.0 / self.time_step:g} Hz' + (' in lockstep' if self.lockstep else '')
            + f', {self.control_mode} mode')

    # -- parameters -----------------------------------------------------------------------------

    def _on_parameters_set(self, parameters) -> None:
        self._pending_changes.extend(parameters)

    def _pending_mode(self) -> str:
        """The control mode the next step will run in (a change applies at the step)."""
        for parameter in reversed(self._pending_changes):
            if parameter.name == 'control_mode':
                return parameter.value
        return self.control_mode

    def _apply_changes(self) -> None:
        appliers = {
            'solver_iterations': self.sim.set_solver_iterations,
            'gravity': self.sim.set_gravity,
            'real_time_factor': self._repace,
            'control_mode': self._switch_mode,
            'stiffness': lambda value: self.drive.configure(stiffness=value),
            'damping_gain': lambda value: self.drive.configure(damping=value),
            'test_solver_iterations': lambda value: self.drive.configure(test_iterations=value),
            'test_warm_start': lambda value: self.drive.configure(warm_start=value),
            'offset_source': lambda value: self.drive.configure(offset_source=value),
        }
        for parameter in self._pending_changes:
            apply = appliers.get(parameter.name)
            if apply is not None:
                apply(self.parameters.table[parameter.name].coerce(parameter.value))
        self._pending_changes = []

    def _repace(self, real_time_factor: float) -> None:
        if not self.lockstep:
            self.destroy_timer(self.timer)
            self.timer = self._pacing_timer(real_time_factor)
            self._wall_start, self._steps_at_start = time.monotonic(), self.sim.steps

    def _switch_mode(self, mode: str) -> None:
        """Change the control mode between steps, without a jump in torque."""
        if mode == self.control_mode:
            return
        self.control_mode = mode
        if mode == 'pliant':
            if self._reference_subscription is None:
                self._reference_subscription = self.create_subscription(
                    JointState, names.JOINT_REFERENCE_TOPIC, self._on_joint_reference,
                    names.RELIABLE)
            # Start by holding where the arm is; a fresh reference is then followed (it
            # comes from a controller whose θ tracks the arm), never an old one.
            self._start_holding(self.sim.joint_positions())
            self._reference_checked = False
        self.get_logger().info(f'control mode: {mode}')

    def _start_holding(self, theta: np.ndarray) -> None:
        self._hold_theta = self.model.limits.clip(np.asarray(theta, dtype=float))
        self._following = False
        self.drive.restart()

    def _pacing_timer(self, real_time_factor: float):
        period = self.time_step / real_time_factor if real_time_factor > 0 else 0.0
        return self.create_timer(period, self._on_timer, clock=self._wall_clock)

    # -- inputs ---------------------------------------------------------------------------------

    def _warn(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._last_log.get(key, -math.inf) >= 2.0:
            self._last_log[key] = now
            self.get_logger().warning(text)

    def _on_serialized_command(self, data: bytes) -> None:
        values = float64_array_values(data) if self._read_commands_fast else None
        if values is None:   # a layout with dimensions, or another wire form
            try:
                values = deserialize_message(data, Float64MultiArray).data
            except Exception as exc:  # bytes nobody can read: like any bad command
                self._warn('command', f'command ignored: cannot read it ({exc})')
                values = ()
        self._use_command(values)

    def _use_command(self, values) -> None:
        command = np.array(values, dtype=float)
        if command.shape != (self.model.dof,) or not np.isfinite(command).all():
            self._warn('command', f'command ignored: need {self.model.dof} finite values in '
                       f'joints order {self.model.joint_names}, got {command.tolist()}')
            command = None
        self._command = command
        self._command_received = time.monotonic()
        if self.lockstep:
            if self._command_owed:      # the late partner of a reference already stepped on
                self._command_owed = False
                return
            self._command_seen = True
            self._lockstep_maybe_step()

    def _reference_index(self, names) -> Optional[np.ndarray]:
        key = tuple(names)
        index = self._reference_order.get(key)
        if index is None and key not in self._reference_order:
            position = {name: i for i, name in enumerate(key)}
            missing = [name for name in self.model.joint_names if name not in position]
            index = (None if missing
                     else np.array([position[name] for name in self.model.joint_names]))
            self._reference_order[key] = index
        return index

    def _on_joint_reference(self, msg: JointState) -> None:
        index = self._reference_index(msg.name)
        names = len(msg.name)
        if (index is None or len(msg.position) != names
                or len(msg.velocity) not in (0, names)):
            self._warn('reference', 'joint reference ignored: it needs a position (and '
                       f'velocity) for each of {self.model.joint_names}, by name')
            return
        theta = np.asarray(msg.position, dtype=float)[index]
        omega = (np.asarray(msg.velocity, dtype=float)[index] if len(msg.velocity)
                 else np.zeros(self.model.dof))
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(omega))):
            self._warn('reference', 'joint reference ignored: non-finite values')
            return
        stamp = time_to_seconds(msg.header.stamp)
        previous = self.joint_reference
        acceleration = None
        if previous is not None:
            gap = stamp - previous.stamp
            if 0.0 < gap <= MAX_REFERENCE_GAP_S and (
                    np.abs(theta - previous.theta).max() < REFERENCE_JUMP_RAD):
                bound = MAX_ACCELERATION_PER_VELOCITY_LIMIT * np.where(
                    np.isfinite(self.model.limits.velocity), self.model.limits.velocity, 1e3)
                acceleration = np.clip((omega - previous.omega) / gap, -bound, bound)
        self.joint_reference = JointReference(theta, omega, acceleration, stamp,
                                              time.monotonic())
        self._ever_referenced = True
        if self.lockstep and 0.5 * self.time_step < stamp - self.sim.time <= MAX_REFERENCE_GAP_S:
            self._reference_seen = True     # a reference for the end of the coming step
            self._lockstep_maybe_step()

    def _lockstep_maybe_step(self) -> None:
        """Step once the answer the (coming) mode needs has come for the present state."""
        mode = self._pending_mode()
        if mode == 'velocity' and self._command_seen:
            self.step()
        elif mode == 'pliant' and (self._reference_seen or (
                self._command_seen and not self._ever_referenced)):
            # (With no reference ever, commands keep the lockstep going: it holds still.)
            self._command_owed = not self._command_seen
            self.step()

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
        self.sim.reset(np.array(self.parameters.values['initial_positions'], dtype=float))
        self._command = None
        self.joint_reference = None
        self._start_holding(self.sim.joint_positions())
        self._reference_checked = False
        self._command_seen = self._reference_seen = self._command_owed = False
        self._wall_start, self._steps_at_start = time.monotonic(), self.sim.steps
        self.publish_state()
        response.success = True
        response.message = f'reset to {self.parameters.values["initial_positions"]}'
        return response

    # -- stepping -------------------------------------------------------------------------------

    def _active_command(self) -> Optional[np.ndarray]:
        timeout = self.parameters.values['command_timeout']
        if self._command is None or time.monotonic() - self._command_received > timeout:
            return None
        return self._command

    def _pliant_target(self):
        """θ, ω and the acceleration to follow this step: the reference, or holding still."""
        reference = self.joint_reference
        fresh = reference is not None and (
            self.lockstep or time.monotonic() - reference.received
            <= self.parameters.values['command_timeout'])
        if fresh and not self._reference_checked:
            jump = float(np.abs(reference.theta - self.sim.joint_positions()).max())
            if jump > REFERENCE_JUMP_RAD:
                self._warn('reference_far', f'joint reference ignored: {jump:.2f} rad from '
                           'the arm (a controller not yet resynchronised?); holding still')
                fresh = False
            else:
                self._reference_checked = True
        if fresh:
            if not self._following:
                self._following = True
                self.get_logger().info('pliant: following the joint reference')
            self._hold_theta = reference.theta
            acceleration = reference.acceleration
            return (reference.theta, reference.omega,
                    np.zeros(self.model.dof) if acceleration is None else acceleration)
        if self._following:
            self._warn('reference_stale', 'pliant: no fresh joint reference; holding still')
            self._following = False
            self._reference_checked = False
        zeros = np.zeros(self.model.dof)
        return self._hold_theta, zeros, zeros

    def step(self) -> None:
        """One physics step with the latest command or reference (or holding), then publish."""
        self._apply_changes()
        if self.control_mode == 'pliant':
            theta, omega, acceleration = self._pliant_target()
            self.drive.step(theta, omega, acceleration=acceleration)
            self.pliant_steps += 1
        else:
            command = self._command if self.lockstep else self._active_command()
            self.sim.step(command)
        self._command_seen = self._reference_seen = False
        self.publish_state()

    def _on_timer(self) -> None:
        rtf = self.parameters.values['real_time_factor']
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
        position, velocity, effort = self.sim.joint_state()
        if self.clock_pub is not None and self.clock_pub.get_subscription_count():
            if self._clock_bytes:
                self.clock_pub.publish(clock_message(stamp.sec, stamp.nanosec))
            else:
                self._clock_msg.clock = stamp
                self.clock_pub.publish(self._clock_msg)
        if self._state_writer is not None:
            self.state_pub.publish(self._state_writer.serialize(
                stamp.sec, stamp.nanosec, position, velocity, effort))
        else:
            state = self._state_msg
            state.header.stamp = stamp
            state.position = position.tolist()
            state.velocity = velocity.tolist()
            state.effort = effort.tolist()
            self.state_pub.publish(state)
        if self.pose_pub.get_subscription_count():   # converting it costs; only for listeners
            position, orientation = self.sim.tip_pose()
            self._pose_msg.header.stamp = stamp
            fill_pose(self._pose_msg.pose, position, orientation)
            self.pose_pub.publish(self._pose_msg)

    def shutdown(self) -> None:
        """Hold still and release PyBullet."""
        self.drive.close()
        self.sim.close()


def main(args=None) -> None:
    """Entry point of ``ros2 run trajectory_ik arm_sim``."""
    sys.exit(run_node(ArmSimNode, args))


if __name__ == '__main__':
    main()
