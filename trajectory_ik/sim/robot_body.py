"""A robot loaded for simulation: its controlled and held joints, drives, poses and pushes.

:class:`RobotBody` is what :class:`~.arm_simulation.ArmSimulation` steps: the PyBullet body of
the whole robot (:mod:`.pybullet_loading`), the controlled joints in command order, the held
joints (:class:`HeldJoints`), their drives (:mod:`.joint_motors`), the whole robot's dynamics
(:mod:`.robot_dynamics`), link poses (:mod:`.link_poses`) and external wrenches
(:mod:`.external_wrenches`).

A chain in a large tree (one arm of a humanoid, an arm on a mobile base) leaves many movable
joints uncontrolled: the other arm, a torso, the fingers. The simulator holds each of them at a
position the user may set by joint name (default 0, or the nearest limit when 0 is outside its
limits), at most with its URDF effort.
"""
from __future__ import annotations

import math
from typing import List, Mapping, Sequence, Tuple

import numpy as np
import pybullet as p

from trajectory_ik.core.errors import SimulationError
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.sim import pybullet_loading as loading
from trajectory_ik.sim.controlled_joints import ControlledJoints
from trajectory_ik.sim.external_wrenches import ExternalWrenches
from trajectory_ik.sim.joint_motors import JointMotors
from trajectory_ik.sim.link_poses import LinkPoses
from trajectory_ik.sim.robot_dynamics import RobotDynamics

#: Motor torque [N·m] or force [N] used for joints whose URDF gives no effort limit.
DEFAULT_MAX_EFFORT = 1e4


class HeldJoints:
    """The held joints of a loaded robot: PyBullet indices, target positions, efforts.

    Args:
        robot: the loaded robot.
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

    def __init__(self, robot: loading.LoadedRobot, names: Sequence[str],
                 positions: Mapping[str, float]):
        self.names = list(names)
        unknown = sorted(set(positions) - set(self.names))
        if unknown:
            raise SimulationError(f'held positions are given for {unknown}, which are not held '
                                  f"joints (held: {', '.join(self.names) or 'none'})")
        self.indices: List[int] = []
        self.targets: List[float] = []
        self.efforts: List[float] = []
        for name in self.names:
            info = robot.joint_info(name)
            lower, upper, effort = info[8], info[9], info[10]
            limited = lower <= upper   # PyBullet's way of saying the joint has limits
            target = positions.get(name)
            if target is None:
                target = min(max(0.0, lower), upper) if limited else 0.0
            else:
                target = float(target)
                if not math.isfinite(target):
                    raise SimulationError(f"the held position of '{name}' must be finite, "
                                          f'got {target}')
                if limited and not lower - 1e-9 <= target <= upper + 1e-9:
                    raise SimulationError(f"the held position of '{name}', {target:g}, is "
                                          f'outside its limits [{lower:g}, {upper:g}]')
            self.indices.append(info[0])
            self.targets.append(target)
            self.efforts.append(effort if effort > 0.0 else DEFAULT_MAX_EFFORT)


class RobotBody:
    """The robot in one configured physics client.

    Args:
        client: the physics client (connected, physics configured, gravity set).
        urdf_xml: the description PyBullet reads (meshes resolved).
        model: the robot model (its URDF and ``base_frame``).
        joints: the controlled joints.
        held_positions: held joints' positions by name (see :class:`.HeldJoints`).
        gravity: gravity [m/s²] in the world frame.
        gravity_compensation: whether the drives compensate gravity.

    Attributes:
        body: the PyBullet body id; urdf_file: the temporary file it was loaded from.
        link_index, link_names: the links (root first, index −1).
        controlled: PyBullet indices of the controlled joints, command order.
        held: the :class:`.HeldJoints`; held_joint_names: their names.
        notes: what loading changed or assumed (for a node to log once).
        joint_damping: URDF damping [N·m·s/rad] of the controlled joints, as PyBullet applies it
            (explicitly, τ = −d·v_n, every step).
        effort_limits: the controlled joints' largest torques (URDF, or
            :data:`DEFAULT_MAX_EFFORT`).
        dynamics, motors, poses, wrenches: see the module docstring.

    Raises:
        SimulationError: if PyBullet cannot load it, or a controlled joint is not movable there.
    """

    def __init__(self, client: int, urdf_xml: str, model: RobotModel, joints: ControlledJoints,
                 held_positions: Mapping[str, float], gravity: Sequence[float],
                 gravity_compensation: bool):
        self.client = client
        massless = {link for link, mass in model.tree.link_masses().items()
                    if not mass > 0.0}
        robot = loading.load_robot(client, urdf_xml, robot_name=model.robot_name,
                                   massless_links=massless,
                                   velocity_limits=joints.limits.velocity.tolist())
        self.urdf_file = robot.urdf_file
        self.body, self.link_index, self.link_names = robot.body, robot.link_index, \
            robot.link_names
        missing = [name for name in joints.joint_names if name not in robot.movable_joints]
        if missing:
            loading.release_file(robot.urdf_file)
            raise SimulationError(f'PyBullet did not load the joints {missing} as movable')
        self.held_joint_names = [name for name in robot.movable_joints
                                 if name not in joints.joint_names]
        self.held = HeldJoints(robot, self.held_joint_names, held_positions)
        self.notes = robot.notes + loading.joint_limit_notes(
            robot, joints.joint_names, joints.limits.velocity, DEFAULT_MAX_EFFORT)
        self.controlled = [robot.joint_index[name] for name in joints.joint_names]
        self.joint_damping = np.array([robot.joint_info(name)[6] for name in joints.joint_names])
        self.effort_limits = np.where(np.isfinite(joints.limits.effort), joints.limits.effort,
                                      DEFAULT_MAX_EFFORT)
        self.dynamics = RobotDynamics(model.urdf_xml, joints.joint_names + self.held_joint_names,
                                      gravity)
        self.motors = JointMotors(client, self.body, self.controlled, self.held.indices,
                                  np.concatenate([self.effort_limits, self.held.efforts]),
                                  self.dynamics, gravity_compensation)
        self.motors.held_targets = list(self.held.targets)
        self.poses = LinkPoses(client, self.body, self.link_index, model.base_frame)
        self.wrenches = ExternalWrenches(self.link_index)
        self._movable = self.controlled + self.held.indices

    def place(self, positions: Sequence[float]) -> None:
        """Controlled joints at ``positions``, held joints at their targets, all at rest."""
        for index, value in zip(self._movable, list(positions) + self.held.targets):
            p.resetJointState(self.body, index, float(value), 0.0, physicsClientId=self.client)
        self.motors.rest()

    def set_movable_state(self, state: Tuple[list, list]) -> None:
        """Every movable joint at ``([q], [v])``, controlled then held (no checks)."""
        positions, velocities = state
        p.resetJointStatesMultiDof(self.body, self._movable, [[q] for q in positions],
                                   [[v] for v in velocities], physicsClientId=self.client)
