"""Pliant tracking (the note's §7): soft joints that follow a virtual trajectory like stiff ones.

Each physics step, :class:`PliantDrive` drives the controlled joints with soft joints (spring K,
damper D per joint) toward the virtual trajectory θ_{n+1}, ω_{n+1} of the
controller, plus an *offset* torque that a test simulation found, after Tokizaki, Tazaki,
Mitake and Hasegawa, "Pliant motion" (SIGGRAPH 2009) and Springhead's implementation of it:

1. test simulation: the robot's present state is copied into a replica of the simulation that
   holds the robot alone (so: no contacts, no obstacles, no external wrenches), and one step
   is taken there with every controlled joint driven rigidly (velocity motors at the effort
   limits, ``test_iterations`` solver iterations) at the drive velocity v*;
2. the torques the joints needed are the offset τ_off;
3. the real world was never touched, so there is nothing to roll back: copying the state is
   the exact equivalent of PyBullet's ``saveState``/``restoreState`` around a test step in
   the world (where the world has no contacts; a test asserts bit-equal offsets), at a
   fraction of the cost;
4. real step (the robot's own solver iterations): joint torques
   τ = clip(τ_off + τ_pd, ±effort limit), with τ_pd the implicit soft spring-damper.

The drive velocity, and why it is not simply ω_{n+1}
----------------------------------------------------
The test drive is v* = v_n + Δt·a, where a is the virtual trajectory's acceleration: the offset
is then τ_off = M(q_n)·a + h(q_n, v_n) (gravity, Coriolis, URDF joint damping), the
computed-torque feedforward at the real state, and it holds no correction of the arm's
deviation; the spring-damper alone corrects that, so the error obeys
``M(q) ë + D ė + K e = −τ_ext``: a push F deflects the hand by J K⁻¹ Jᵀ F, it springs back with
the gains' own time constants, and with no push it tracks as if stiff. Springhead's sample
taken literally, v* = ω_{n+1}, would put M (ω_{n+1} − v_n)/Δt into the offset too, a damper of
M/Δt that no spring-damper on top can soften (pushed, the arm creeps instead of yielding):
``bench/pliant_variants.py`` keeps it, with the other variants of the §7.2 study.

The offset's accuracy: PyBullet's sequential-impulse solver starts every step from zero, so
the offset is only as exact as ``test_iterations`` allow (the note's §7.2). With
``warm_start`` (the default) the test step also applies the previous offset as a joint torque,
and the motors find only the change: along a smooth motion a few iterations give what a
hundred cold ones do. ``offset_source='inverse_dynamics'`` computes the same τ_off with
Pinocchio's RNEA of the whole robot instead, RNEA(q_n, v_n, (v* − v_n)/Δt) + d·v_n (d: the URDF
joint damping PyBullet applies explicitly); it agrees with a converged test simulation to
~1e-12 N·m.

The soft joints: an implicit spring-damper, stable always
--------------------------------------------------------
Over a physics step, with e = θ − q and s = ω − v and an offset torque that already carries the
arm along the virtual trajectory, the spring-damper torque τ_pd and the external joint torques
τ_ext leave M(s_{n+1} − s_n) = −Δt (τ_pd + τ_ext), and the integrator e_{n+1} = e_n + Δt·s_{n+1}.
An explicit PD, τ_pd = K e_n + D s_n, is forward Euler: it diverges as soon as Δt·D exceeds about
twice a joint's inertia (arm7's wrist with D = 20 N·m·s/rad: a test shows it). Here τ_pd is the
spring-damper at the *end* of the step, as an LCP with a soft joint constraint has it::

    τ_pd = K e_{n+1} + D s_{n+1} = M A⁻¹ (K e_n + G s_n + τ_ext) − τ_ext,
    A = M + Δt G,  G = D + Δt K,

with M = M(q_n) the joint-space inertia. That is backward Euler for ``M ë + D ė + K e = −τ_ext``,
and its energy E = ½ sᵀ M s + ½ eᵀ K e obeys, for any symmetric M > 0, diagonal K, D ≥ 0 and
any Δt,

    E_{n+1} − E_n = −Δt s_{n+1}ᵀ D s_{n+1} − ½ ΔsᵀMΔs − ½ ΔeᵀKΔe − Δt s_{n+1}ᵀ τ_ext,

so without external forces E never grows, whatever the gains in [0, ∞) (tests check it on
arm7 over K ∈ [0, 1e5] N·m/rad, D ∈ [0, 1e4] N·m·s/rad), and with them the arm is passive;
at rest under a push, K e = −τ_ext exactly (the static compliance is K⁻¹, a test checks
J K⁻¹ Jᵀ F). What the proof leaves out: M(q) changes along the motion (a second-order term
½ sᵀ(M_{n+1} − M_n)s), the offset is only as exact as its source, the torque clip, and
contacts: PyBullet solves them in the real step after τ_pd is fixed, so against an obstacle
τ_pd acts explicitly (stable, but a light joint is less stiff against a contact by the factor
M/(M + Δt G)).

Torques never exceed the URDF effort limits (:attr:`PliantStep.saturated` says where the clip
acted). Velocity limits are not enforced in torque mode; the controller's virtual trajectory
respects them. Held joints stay held by the simulation's own motors.

Units: radians, seconds, newton-metres. Vectors are in command order.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from trajectory_ik.core.errors import SimulationError
from trajectory_ik.sim.arm_simulation import ArmSimulation
from trajectory_ik.sim.arm_simulation import iteration_count
from trajectory_ik.sim.arm_simulation import one_of
from trajectory_ik.sim.drive_model import per_joint
from trajectory_ik.sim.drive_model import Value

#: Where the offset torque comes from.
OFFSET_SOURCES = ('test_simulation', 'inverse_dynamics')


@dataclass
class PliantStep:
    """What one pliant step applied, command order.

    Attributes:
        offset: τ_off, the offset torque of the test simulation or RNEA [N·m].
        spring_damper: τ_pd, the implicit soft spring-damper torque [N·m].
        wanted: τ_off + τ_pd, before the clip to the effort limits [N·m].
        torque: the torque applied, clip(τ_off + τ_pd) [N·m].
        saturated: per joint, whether the clip acted.
        drive_velocity: v*, the test drive's target velocity [rad/s].
    """

    offset: np.ndarray
    spring_damper: np.ndarray
    wanted: np.ndarray
    torque: np.ndarray
    saturated: np.ndarray
    drive_velocity: np.ndarray


class PliantDrive:
    """Pliant tracking of a virtual trajectory for one :class:`ArmSimulation`.

    Args:
        sim: the robot (the "real" world); the drive makes a replica of it for the test
            simulation (:meth:`ArmSimulation.replica`).
        stiffness: joint spring K [N·m/rad]: one number, or one per joint; ≥ 0.
        damping: joint damper D [N·m·s/rad]: one number, or one per joint; ≥ 0.
        offset_source: one of :data:`OFFSET_SOURCES`.
        test_iterations: solver iterations of the test simulation (≥ 1).
        warm_start: start the test solver from the previous offset.

    Attributes:
        stiffness: K [N·m/rad] per joint.
        damping: D [N·m·s/rad] per joint.

    Raises:
        SimulationError: on invalid options.
    """

    def __init__(self, sim: ArmSimulation, *, stiffness: Value = 50.0, damping: Value = 20.0,
                 offset_source: str = 'test_simulation', test_iterations: int = 100,
                 warm_start: bool = True):
        self.sim = sim
        self.dof = sim.dof
        self._dt = sim.time_step
        self._test: Optional[ArmSimulation] = None
        self.configure(stiffness=stiffness, damping=damping, offset_source=offset_source,
                       test_iterations=test_iterations, warm_start=warm_start)
        self._damping_urdf = sim.joint_damping
        self._limits = sim.limits
        self._effort = sim.effort_limits
        self._last_omega: Optional[np.ndarray] = None
        self._last_offset: Optional[np.ndarray] = None    # the warm start of the next test

    # -- settings -------------------------------------------------------------------------------

    def configure(self, *, stiffness: Optional[Value] = None, damping: Optional[Value] = None,
                  offset_source: Optional[str] = None,
                  test_iterations: Optional[int] = None,
                  warm_start: Optional[bool] = None) -> None:
        """Change any of the run-time settings (between steps); None keeps a setting.

        Raises:
            SimulationError: on an invalid value (then nothing changes).
        """
        source = (self.offset_source if offset_source is None
                  else one_of(offset_source, OFFSET_SOURCES, 'offset_source'))
        iterations = (self.test_iterations if test_iterations is None
                      else iteration_count(test_iterations, 'test_iterations'))
        if warm_start is not None and not isinstance(warm_start, (bool, np.bool_)):
            raise SimulationError(f'warm_start must be true or false, got {warm_start!r}')
        new_k = (self.stiffness if stiffness is None
                 else per_joint(stiffness, self.dof, 'stiffness'))
        new_d = self.damping if damping is None else per_joint(damping, self.dof, 'damping')
        self.stiffness, self.damping = new_k, new_d
        self._g = new_d + self._dt * new_k                    # G = D + Δt·K
        if warm_start is not None:
            self.warm_start = bool(warm_start)
        self.offset_source = source
        if self._test is not None and iterations != self.test_iterations:
            self._test.set_solver_iterations(iterations)
        self.test_iterations = iterations

    def restart(self) -> None:
        """Forget the previous target: the next step feeds forward no acceleration.

        Call it when the virtual trajectory starts afresh (mode switch, reset, a new
        reference stream), so that a jump between old and new targets is not mistaken for an
        acceleration (which the offset would follow rigidly, with a torque spike).
        """
        self._last_omega = None
        self._last_offset = None

    def warm_start_from(self, offset: Sequence[float]) -> None:
        """Take ``offset`` [N·m] as the previous step's, for the next test's warm start."""
        self._last_offset = self.sim.checked_vector(offset, 'the warm-start offset')

    # -- the offset -----------------------------------------------------------------------------

    def prepare(self) -> None:
        """Make the test simulation now (it is otherwise made on first use).

        Loading it takes some tens of milliseconds: a node does it at start, not in a step.
        """
        self._test_client()

    def _test_client(self) -> ArmSimulation:
        if self._test is None:
            self._test = self.sim.replica(solver_iterations=self.test_iterations)
        return self._test

    def test_offset(self, drive_velocity: Sequence[float], state=None) -> np.ndarray:
        """The torques a rigid drive at ``drive_velocity`` needs from the arm's present state.

        Args:
            drive_velocity: v* [rad/s], command order.
            state: the arm's movable state (``sim.movable_state()``), if the caller has it.

        The world is not touched: the test step is taken in the replica.
        """
        test = self._test_client()
        test.set_movable_state(self.sim.movable_state() if state is None else state)
        return test.step_drive(drive_velocity, self.warm_torques())

    def warm_torques(self) -> Optional[np.ndarray]:
        """The previous offset when warm-starting, else None (the test step clips it)."""
        return self._last_offset if self.warm_start else None

    def offset(self, drive_velocity: np.ndarray, state) -> np.ndarray:
        """τ_off for the drive velocity v* from the arm's movable ``state``: the test or RNEA."""
        if self.offset_source == 'inverse_dynamics':
            n = self.dof
            return self.inverse_dynamics_offset(drive_velocity, np.array(state[0][:n]),
                                                np.array(state[1][:n]))
        return self.test_offset(drive_velocity, state)

    def _whole(self, positions, velocities=None) -> tuple:
        """The whole robot's state with the controlled joints' part replaced (if given)."""
        q_all, v_all = (np.array(x) for x in self.sim.movable_state())
        n = self.dof
        if positions is not None:
            q_all[:n] = positions
        if velocities is not None:
            v_all[:n] = velocities
        return q_all, v_all

    def inverse_dynamics_offset(self, drive_velocity: Sequence[float],
                                positions: Optional[np.ndarray] = None,
                                velocities: Optional[np.ndarray] = None) -> np.ndarray:
        """The offset by RNEA: M a + h at (q_n, v_n) with a = (v* − v_n)/Δt, plus d·v_n.

        ``positions``/``velocities`` (controlled joints) default to the robot's present state;
        held joints are where they are, not accelerating.
        """
        q_all, v_all = self._whole(positions, velocities)
        n = self.dof
        a_all = np.zeros_like(v_all)
        a_all[:n] = (np.asarray(drive_velocity, dtype=float) - v_all[:n]) / self._dt
        tau = self.sim.dynamics.inverse_dynamics(q_all, v_all, a_all)[:n]
        return tau + self._damping_urdf * v_all[:n]

    def mass_matrix(self, positions: Sequence[float]) -> np.ndarray:
        """The joint-space inertia M(q) [kg·m²] of the controlled joints, command order."""
        n = self.dof
        q_all = self._whole(np.asarray(positions, dtype=float))[0]
        return self.sim.dynamics.mass_matrix(q_all)[:n, :n]

    def _wrench_torques(self, q_all: np.ndarray) -> Optional[np.ndarray]:
        """Joint torques of the external wrenches in force, Σ Jᵀ w at ``q_all`` (or None)."""
        wrenches = self.sim.wrenches.active
        if not wrenches:
            return None
        return self.sim.dynamics.wrench_torques(q_all, wrenches)[:self.dof]

    def spring_damper(self, positions: np.ndarray, error: np.ndarray,
                      velocity_error: np.ndarray,
                      external: Optional[np.ndarray] = None) -> np.ndarray:
        """The implicit spring-damper torque K e_{n+1} + D s_{n+1} for the step it causes.

        Args:
            positions: q_n, the controlled joints' positions [rad].
            error: θ_{n+1} − q_n − Δt v* [rad] (= θ_n − q_n when v* follows the trajectory).
            velocity_error: ω_{n+1} − v* [rad/s].
            external: τ_ext [N·m] known before the step, or None for none.

        Returns:
            τ_pd = M A⁻¹ (K e + G s + τ_ext) − τ_ext [N·m] (the module docstring).
        """
        return self._spring_damper(self._whole(np.asarray(positions, dtype=float))[0], error,
                                   velocity_error, external)

    def _spring_damper(self, q_all: np.ndarray, error: np.ndarray, velocity_error: np.ndarray,
                       external: Optional[np.ndarray]) -> np.ndarray:
        g = self._g
        if not g.any():       # K = D = 0: no spring-damper (and no M to compute)
            return np.zeros(self.dof)
        predicted = self.stiffness * error + self.damping * velocity_error
        total = predicted if external is None else predicted + external
        x = self.sim.dynamics.solve_inertia(q_all, self._dt * g, total)   # A⁻¹ y
        # M A⁻¹ y = y − Δt G A⁻¹ y; minus τ_ext, that is:
        return predicted - self._dt * g * x

    # -- the step -------------------------------------------------------------------------------

    def drive_velocity(self, omega: np.ndarray, velocities: np.ndarray,
                       acceleration: Optional[np.ndarray]) -> np.ndarray:
        """v* of the test drive for the target ω_{n+1}, at joint velocities v_n."""
        if acceleration is None:
            if self._last_omega is None:
                return velocities.copy()
            return velocities + (omega - self._last_omega)      # v_n + Δt·a
        return velocities + self._dt * acceleration

    def step(self, theta_target: Sequence[float], omega_target: Sequence[float], *,
             acceleration: Optional[Sequence[float]] = None) -> PliantStep:
        """Advance the robot one time step toward (θ_{n+1}, ω_{n+1}), pliantly.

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
        theta = self._limits.clip(sim.checked_vector(theta_target, 'the target positions'))
        omega = sim.checked_vector(omega_target, 'the target velocities')
        if acceleration is not None:
            acceleration = sim.checked_vector(acceleration, 'the target acceleration')
        state = sim.movable_state()
        n = self.dof
        q_all = np.array(state[0])
        q, v = q_all[:n], np.array(state[1][:n])
        v_star = self.drive_velocity(omega, v, acceleration)
        offset = self.offset(v_star, state)
        spring_damper = self._spring_damper(q_all, theta - q - self._dt * v_star,
                                            omega - v_star, self._wrench_torques(q_all))
        wanted = offset + spring_damper
        torque = sim.step_torque(wanted)     # clipped to the effort limits
        self._last_omega = omega.copy()
        self._last_offset = offset
        return PliantStep(offset=offset, spring_damper=spring_damper, wanted=wanted,
                          torque=torque, saturated=np.abs(wanted) > self._effort,
                          drive_velocity=v_star)

    def close(self) -> None:
        """Release the test simulation (the robot's own simulation stays open)."""
        if self._test is not None:
            self._test.close()
            self._test = None
