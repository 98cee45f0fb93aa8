"""The joint drives of the simulated robot: servos, torque mode, a rigid test drive, holding.

Velocity servos, torque mode and the rigid drive of a test step move the controlled joints;
position motors hold the joints no command group moves.

Real velocity-controlled arms hold themselves up: their drives compensate gravity inside the
effort limit, and the velocity loop only supplies the rest. :class:`JointMotors` does the same
(``gravity_compensation``, on by default): before each step it applies the gravity torques of
the whole robot at its present pose (clipped to the URDF efforts) as joint torques, and gives
each motor what is left of the effort limit, so that the whole torque stays within the URDF
effort. The motor then has little to find, which also makes PyBullet's iterative solver exact
where it would otherwise leave the arm sagging. Without it, the motors alone hold the robot up
(as far as their iterations allow).

Held joints (movable joints in no command group: the other arm, a torso nobody drives,
fingers: a chain in a large tree leaves many) are held at their target positions
(:class:`HeldJoints`: set by joint name, default 0, or the nearest limit when 0 is outside
them) by a stiff position motor (one that corrects the whole error in one step, at most the
joint's URDF effort), gravity-compensated likewise.

PyBullet facts used: ``TORQUE_CONTROL`` torques act once, in the next step, on top of any
motor, and torques set twice before a step add up (so they are set only right before one); a
joint's reported motor torque (``getJointState(...)[3]``) is the motor's alone.
"""
from __future__ import annotations

from typing import List, Mapping, Optional, Sequence, Tuple

import numpy as np
import pybullet as p

from trajectory_ik.core.description import KinematicTree
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.core.robot_model import joint_limits
from trajectory_ik.core.robot_model import JointLimits
from trajectory_ik.sim import pybullet_loading as loading
from trajectory_ik.sim.command_groups import within_limits
from trajectory_ik.sim.robot_dynamics import RobotDynamics

#: Motor torque [N·m] or force [N] used for joints whose URDF gives no effort limit.
DEFAULT_MAX_EFFORT = 1e4


class HeldJoints:
    """The held joints of a loaded robot: PyBullet indices, target positions, efforts.

    Args:
        robot: the loaded robot.
        tree: its URDF's tree (the joints' limits).
        names: the held joints, in the simulator's order.
        positions: target positions [rad or m] by joint name, for some or all of them.

    Attributes:
        names, indices: the held joints and their PyBullet joint indices.
        targets: where each is held [rad or m].
        efforts: the largest torque or force of each holding motor (its URDF effort, or
            :data:`DEFAULT_MAX_EFFORT`).

    Raises:
        SimulationError: a position for a joint that is not held, not finite, or outside the
            joint's limits (one sentence).
    """

    def __init__(self, robot: loading.LoadedRobot, tree: KinematicTree, names: Sequence[str],
                 positions: Mapping[str, float]):
        self.names = list(names)
        unknown = sorted(set(positions) - set(self.names))
        if unknown:
            raise SimulationError(f'held positions are given for {unknown}, which are not held '
                                  f"joints (held: {', '.join(self.names) or 'none'})")
        # A held joint whose URDF limits are reversed is held as PyBullet reads it: unlimited.
        rows = np.array([joint_limits(tree, tree.joints[name], reversed_unlimited=True)
                         for name in self.names]).reshape(-1, 4)
        limits = JointLimits(*rows.T)
        targets = limits.clip(np.zeros(len(self.names)))   # 0, or the nearest limit
        for i, name in enumerate(self.names):
            if name in positions:
                targets[i] = positions[name]
        self.indices = [robot.joint_index[name] for name in self.names]
        self.targets = within_limits(targets, self.names, limits, 'held_positions').tolist()
        self.efforts = motor_efforts(limits.effort)


def motor_efforts(efforts: np.ndarray) -> np.ndarray:
    """The URDF efforts [N·m or N], :data:`DEFAULT_MAX_EFFORT` where the URDF gives none."""
    return np.where(np.isfinite(efforts), efforts, DEFAULT_MAX_EFFORT)


class JointMotors:
    """The motors of one body's controlled and held joints.

    Args:
        client, body: the PyBullet client and body.
        controlled: PyBullet joint indices of the controlled joints, command order.
        efforts: the largest torque or force [N·m, N] of each controlled joint.
        held: the held joints.
        dynamics: the whole robot's dynamics, in the order controlled then held.
        gravity_compensation: compensate gravity inside the effort limits (see above).

    Attributes:
        held_targets: the positions the held joints are held at [rad or m].
        gravity_compensation: whether gravity is compensated.
    """

    def __init__(self, client: int, body: int, controlled: List[int], efforts: np.ndarray,
                 held: HeldJoints, dynamics: RobotDynamics, gravity_compensation: bool):
        self._client = client
        self._body = body
        self._controlled = list(controlled)
        self._held = list(held.indices)
        self._all = self._controlled + self._held
        self._dof = len(controlled)
        self._efforts = np.concatenate([efforts, held.efforts])
        self._controlled_efforts = self._efforts[:self._dof].tolist()
        self._dynamics = dynamics
        self.gravity_compensation = bool(gravity_compensation)
        self.held_targets = list(held.targets)
        self._torque_mode = False
        # The torques the next (or last) step applies besides the motors, controlled then held.
        self._applied = np.zeros(len(self._all))

    # -- reading ------------------------------------------------------------------------------

    def states(self) -> Tuple[list, list]:
        """``([q], [v])`` of every controlled then held joint (lists of floats)."""
        states = p.getJointStates(self._body, self._all, physicsClientId=self._client)
        return [state[0] for state in states], [state[1] for state in states]

    def place(self, state: Tuple[Sequence[float], Sequence[float]]) -> None:
        """Every controlled then held joint at ``([q], [v])`` (no checks)."""
        positions, velocities = state
        p.resetJointStatesMultiDof(self._body, self._all, [[q] for q in positions],
                                   [[v] for v in velocities], physicsClientId=self._client)

    def read(self, count: int, stepped: bool) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and efforts of the first ``count`` joints (controlled first).

        Efforts are what the last step applied: motor plus the torques besides it (gravity
        compensation, a torque step's torques); zero when nothing was ``stepped`` yet.
        """
        states = p.getJointStates(self._body, self._all[:count], physicsClientId=self._client)
        values = np.array([state[:2] + (state[3],) for state in states])
        efforts = (values[:, 2] + self._applied[:count]) if stepped else np.zeros(count)
        return values[:, 0].copy(), values[:, 1].copy(), efforts

    def gravity_torques(self) -> np.ndarray:
        """Gravity torques of every controlled then held joint at the present pose [N·m, N]."""
        return self._dynamics.gravity_torques(self.states()[0])

    def shortfalls(self, names: Sequence[str]) -> List[Tuple[str, float, float]]:
        """Joints whose effort cannot hold the robot up at the present pose.

        Returns:
            ``(joint, torque needed, effort limit)`` for each, in the order of ``names``
            (the names of the controlled then held joints).
        """
        needed = np.abs(self.gravity_torques())
        return [(name, float(need), float(effort))
                for name, need, effort in zip(names, needed, self._efforts)
                if need > effort * (1.0 + 1e-9)]

    # -- commanding -----------------------------------------------------------------------------

    def _compensation(self) -> Optional[np.ndarray]:
        """Gravity torques clipped to the efforts (controlled then held), or None when off."""
        if not self.gravity_compensation:
            return None
        tau = self.gravity_torques()
        return np.minimum(np.maximum(tau, -self._efforts), self._efforts)

    def hold(self, compensation: Optional[np.ndarray] = None) -> None:
        """Set the held joints' position motors (and their share of the compensation)."""
        if not self._held:
            return
        count = len(self._held)
        forces = self._efforts[self._dof:]
        self._applied[self._dof:] = 0.0
        if compensation is not None:
            tau = compensation[self._dof:]
            p.setJointMotorControlArray(self._body, self._held, p.TORQUE_CONTROL,
                                        forces=tau.tolist(), physicsClientId=self._client)
            forces = forces - np.abs(tau)
            self._applied[self._dof:] = tau
        p.setJointMotorControlArray(self._body, self._held, p.POSITION_CONTROL,
                                    targetPositions=self.held_targets,
                                    targetVelocities=[0.0] * count,
                                    positionGains=[1.0] * count, velocityGains=[1.0] * count,
                                    forces=forces.tolist(), physicsClientId=self._client)

    def _command(self, torques: Optional[np.ndarray], velocities: Optional[list] = None,
                 forces: Optional[list] = None) -> None:
        """The controlled joints' torques for the next step (None: none) and velocity motors.

        The motors drive to ``velocities`` within ``forces`` (None: they stay as they are).
        """
        if torques is not None:
            p.setJointMotorControlArray(self._body, self._controlled, p.TORQUE_CONTROL,
                                        forces=torques.tolist(), physicsClientId=self._client)
        self._applied[:self._dof] = 0.0 if torques is None else torques
        if velocities is not None:
            p.setJointMotorControlArray(self._body, self._controlled, p.VELOCITY_CONTROL,
                                        targetVelocities=velocities, forces=forces,
                                        physicsClientId=self._client)
            self._torque_mode = False

    def rest(self) -> None:
        """Servos at zero velocity with their whole effort, held joints held; no torques.

        (For a reset: torques set now would add to those of the next step.)
        """
        self._command(None, [0.0] * self._dof, self._controlled_efforts)
        self.hold()

    def velocity(self, omega: list) -> None:
        """Velocity servos at ``omega`` [rad/s or m/s] for the next step, gravity compensated."""
        compensation = self._compensation()
        if compensation is None:
            self._command(None, omega, self._controlled_efforts)
            return
        tau = compensation[:self._dof]
        self._command(tau, omega, (self._efforts[:self._dof] - np.abs(tau)).tolist())
        self.hold(compensation)

    def torque(self, tau: np.ndarray) -> None:
        """Joint torques ``tau`` (within the efforts) for the next step, motors off."""
        if not self._torque_mode:
            self._command(None, [0.0] * self._dof, [0.0] * self._dof)   # the motors off
            self._torque_mode = True
        self._command(tau)
        if self.gravity_compensation and self._held:
            self.hold(self._compensation())

    def rigid(self, targets: list, base: Optional[np.ndarray]) -> None:
        """Velocity motors at the effort limits driving to ``targets``, plus ``base`` torques."""
        self._command(base, targets, self._controlled_efforts)
        if self.gravity_compensation and self._held:
            self.hold(self._compensation())

    def motor_torques(self) -> np.ndarray:
        """What the controlled joints' motors applied in the last step [N·m, N]."""
        states = p.getJointStates(self._body, self._controlled, physicsClientId=self._client)
        return np.array([state[3] for state in states])
