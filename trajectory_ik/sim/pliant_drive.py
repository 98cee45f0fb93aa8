"""Pliant tracking (the note's §7): soft joints that follow a virtual trajectory like stiff ones.

Each physics step, :class:`PliantDrive` drives the arm with soft joints (spring K, damper D
per joint) toward the virtual trajectory θ_{n+1}, ω_{n+1} of the controller, plus an *offset*
torque that a test simulation found, after Tokizaki, Tazaki, Mitake and Hasegawa, "Pliant
motion" (SIGGRAPH 2009) and Springhead's implementation of it:

1. test simulation: the arm's present state (q_n, v_n) is copied into a second PyBullet
   client that holds the robot alone (so: no contacts, no obstacles, no external wrenches),
   and one step is taken there with every joint driven rigidly (velocity motors at the
   effort limits, ``test_iterations`` solver iterations) at the drive velocity v*;
2. the torques the joints needed are the offset τ_off;
3. the real world was never touched, so there is nothing to roll back: copying the state
   with ``resetJointStatesMultiDof`` is the exact equivalent of PyBullet's
   ``saveState``/``restoreState`` around a test step in the world (where the world has no
   contacts; a test asserts bit-equal offsets), at a fraction of the cost (``saveState``
   alone takes about 1 ms on arm7);
4. real step (the arm's own client, its own ``solver_iterations``): joint torques
   τ = clip(τ_off + τ_pd, ±effort limit), with τ_pd the soft spring-damper, implicit.

The drive velocity, and why it is not simply ω_{n+1}
----------------------------------------------------
With the default ``test_drive='feedforward'`` the test drive is v* = v_n + Δt·a, where
a = (ω_{n+1} − ω_n)/Δt is the virtual trajectory's acceleration: the test step makes the arm
change its *own* velocity as the virtual trajectory changes its velocity. The offset is then
τ_off = M(q_n)·a + h(q_n, v_n) (gravity, Coriolis, URDF joint damping: whatever the physics
has) — the computed-torque feedforward, at the real state — and it holds no correction of the
arm's deviation. The soft spring-damper alone corrects the deviation, so with e = θ − q the
error obeys (as exactly as the test solver converges) ``M(q) ë + D ė + K e = −τ_ext``: a push
F deflects the arm by K⁻¹ Jᵀ F, it springs back with the gains' own time constants, and with
no push it tracks as if stiff (e stays 0).

``test_drive='velocity'`` is Springhead's sample taken literally: v* = ω_{n+1}. The offset then
also contains M (ω_{n+1} − v_n)/Δt, a one-step correction of the arm's velocity error: a
damper of M/Δt (a thousand times any soft damper at 1 kHz) that no spring-damper on top can
soften. The arm is velocity-stiff: pushed, it creeps (at Δt·M⁻¹τ_ext) instead of yielding, and
goes back toward θ only at the rate Δt·K/M. Kept for the §7.2 study and comparison.

The test solver's accuracy, and warm starting
---------------------------------------------
PyBullet's sequential-impulse solver starts every step from zero impulses, so the offset is
only as exact as ``test_iterations`` allow (the note's §7.2; the error shrinks by a constant
factor per iteration). With ``warm_start`` (the default) the test step also applies the
previous step's offset as a joint torque, and the motors find only the change: along a smooth
motion that is tiny, so a few iterations give what a hundred cold ones do.

``offset_source='inverse_dynamics'`` computes the same τ_off with Pinocchio's RNEA instead:
RNEA(q_n, v_n, (v* − v_n)/Δt) + d·v_n, with d the URDF joint damping that PyBullet applies
explicitly. It needs no iterations; it agrees with a converged test simulation to ~1e-12 N·m.
(``'none'``: the soft spring-damper alone, for comparison.)

The implicit spring-damper, and why it is stable for every gain
---------------------------------------------------------------
Over the step, with e = θ − q and s = ω − v, the offset leaves M(s_{n+1} − s_n) =
−Δt (τ_pd + τ_ext), and the integrator e_{n+1} = e_n + Δt·s_{n+1}. An explicit PD,
τ_pd = K e_n + D s_n, is forward Euler: it diverges as soon as Δt·D exceeds about twice a joint's
inertia (arm7's wrist with D = 20 N·m·s/rad: a test shows it). Here τ_pd is the spring-damper
at the *end* of the step, as an LCP with a soft joint constraint has it::

    τ_pd = K e_{n+1} + D s_{n+1} = M A⁻¹ (K e_n + G s_n + τ_ext) − τ_ext,
    A = M + Δt G,  G = D + Δt K,

with M = M(q_n) from Pinocchio (CRBA; a test checks it is PyBullet's), solved by Cholesky
(``K e_n + G s_n`` is computed as K(θ_{n+1} − q_n − Δt v*) + D(ω_{n+1} − v*), exact for
either drive), and τ_ext the joint torques Σ Jᵀ w of the external wrenches in force. That is
backward Euler for ``M ë + D ė + K e = −τ_ext``, and its energy E = ½ sᵀ M s + ½ eᵀ K e obeys,
for any symmetric M > 0, diagonal K, D ≥ 0 and any Δt,

    E_{n+1} − E_n = −Δt s_{n+1}ᵀ D s_{n+1} − ½ ΔsᵀMΔs − ½ ΔeᵀKΔe − Δt s_{n+1}ᵀ τ_ext,

so without external forces E never grows, whatever the gains in [0, ∞) (tests check it on
arm7 over K ∈ [0, 1e5] N·m/rad, D ∈ [0, 1e4] N·m·s/rad), and with them the arm is passive;
at rest under a push, K e = −τ_ext exactly (the static compliance is K⁻¹, a test checks
J K⁻¹ Jᵀ F). What the proof leaves out: M(q) changes along the motion (a second-order term
½ sᵀ(M_{n+1} − M_n)s), the offset is only as exact as the test iterations, the torque clip,
and contacts: PyBullet solves them in the real step after τ_pd is fixed, so against an
obstacle τ_pd acts explicitly (stable, but a light joint is less stiff against a contact by
the factor M/(M + Δt G)).

Torques never exceed the URDF effort limits: τ_off + τ_pd is clipped to ±effort per joint
(:attr:`PliantStep.saturated` says where). Velocity limits are not enforced in torque mode;
the controller's virtual trajectory respects them.

Units: radians, seconds, newton-metres. Vectors are in command order.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Union

import numpy as np
import pinocchio as pin
import pybullet as p

from trajectory_ik.core.errors import SimulationError
from trajectory_ik.core.tracking_controller import TrackingController
from trajectory_ik.sim.arm_simulation import ArmSimulation
from trajectory_ik.sim.lockstep_harness import TrackingRecord

#: Where the offset torque comes from (``'none'``: the soft spring-damper alone, to compare).
OFFSET_SOURCES = ('test_simulation', 'inverse_dynamics', 'none')
#: How the test simulation drives the joints (see the module docstring).
TEST_DRIVES = ('feedforward', 'velocity')
#: How the test step is rolled back: a robot-only second client, or save/restore in the world.
TEST_METHODS = ('test_client', 'save_restore')

Gain = Union[float, Sequence[float]]


def _gains(value, dof: int, what: str) -> np.ndarray:
    """One gain per joint from a number or a list of ``dof`` numbers, each finite and ≥ 0."""
    if isinstance(value, (bool, str)):
        raise SimulationError(f'{what} must be a number or {dof} numbers, got {value!r}')
    try:
        gains = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SimulationError(f'{what} must be a number or {dof} numbers, got {value!r}') from None
    if gains.ndim == 0:
        gains = np.full(dof, float(gains))
    if gains.shape != (dof,):
        raise SimulationError(f'{what} needs one number or {dof} (one per joint), '
                              f'got {gains.size}')
    if not np.all(np.isfinite(gains)) or np.any(gains < 0.0):
        raise SimulationError(f'{what} must be finite and >= 0, got {gains.tolist()}')
    return gains


def _iterations(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise SimulationError(f'test_iterations must be an integer >= 1, got {n!r}')
    return int(n)


def _choice(value, choices, what: str) -> str:
    if value not in choices:
        raise SimulationError(f"{what} must be one of {', '.join(choices)}, got {value!r}")
    return value


@dataclass
class PliantStep:
    """What one pliant step applied, command order.

    Attributes:
        offset: τ_off, the offset torque of the test simulation or RNEA [N·m].
        spring_damper: τ_pd, the implicit soft spring-damper torque [N·m].
        torque: the torque applied, clip(τ_off + τ_pd) [N·m].
        saturated: per joint, whether the clip to the effort limit acted.
        drive_velocity: v*, the test drive's target velocity [rad/s].
    """

    offset: np.ndarray
    spring_damper: np.ndarray
    torque: np.ndarray
    saturated: np.ndarray
    drive_velocity: np.ndarray


class PliantDrive:
    """Pliant tracking of a virtual trajectory for one :class:`ArmSimulation`.

    Args:
        sim: the arm (the "real" world). The drive makes its own robot-only PyBullet client
            for the test simulation (same URDF, time step, gravity and solver type).
        stiffness: joint spring K [N·m/rad]: one number, or one per joint; ≥ 0.
        damping: joint damper D [N·m·s/rad]: one number, or one per joint; ≥ 0.
        offset_source: ``'test_simulation'`` or ``'inverse_dynamics'``.
        test_iterations: solver iterations of the test simulation (≥ 1).
        test_drive: ``'feedforward'`` (default) or ``'velocity'`` (see the module docstring).
        test_method: ``'test_client'`` (default, fast) or ``'save_restore'`` (PyBullet's
            ``saveState``/``restoreState`` around a test step in the world itself: slow, and it
            sees the world's contacts; the reference the fast way is tested against).

    Raises:
        SimulationError: on invalid options.
    """

    def __init__(self, sim: ArmSimulation, *, stiffness: Gain = 50.0, damping: Gain = 20.0,
                 offset_source: str = 'test_simulation', test_iterations: int = 100,
                 warm_start: bool = True, test_drive: str = 'feedforward',
                 test_method: str = 'test_client'):
        self.sim = sim
        self.model = sim.model
        self.dof = sim.dof
        self._dt = sim.time_step
        self._test: Optional[ArmSimulation] = None
        self._test_drive = _choice(test_drive, TEST_DRIVES, 'test_drive')
        self._test_method = _choice(test_method, TEST_METHODS, 'test_method')
        self.stiffness = np.zeros(self.dof)
        self.damping = np.zeros(self.dof)
        self.offset_source = OFFSET_SOURCES[0]
        self.test_iterations = 100
        self.warm_start = True
        self.configure(stiffness=stiffness, damping=damping, offset_source=offset_source,
                       test_iterations=test_iterations, warm_start=warm_start)
        # Command order -> Pinocchio order, for the mass matrix and RNEA. Two private copies of
        # the Pinocchio model: one for RNEA and M(q), one whose armature holds Δt·G, so that
        # CRBA and a Cholesky factorisation give (M + Δt·G)⁻¹ in about 2 µs.
        pin_model = self.model.model
        names = [pin_model.names[i] for i in range(1, pin_model.njoints)]
        self._pin_index = np.array([names.index(name) for name in sim.joint_names])
        self._identity_order = bool(np.array_equal(self._pin_index, np.arange(self.dof)))
        self._id_model = pin.Model(pin_model)
        self._id_model.armature = np.zeros(self._id_model.nv)   # PyBullet has no armature
        self._id_data = self._id_model.createData()
        self._pd_model = pin.Model(self._id_model)
        self._pd_data = self._pd_model.createData()
        self._test_gravity = None
        self._damping_urdf = sim.joint_damping
        self._limits = self.model.limits
        self._effort = sim.effort_limits
        self._last_omega: Optional[np.ndarray] = None
        self._last_offset: Optional[np.ndarray] = None    # the warm start of the next test

    # -- settings -------------------------------------------------------------------------------

    def configure(self, *, stiffness: Optional[Gain] = None, damping: Optional[Gain] = None,
                  offset_source: Optional[str] = None,
                  test_iterations: Optional[int] = None,
                  warm_start: Optional[bool] = None) -> None:
        """Change any of the run-time settings (between steps); None keeps a setting.

        Raises:
            SimulationError: on an invalid value (then nothing changes).
        """
        new_k = (self.stiffness if stiffness is None
                 else _gains(stiffness, self.dof, 'stiffness'))
        new_d = self.damping if damping is None else _gains(damping, self.dof, 'damping')
        source = (self.offset_source if offset_source is None
                  else _choice(offset_source, OFFSET_SOURCES, 'offset_source'))
        iterations = (self.test_iterations if test_iterations is None
                      else _iterations(test_iterations))
        if warm_start is not None and not isinstance(warm_start, (bool, np.bool_)):
            raise SimulationError(f'warm_start must be true or false, got {warm_start!r}')
        self.stiffness, self.damping = new_k, new_d
        self._g = new_d + self._dt * new_k                    # G = D + Δt·K
        self._pd_gains_changed = True
        if warm_start is not None:
            self.warm_start = bool(warm_start)
        self.offset_source = source
        if iterations != self.test_iterations and self._test is not None:
            self._test.set_solver_iterations(iterations)
        self.test_iterations = iterations

    @property
    def test_drive(self) -> str:
        """``'feedforward'`` or ``'velocity'``."""
        return self._test_drive

    @property
    def test_method(self) -> str:
        """``'test_client'`` or ``'save_restore'``."""
        return self._test_method

    def restart(self) -> None:
        """Forget the previous target: the next step feeds forward no acceleration.

        Call it when the virtual trajectory starts afresh (mode switch, reset, a new
        reference stream), so that a jump between old and new targets is not mistaken for an
        acceleration (which the offset would follow rigidly, with a torque spike).
        """
        self._last_omega = None
        self._last_offset = None

    # -- the offset -----------------------------------------------------------------------------

    def prepare(self) -> None:
        """Make the robot-only test client now (it is otherwise made on first use).

        Loading it takes some tens of milliseconds: a node does it at start, not in a step.
        """
        self._test_client()

    def _test_client(self) -> ArmSimulation:
        sim = self.sim
        if self._test is None:
            self._test = ArmSimulation(self.model, time_step=self._dt, gravity=sim.gravity,
                                       solver_iterations=self.test_iterations,
                                       solver=sim.solver,
                                       initial_positions=sim.initial_positions,
                                       urdf_directory=sim.urdf_directory,
                                       mesh_cache_dir=sim.mesh_cache_dir)
            self._test_gravity = sim._gravity
        elif self._test_gravity is not sim._gravity:   # set_gravity makes a new array
            self._test.set_gravity(sim._gravity)
            self._test_gravity = sim._gravity
        return self._test

    def test_offset(self, drive_velocity: Sequence[float], *,
                    method: Optional[str] = None) -> np.ndarray:
        """The torques a rigid drive at ``drive_velocity`` needs from the arm's present state.

        Args:
            drive_velocity: v* [rad/s], command order.
            method: ``'test_client'`` or ``'save_restore'``; default: :attr:`test_method`.

        The world is left exactly as it was.
        """
        method = self._test_method if method is None else _choice(method, TEST_METHODS,
                                                                  'method')
        sim = self.sim
        base = self._warm_torques()
        if method == 'test_client':
            test = self._test_client()
            test.restore(sim.snapshot())
            return test.step_drive(drive_velocity, base)
        client = sim.client
        state = p.saveState(physicsClientId=client)
        real_iterations = sim.solver_iterations
        try:
            sim.set_solver_iterations(self.test_iterations)
            return sim.step_drive(drive_velocity, base)
        finally:
            p.restoreState(state, physicsClientId=client)
            p.removeState(state, physicsClientId=client)
            sim.set_solver_iterations(real_iterations)

    def _warm_torques(self) -> Optional[np.ndarray]:
        """The previous offset (clipped to the effort limits) when warm-starting, else None."""
        if not self.warm_start or self._last_offset is None:
            return None
        return np.minimum(np.maximum(self._last_offset, -self._effort), self._effort)

    def _to_pin(self, vector: np.ndarray) -> np.ndarray:
        if self._identity_order:
            return vector
        result = np.empty(self.dof)
        result[self._pin_index] = vector
        return result

    def _from_pin(self, vector) -> np.ndarray:
        vector = np.asarray(vector)
        return vector if self._identity_order else vector[self._pin_index]

    def inverse_dynamics_offset(self, drive_velocity: Sequence[float],
                                positions: Optional[np.ndarray] = None,
                                velocities: Optional[np.ndarray] = None) -> np.ndarray:
        """The offset by RNEA: M a + h at (q_n, v_n) with a = (v* − v_n)/Δt, plus d·v_n.

        ``positions``/``velocities`` default to the arm's present state.
        """
        if positions is None or velocities is None:
            positions, velocities, _ = self.sim.joint_state()
        v = np.asarray(velocities, dtype=float)
        a = (np.asarray(drive_velocity, dtype=float) - v) / self._dt
        model = self._id_model
        model.gravity.linear = self.sim.gravity_in_base()
        tau = pin.rnea(model, self._id_data, self._to_pin(np.asarray(positions, dtype=float)),
                       self._to_pin(v), self._to_pin(a))
        return self._from_pin(tau) + self._damping_urdf * v

    def mass_matrix(self, positions: Sequence[float]) -> np.ndarray:
        """The joint-space inertia M(q) [kg·m²], command order (Pinocchio's CRBA)."""
        matrix = pin.crba(self._id_model, self._id_data,
                          self._to_pin(np.asarray(positions, dtype=float)))
        matrix = np.triu(matrix) + np.triu(matrix, 1).T
        return matrix[np.ix_(self._pin_index, self._pin_index)]

    def wrench_torques(self, positions: np.ndarray) -> Optional[np.ndarray]:
        """Joint torques of the external wrenches in force, Σ Jᵀ w at ``positions`` (or None).

        Links that are not on the controlled chain (Pinocchio has no frame for them) are left
        out: their wrenches then act on the spring-damper explicitly, one step late.
        """
        wrenches = self.sim.external_wrenches()
        if not wrenches:
            return None
        model, data = self._id_model, self._id_data
        pin.computeJointJacobians(model, data, self._to_pin(positions))
        pin.updateFramePlacements(model, data)
        torques = np.zeros(self.dof)
        for link, (force, torque) in wrenches.items():
            if not model.existFrame(link):
                continue
            jacobian = pin.getFrameJacobian(model, data, model.getFrameId(link),
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            torques += self._from_pin(jacobian.T @ np.concatenate([force, torque]))
        return torques

    def spring_damper(self, positions: np.ndarray, error: np.ndarray,
                      velocity_error: np.ndarray,
                      external: Optional[np.ndarray] = None) -> np.ndarray:
        """The implicit spring-damper torque: K e_{n+1} + D s_{n+1} for the step it causes.

        With A = M + Δt G, G = D + Δt K, and τ_ext the joint torques of the external wrenches
        (known before the step, so they enter the implicit solve as they would an LCP's):
        τ_pd = M A⁻¹ (K e + G s + τ_ext) − τ_ext  (= M A⁻¹ (K e + G s) with no wrench).

        Args:
            positions: q_n, where M is evaluated [rad].
            error: θ_{n+1} − q_n − Δt v* [rad] (= θ_n − q_n when v* follows the trajectory).
            velocity_error: ω_{n+1} − v* [rad/s].
            external: τ_ext [N·m], or None for none.
        """
        g = self._g
        predicted = self.stiffness * error + self.damping * velocity_error
        if self._pd_gains_changed:
            self._pd_model.armature = self._to_pin(self._dt * g)
            self._pd_gains_changed = False
            self._pd_any = bool(g.any())
        if not self._pd_any:
            return predicted
        model, data = self._pd_model, self._pd_data
        pin.crba(model, data, self._to_pin(positions))       # A = M + Δt·G (as armature)
        pin.cholesky.decompose(model, data)
        total = predicted if external is None else predicted + external
        x = self._from_pin(pin.cholesky.solve(model, data, self._to_pin(total)))
        # M A⁻¹ y = y − Δt G A⁻¹ y; minus τ_ext, that is:
        return predicted - self._dt * g * x

    # -- the step -------------------------------------------------------------------------------

    def drive_velocity(self, omega: np.ndarray, velocities: np.ndarray,
                       acceleration: Optional[np.ndarray]) -> np.ndarray:
        """v* of the test drive for the target ω_{n+1}, at joint velocities v_n."""
        if self._test_drive == 'velocity':
            return omega.copy()
        if acceleration is None:
            if self._last_omega is None:
                return velocities.copy()
            return velocities + (omega - self._last_omega)      # v_n + Δt·a
        return velocities + self._dt * acceleration

    def step(self, theta_target: Sequence[float], omega_target: Sequence[float], *,
             acceleration: Optional[Sequence[float]] = None) -> PliantStep:
        """Advance the arm one time step toward (θ_{n+1}, ω_{n+1}), pliantly.

        Args:
            theta_target: θ_{n+1} [rad], clipped into the joint limits.
            omega_target: ω_{n+1} [rad/s].
            acceleration: the trajectory's acceleration over this step [rad/s²]; default
                (ω_{n+1} − ω_n)/Δt from the previous step (zero after :meth:`restart`).

        Returns:
            A :class:`PliantStep`.

        Raises:
            SimulationError: on targets of the wrong length or with non-finite values.
        """
        sim = self.sim
        client = sim.client
        theta = np.minimum(np.maximum(sim._vector(theta_target, 'the target positions'),
                                      self._limits.lower), self._limits.upper)
        omega = sim._vector(omega_target, 'the target velocities')
        if acceleration is not None:
            acceleration = sim._vector(acceleration, 'the target acceleration')
        positions, velocities = sim._raw_states(client)
        n = self.dof
        q = np.array(positions[:n]).reshape(n)
        v = np.array(velocities[:n]).reshape(n)
        v_star = self.drive_velocity(omega, v, acceleration)
        if self.offset_source == 'inverse_dynamics':
            offset = self.inverse_dynamics_offset(v_star, q, v)
        elif self.offset_source == 'none':
            offset = np.zeros(n)
        elif self._test_method == 'test_client':
            test = self._test_client()
            test_client = test.client
            test._set_states(test_client, positions, velocities)
            offset = test._drive_step(test_client, v_star.tolist(), self._warm_torques())
        else:
            offset = self.test_offset(v_star)
        dt = self._dt
        spring_damper = self.spring_damper(q, theta - q - dt * v_star, omega - v_star,
                                           self.wrench_torques(q) if sim._wrenches else None)
        wanted = offset + spring_damper
        torque = np.minimum(np.maximum(wanted, -self._effort), self._effort)
        sim._torque_step(client, torque)
        self._last_omega = omega.copy()
        self._last_offset = offset
        return PliantStep(offset=offset, spring_damper=spring_damper, torque=torque,
                          saturated=np.abs(wanted) > self._effort, drive_velocity=v_star)

    def close(self) -> None:
        """Release the test client (the arm's own simulation stays open)."""
        if self._test is not None:
            self._test.close()
            self._test = None


# -- lock-step loops without ROS ------------------------------------------------------------------


@dataclass
class PliantRecord(TrackingRecord):
    """A :class:`closed_loop.TrackingRecord` of a pliant run, with the torques.

    Attributes:
        theta: the virtual trajectory θ_{n+1} per tick (N,n) [rad].
        torques: torques applied (N,n) [N·m]; ``commands`` holds ω_{n+1}.
        offsets: offset torques (N,n) [N·m].
    """

    theta: np.ndarray = None
    torques: np.ndarray = None
    offsets: np.ndarray = None

    def joint_errors(self) -> np.ndarray:
        """|θ − q| per tick, the largest over the joints [rad]."""
        return np.abs(self.theta - self.positions).max(axis=1)


def run_lockstep_pliant(controller: TrackingController, drive: PliantDrive, duration: float,
                        *, on_tick: Optional[Callable] = None) -> PliantRecord:
    """Controller and a pliant arm in lock-step for ``duration`` simulated seconds.

    As :func:`closed_loop.run_lockstep`, but each tick the arm follows the controller's
    virtual trajectory (θ_{n+1}, ω_{n+1}) with :meth:`PliantDrive.step` instead of taking its
    velocity command. ``on_tick(k, t)`` is called before tick ``k``.
    """
    sim = drive.sim
    if abs(controller.dt - sim.time_step) > 1e-12:
        raise ValueError('controller period and simulator time step differ')
    steps = int(round(duration / sim.time_step))
    n = sim.dof
    record = PliantRecord(times=np.empty(steps), reference=np.empty((steps, 3)),
                          actual=np.empty((steps, 3)), commands=np.empty((steps, n)),
                          positions=np.empty((steps, n)), theta=np.empty((steps, n)),
                          torques=np.empty((steps, n)), offsets=np.empty((steps, n)))
    for k in range(steps):
        t = sim.time
        if on_tick is not None:
            on_tick(k, t)
        result = controller.tick(t, sim.joint_positions())
        applied = drive.step(result.theta, result.omega)
        record.times[k] = sim.time
        record.reference[k] = result.reference.position
        record.actual[k] = sim.tip_pose()[0]
        record.commands[k] = result.omega
        record.positions[k] = sim.joint_positions()
        record.theta[k] = result.theta
        record.torques[k] = applied.torque
        record.offsets[k] = applied.offset
    return record
