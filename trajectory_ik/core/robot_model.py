"""Robot model: a serial chain of a URDF as a Pinocchio model (§8.1, §8.4 of the note).

The description is read by the standard parser (:class:`~.description.KinematicTree`:
urdfdom, through Pinocchio). The path from ``base_frame`` to ``tip_frame`` becomes a Pinocchio
model of its own (``pinocchio.buildReducedModel``) whose joints are exactly the movable joints
on that path: the controlled ones (``joints``, in command order) and the *uncontrolled* ones,
which other controllers move (a torso lift under an arm). Their positions are configuration
the owner sets (:meth:`RobotModel.set_uncontrolled_positions`, from the measured joint states)
and every pose, Jacobian and torque uses. Every other movable joint (another arm, the fingers)
is locked at position zero, its links' masses added to the body they hang from, so nothing off
the path costs time: the model is the chain and what moves it, whatever the size of the robot.
Its world is ``base_frame``.

Forward kinematics and the tip Jacobian run as one compiled call over a table of the chain
(:mod:`.kernels.chain`), made from this Pinocchio model; other frames and dynamics use Pinocchio.

Units: metres, radians, seconds, kilograms, newtons.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import os
from typing import Mapping, Optional, Sequence, Union

import numpy as np
import pinocchio as pin

from trajectory_ik.core.description import configuration
from trajectory_ik.core.description import joint_axis
from trajectory_ik.core.description import KinematicTree
from trajectory_ik.core.description import locked_joints
from trajectory_ik.core.description import MOVABLE_TYPES
from trajectory_ik.core.description import read_urdf_file
from trajectory_ik.core.description import reroot
from trajectory_ik.core.description import reroot_geometry
from trajectory_ik.core.description import TreeJoint
from trajectory_ik.core.description import urdf_type
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.kernels import chain as chain_kernel

# Speed limits for joints whose URDF gives none (a continuous joint may omit <limit>): no
# command is ever unbounded [rad/s, m/s].
FALLBACK_VELOCITY_LIMIT = {'revolute': 2.0, 'continuous': 2.0, 'prismatic': 0.5}
_FLOAT = np.dtype(np.float64)


@dataclass(frozen=True)
class JointLimits:
    """Limits of the controlled joints, in command order.

    Attributes:
        lower: lowest position [rad or m]; ``-inf`` where unlimited (continuous joints).
        upper: highest position [rad or m]; ``+inf`` where unlimited.
        velocity: largest speed [rad/s or m/s]; where the URDF gives none,
            :data:`FALLBACK_VELOCITY_LIMIT` (commands are never unbounded).
        effort: largest torque or force [N·m or N]; ``+inf`` where the URDF gives none.
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Return ``q`` clipped into the position limits."""
        # What np.clip computes (NaN and signed zeros included), without its Python wrapper.
        return np.minimum(np.maximum(q, self.lower), self.upper)

    def contains(self, q: np.ndarray, tolerance: float = 0.0) -> np.ndarray:
        """Per joint: whether ``q`` is inside the position limits (widened by ``tolerance``)."""
        return (q >= self.lower - tolerance) & (q <= self.upper + tolerance)


#: Branch ends a message names at most.
MAX_NAMED = 6


def joint_limits(tree: KinematicTree, joint: TreeJoint, *,
                 reversed_unlimited: bool = False) -> tuple:
    """``(lower, upper, velocity, effort)`` of a movable joint, as :class:`JointLimits` holds.

    urdfdom reads a limit the URDF does not give as 0 (effort, velocity) and a continuous
    joint's position as (cos, sin): those become "none" here. A lower limit above the upper is
    refused, or with ``reversed_unlimited`` read as no position limits, as PyBullet reads it
    (for joints nothing here controls: a simulator holds them where PyBullet would).
    """
    model = tree.model
    index = model.joints[joint.index]
    lower, upper = -math.inf, math.inf
    if joint.type != 'continuous':
        lower = float(model.lowerPositionLimit[index.idx_q])
        upper = float(model.upperPositionLimit[index.idx_q])
    velocity = float(model.velocityLimit[index.idx_v])
    effort = float(model.effortLimit[index.idx_v])
    if not (0.0 < velocity < math.inf):
        velocity = FALLBACK_VELOCITY_LIMIT[joint.type]
    if not effort > 0.0:
        effort = math.inf
    if lower > upper and reversed_unlimited:
        lower, upper = -math.inf, math.inf
    if lower > upper:
        raise RobotModelError(f"joint '{joint.name}' has lower limit {lower} above upper {upper}")
    return lower, upper, velocity, effort


def chain_table(model: pin.Model, tip_frame_id: int, columns: Sequence[int]) -> np.ndarray:
    """The table of :mod:`.kernels.chain` for a serial Pinocchio model and its tip frame.

    One row per joint (its placement, unit axis, kind, and ``columns[i]``: its command index,
    or −1 where it is not controlled, held at 0 until set) and one for the tip frame's
    placement on the last joint.
    """
    if (any(model.parents[i] != i - 1 for i in range(1, model.njoints))
            or model.frames[tip_frame_id].parentJoint != model.njoints - 1):
        raise ValueError('chain_table takes a serial chain whose tip is on the last joint')
    table = np.zeros((model.njoints, chain_kernel.ROW))
    for i in range(1, model.njoints):
        joint = model.joints[i]
        placement = model.jointPlacements[i]
        row = table[i - 1]
        row[:chain_kernel.TRANSLATION] = placement.rotation.reshape(-1)
        row[chain_kernel.TRANSLATION:chain_kernel.AXIS] = placement.translation
        row[chain_kernel.AXIS:chain_kernel.KIND] = joint_axis(joint)
        row[chain_kernel.KIND] = (chain_kernel.PRISMATIC if urdf_type(joint) == 'prismatic'
                                  else chain_kernel.REVOLUTE)
        row[chain_kernel.COLUMN] = columns[i - 1]
    tip = model.frames[tip_frame_id].placement
    table[-1, :chain_kernel.TRANSLATION] = tip.rotation.reshape(-1)
    table[-1, chain_kernel.TRANSLATION:chain_kernel.AXIS] = tip.translation
    table[-1, chain_kernel.KIND] = chain_kernel.TIP
    table[-1, chain_kernel.COLUMN] = -1.0
    return table


def no_movable_joints(tree: KinematicTree, base: str, tip: str, *, tip_given: bool) -> str:
    """Why the chain from ``base`` to ``tip`` cannot be controlled, and what to set instead."""
    message = f"the chain from '{base}' to '{tip}' has no movable joints"
    ends = tree.branch_ends(tip)
    if tip_given or len(ends) < 2:
        return message
    named = ', '.join(f"'{end}'" for end in ends[:MAX_NAMED])
    more = f' and {len(ends) - MAX_NAMED} more' if len(ends) > MAX_NAMED else ''
    return (f'{message}: the robot branches there into {len(ends)} chains that move (ending at '
            f'{named}{more}); set tip_frame to the one to control')


class RobotModel:
    """Kinematics and dynamics of the chain of a URDF from ``base_frame`` to ``tip_frame``.

    Configuration vectors ``q`` are the controlled joints' positions in command order, the
    order of :attr:`joint_names`; the chain's uncontrolled movable joints take the positions
    last given to :meth:`set_uncontrolled_positions` (0 until then).

    Attributes:
        urdf_xml: the URDF text the model came from; tree: its
            :class:`~.description.KinematicTree` (the whole robot, as urdfdom reads it).
        robot_name: the robot's name in the URDF.
        base_frame: link the poses are expressed in.
        tip_frame: link whose pose is tracked (the hand).
        joint_names: controlled joints, in command order; dof: their number.
        uncontrolled_joint_names: the movable joints of the chain that are not controlled,
            base first (they move the hand, but another controller moves them).
        limits: the controlled joints' :class:`JointLimits`.
        joint_types: the controlled joints' URDF types.
        model, data: the Pinocchio model of the chain (every movable joint of the chain, in
            chain order; its world is ``base_frame``) and its workspace; tip_frame_id: the
            tip's frame there.
        urdf_directory: where the description's relative mesh filenames start (set by
            :meth:`from_file`; None: unknown).
        locked: the whole robot's Pinocchio joints locked at zero to make :attr:`model` (what
            :meth:`chain_geometry` locks too).

    The tip's pose and Jacobian may be asked from several threads at once; :meth:`frame_pose`
    and :meth:`inverse_dynamics` use the one Pinocchio workspace, one thread at a time.
    """

    def __init__(self, urdf_xml: str, *, base_frame: str = '', tip_frame: str = '',
                 joints: Sequence[str] = ()):
        # urdfdom reads the text as a C string, up to its first NUL (PyBullet's humanoid ends in
        # one, which Python's XML parsers refuse).
        self.urdf_xml = urdf_xml = urdf_xml.split('\x00', 1)[0]
        self.urdf_directory: Optional[str] = None
        self.tree = KinematicTree(urdf_xml)
        self.robot_name = self.tree.model.name
        self.base_frame = base_frame or self.tree.root
        self.tip_frame = tip_frame or self.tree.default_tip(self.base_frame)
        path = self.tree.path(self.base_frame, self.tip_frame)
        chain_movable = [j.name for j in path if j.type in MOVABLE_TYPES]
        unsupported = [f"'{j.name}' ({j.type})" for j in path
                       if j.type not in MOVABLE_TYPES + ('fixed',)]
        if unsupported:
            raise RobotModelError('the chain has joints of a type this package does not '
                                  'control: ' + ', '.join(unsupported))
        joints = list(joints) or chain_movable
        outside = [name for name in joints if name not in chain_movable]
        if outside:
            raise RobotModelError(
                f"joints {outside} are not movable joints of the chain from '{self.base_frame}' "
                f"to '{self.tip_frame}' (which has {chain_movable})")
        if len(set(joints)) != len(joints):
            raise RobotModelError(f'joints {joints} lists a joint twice')
        if not joints:
            raise RobotModelError(no_movable_joints(self.tree, self.base_frame, self.tip_frame,
                                                    tip_given=bool(tip_frame)))
        self.joint_names = list(joints)
        self.dof = len(joints)
        self.uncontrolled_joint_names = [name for name in chain_movable if name not in joints]
        self.locked = locked_joints(self.tree, chain_movable)
        self.model = pin.buildReducedModel(self.tree.model, self.locked,
                                           pin.neutral(self.tree.model))
        self._to_base = reroot(self.model, self.base_frame)
        # Chain (Pinocchio velocity) order of each controlled joint, in command order; of the
        # others.
        order = {self.model.names[i]: self.model.joints[i].idx_v
                 for i in range(1, self.model.njoints)}
        self._pin_index = np.array([order[name] for name in self.joint_names])
        self._held_index = np.array([order[name] for name in self.uncontrolled_joint_names],
                                    dtype=int)
        rows = np.array([joint_limits(self.tree, self.tree.joints[name])
                         for name in self.joint_names], dtype=float)
        # Contiguous copies: the compiled IK step takes them as they are.
        lower, upper, velocity, effort = (np.ascontiguousarray(column) for column in rows.T)
        self.limits = JointLimits(lower=lower, upper=upper, velocity=velocity, effort=effort)
        self.joint_types = [self.tree.joints[name].type for name in self.joint_names]
        self.tip_frame_id = self.model.getFrameId(self.tip_frame)
        self.data = self.model.createData()
        # The chain's positions, one per joint (velocity order): the uncontrolled joints'
        # stay here between calls.
        self._positions = np.zeros(self.model.nv)
        columns = np.full(self.model.nv, -1)
        columns[self._pin_index] = np.arange(self.dof)
        self._chain = chain_table(self.model, self.tip_frame_id, columns)
        self._reach = float(np.linalg.norm(
            self._chain[1:, chain_kernel.TRANSLATION:chain_kernel.AXIS], axis=1).sum())

    @classmethod
    def from_file(cls, path: str, **kwargs) -> 'RobotModel':
        """Load a model from a URDF file path (keyword arguments as for the constructor).

        Its :attr:`urdf_directory` is the file's, where relative mesh filenames start.
        """
        model = cls(read_urdf_file(path), **kwargs)
        model.urdf_directory = os.path.dirname(os.path.abspath(path))
        return model

    def chain_geometry(self, geometry: pin.GeometryModel) -> pin.GeometryModel:
        """A geometry model of the whole robot (:attr:`tree`'s model) placed on the chain.

        Locks what :attr:`model` locks and makes ``base_frame`` its world, as for the model.
        """
        _, placed = pin.buildReducedModel(self.tree.model, geometry, self.locked,
                                          pin.neutral(self.tree.model))
        reroot_geometry(placed, self._to_base)
        return placed

    # -- the uncontrolled joints of the chain ---------------------------------------------------

    @property
    def uncontrolled_positions(self) -> np.ndarray:
        """Positions of :attr:`uncontrolled_joint_names` in use [rad or m] (a copy)."""
        return self._positions[self._held_index]

    def set_uncontrolled_positions(
            self, positions: Union[Mapping[str, float], Sequence[float], np.ndarray]) -> None:
        """Set where the chain's uncontrolled joints are, for every later pose and torque.

        Args:
            positions: [rad or m] either a mapping from joint name to position (any of
                :attr:`uncontrolled_joint_names`; those not named keep their value), or a
                sequence with one value per uncontrolled joint, in that order.

        Raises:
            RobotModelError: for an unknown name, a wrong count or a value that is not finite;
                then nothing changes.
        """
        names = self.uncontrolled_joint_names
        if isinstance(positions, Mapping):
            unknown = [name for name in positions if name not in names]
            if unknown:
                raise RobotModelError(f'{unknown} are not uncontrolled joints of the chain '
                                      f'(which are {names})')
            index = np.array([self._held_index[names.index(name)] for name in positions],
                             dtype=int)
            values = list(positions.values())
        else:
            index = self._held_index
            values = positions
        try:
            values = np.array(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise RobotModelError('uncontrolled joint positions must be numbers, got '
                                  f'{positions!r}') from None
        if values.shape != index.shape:
            raise RobotModelError(f'{values.size} uncontrolled joint positions given, but the '
                                  f'chain has {len(names)} uncontrolled joints ({names})')
        if not np.all(np.isfinite(values)):
            raise RobotModelError(f'uncontrolled joint positions must be finite, got {values}')
        self._positions[index] = values
        self._chain[index, chain_kernel.HELD] = values

    # -- kinematics -----------------------------------------------------------------------------

    def configuration(self, q) -> np.ndarray:
        """Pinocchio's configuration of the chain with the controlled joints at ``q`` (new)."""
        positions = self._positions.copy()
        positions[self._pin_index] = q
        return configuration(self.model, positions)

    def _joint_positions(self, q) -> np.ndarray:
        """``q`` as the compiled kinematics takes it: n float64 numbers in one dimension."""
        if not (type(q) is np.ndarray and q.dtype is _FLOAT and q.ndim == 1):
            q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape[0] != self.dof:
            raise ValueError(f'q has {q.shape[0]} values, the model {self.dof} joints')
        return q

    @property
    def kinematic_chain(self) -> np.ndarray:
        """The chain table the compiled kinematics take (:mod:`.kernels.chain`). Read only.

        It holds the uncontrolled joints' positions as :meth:`set_uncontrolled_positions` set
        them.
        """
        return self._chain

    @property
    def reach(self) -> float:
        """The farthest the tip could be from the first joint [m] (an upper bound).

        The sum of the distances from each joint to the next and from the last to the tip.
        """
        return self._reach

    def _kinematics(self, q, jacobian: np.ndarray) -> np.ndarray:
        """Tip pose (R; p) as a new (4, 3) array and, into ``jacobian``, its Jacobian."""
        pose = np.empty((4, 3))   # per call: the tip kinematics share no buffer between threads
        if not chain_kernel.tip_kinematics(self._chain, self._joint_positions(q), pose,
                                           jacobian):
            raise ValueError(f'the Jacobian buffer must be (6, {self.dof})')
        return pose

    def forward_kinematics(self, q: np.ndarray) -> pin.SE3:
        """Pose of ``tip_frame`` in ``base_frame`` at joint positions ``q`` (a copy)."""
        return self.tip_pose_and_jacobian(q)[0]

    def frame_pose(self, q: np.ndarray, frame: str) -> pin.SE3:
        """Pose of any link ``frame`` of the model in ``base_frame`` at ``q`` (a copy)."""
        pin.framesForwardKinematics(self.model, self.data, self.configuration(q))
        return pin.SE3(self.data.oMf[self.model.getFrameId(frame)])

    def tip_pose_and_jacobian(self, q: np.ndarray) -> tuple:
        """Tip pose and its 6×n Jacobian at ``q``, in one pass.

        The Jacobian is in LOCAL_WORLD_ALIGNED: rows 0–2 are the tip origin's linear velocity
        and rows 3–5 the angular velocity, both in ``base_frame`` axes; columns in command
        order. Returns ``(pose, jacobian)`` (a pin.SE3 and a new array).
        """
        jacobian = np.empty((6, self.dof))
        pose = self._kinematics(q, jacobian)
        se3 = pin.SE3.Identity()   # then set: cheaper than the constructor from arrays
        se3.rotation = pose[:3]
        se3.translation = pose[3]
        return se3, jacobian

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The 6×n tip Jacobian at ``q`` (see :meth:`tip_pose_and_jacobian`)."""
        jacobian = np.empty((6, self.dof))
        self._kinematics(q, jacobian)
        return jacobian

    # -- dynamics -----------------------------------------------------------------------------

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                         gravity: Sequence[float] = (0.0, 0.0, -9.81)) -> np.ndarray:
        """Joint torques [N·m] for motion (q, v, a) under ``gravity`` (RNEA), command order.

        The uncontrolled joints of the chain stand still at their set positions.
        """
        self.model.gravity.linear = np.asarray(gravity, dtype=float)
        v_pin = np.zeros(self.model.nv)
        a_pin = np.zeros(self.model.nv)
        v_pin[self._pin_index] = v
        a_pin[self._pin_index] = a
        tau = pin.rnea(self.model, self.data, self.configuration(q), v_pin, a_pin)
        return np.asarray(tau)[self._pin_index]

    def middle_of_range(self) -> np.ndarray:
        """The middle of each joint's range (0 for unlimited joints)."""
        lower = np.where(np.isfinite(self.limits.lower), self.limits.lower, 0.0)
        upper = np.where(np.isfinite(self.limits.upper), self.limits.upper, 0.0)
        return 0.5 * (lower + upper)
