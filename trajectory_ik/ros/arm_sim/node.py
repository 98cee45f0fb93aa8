"""The ``arm_sim`` node: the robot in PyBullet, driven by velocity commands (docs/topics.md).

Wiring and the tick around :class:`~trajectory_ik.sim.arm_simulation.ArmSimulation`; what it
is made of lives in ROS-free classes: the command groups' commands
(:class:`~trajectory_ik.sim.command_groups.CommandIntake`), the lock-step handshake
(:mod:`~trajectory_ik.sim.lockstep_handshake`), the joint references of pliant mode
(:mod:`~trajectory_ik.sim.pliant.reference`), the pacing (:mod:`~trajectory_ik.sim.pacing`),
the messages read (:mod:`.messages`; those written are :mod:`trajectory_ik.ros.cdr`'s) and the
robot from parameters (:mod:`.parameters`).

Two ways to run: paced (default), a wall timer steps the physics at ``time_step /
real_time_factor`` (0: as fast as it can) with the latest commands; or ``lockstep: true``, one
physics step once every driven group has answered the state last published (deterministic
whatever the machine's load).

Two control modes (``control_mode``, switchable at run time): ``velocity``, stiff velocity
servos take each group's commands on ``<group>/commands``; ``pliant`` (the note's §7), soft
joints follow each group's joint reference (``ik_controller/joint_reference`` and
``<group>/joint_reference``) plus an offset torque, evaluated at each step's own time. A group
whose input goes stale (``command_timeout``, wall time) holds still while the others move.
Switching modes or resetting never makes a torque spike: pliant mode starts holding the arm's
present pose, and both modes stay within the URDF effort limits.
"""
from __future__ import annotations

import math
import sys
import time

from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.ros import names
from trajectory_ik.ros.arm_sim.messages import CommandReader
from trajectory_ik.ros.arm_sim.messages import ReferenceReader
from trajectory_ik.ros.arm_sim.parameters import ArmSimOptions
from trajectory_ik.ros.arm_sim.parameters import load_simulated_robot
from trajectory_ik.ros.cdr import joint_state_messages
from trajectory_ik.ros.conversions import pose_stamped
from trajectory_ik.ros.conversions import seconds_to_stamp
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.conversions import vector_array
from trajectory_ik.ros.listeners import Listeners
from trajectory_ik.ros.obstacle_messages import declare_obstacle_parameters
from trajectory_ik.ros.obstacle_messages import ObstacleInputs
from trajectory_ik.ros.process import run_node
from trajectory_ik.ros.robot_description import robot_parameters
from trajectory_ik.ros.robot_description import urdf_directory
from trajectory_ik.ros.robot_description import within_joint_limits
from trajectory_ik.ros.throttled_log import ThrottledWarnings
from trajectory_ik.sim.arm_simulation import ArmSimulation
from trajectory_ik.sim.command_groups import CommandIntake
from trajectory_ik.sim.command_groups import ControlledJoints
from trajectory_ik.sim.command_groups import DEFAULT_GROUP
from trajectory_ik.sim.command_groups import default_positions
from trajectory_ik.sim.drive_model import DriveSettings
from trajectory_ik.sim.drive_model import FIGURES
from trajectory_ik.sim.drive_model import with_preset
from trajectory_ik.sim.lockstep_handshake import HANDSHAKE_PERIOD_S
from trajectory_ik.sim.lockstep_handshake import LockstepHandshake
from trajectory_ik.sim.obstacles import SimulatedObstacles
from trajectory_ik.sim.pacing import Pacing
from trajectory_ik.sim.pliant.drive import PliantDrive
from trajectory_ik.sim.pliant.reference import MAX_REFERENCE_GAP_S
from trajectory_ik.sim.pliant.reference import pliant_step
from trajectory_ik.sim.pliant.reference import PliantFollower

#: A wrench stamped further ahead of the simulated time is not scheduled but applied at once
#: (its stamp is likely wall-clock time, as ``now()`` gives it) [s].
MAX_WRENCH_LEAD_S = 10.0
#: The parameters applied through the simulation, the drive or the node, by name.
DRIVE_SETTINGS = {'stiffness': 'stiffness', 'damping_gain': 'damping',
                  'test_solver_iterations': 'test_iterations', 'test_warm_start': 'warm_start',
                  'offset_source': 'offset_source'}


class ArmSimNode(Node):
    """Simulates the robot in PyBullet and closes the loop over ROS topics."""

    def __init__(self, **kwargs):
        super().__init__('arm_sim', **kwargs)
        self.parameters = robot_parameters(self)
        robot_values = dict(self.parameters.values)
        options = declarations(ArmSimOptions)
        controllers = self.parameters.declare({'controllers': options.pop('controllers')})
        robot = load_simulated_robot(self, self.parameters, robot_values,
                                     controllers['controllers'])
        self.model, self.groups = robot.model, robot.groups
        joints = ControlledJoints(robot.chains)
        self.parameters.resolve({'joints': joints.joint_names,
                                 'base_frame': self.model.base_frame,
                                 'tip_frame': self.model.tip_frame})
        values = self.parameters.declare(
            options, {'initial_positions': default_positions(robot.chains).tolist()},
            dof=joints.dof, checks={'initial_positions': within_joint_limits(joints)})
        fixed_obstacles = declare_obstacle_parameters(self, base_frame=self.model.base_frame)
        self._pending = []       # parameters set since the last step (they apply at a step)
        self._published_stamp = -math.inf
        self.add_post_set_parameters_callback(lambda changed: self._pending.extend(changed))
        self.time_step, self.lockstep = values['time_step'], values['lockstep']
        self.sim = ArmSimulation(
            self.model, chains=robot.chains, held_positions=robot.held_positions,
            gravity_compensation=values['gravity_compensation'], time_step=self.time_step,
            gravity=values['gravity'], solver_iterations=values['solver_iterations'],
            solver=values['solver'], gui=values['gui'],
            urdf_directory=urdf_directory(robot_values),
            initial_positions=np.array(values['initial_positions'], dtype=float),
            drive=self._drive_model(values))
        self.parameters.resolve({f'held_positions.{joint}': value for joint, value
                                 in self.sim.held_positions.items()
                                 if f'held_positions.{joint}' in self.parameters.table})
        self.drive = PliantDrive(self.sim, **{keyword: values[name]
                                              for name, keyword in DRIVE_SETTINGS.items()})
        self.drive.prepare()     # the test simulation: loaded now, not in the first pliant step
        # The obstacles the controller avoids, as static bodies the simulated arm hits: those
        # of the parameter file, and those on the controller's obstacle topic.
        self.scene = SimulatedObstacles(self.sim)
        self.warnings = ThrottledWarnings(self.get_logger())
        self.obstacles = ObstacleInputs(fixed_obstacles, self.model.base_frame,
                                        self.sim.link_names, place=self._place_obstacles,
                                        warnings=self.warnings)
        self.intake = CommandIntake(self.groups)
        self.handshake = LockstepHandshake(len(self.groups))
        self.follower = PliantFollower(self.groups, self.sim.limits.velocity,
                                       self.sim.joint_positions(), self.time_step)
        self.pacing = Pacing(self.time_step, values['real_time_factor'])
        self.control_mode = 'velocity'
        self._create_topics(values['publish_clock'])
        # The simulator makes simulated time, so it paces itself by the wall clock, even
        # when use_sim_time is set.
        self._wall_clock = RosClock(clock_type=ClockType.STEADY_TIME)
        if self.lockstep:
            self.create_timer(HANDSHAKE_PERIOD_S, self._offer_state, clock=self._wall_clock)
        else:
            self.timer = self.create_timer(self.pacing.timer_period, self._on_timer,
                                           clock=self._wall_clock)
        if values['control_mode'] == 'pliant':
            self._switch_mode('pliant')
        self._place_obstacles(self.obstacles.all)
        self._tell_about_the_robot()
        self.publish_state()

    def _create_topics(self, publish_clock: bool) -> None:
        # The service first: a client that sees the topics finds the reset there too (its
        # endpoints are announced in the order they are made).
        self.create_service(Trigger, '~/reset', self._on_reset)
        joint_names = self.sim.joint_names + self.sim.held_joint_names
        # Written as bytes where rclpy reads them back as meant, else rclpy's messages.
        self._joint_state_message = joint_state_messages(joint_names)
        self.state_pub = self.create_publisher(JointState, names.JOINT_STATES_TOPIC,
                                               names.STREAM)
        self.clock_pub = (self.create_publisher(Clock, names.CLOCK_TOPIC, 10)
                          if publish_clock else None)
        self.pose_pub = self.create_publisher(PoseStamped, '~/end_effector_pose', 10)
        # Whether /clock and ~/end_effector_pose have listeners.
        self._listened = Listeners((self.clock_pub, self.pose_pub))
        for index, group in enumerate(self.groups):
            reader = CommandReader(group.dof)
            self.create_subscription(
                Float64MultiArray, f'{group.name}/commands',
                lambda data, i=index, r=reader: self._on_command(i, *r.read(data)),
                names.RELIABLE, raw=True)
        # Joint references only matter in pliant mode: subscribed on first use, so that in
        # velocity mode the controller's 1 kHz reference costs neither process anything.
        self._references = None
        self.create_subscription(WrenchStamped, '~/external_wrench', self._on_wrench, 10)
        self.create_subscription(MarkerArray, names.OBSTACLES_TOPIC, self.obstacles.take,
                                 names.RELIABLE)

    def _tell_about_the_robot(self) -> None:
        logger = self.get_logger()
        for note in self.model.tree.fixes + tuple(self.sim.notes):
            logger.info(note)
        for joint, needed, effort in self.sim.gravity_shortfalls():
            logger.warning(f"joint '{joint}' cannot hold the robot up at its start pose: it "
                           f'needs {needed:.4g} N·m (or N) against gravity, its URDF effort '
                           f'limit is {effort:.4g}')
        groups = ('' if len(self.groups) == 1 and not self.sim.held_joint_names else
                  ' in ' + ', '.join(f'{g.name} ({g.dof})' for g in self.groups)
                  + f'; {len(self.sim.held_joint_names)} held')
        logger.info(f'simulating {self.model.robot_name} ({self.sim.dof} joints{groups}) at '
                    f'{1.0 / self.time_step:g} Hz' + (' in lockstep' if self.lockstep else '')
                    + f', {self.control_mode} mode')

    # -- parameters -----------------------------------------------------------------------------

    def _pending_mode(self) -> str:
        """The control mode the next step will run in (a change applies at the step)."""
        return self.parameters.values['control_mode']

    @staticmethod
    def _drive_model(values: dict) -> DriveSettings:
        return with_preset(values['drive_preset'], **{name: values[name] for name in FIGURES})

    def _apply_changes(self) -> None:
        if any(parameter.name in FIGURES or parameter.name == 'drive_preset'
               for parameter in self._pending):
            self.sim.set_drive(self._drive_model(self.parameters.values))
        appliers = {'solver_iterations': self.sim.set_solver_iterations,
                    'gravity': self.sim.set_gravity,
                    'gravity_compensation': self.sim.set_gravity_compensation,
                    'real_time_factor': self._repace, 'control_mode': self._switch_mode}
        for parameter in self._pending:
            value = self.parameters.values.get(parameter.name)   # as the table took it
            if parameter.name in appliers:
                appliers[parameter.name](value)
            elif parameter.name in DRIVE_SETTINGS:
                self.drive.configure(**{DRIVE_SETTINGS[parameter.name]: value})
        self._pending = []

    def _repace(self, real_time_factor: float) -> None:
        if not self.lockstep:
            self.destroy_timer(self.timer)
            self.pacing.restart(self.sim.steps, real_time_factor)
            self.timer = self.create_timer(self.pacing.timer_period, self._on_timer,
                                           clock=self._wall_clock)

    def _switch_mode(self, mode: str) -> None:
        """Change the control mode between steps, without a jump in torque."""
        if mode == self.control_mode:
            return
        self.control_mode = mode
        if mode == 'pliant':
            if self._references is None:
                self._subscribe_references()
            # Start by holding where the arm is; a fresh reference is then followed (it
            # comes from a controller whose θ tracks the arm), never an old one.
            self.follower.hold(self.sim.joint_positions())
            self.drive.restart()
        self.get_logger().info(f'control mode: {mode}')

    def _subscribe_references(self) -> None:
        self._references = ReferenceReader(self.groups)
        topics = [names.JOINT_REFERENCE_TOPIC] + [f'{g.name}/joint_reference'
                                                  for g in self.groups if g.name != DEFAULT_GROUP]
        for topic in topics:   # serialized: read by the fast path, 1000 times a second
            self.create_subscription(JointState, topic, self._on_reference, names.RELIABLE,
                                     raw=True)

    # -- inputs ---------------------------------------------------------------------------------

    def _on_command(self, group: int, values, error) -> None:
        if error is None:
            error = self.intake.take(group, values)
        else:
            self.intake.take(group, ())      # unreadable bytes: held still, as a bad command
        if error:
            self.warnings.warn(f'command {group}', f'{self.groups[group].name}: {error}')
        if self.lockstep and self.handshake.command(group, self._pending_mode()):
            self.step()

    def _on_reference(self, data: bytes) -> None:
        found, problem = self._references.read_bytes(data)
        if problem:
            self.warnings.warn('reference', problem)
        now, sim_time = time.monotonic(), self.sim.time
        step = False
        for reference in found:
            self.follower.take(reference.group, reference.stamp, reference.theta,
                               reference.omega, sim_time=sim_time, wall_time=time.time(),
                               now=now)
            # In lock-step: a reference for the end of the coming step is an answer.
            if self.lockstep and (0.5 * self.time_step < reference.stamp - sim_time
                                  <= MAX_REFERENCE_GAP_S):
                step = self.handshake.reference(reference.group, self._pending_mode()) or step
        if step:
            self.step()

    def _on_wrench(self, msg: WrenchStamped) -> None:
        # Stamped (simulated time): from the step nearest the stamp; zero or past: the next.
        start = time_to_seconds(msg.header.stamp)
        if start - self.sim.time > MAX_WRENCH_LEAD_S:
            self.warnings.warn('wrench_stamp', f'external wrench stamped '
                               f'{start - self.sim.time:.4g} s ahead of the simulated time: '
                               'applied now (to schedule it, stamp it in simulated time, at '
                               f'most {MAX_WRENCH_LEAD_S:g} s ahead)')
            start = 0.0
        try:
            self.sim.wrenches.schedule(start, msg.header.frame_id or self.model.tip_frame,
                                       vector_array(msg.wrench.force),
                                       vector_array(msg.wrench.torque))
        except SimulationError as exc:
            self.warnings.warn('wrench', f'external wrench ignored: {exc}')

    def _place_obstacles(self, obstacles: list) -> None:
        for obstacle, reason in self.scene.set_obstacles(obstacles):
            self.warnings.warn('obstacles', f'obstacle {obstacle.label} left out: {reason}')

    def _on_reset(self, request, response):
        self.sim.reset(np.array(self.parameters.values['initial_positions'], dtype=float))
        self.intake.clear()
        self.follower.hold(self.sim.joint_positions())
        self.drive.restart()
        self.handshake.reset()
        self.pacing.restart(self.sim.steps)
        self.publish_state()
        response.success = True
        response.message = f'reset to {self.parameters.values["initial_positions"]}'
        return response

    # -- stepping -------------------------------------------------------------------------------

    def step(self) -> None:
        """One physics step with the latest commands or references (or holding), then publish."""
        self._apply_changes()
        self.sim.wrenches.start_due(self.sim.time + 0.5 * self.time_step)
        timeout = None if self.lockstep else self.parameters.values['command_timeout']
        if self.control_mode == 'pliant':
            # A wall-clock reference is taken when the controller will read this step's state
            # (the follower's read delays, from the steps' times and the references').
            started = time.time()
            notes = pliant_step(self.drive, self.follower, now=time.monotonic(), timeout=timeout,
                                wall_time=started)
            for kind, text in notes:
                if kind == 'following':
                    self.get_logger().info(text)
                else:
                    self.warnings.warn(kind, text)
        else:
            command = self.intake.command(timeout)
            self.sim.step(command)
            # In lock-step an answer buys one new state: the drives' next (their rate may be
            # below the physics'), each step with the same command.
            while self.lockstep and not self._new_state():
                self.sim.step(command)
        self.scene.follow()   # obstacles fixed in moving links ride along
        self.handshake.stepped(self.control_mode)
        if self.control_mode == 'pliant' or self._new_state():
            self.publish_state()
        elif self._listened()[0]:
            self.clock_pub.publish(Clock(clock=seconds_to_time(self.sim.time)))
        if self.control_mode == 'pliant':
            self.follower.stepped(started, time.time())

    def _new_state(self) -> bool:
        """Whether the drives sent a state after the last step that was not published yet."""
        return self.sim.sends_state() and self.sim.reading.stamp > self._published_stamp

    def _on_timer(self) -> None:
        for _ in range(self.pacing.due(self.sim.steps)):
            self.step()

    def _offer_state(self) -> None:
        if self.handshake.ready(self._pending_mode()):   # a silent group is waited for no more
            self.step()
        elif self.handshake.offer_due(self.handshake.silence()):
            self.publish_state()

    def publish_state(self) -> None:
        """Publish joint_states (every joint), /clock and the hand pose, in simulation time.

        With a drive model the controlled joints are as the drives sent them (stamped when
        measured, rounded to the encoders); the hand pose is always the true, present one.
        """
        now = self.sim.time
        _, position, velocity, effort = self.sim.robot_joint_state()
        stamp = now
        if self.sim.drive is not None and self.control_mode == 'velocity':
            reading, dof = self.sim.reading, self.sim.dof
            stamp = reading.stamp
            position[:dof], velocity[:dof] = reading.positions, reading.velocities
        clock, pose = self._listened()       # (converting them costs: only for listeners)
        if clock:
            self.clock_pub.publish(Clock(clock=seconds_to_time(now)))
        self.state_pub.publish(self._joint_state_message(*seconds_to_stamp(stamp), position,
                                                         velocity, effort))
        self._published_stamp = stamp
        if pose:
            self.pose_pub.publish(pose_stamped(self.model.base_frame, seconds_to_time(now),
                                               *self.sim.tip_pose()))

    def shutdown(self) -> None:
        """Release PyBullet."""
        self.drive.close()
        self.sim.close()


def main(args=None) -> None:
    """Entry point of ``ros2 run trajectory_ik arm_sim``."""
    sys.exit(run_node(ArmSimNode, args))
