"""The whole robot's rigid-body dynamics, for the simulator's drives (Pinocchio).

The controller's :class:`~trajectory_ik.core.robot_model.RobotModel` holds one chain; the
simulator moves every joint of the robot (several arms, a torso, held fingers), so its drives
need the dynamics of the whole tree at the whole configuration: the gravity torques a
velocity-controlled drive compensates, and the inverse dynamics, mass matrix and wrench torques
of pliant tracking. :class:`RobotDynamics` builds them with Pinocchio and
works in the simulator's joint order (any order of the movable joints, by name). The model is
urdfdom's (:class:`~trajectory_ik.core.description.KinematicTree`), as the controller's, so a
description loads here whenever it loads in the controller; positions are one coordinate per
joint (continuous joints one angle), as PyBullet counts them.

Units: radians, metres, seconds, kilograms, newtons (N·m for torques).
"""
from __future__ import annotations

from typing import Mapping, Sequence, Tuple

import numpy as np
import pinocchio as pin

from trajectory_ik.core.description import configuration
from trajectory_ik.core.description import KinematicTree
from trajectory_ik.core.description import locked_joints
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.errors import SimulationError

#: Armature that makes a joint rigid in :meth:`RobotDynamics.solve_inertia` [kg·m², kg]: a
#: million million times any link inertia here, so the other joints' share is below rounding.
RIGID_ARMATURE = 1e12
#: A wrench as the simulator keeps it: force [N] and torque [N·m] in world axes.
Wrench = Tuple[Sequence[float], Sequence[float]]


class RobotDynamics:
    """Gravity, inverse dynamics and inertia of the whole robot, in a given joint order.

    Args:
        urdf_xml: the robot description.
        joint_names: the movable joints, in the order every vector here uses.
        gravity: gravity [m/s²] in the world frame (the URDF root link's).

    Attributes:
        joint_names: as given.
        model, data: the Pinocchio model of the whole robot (fixed base) and its workspace.

    Raises:
        SimulationError: if Pinocchio cannot read the description, or the joints are not
            exactly its movable joints.
    """

    def __init__(self, urdf_xml: str, joint_names: Sequence[str],
                 gravity: Sequence[float] = (0.0, 0.0, -9.81)):
        try:
            tree = KinematicTree(urdf_xml)
        except RobotModelError as exc:
            raise SimulationError(f'cannot build the dynamics of the robot: {exc}') from None
        locked = locked_joints(tree, joint_names)   # floating or planar joints: fixed here
        model = (pin.buildReducedModel(tree.model, locked, pin.neutral(tree.model))
                 if locked else tree.model)
        self.joint_names = list(joint_names)
        missing = [name for name in self.joint_names if not model.existJointName(name)]
        if missing or model.nv != len(self.joint_names):
            raise SimulationError(
                f'the dynamics model has {model.nv} joint velocities but the simulator moves '
                f'{len(self.joint_names)} joints' + (f' (it lacks {missing})' if missing else ''))
        model.armature = np.zeros(model.nv)   # PyBullet has no armature
        self.model = model
        self.data = model.createData()
        # A copy whose armature holds a diagonal added to M, for solve_inertia.
        self._solve_model = pin.Model(model)
        self._solve_data = self._solve_model.createData()
        self._solve_diagonal = None
        joints = [model.joints[model.getJointId(name)] for name in self.joint_names]
        self._v_index = np.array([joint.idx_v for joint in joints], dtype=int)
        self._positions = np.zeros(model.nv)
        self._v = np.zeros(model.nv)
        self._a = np.zeros(model.nv)
        self.set_gravity(gravity)

    def set_gravity(self, gravity: Sequence[float]) -> None:
        """Gravity [m/s²] in the world frame from now on."""
        self.model.gravity.linear = np.asarray(gravity, dtype=float)

    def configuration(self, positions: Sequence[float]) -> np.ndarray:
        """Pinocchio's configuration for joint positions in :attr:`joint_names` order."""
        self._positions[self._v_index] = positions
        return configuration(self.model, self._positions)

    def _tangent(self, values: Sequence[float], out: np.ndarray) -> np.ndarray:
        out[self._v_index] = values
        return out

    def gravity_torques(self, positions: Sequence[float]) -> np.ndarray:
        """The joint torques [N·m, N] that hold the robot still at ``positions``."""
        tau = pin.computeGeneralizedGravity(self.model, self.data,
                                            self.configuration(positions))
        return tau[self._v_index]

    def inverse_dynamics(self, positions: Sequence[float], velocities: Sequence[float],
                         accelerations: Sequence[float]) -> np.ndarray:
        """RNEA: the joint torques for the motion (q, v, a) [N·m, N]."""
        tau = pin.rnea(self.model, self.data, self.configuration(positions),
                       self._tangent(velocities, self._v), self._tangent(accelerations, self._a))
        return tau[self._v_index]

    def mass_matrix(self, positions: Sequence[float]) -> np.ndarray:
        """The joint-space inertia M(q) [kg·m², kg], symmetric, in :attr:`joint_names` order."""
        matrix = pin.crba(self.model, self.data, self.configuration(positions))
        matrix = np.triu(matrix) + np.triu(matrix, 1).T
        return matrix[np.ix_(self._v_index, self._v_index)]

    def solve_inertia(self, positions: Sequence[float], diagonal: np.ndarray,
                      rhs: np.ndarray) -> np.ndarray:
        """Solve (M_cc + diag(diagonal)) x = rhs for the first joints, the others held rigid.

        M's Cholesky factorisation through the tree (Pinocchio), with the diagonal as armature
        and :data:`RIGID_ARMATURE` on the other joints: a few microseconds where a dense solve
        takes several times that.

        Args:
            positions: every joint's position, :attr:`joint_names` order.
            diagonal: what is added to the first joints' inertia (≥ 0).
            rhs: the right-hand side for the first joints.
        """
        n = len(diagonal)
        model, data = self._solve_model, self._solve_data
        if self._solve_diagonal is None or not np.array_equal(diagonal, self._solve_diagonal):
            armature = np.full(model.nv, RIGID_ARMATURE)
            armature[self._v_index[:n]] = diagonal
            model.armature = armature
            self._solve_diagonal = np.array(diagonal, dtype=float)
        pin.crba(model, data, self.configuration(positions))
        pin.cholesky.decompose(model, data)
        full = np.zeros(model.nv)
        full[self._v_index[:n]] = rhs
        return pin.cholesky.solve(model, data, full)[self._v_index[:n]]

    def wrench_torques(self, positions: Sequence[float],
                       wrenches: Mapping[str, Wrench]) -> np.ndarray:
        """Σ Jᵀ w: the joint torques of wrenches acting at link frame origins, world axes.

        Args:
            positions: the joint positions.
            wrenches: ``(force, torque)`` by link name.
        """
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, self.configuration(positions))
        pin.updateFramePlacements(model, data)
        torques = np.zeros(model.nv)
        for link, (force, torque) in wrenches.items():
            frame = model.getFrameId(link, pin.FrameType.BODY)
            if frame >= model.nframes:
                continue
            jacobian = pin.getFrameJacobian(model, data, frame,
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            torques += jacobian.T @ np.concatenate([force, torque])
        return torques[self._v_index]
