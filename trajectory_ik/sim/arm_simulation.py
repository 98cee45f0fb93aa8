"""PyBullet simulation of a serial arm driven by joint velocity commands (the ``arm_sim`` core).

:class:`ArmSimulation` loads the URDF of a :class:`~..core.robot_model.RobotModel` into a
physics client of its own (never PyBullet's global default client), with a fixed base and an
explicit time step, and steps it in velocity mode: each controlled joint has a velocity motor
whose target is the command (clipped to the URDF velocity limit) and whose largest torque is the
URDF effort limit. That is the interface of ros2_control's JointGroupVelocityController.

Physics settings chosen here, and why:

* PyBullet integrates semi-implicitly, ``q_{n+1} = q_n + Δt·v_{n+1}``; with a motor strong enough
  to reach its target velocity in one step, ``q_{n+1} = q_n + Δt·ω`` exactly (the note's
  footnote *1). For that to hold to machine precision the constraint solver must actually run
  its iterations: PyBullet's default ``solverResidualThreshold`` (1e-7) stops it early and
  leaves a velocity error of about 1e-4 rad/s under gravity, so it is set to 0 here and
  ``solver_iterations`` alone decides the accuracy (the note's §7.2 is about that number).
* Links without ``<inertial>`` get PyBullet's default of 1 kg with unit inertia; here they get
  none (links on fixed joints) or a negligible one (links on movable joints, so that the
  articulated inertia stays invertible), as the URDF means and as Pinocchio models them.
* ``solver='direct'`` switches to PyBullet's MLCP solver with Dantzig pivoting, which solves
  each step's motors and constraints exactly (no iteration count; as fast here). How well the
  default iterative solver converges in 50 iterations depends on the pose: on the bundled arm7
  it is exact to 1e-11 rad/s at one pose and off by 2e-3 rad/s at another.
* Linear and angular damping are 0 (PyBullet's default 0.04 is not physics); joint damping and
  the joint-limit constraints from the URDF stay as PyBullet reads them.
* PyBullet clamps joint speeds at ``maxJointVelocity`` (100 rad/s by default); it is raised well
  above every URDF velocity limit so that the URDF limits, not the clamp, decide.

Joint position limits: PyBullet adds a joint-limit constraint for every revolute or prismatic
joint with ``lower <= upper`` and the solver enforces it like any other constraint (as far as
its iterations allow). A joint driven into its limit stops there while its velocity motor keeps
pushing at the effort limit, which shows in :meth:`ArmSimulation.joint_efforts`. Nothing here
clamps positions or commands beyond that; keeping the arm inside its limits is the controller's
job.

Precision: PyBullet reports link poses in single precision (errors of about 1e-7 m and rad);
joint positions and velocities are double precision.

Besides velocity mode, :meth:`ArmSimulation.step_torque` applies joint torques directly (the
velocity motors are switched off for that step, torques clipped to the effort limits), and
:meth:`ArmSimulation.step_pliant` runs the note's §7 pliant tracking (see :mod:`.pliant`): soft
joints plus an offset torque found by a test simulation in a second, robot-only client.

Movable joints that are not controlled (fingers, or chain joints left out of ``joints``) are set
to 0 on reset, where :class:`RobotModel` assumes them, and held there by a stiff position motor
(target 0, at most their URDF effort).

Units: metres, radians, seconds, kilograms, newtons. Vectors are in command order, the order of
:attr:`ArmSimulation.joint_names`. Poses are ``(position (3,), quaternion (x, y, z, w))`` of
URDF link frames expressed in the model's ``base_frame``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import os
import tempfile
from typing import Dict, Optional, Sequence, Tuple
import weakref

import numpy as np
import pybullet as p

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.errors import MeshError
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.sim.meshes import prepare_for_pybullet

#: Motor torque [N·m] or force [N] used for joints whose URDF gives no effort limit.
DEFAULT_MAX_EFFORT = 1e4
#: Smallest joint speed clamp [rad/s or m/s] handed to PyBullet's ``maxJointVelocity``.
MIN_JOINT_VELOCITY_CLAMP = 1000.0
#: Mass [kg] and principal inertia [kg·m²] given to massless links on movable joints.
NEGLIGIBLE_MASS = 1e-6
NEGLIGIBLE_INERTIA = 1e-9

_SINGLE_DOF_TYPES = (p.JOINT_REVOLUTE, p.JOINT_PRISMATIC)
#: The ``solver`` choices and the PyBullet constraint solvers behind them.
SOLVERS = {'iterative': p.CONSTRAINT_SOLVER_LCP_SI, 'direct': p.CONSTRAINT_SOLVER_LCP_DANTZIG}

Pose = Tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class JointSnapshot:
    """Positions and velocities of every movable joint: the whole state of a fixed-base arm.

    Attributes:
        positions, velocities: of the controlled joints, command order [rad, rad/s or m, m/s].
        held_positions, held_velocities: of the movable joints that are not controlled (held
            at 0), in PyBullet's joint order.
    """

    positions: np.ndarray
    velocities: np.ndarray
    held_positions: tuple = ()
    held_velocities: tuple = ()


# -- quaternion algebra (x, y, z, w) on plain floats: in double precision (pybullet's
# multiplyTransforms and invertTransform work in single precision) and without the overhead
# numpy has on 3-vectors.


def _quat_multiply(a: Sequence[float], b: Sequence[float]) -> tuple:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def _quat_conjugate(q: Sequence[float]) -> tuple:
    return (-q[0], -q[1], -q[2], q[3])


def _quat_rotate(q: Sequence[float], v: Sequence[float]) -> tuple:
    """Rotate the vector ``v`` by the unit quaternion ``q``: v + 2w(u×v) + 2u×(u×v)."""
    x, y, z, w = q
    vx, vy, vz = v
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty,
            vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


def _relative_pose(base: tuple, pose: tuple) -> Pose:
    """``pose`` (world) expressed in the frame ``base`` (world), as numpy arrays."""
    inverse = _quat_conjugate(base[1])
    offset = (pose[0][0] - base[0][0], pose[0][1] - base[0][1], pose[0][2] - base[0][2])
    return (np.array(_quat_rotate(inverse, offset)),
            np.array(_quat_multiply(inverse, pose[1])))


# -- the simulation ---------------------------------------------------------------------------


def _release(client: int, urdf_file: str) -> None:
    """Disconnect a physics client and delete its temporary URDF file, ignoring failures."""
    try:
        p.disconnect(physicsClientId=client)
    except p.error:  # already disconnected (e.g. the GUI window was closed)
        pass
    try:
        os.remove(urdf_file)
    except OSError:
        pass


def _vector3(value, what: str) -> np.ndarray:
    try:
        vector = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise SimulationError(f'{what} must be three numbers, got {value!r}') from None
    if vector.shape != (3,) or not np.all(np.isfinite(vector)):
        raise SimulationError(f'{what} must be three finite numbers, got {value!r}')
    return vector


def _solver_iterations(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise SimulationError(f'solver_iterations must be an integer >= 1, got {n!r}')
    return int(n)


class ArmSimulation:
    """A robot arm in PyBullet, stepped with joint velocity commands.

    Args:
        model: the arm; its URDF, controlled joints, limits, base and tip frames are used.
        time_step: physics step Δt [s], > 0.
        gravity: gravity [m/s²] in the world frame (the URDF root link's frame).
        solver_iterations: constraint-solver iterations per step (PyBullet's
            ``numSolverIterations``); every step runs exactly this many.
        solver: ``'iterative'`` (PyBullet's default sequential-impulse solver, whose accuracy
            ``solver_iterations`` sets) or ``'direct'`` (MLCP with Dantzig pivoting: exact, and
            ``solver_iterations`` does not matter).
        gui: open PyBullet's GUI instead of a headless (DIRECT) client.
        initial_positions: joint positions [rad or m] in command order for construction and
            :meth:`reset`; default: the bundled arm's ready pose, else the middle of the joint
            ranges. Must be finite and within the joint limits.
        urdf_directory: directory of the original URDF file, against which relative mesh
            filenames are resolved (default: the current working directory).
        mesh_cache_dir: where meshes PyBullet cannot read as they are (COLLADA, ASCII STL,
            PLY, glTF...) are kept once converted to OBJ (default:
            :func:`.meshes.default_cache_dir`); see :func:`.meshes.prepare_for_pybullet`.

    Attributes:
        model: the :class:`RobotModel` given.
        joint_names: controlled joints, in command order (``model.joint_names``).
        link_names: every link PyBullet knows, root first.
        initial_positions: the positions :meth:`reset` returns to by default.
        urdf_directory, mesh_cache_dir: as given (a second simulation of the same model,
            such as pliant mode's test simulation, is made with the same).
        time: simulated time [s] since construction or the last :meth:`reset`.
        steps: physics steps since construction or the last :meth:`reset`.

    Raises:
        SimulationError: on invalid options, or if PyBullet cannot load the URDF (a mesh that
            is missing or cannot be converted, a package not in the ament index: one
            sentence naming the mesh, its link and its package).
    """

    def __init__(self, model: RobotModel, *, time_step: float = 0.001,
                 gravity: Sequence[float] = (0.0, 0.0, -9.81), solver_iterations: int = 50,
                 solver: str = 'iterative', gui: bool = False,
                 initial_positions: Optional[Sequence[float]] = None,
                 urdf_directory: Optional[str] = None, mesh_cache_dir: Optional[str] = None):
        self._client: Optional[int] = None
        self.urdf_directory = urdf_directory
        self.mesh_cache_dir = mesh_cache_dir
        self.model = model
        self.joint_names = list(model.joint_names)
        self.dof = len(self.joint_names)
        try:
            time_step = float(time_step)
        except (TypeError, ValueError):
            raise SimulationError(f'time_step must be a number, got {time_step!r}') from None
        if not (math.isfinite(time_step) and time_step > 0.0):
            raise SimulationError(f'time_step must be a finite number > 0 s, got {time_step}')
        self._time_step = time_step
        self._gravity = _vector3(gravity, 'gravity')
        self._solver_iterations = _solver_iterations(solver_iterations)
        if solver not in SOLVERS:
            raise SimulationError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        self._solver = solver
        if initial_positions is None:
            initial_positions = bundled.ready_pose(model.robot_name, model.dof)
            if initial_positions is None:
                initial_positions = model.middle_of_range()
        self.initial_positions = self._checked_positions(initial_positions, 'initial_positions')
        self.time = 0.0
        self.steps = 0
        self._wrenches: Dict[int, Tuple[list, list]] = {}  # link index -> (force, torque)
        self._stepped = False
        self._zeros = np.zeros(self.dof)
        self._torque_mode = False      # velocity motors switched off (torque stepping)
        self._applied_torque: Optional[np.ndarray] = None   # of the last torque step
        self._pliant = None            # the PliantDrive of step_pliant, made on first use

        try:
            urdf_xml = prepare_for_pybullet(model.urdf_xml, urdf_directory, mesh_cache_dir)
        except MeshError as exc:
            raise SimulationError(str(exc)) from None
        try:
            client = p.connect(p.GUI if gui else p.DIRECT)
        except p.error:
            client = -1
        if client < 0:
            raise SimulationError('cannot connect to a PyBullet '
                                  + ('GUI (is a display available?)' if gui else 'server'))
        self._client = client
        handle, urdf_file = tempfile.mkstemp(prefix='trajectory_ik_', suffix='.urdf')
        # Released by close(), or when the simulation is garbage or the interpreter exits.
        self._finalizer = weakref.finalize(self, _release, client, urdf_file)
        try:
            with os.fdopen(handle, 'w', encoding='utf-8') as stream:
                stream.write(urdf_xml)
            self._load(urdf_file)
        except BaseException:
            self.close()
            raise
        self.reset()

    # -- construction -------------------------------------------------------------------------

    def _load(self, urdf_file: str) -> None:
        client = self._client
        p.resetSimulation(physicsClientId=client)
        p.setTimeStep(self._time_step, physicsClientId=client)
        p.setPhysicsEngineParameter(fixedTimeStep=self._time_step, numSubSteps=0,
                                    numSolverIterations=self._solver_iterations,
                                    solverResidualThreshold=0.0,
                                    constraintSolverType=SOLVERS[self._solver],
                                    physicsClientId=client)
        p.setGravity(*self._gravity, physicsClientId=client)

        try:
            body = p.loadURDF(urdf_file, basePosition=(0.0, 0.0, 0.0),
                              baseOrientation=(0.0, 0.0, 0.0, 1.0), useFixedBase=True,
                              flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
        except p.error as exc:
            raise SimulationError(f'PyBullet cannot load the URDF of '
                                  f"'{self.model.robot_name}': {exc}") from None
        self._body = body

        # Names <-> PyBullet indices. Link i is the child of joint i; the root link is -1.
        root_name = p.getBodyInfo(body, physicsClientId=client)[0].decode()
        self._link_index = {root_name: -1}
        self.link_names = [root_name]
        joint_index, joint_type, parent_type = {}, {}, {-1: None}
        for i in range(p.getNumJoints(body, physicsClientId=client)):
            info = p.getJointInfo(body, i, physicsClientId=client)
            name, link = info[1].decode(), info[12].decode()
            joint_index[name] = i
            joint_type[i] = info[2]
            parent_type[i] = info[2]
            self._link_index[link] = i
            self.link_names.append(link)
        missing = [name for name in self.joint_names if name not in joint_index]
        if missing:
            raise SimulationError(f'PyBullet did not load the joints {missing}')
        self._controlled = [joint_index[name] for name in self.joint_names]
        self._held = [i for i, kind in joint_type.items()
                      if kind in _SINGLE_DOF_TYPES and i not in self._controlled]
        self._held_forces = []
        for i in self._held:
            force = p.getJointInfo(body, i, physicsClientId=client)[10]
            self._held_forces.append(force if force > 0.0 else DEFAULT_MAX_EFFORT)

        # URDF joint damping: PyBullet applies it explicitly, τ = −d·v_n, at every step.
        self._joint_damping = np.array([p.getJointInfo(body, i, physicsClientId=client)[6]
                                        for i in self._controlled])

        limits = self.model.limits
        self._velocity_limit = limits.velocity.copy()
        self._max_force = np.where(np.isfinite(limits.effort), limits.effort,
                                   DEFAULT_MAX_EFFORT).tolist()
        self._effort_limit = np.array(self._max_force)
        finite = limits.velocity[np.isfinite(limits.velocity)]
        clamp = max(MIN_JOINT_VELOCITY_CLAMP, 10.0 * float(finite.max()) if finite.size else 0.0)

        massless = {link.name for link in self.model.urdf.robot.links
                    if link.inertial is None or link.inertial.mass is None
                    or link.inertial.mass <= 0.0}
        for name, i in self._link_index.items():
            p.changeDynamics(body, i, linearDamping=0.0, angularDamping=0.0,
                             maxJointVelocity=clamp, physicsClientId=client)
            if i >= 0 and name in massless:
                if parent_type[i] == p.JOINT_FIXED:
                    p.changeDynamics(body, i, mass=0.0, localInertiaDiagonal=(0.0, 0.0, 0.0),
                                     physicsClientId=client)
                else:
                    p.changeDynamics(body, i, mass=NEGLIGIBLE_MASS,
                                     localInertiaDiagonal=(NEGLIGIBLE_INERTIA,) * 3,
                                     physicsClientId=client)

        # The root link frame in the world: PyBullet reports the base's inertial frame.
        com_position, com_orientation = p.getBasePositionAndOrientation(
            body, physicsClientId=client)
        info = p.getDynamicsInfo(body, -1, physicsClientId=client)
        inertial_position, inertial_orientation = info[3], info[4]
        rotation = _quat_multiply(com_orientation, _quat_conjugate(inertial_orientation))
        shift = _quat_rotate(rotation, inertial_position)
        self._root_pose = (tuple(c - s for c, s in zip(com_position, shift)), rotation)
        if self.model.base_frame not in self._link_index:
            raise SimulationError(f"base_frame '{self.model.base_frame}' is not a link "
                                  'PyBullet loaded')
        self._base_index = self._link_index[self.model.base_frame]

    def _checked_positions(self, positions, what: str) -> np.ndarray:
        try:
            q = np.array(positions, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise SimulationError(f'{what} must be a list of numbers, got {positions!r}') from None
        if q.shape != (self.dof,):
            raise SimulationError(f'{what} has {q.size} values but the arm has {self.dof} '
                                  f'joints ({", ".join(self.joint_names)})')
        bad = [name for name, value in zip(self.joint_names, q) if not math.isfinite(value)]
        if bad:
            raise SimulationError(f'{what} must be finite, but is not for {", ".join(bad)}')
        limits = self.model.limits
        outside = ~limits.contains(q, tolerance=1e-9)
        if np.any(outside):
            i = int(np.flatnonzero(outside)[0])
            raise SimulationError(
                f"{what} puts joint '{self.joint_names[i]}' at {q[i]:.6g}, outside its limits "
                f'[{limits.lower[i]:.6g}, {limits.upper[i]:.6g}]')
        return q

    def _require_open(self) -> int:
        if self._client is None:
            raise SimulationError('the simulation has been closed')
        return self._client

    # -- properties ---------------------------------------------------------------------------

    @property
    def time_step(self) -> float:
        """Physics step Δt [s]."""
        return self._time_step

    @property
    def gravity(self) -> np.ndarray:
        """Gravity [m/s²] in the world frame (a copy)."""
        return self._gravity.copy()

    @property
    def solver_iterations(self) -> int:
        """Constraint-solver iterations per step."""
        return self._solver_iterations

    @property
    def solver(self) -> str:
        """The constraint solver: ``'iterative'`` or ``'direct'``."""
        return self._solver

    @property
    def effort_limits(self) -> np.ndarray:
        """Largest motor torque [N·m] or force [N] per joint (a copy).

        The URDF effort limit, or :data:`DEFAULT_MAX_EFFORT` where it gives none.
        """
        return self._effort_limit.copy()

    @property
    def joint_damping(self) -> np.ndarray:
        """URDF joint damping [N·m·s/rad] per joint, as PyBullet applies it (τ = −d·v, a copy)."""
        return self._joint_damping.copy()

    @property
    def client(self) -> int:
        """The PyBullet physics client id (for advanced use such as saveState)."""
        return self._require_open()

    @property
    def body(self) -> int:
        """The PyBullet body id of the arm."""
        self._require_open()
        return self._body

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has been called."""
        return self._client is None

    # -- driving ------------------------------------------------------------------------------

    def reset(self, positions: Optional[Sequence[float]] = None) -> None:
        """Put the arm at rest at ``positions`` and restart the clock.

        Args:
            positions: joint positions [rad or m], command order; default
                :attr:`initial_positions`. Uncontrolled movable joints go to 0.

        Velocities become zero, :attr:`time` and :attr:`steps` zero, and every joint is held
        (zero velocity target) until the next :meth:`step`. External wrenches stay in force.

        Raises:
            SimulationError: if ``positions`` has the wrong length, is not finite, or is outside
                the joint limits.
        """
        client = self._require_open()
        q = (self.initial_positions if positions is None
             else self._checked_positions(positions, 'reset positions'))
        for index, value in zip(self._controlled, q):
            p.resetJointState(self._body, index, float(value), 0.0, physicsClientId=client)
        for index in self._held:
            p.resetJointState(self._body, index, 0.0, 0.0, physicsClientId=client)
        p.setJointMotorControlArray(self._body, self._controlled, p.VELOCITY_CONTROL,
                                    targetVelocities=[0.0] * self.dof, forces=self._max_force,
                                    physicsClientId=client)
        if self._held:
            # A position motor that corrects the whole error in one step: a velocity motor
            # with target 0 would let the joint creep by the solver's residual (~1e-5 rad/s).
            count = len(self._held)
            p.setJointMotorControlArray(self._body, self._held, p.POSITION_CONTROL,
                                        targetPositions=[0.0] * count,
                                        targetVelocities=[0.0] * count,
                                        positionGains=[1.0] * count, velocityGains=[1.0] * count,
                                        forces=self._held_forces, physicsClientId=client)
        self.time = 0.0
        self.steps = 0
        self._stepped = False
        self._torque_mode = False
        self._applied_torque = None
        if self._pliant is not None:
            self._pliant.restart()

    def step(self, velocity_command: Optional[Sequence[float]] = None) -> None:
        """Advance the physics by one :attr:`time_step` in velocity mode.

        Args:
            velocity_command: target joint velocities ω [rad/s or m/s], command order; each is
                clipped to its URDF velocity limit, and the motors apply at most the URDF
                effort limits. None (or omitted) holds the arm still (ω = 0).

        The external wrenches set by :meth:`set_external_wrench` act during the step.

        Raises:
            SimulationError: if the command has the wrong length or a non-finite entry (nothing
                is stepped then; sanitising commands is the caller's job).
        """
        client = self._require_open()
        if velocity_command is None:
            omega = [0.0] * self.dof
        else:
            try:
                command = np.asarray(velocity_command, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise SimulationError('the velocity command must be a list of numbers, got '
                                      f'{velocity_command!r}') from None
            if command.shape != (self.dof,):
                raise SimulationError(
                    f'the velocity command has {command.size} values but the arm has '
                    f'{self.dof} joints ({", ".join(self.joint_names)})')
            if not np.all(np.isfinite(command)):
                raise SimulationError('the velocity command has non-finite values: '
                                      f'{command.tolist()}')
            # (np.clip's result, without its wrapper: this runs every step)
            omega = np.minimum(np.maximum(command, -self._velocity_limit),
                               self._velocity_limit).tolist()
        p.setJointMotorControlArray(self._body, self._controlled, p.VELOCITY_CONTROL,
                                    targetVelocities=omega, forces=self._max_force,
                                    physicsClientId=client)
        self._torque_mode = False
        self._applied_torque = None
        self._advance(client)

    def _advance(self, client: int) -> None:
        """Apply the external wrenches, step the physics once and count the step."""
        for index, (force, torque) in self._wrenches.items():
            # PyBullet clears external forces after every step: apply them again each time.
            origin = self._world_pose(index)[0]
            p.applyExternalForce(self._body, index, force, origin, p.WORLD_FRAME,
                                 physicsClientId=client)
            p.applyExternalTorque(self._body, index, torque, p.WORLD_FRAME,
                                  physicsClientId=client)
        p.stepSimulation(physicsClientId=client)
        self.steps += 1
        self.time = self.steps * self._time_step
        self._stepped = True

    def _vector(self, values, what: str) -> np.ndarray:
        """``values`` as ``dof`` finite floats, or a :class:`SimulationError` saying why not."""
        try:
            vector = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise SimulationError(f'{what} must be a list of numbers, got {values!r}') from None
        if vector.shape != (self.dof,):
            raise SimulationError(f'{what} has {vector.size} values but the arm has {self.dof} '
                                  f'joints ({", ".join(self.joint_names)})')
        # 0·x is 0 for every finite x and NaN for ±inf and NaN: one cheap dot product.
        if not math.isfinite(vector.dot(self._zeros)):
            raise SimulationError(f'{what} has non-finite values: {vector.tolist()}')
        return vector

    def step_torque(self, torques: Sequence[float]) -> np.ndarray:
        """Advance the physics by one :attr:`time_step` applying joint torques directly.

        Args:
            torques: joint torques [N·m] or forces [N], command order; each is clipped to
                ±:attr:`effort_limits`.

        The velocity motors of the controlled joints are off during the step (PyBullet's
        ``TORQUE_CONTROL`` after disabling them with force 0); the next :meth:`step` switches
        them on again. External wrenches act; URDF joint damping and the joint-limit
        constraints act as in velocity mode. :meth:`joint_efforts` then reports the clipped
        torques.

        Returns:
            The torques applied (clipped), command order.

        Raises:
            SimulationError: if ``torques`` has the wrong length or a non-finite entry (nothing
                is stepped then).
        """
        client = self._require_open()
        tau = np.clip(self._vector(torques, 'the torque command'), -self._effort_limit,
                      self._effort_limit)
        self._torque_step(client, tau)
        return tau.copy()

    def _torque_step(self, client: int, tau: np.ndarray) -> None:
        """:meth:`step_torque` with torques already checked and clipped."""
        if not self._torque_mode:
            p.setJointMotorControlArray(self._body, self._controlled, p.VELOCITY_CONTROL,
                                        targetVelocities=[0.0] * self.dof,
                                        forces=[0.0] * self.dof, physicsClientId=client)
            self._torque_mode = True
        p.setJointMotorControlArray(self._body, self._controlled, p.TORQUE_CONTROL,
                                    forces=tau.tolist(), physicsClientId=client)
        self._applied_torque = tau
        self._advance(client)

    def step_drive(self, target_velocities: Sequence[float],
                   base_torques: Optional[Sequence[float]] = None) -> np.ndarray:
        """One *test* step: the joints driven rigidly at ``target_velocities``; the torques.

        The rigid drive of a pliant test simulation (see :mod:`.pliant`): velocity motors
        whose largest torque is :attr:`effort_limits`, targets *not* clipped to the velocity
        limits, and *no* external wrenches. The physics advances, but :attr:`time` and
        :attr:`steps` do not (roll the state back with :meth:`restore`, or use a simulation
        kept for testing only).

        Args:
            target_velocities: the drive's target v* [rad/s], command order.
            base_torques: joint torques applied besides the motors (clipped to
                ±:attr:`effort_limits`), e.g. a guess of the result: the motors then supply only
                the rest, and the solver's error shrinks in proportion (a warm start).

        Returns:
            The joint torques [N·m] the drive needed: the base torques plus PyBullet's applied
            motor torques, command order; only as exact as :attr:`solver_iterations` allow.

        Raises:
            SimulationError: on the wrong length or non-finite values.
        """
        client = self._require_open()
        targets = self._vector(target_velocities, 'the drive velocity').tolist()
        base = None
        if base_torques is not None:
            base = np.clip(self._vector(base_torques, 'the base torques'), -self._effort_limit,
                           self._effort_limit)
        return self._drive_step(client, targets, base)

    def _drive_step(self, client: int, targets: list,
                    base: Optional[np.ndarray] = None) -> np.ndarray:
        """:meth:`step_drive` with its arguments already checked (and clipped)."""
        if base is not None:
            p.setJointMotorControlArray(self._body, self._controlled, p.TORQUE_CONTROL,
                                        forces=base.tolist(), physicsClientId=client)
        p.setJointMotorControlArray(self._body, self._controlled, p.VELOCITY_CONTROL,
                                    targetVelocities=targets, forces=self._max_force,
                                    physicsClientId=client)
        self._torque_mode = False
        p.stepSimulation(physicsClientId=client)
        motors = np.array([state[3] for state in self._joint_states()])
        return motors if base is None else base + motors

    def snapshot(self) -> JointSnapshot:
        """Positions and velocities of every movable joint (see :meth:`restore`)."""
        client = self._require_open()
        states = self._joint_states()
        held = (p.getJointStates(self._body, self._held, physicsClientId=client)
                if self._held else [])
        return JointSnapshot(np.array([state[0] for state in states]),
                             np.array([state[1] for state in states]),
                             tuple(state[0] for state in held), tuple(state[1] for state in held))

    def restore(self, snapshot: JointSnapshot) -> None:
        """Put every movable joint at the positions and velocities of ``snapshot``.

        The snapshot may come from another simulation of the same model (that is how a
        pliant test simulation is synchronised). :attr:`time`, :attr:`steps`, the motors and
        the external wrenches are unchanged. No limit checks: the values are taken as they are.

        Raises:
            SimulationError: if the snapshot does not fit this arm.
        """
        client = self._require_open()
        if (len(snapshot.positions) != self.dof or len(snapshot.velocities) != self.dof
                or len(snapshot.held_positions) != len(self._held)
                or len(snapshot.held_velocities) != len(self._held)):
            raise SimulationError('the snapshot does not fit this arm')
        positions = list(snapshot.positions) + list(snapshot.held_positions)
        velocities = list(snapshot.velocities) + list(snapshot.held_velocities)
        self._set_states(client, [[float(x)] for x in positions],
                         [[float(x)] for x in velocities])

    def _set_states(self, client: int, positions: list, velocities: list) -> None:
        """Reset the controlled then the held joints to ``[[q], ...]``, ``[[v], ...]``."""
        p.resetJointStatesMultiDof(self._body, self._controlled + self._held, positions,
                                   velocities, physicsClientId=client)

    def _raw_states(self, client: int) -> Tuple[list, list]:
        """``([[q], ...], [[v], ...])`` of the controlled then the held joints (for syncing)."""
        states = p.getJointStates(self._body, self._controlled + self._held,
                                  physicsClientId=client)
        return [[state[0]] for state in states], [[state[1]] for state in states]

    def step_pliant(self, theta_target: Sequence[float], omega_target: Sequence[float], *,
                    stiffness=50.0, damping=20.0, offset_source: str = 'test_simulation',
                    test_iterations: int = 100, acceleration: Optional[Sequence[float]] = None):
        """One pliant step toward the virtual trajectory (θ, ω) with soft joints (§7).

        A convenience around :class:`.pliant.PliantDrive` (one is made on first use and kept,
        with its robot-only test client, until :meth:`close`); see there for the method.

        Args:
            theta_target: θ_{n+1}, the virtual trajectory at the end of this step [rad].
            omega_target: ω_{n+1} [rad/s].
            stiffness: joint spring K [N·m/rad], one number or one per joint, ≥ 0.
            damping: joint damper D [N·m·s/rad], one number or one per joint, ≥ 0.
            offset_source: ``'test_simulation'`` or ``'inverse_dynamics'`` (Pinocchio RNEA).
            test_iterations: solver iterations of the test simulation (≥ 1).
            acceleration: the virtual trajectory's acceleration over this step [rad/s²];
                default: (ω_{n+1} − ω_n)/Δt from the previous call's ω.

        Returns:
            The :class:`.pliant.PliantStep` (offset, spring-damper and applied torques).
        """
        if self._pliant is None:
            from trajectory_ik.sim.pliant_drive import PliantDrive
            self._pliant = PliantDrive(self)
        drive = self._pliant
        drive.configure(stiffness=stiffness, damping=damping, offset_source=offset_source,
                        test_iterations=test_iterations)
        return drive.step(theta_target, omega_target, acceleration=acceleration)

    def set_external_wrench(self, link_name: str, force: Sequence[float],
                            torque: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        """Push on a link from now on, at every step, until changed.

        Args:
            link_name: a URDF link of the arm.
            force: force [N] in world axes, acting at the origin of the link's URDF frame.
            torque: torque [N·m] in world axes.

        A zero force and torque removes the link's wrench.

        Raises:
            SimulationError: if the link is unknown or the vectors are not three finite numbers.
        """
        self._require_open()
        if link_name not in self._link_index:
            raise SimulationError(f"cannot apply a wrench to '{link_name}': the arm has no such "
                                  f'link (links: {", ".join(self.link_names)})')
        force = _vector3(force, 'the external force')
        torque = _vector3(torque, 'the external torque')
        index = self._link_index[link_name]
        if not force.any() and not torque.any():
            self._wrenches.pop(index, None)
        else:
            self._wrenches[index] = (force.tolist(), torque.tolist())

    def external_wrenches(self) -> Dict[str, Tuple[np.ndarray, np.ndarray]]:
        """The wrenches in force, by link name: ``(force, torque)`` in ``base_frame`` axes.

        (:meth:`set_external_wrench` takes them in world axes, the URDF root link's; the two
        differ only when ``base_frame`` is not the root.)
        """
        self._require_open()
        if not self._wrenches:
            return {}
        rotation = self._world_pose(self._base_index)[1]
        inverse = _quat_conjugate(rotation)
        names = {index: name for name, index in self._link_index.items()}
        return {names[index]: (np.array(_quat_rotate(inverse, force)),
                               np.array(_quat_rotate(inverse, torque)))
                for index, (force, torque) in self._wrenches.items()}

    def gravity_in_base(self) -> np.ndarray:
        """Gravity [m/s²] in ``base_frame`` axes, as Pinocchio's model of the chain needs it.

        Equal to :attr:`gravity` when the base is the URDF root.
        """
        self._require_open()
        rotation = self._world_pose(self._base_index)[1]
        return np.array(_quat_rotate(_quat_conjugate(rotation), self._gravity))

    def clear_external_wrenches(self) -> None:
        """Remove the external wrenches of every link."""
        self._wrenches.clear()

    def set_solver_iterations(self, n: int) -> None:
        """Set the constraint-solver iterations per step (an integer >= 1).

        Raises:
            SimulationError: if ``n`` is not an integer >= 1.
        """
        client = self._require_open()
        self._solver_iterations = _solver_iterations(n)
        p.setPhysicsEngineParameter(numSolverIterations=self._solver_iterations,
                                    physicsClientId=client)

    def set_gravity(self, gravity: Sequence[float]) -> None:
        """Set gravity [m/s²] in the world frame, from the next step on.

        Raises:
            SimulationError: if ``gravity`` is not three finite numbers.
        """
        client = self._require_open()
        self._gravity = _vector3(gravity, 'gravity')
        p.setGravity(*self._gravity, physicsClientId=client)

    # -- reading ------------------------------------------------------------------------------

    def _joint_states(self) -> list:
        return p.getJointStates(self._body, self._controlled, physicsClientId=self._client)

    def joint_positions(self) -> np.ndarray:
        """Joint positions [rad or m], command order."""
        self._require_open()
        return np.array([state[0] for state in self._joint_states()])

    def joint_velocities(self) -> np.ndarray:
        """Joint velocities [rad/s or m/s], command order."""
        self._require_open()
        return np.array([state[1] for state in self._joint_states()])

    def joint_efforts(self) -> np.ndarray:
        """Motor torques [N·m] or forces [N] applied during the last step, command order.

        Zero after construction or :meth:`reset` until the first :meth:`step`. These are the
        velocity motors' efforts only, not the URDF joint damping or external wrenches; after a
        torque (or pliant) step, the torques applied.
        """
        self._require_open()
        if not self._stepped:
            return np.zeros(self.dof)
        if self._applied_torque is not None:
            return self._applied_torque.copy()
        return np.array([state[3] for state in self._joint_states()])

    def joint_state(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and efforts together, in one PyBullet call (the cheap way).

        Returns:
            ``(positions, velocities, efforts)`` as :meth:`joint_positions`,
            :meth:`joint_velocities` and :meth:`joint_efforts` return them.
        """
        self._require_open()
        states = np.array([state[:2] + (state[3],) for state in self._joint_states()])
        if not self._stepped:
            efforts = np.zeros(self.dof)
        elif self._applied_torque is not None:
            efforts = self._applied_torque.copy()
        else:
            efforts = states[:, 2].copy()
        return states[:, 0].copy(), states[:, 1].copy(), efforts

    def _world_pose(self, index: int) -> tuple:
        if index < 0:
            return self._root_pose
        state = p.getLinkState(self._body, index, computeForwardKinematics=True,
                               physicsClientId=self._client)
        return state[4], state[5]

    def link_pose(self, link_name: str) -> Pose:
        """Pose of a link's URDF frame in the model's ``base_frame``, as PyBullet computes it.

        Returns:
            ``(position, quaternion)``: position (3,) [m] and unit quaternion (x, y, z, w).

        Raises:
            SimulationError: if the arm has no such link.
        """
        self._require_open()
        index = self._link_index.get(link_name)
        if index is None:
            raise SimulationError(f"the arm has no link '{link_name}'")
        return _relative_pose(self._world_pose(self._base_index), self._world_pose(index))

    def tip_pose(self) -> Pose:
        """Pose of the model's ``tip_frame`` in ``base_frame`` (see :meth:`link_pose`)."""
        return self.link_pose(self.model.tip_frame)

    # -- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Disconnect from PyBullet and delete the temporary URDF file; safe to call twice."""
        if self._client is not None:
            if self._pliant is not None:
                self._pliant.close()
                self._pliant = None
            self._client = None
            self._finalizer()  # runs _release once

    def __enter__(self) -> 'ArmSimulation':
        """Return the simulation itself, for ``with ArmSimulation(model) as sim:``."""
        return self

    def __exit__(self, *exc_info) -> None:
        """Close the simulation."""
        self.close()
