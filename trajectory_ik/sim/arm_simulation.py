"""PyBullet simulation of a robot driven by joint velocity commands (the ``arm_sim`` core).

:class:`ArmSimulation` loads a robot's URDF into a physics client of its own, with a fixed
base and an explicit time step, and steps it. The controlled joints are those of one chain (a
:class:`~trajectory_ik.core.robot_model.RobotModel`) or of several (two arms, an arm and a
torso: ``chains``, in command order); every other movable joint is *held* at a position of its
own (``held_positions``; :class:`.joint_motors.HeldJoints`).
The robot's parts: its body and link poses (:mod:`.pybullet_loading`), the drives of its
controlled and held joints (:mod:`.joint_motors`), the whole robot's dynamics
(:mod:`.robot_dynamics`) and external wrenches (:mod:`.external_wrenches`).

In velocity mode each controlled joint has a velocity servo whose target is the command
(clipped to the URDF velocity limit) and whose torque, gravity compensation included, stays
within the URDF effort limit (:mod:`.joint_motors`): ros2_control's
JointGroupVelocityController on a drive that holds itself up. PyBullet integrates
semi-implicitly, ``q_{n+1} = q_n + Δt·v_{n+1}``; with a servo strong enough to reach its target
in one step, ``q_{n+1} = q_n + Δt·ω`` exactly (the note's footnote *1). ``solver='direct'``
(PyBullet's MLCP solver, Dantzig pivoting) is exact in every step; how well the default
iterative solver converges in ``solver_iterations`` depends on the pose. PyBullet enforces the
URDF position limits as constraints; keeping the arm inside them is the controller's job.
:meth:`~ArmSimulation.step_torque` and :meth:`~ArmSimulation.step_drive` (a rigid test step)
are what the pliant drive of :mod:`.pliant.drive` is made of.

A :class:`~.drive_model.DriveSettings` (``drive``) makes the velocity mode's drives answer as
a real arm's do, late and softly, at their own rate (:mod:`.drive_model`):
:meth:`~ArmSimulation.step` then feeds the commands through them, and
:attr:`~ArmSimulation.reading` is the state they send (delayed, quantised, at the drive rate),
while :meth:`~ArmSimulation.joint_state` and :meth:`~ArmSimulation.tip_pose` stay the truth.

Units: metres, radians, seconds, kilograms, newtons. Vectors are in command order, the order of
:attr:`ArmSimulation.joint_names`. Poses are ``(position (3,), quaternion (x, y, z, w))`` of URDF
link frames in the model's ``base_frame`` (:class:`.pybullet_loading.LoadedRobot`).
"""
from __future__ import annotations

from typing import List, Mapping, Optional, Sequence, Tuple
import weakref

import numpy as np
import pybullet as p

from trajectory_ik.core.description import without_missing_visuals
from trajectory_ik.core.errors import MeshError
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.values import positive_number
from trajectory_ik.sim import pybullet_loading as loading
from trajectory_ik.sim.command_groups import ControlledJoints
from trajectory_ik.sim.command_groups import default_positions
from trajectory_ik.sim.drive_model import DriveModel
from trajectory_ik.sim.drive_model import DriveReading
from trajectory_ik.sim.drive_model import DriveSettings
from trajectory_ik.sim.external_wrenches import ExternalWrenches
from trajectory_ik.sim.external_wrenches import finite_vector3
from trajectory_ik.sim.joint_motors import DEFAULT_MAX_EFFORT
from trajectory_ik.sim.joint_motors import HeldJoints
from trajectory_ik.sim.joint_motors import JointMotors
from trajectory_ik.sim.joint_motors import motor_efforts
from trajectory_ik.sim.meshes import prepare_for_pybullet
from trajectory_ik.sim.pybullet_loading import Pose
from trajectory_ik.sim.robot_dynamics import RobotDynamics

SOLVERS = loading.SOLVERS


def iteration_count(n, what: str) -> int:
    """``n`` as an int >= 1 (solver iterations), or a :class:`SimulationError` naming ``what``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise SimulationError(f'{what} must be an integer >= 1, got {n!r}')
    return int(n)


def one_of(value, choices, what: str):
    """``value`` if it is one of ``choices``, or a :class:`SimulationError` naming ``what``."""
    if value not in choices:
        raise SimulationError(f"{what} must be one of {', '.join(choices)}, got {value!r}")
    return value


class ArmSimulation:
    """A robot in PyBullet, stepped with joint velocity commands.

    Args:
        model: the robot: its URDF, the ``base_frame`` poses are in and ``tip_frame``; its
            joints are the controlled ones unless ``chains`` says otherwise.
        chains: models of the same URDF whose joints, in this order, are the controlled ones
            (command groups); default ``[model]``.
        held_positions: positions [rad or m] of held joints by name (default 0, or the nearest
            limit when 0 is outside them).
        gravity_compensation: the drives compensate gravity within the efforts.
        time_step: physics step Δt [s], > 0.
        gravity: gravity [m/s²] in the world frame (the URDF root link's frame).
        solver_iterations: constraint-solver iterations per step (``numSolverIterations``).
        solver: ``'iterative'`` (sequential impulses) or ``'direct'`` (MLCP, Dantzig: exact).
        gui: open PyBullet's GUI instead of a headless (DIRECT) client.
        initial_positions: controlled joint positions for construction and :meth:`reset`,
            finite and within the limits; default :func:`.default_positions`.
        urdf_directory: where relative mesh filenames start (default: the model's
            ``urdf_directory``, else the working directory).
        drive: how the drives answer in velocity mode (default: perfectly).

    Attributes:
        model, chains: as given; joint_names: the controlled joints, command order; dof.
        held_joint_names: the other movable joints; held_positions: where they are held.
        limits: the controlled joints' :class:`~trajectory_ik.core.robot_model.JointLimits`.
        link_names: every link PyBullet knows, root first.
        initial_positions: the positions :meth:`reset` returns to by default.
        notes: what loading changed or assumed (massless links, joints without limits), one
            sentence each, for a node to log once.
        dynamics: the whole robot's :class:`.robot_dynamics.RobotDynamics` (controlled, then
            held joints).
        wrenches: the :class:`.external_wrenches.ExternalWrenches` in force.
        time, steps: simulated time [s] and physics steps since construction or :meth:`reset`.
        drive: the :class:`~.drive_model.DriveModel` of the velocity mode (None: ideal drives).

    Raises:
        SimulationError: on invalid options, or if PyBullet cannot load the URDF (a mesh that
            is missing or cannot be converted, a package not in the ament index: one sentence
            naming the mesh, its link and its package).
    """

    def __init__(self, model: RobotModel, *, chains: Optional[Sequence[RobotModel]] = None,
                 held_positions: Optional[Mapping[str, float]] = None,
                 gravity_compensation: bool = True, time_step: float = 0.001,
                 gravity: Sequence[float] = (0.0, 0.0, -9.81), solver_iterations: int = 50,
                 solver: str = 'iterative', gui: bool = False,
                 initial_positions: Optional[Sequence[float]] = None,
                 urdf_directory: Optional[str] = None, drive: Optional[DriveSettings] = None):
        self._client: Optional[int] = None
        self.model = model
        urdf_directory = urdf_directory or getattr(model, 'urdf_directory', None)
        chains = list(chains) if chains else [model]
        if any(chain.urdf_xml != model.urdf_xml for chain in chains):
            raise SimulationError('every chain must be of the same robot description')
        self._joints = ControlledJoints(chains)
        self.chains, self.joint_names = self._joints.chains, self._joints.joint_names
        self.dof, self.limits = self._joints.dof, self._joints.limits
        self._time_step = positive_number(time_step, 'time_step', SimulationError)
        self._gravity = finite_vector3(gravity, 'gravity')
        self._solver_iterations = iteration_count(solver_iterations, 'solver_iterations')
        self._solver = one_of(solver, SOLVERS, 'solver')
        self._options = dict(held_positions=dict(held_positions or {}),
                             gravity_compensation=gravity_compensation, time_step=time_step,
                             solver=solver, urdf_directory=urdf_directory)
        self.initial_positions = self._joints.positions(
            default_positions(chains) if initial_positions is None else initial_positions,
            'initial_positions')
        self.drive = None
        self._replicas: weakref.WeakSet = weakref.WeakSet()
        try:
            urdf_xml, dropped = without_missing_visuals(model.urdf_xml, urdf_directory)
            urdf_xml = prepare_for_pybullet(urdf_xml, urdf_directory)
        except MeshError as exc:
            raise SimulationError(str(exc)) from None
        client = loading.connect(gui)
        files: List[str] = []
        self._client = client
        self._finalizer = weakref.finalize(self, loading.release, client, files)
        self.notes = dropped
        try:
            loading.configure_physics(client, self._time_step, self._solver_iterations, solver)
            p.setGravity(*self._gravity, physicsClientId=client)
            self._load(client, urdf_xml, held_positions or {}, gravity_compensation, files)
            self.reset()
            self.set_drive(drive)
        except BaseException:
            self.close()
            raise

    def _load(self, client: int, urdf_xml: str, held_positions: Mapping[str, float],
              gravity_compensation: bool, files: List[str]) -> None:
        """Load the robot into ``client`` (its file into ``files``) and make its parts.

        Raises:
            SimulationError: if PyBullet cannot load it, or a controlled joint is not movable
                there.
        """
        model, names = self.model, self.joint_names
        massless = {link for link, mass in model.tree.link_masses().items() if not mass > 0.0}
        robot = loading.load_robot(client, urdf_xml, files, robot_name=model.robot_name,
                                   base_frame=model.base_frame, massless_links=massless,
                                   velocity_limits=self.limits.velocity.tolist())
        # The URDF's movable joints (in its order, as arm_sim's held_positions) that PyBullet
        # loaded movable: a controlled one it did not is refused, another is left alone.
        movable = [name for name in model.tree.movable_joint_names
                   if name in robot.joint_index and robot.joint_info(name)[2] != p.JOINT_FIXED]
        missing = [name for name in names if name not in movable]
        if missing:
            raise SimulationError(f'PyBullet did not load the joints {missing} as movable')
        self._robot, self._body, self.link_names = robot, robot.body, robot.link_names
        self.held_joint_names = [name for name in movable if name not in names]
        held = HeldJoints(robot, model.tree, self.held_joint_names, held_positions)
        self.held_positions = dict(zip(held.names, held.targets))
        self.notes = self.notes + robot.notes + loading.joint_limit_notes(
            robot, movable, names, self.limits.velocity, DEFAULT_MAX_EFFORT)
        # URDF damping as PyBullet applies it (explicitly, τ = −d·v_n, every step).
        self._joint_damping = np.array([robot.joint_info(name)[6] for name in names])
        self._effort_limits = motor_efforts(self.limits.effort)
        self.dynamics = RobotDynamics(model.urdf_xml, names + self.held_joint_names,
                                      self._gravity)
        self._motors = JointMotors(client, robot.body, [robot.joint_index[n] for n in names],
                                   self._effort_limits, held, self.dynamics,
                                   gravity_compensation)
        self.wrenches = ExternalWrenches(robot.link_index)

    def _require_open(self) -> int:
        if self._client is None:
            raise SimulationError('the simulation has been closed')
        return self._client

    # -- properties ---------------------------------------------------------------------------

    time_step = property(lambda self: self._time_step, doc='Physics step Δt [s].')
    gravity = property(lambda self: self._gravity.copy(),
                       doc='Gravity [m/s²] in the world frame (a copy).')
    solver_iterations = property(lambda self: self._solver_iterations,
                                 doc='Constraint-solver iterations per step.')
    solver = property(lambda self: self._solver,
                      doc="The constraint solver: ``'iterative'`` or ``'direct'``.")
    gravity_compensation = property(lambda self: self._motors.gravity_compensation,
                                    doc='Whether the drives compensate gravity.')
    effort_limits = property(lambda self: self._effort_limits.copy(),
                             doc='Largest torque [N·m] or force [N] per joint (a copy).')
    joint_damping = property(lambda self: self._joint_damping.copy(),
                             doc='URDF joint damping [N·m·s/rad] per joint, as PyBullet applies '
                                 'it (τ = −d·v, a copy).')
    closed = property(lambda self: self._client is None, doc='Whether it has been closed.')

    @property
    def client(self) -> int:
        """The PyBullet physics client id (for advanced use such as saveState)."""
        return self._require_open()

    @property
    def body(self) -> int:
        """The PyBullet body id of the robot."""
        self._require_open()
        return self._body

    # -- settings -----------------------------------------------------------------------------

    def set_drive(self, drive: Optional[DriveSettings]) -> None:
        """Drive the velocity mode's joints through ``drive`` from the next step on.

        None or ideal: perfectly. The new drives start at rest at the present state.

        Raises:
            SimulationError: if a figure is invalid (the drives in use stay).
        """
        model = (None if drive is None or drive.ideal
                 else DriveModel(drive, self.dof, self._time_step))
        if model is not None:
            model.reset(self.time, self.joint_positions())
        self.drive = model

    def set_solver_iterations(self, n: int) -> None:
        """Set the constraint-solver iterations per step (an integer >= 1).

        Raises:
            SimulationError: if ``n`` is not an integer >= 1.
        """
        client = self._require_open()
        self._solver_iterations = iteration_count(n, 'solver_iterations')
        p.setPhysicsEngineParameter(numSolverIterations=self._solver_iterations,
                                    physicsClientId=client)

    def set_gravity(self, gravity: Sequence[float]) -> None:
        """Set gravity [m/s²] in the world frame from the next step on (replicas too).

        Raises:
            SimulationError: if ``gravity`` is not three finite numbers.
        """
        client = self._require_open()
        self._gravity = finite_vector3(gravity, 'gravity')
        p.setGravity(*self._gravity, physicsClientId=client)
        self.dynamics.set_gravity(self._gravity)
        for replica in self._replicas:
            replica.set_gravity(self._gravity)

    def set_gravity_compensation(self, enabled: bool) -> None:
        """Turn the drives' gravity compensation on or off from the next step on."""
        self._motors.gravity_compensation = bool(enabled)
        for replica in self._replicas:
            replica.set_gravity_compensation(enabled)

    def replica(self, solver_iterations: Optional[int] = None) -> 'ArmSimulation':
        """Another simulation of the same robot and options (a pliant test simulation).

        Its gravity settings follow this one's; its solver iterations are its own.
        """
        self._require_open()
        iterations = self._solver_iterations if solver_iterations is None else solver_iterations
        twin = ArmSimulation(self.model, chains=self.chains, gravity=self._gravity,
                             solver_iterations=iterations,
                             initial_positions=self.initial_positions, **self._options)
        twin.set_gravity_compensation(self.gravity_compensation)
        self._replicas.add(twin)
        return twin

    # -- driving ------------------------------------------------------------------------------

    def reset(self, positions: Optional[Sequence[float]] = None) -> None:
        """Put the robot at rest at ``positions`` (held joints at theirs); restart the clock.

        Args:
            positions: controlled joint positions [rad or m]; default :attr:`initial_positions`.

        Velocities, :attr:`time` and :attr:`steps` become zero; every joint is held until the
        next step. External wrenches stay in force.

        Raises:
            SimulationError: if ``positions`` has the wrong length, is not finite, or is outside
                the joint limits.
        """
        self._require_open()
        q = list(self.initial_positions if positions is None
                 else self._joints.positions(positions, 'reset positions'))
        held = self._motors.held_targets
        self._motors.place((q + held, [0.0] * (len(q) + len(held))))
        self._motors.rest()
        self.time, self.steps = 0.0, 0
        self._stepped = False
        if self.drive is not None:
            self.drive.reset(0.0, self.joint_positions())

    def checked_vector(self, values, what: str) -> np.ndarray:
        """``values`` as ``dof`` finite floats, or a :class:`SimulationError` saying why not."""
        return self._joints.vector(values, what)

    def step(self, velocity_command: Optional[Sequence[float]] = None) -> None:
        """Advance the physics by one :attr:`time_step` in velocity mode.

        Args:
            velocity_command: target joint velocities ω [rad/s or m/s], command order, each
                clipped to its URDF velocity limit; None holds the arm still (ω = 0).

        Raises:
            SimulationError: if the command has the wrong length or a non-finite entry (nothing
                is stepped then; sanitising commands is the caller's job).
        """
        client = self._require_open()
        if velocity_command is None:
            omega = [0.0] * self.dof
        else:
            command = self.checked_vector(velocity_command, 'the velocity command')
            limit = self.limits.velocity   # (np.clip's result, without its wrapper)
            omega = np.minimum(np.maximum(command, -limit), limit).tolist()
        if self.drive is not None:
            omega = self.drive.applied(np.asarray(omega)).tolist()
        self._motors.velocity(omega)
        self._advance(client)
        if self.drive is not None:
            positions, velocities, _ = self.joint_state()
            self.drive.measured(self.time, positions, velocities)

    @property
    def reading(self) -> DriveReading:
        """The controlled joints' state as the drives send it (the latest they sent).

        Ideal drives send the true state after every step.
        """
        if self.drive is not None:
            return self.drive.latest
        positions, velocities, _ = self.joint_state()
        return DriveReading(self.time, positions, velocities)

    def sends_state(self) -> bool:
        """Whether the drives sent a state after the last step (ideal ones: always)."""
        return self.drive is None or self.drive.sends()

    def step_torque(self, torques: Sequence[float]) -> np.ndarray:
        """Advance one step applying joint torques directly, the servos off for the step.

        Args:
            torques: joint torques [N·m] or forces [N], each clipped to ±:attr:`effort_limits`.

        Returns:
            The torques applied (clipped), command order.

        Raises:
            SimulationError: on the wrong length or a non-finite entry (nothing is stepped).
        """
        client = self._require_open()
        limit = self._effort_limits
        tau = np.clip(self.checked_vector(torques, 'the torque command'), -limit, limit)
        self._motors.torque(tau)
        self._advance(client)
        return tau.copy()

    def step_drive(self, target_velocities: Sequence[float],
                   base_torques: Optional[Sequence[float]] = None) -> np.ndarray:
        """One *test* step: the joints driven rigidly at ``target_velocities``; the torques.

        Velocity motors at the effort limits, targets *not* clipped to the velocity limits,
        *no* external wrenches and no gravity compensation of the controlled joints. The
        physics advances, :attr:`time` and :attr:`steps` do not (roll back with
        :meth:`restore`).

        Args:
            target_velocities: the drive's target v* [rad/s], command order.
            base_torques: torques applied besides the motors (clipped to the efforts), e.g. a
                guess of the result: the motors then find only the rest (a warm start).

        Returns:
            The torques [N·m] the drive needed (base plus motors), as exact as the iterations.
        """
        client = self._require_open()
        targets = self.checked_vector(target_velocities, 'the drive velocity').tolist()
        base = None
        if base_torques is not None:
            limit = self._effort_limits
            base = np.clip(self.checked_vector(base_torques, 'the base torques'), -limit, limit)
        motors = self._motors
        motors.rigid(targets, base)
        p.stepSimulation(physicsClientId=client)
        torques = motors.motor_torques()
        return torques if base is None else base + torques

    def _advance(self, client: int) -> None:
        """Apply the external wrenches, step the physics once and count the step."""
        self.wrenches.apply(self._robot)
        p.stepSimulation(physicsClientId=client)
        self.steps += 1
        self.time = self.steps * self._time_step
        self._stepped = True

    # -- state --------------------------------------------------------------------------------

    def movable_state(self) -> Tuple[list, list]:
        """``([q], [v])`` of every movable joint, controlled then held: the whole state."""
        self._require_open()
        return self._motors.states()

    def set_movable_state(self, state: Tuple[list, list]) -> None:
        """Put every movable joint at a :meth:`movable_state` (of this or a replica).

        :attr:`time`, :attr:`steps`, the motors and the wrenches are unchanged; no checks.
        """
        self._require_open()
        self._motors.place(state)

    # -- wrenches -----------------------------------------------------------------------------

    def set_external_wrench(self, link_name: str, force: Sequence[float],
                            torque: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Push on a link from now on, at every step, until changed.

        Args:
            link_name: a URDF link of the robot.
            force: force [N] in world axes, at the origin of the link's URDF frame.
            torque: torque [N·m] in world axes. A zero force and torque removes the wrench.

        Raises:
            SimulationError: if the link is unknown or the vectors are not three finite numbers.
        """
        self._require_open()
        self.wrenches.set(link_name, force, torque)

    def clear_external_wrenches(self) -> None:
        """Remove the external wrenches of every link."""
        self.wrenches.clear()

    # -- reading ------------------------------------------------------------------------------

    def joint_state(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and efforts of the controlled joints, in one PyBullet call.

        Efforts are what the last step applied to each joint: servo plus gravity compensation
        (not the URDF joint damping or external wrenches), the torques of a torque step; zero
        after construction or :meth:`reset` until the first step.
        """
        self._require_open()
        return self._motors.read(self.dof, self._stepped)

    def robot_joint_state(self) -> Tuple[list, np.ndarray, np.ndarray, np.ndarray]:
        """Names, positions, velocities and efforts of every movable joint (held ones last)."""
        self._require_open()
        names = self.joint_names + self.held_joint_names
        return (names, *self._motors.read(len(names), self._stepped))

    def joint_positions(self) -> np.ndarray:
        """Joint positions [rad or m], command order."""
        return self.joint_state()[0]

    def joint_velocities(self) -> np.ndarray:
        """Joint velocities [rad/s or m/s], command order."""
        return self.joint_state()[1]

    def joint_efforts(self) -> np.ndarray:
        """Efforts [N·m or N] applied in the last step, command order (see :meth:`joint_state`)."""
        return self.joint_state()[2]

    def gravity_shortfalls(self) -> List[Tuple[str, float, float]]:
        """Joints that cannot hold the robot up at the present pose within their effort.

        Returns:
            ``(joint, torque needed [N·m or N], effort limit)`` for each such joint.
        """
        self._require_open()
        return self._motors.shortfalls(self.joint_names + self.held_joint_names)

    def link_pose(self, link_name: str) -> Pose:
        """Pose of a link's URDF frame in the model's ``base_frame``, as PyBullet computes it.

        Raises:
            SimulationError: if the robot has no such link.
        """
        self._require_open()
        return self._robot.pose(link_name)

    def tip_pose(self) -> Pose:
        """Pose of the model's ``tip_frame`` in ``base_frame`` (see :meth:`link_pose`)."""
        return self.link_pose(self.model.tip_frame)

    # -- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Disconnect from PyBullet and delete the temporary URDF file; safe to call twice."""
        if self._client is not None:
            self._client = None
            self._finalizer()  # runs loading.release once

    def __enter__(self) -> 'ArmSimulation':
        """Return the simulation itself, for ``with ArmSimulation(model) as sim:``."""
        return self

    def __exit__(self, *exc_info) -> None:
        """Close the simulation."""
        self.close()
