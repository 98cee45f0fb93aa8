"""Robot model: a serial chain of a URDF as a Pinocchio model (§8.1, §8.4 of the note).

:mod:`.urdf` reads and checks the description. The path from ``base_frame`` to ``tip_frame``
becomes a Pinocchio model whose joints are exactly the movable joints on that path, one
coordinate each (continuous joints included): the controlled ones (``joints``, in command
order) and the *uncontrolled* ones, which other controllers move (a torso lift under an arm).
Their positions are configuration the owner sets (:meth:`RobotModel.set_uncontrolled_positions`,
from the measured joint states) and every pose, Jacobian and torque uses. Everything else (fixed
joints, movable joints off the path: another arm, the fingers) is folded at position zero into
the body of the chain link it hangs from, so masses stay right for dynamics and nothing off the
path costs time: the model is the chain and what moves it, whatever the size of the robot.

Forward kinematics and the tip Jacobian run as one compiled call over a table of the chain
(:mod:`.kernels.chain`), made from this Pinocchio model; other frames and dynamics use Pinocchio.

Units: metres, radians, seconds, kilograms, newtons.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Mapping, Optional, Sequence, Set, Union

import numpy as np
import pinocchio as pin

from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.kernels import chain as chain_kernel
from trajectory_ik.core.urdf import MOVABLE_TYPES
from trajectory_ik.core.urdf import parse_urdf
from trajectory_ik.core.urdf import read_urdf_file
from trajectory_ik.core.urdf import URDF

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


def _origin(element) -> np.ndarray:
    origin = getattr(element, 'origin', None)
    return np.eye(4) if origin is None else origin


def _se3(matrix: np.ndarray) -> pin.SE3:
    return pin.SE3(matrix[:3, :3].copy(), matrix[:3, 3].copy())


def _joint_model(joint) -> pin.JointModel:
    axis = joint.axis if joint.axis is not None else np.array([1.0, 0.0, 0.0])
    unit = {(1, 0, 0): 'X', (0, 1, 0): 'Y', (0, 0, 1): 'Z'}.get(tuple(np.round(axis, 12)))
    if joint.type == 'prismatic':
        if unit:
            return getattr(pin, 'JointModelP' + unit)()
        return pin.JointModelPrismaticUnaligned(axis)
    if unit:
        return getattr(pin, 'JointModelR' + unit)()
    return pin.JointModelRevoluteUnaligned(axis)


def _inertia(link) -> Optional[pin.Inertia]:
    inertial = link.inertial
    if inertial is None or not inertial.mass > 0.0:
        return None
    frame = _origin(inertial)
    rotation = frame[:3, :3]
    return pin.Inertia(float(inertial.mass), frame[:3, 3].copy(),
                       rotation @ inertial.inertia @ rotation.T)


def _limits_of(joint) -> tuple:
    limit = joint.limit
    lower, upper = -math.inf, math.inf
    velocity, effort = FALLBACK_VELOCITY_LIMIT.get(joint.type, math.inf), math.inf
    if limit is not None:
        if joint.type != 'continuous' and limit.lower is not None and limit.upper is not None:
            lower, upper = float(limit.lower), float(limit.upper)
        if limit.velocity is not None and limit.velocity > 0.0:
            velocity = float(limit.velocity)
        if limit.effort is not None and limit.effort > 0.0:
            effort = float(limit.effort)
    if lower > upper:
        raise RobotModelError(f"joint '{joint.name}' has lower limit {lower} above upper {upper}")
    return lower, upper, velocity, effort


def build_pinocchio_model(urdf: URDF, root_link: str, movable: Set[str]) -> pin.Model:
    """The Pinocchio model of the tree below ``root_link``, fixed at that link.

    Built by walking the link tree with this package's own URDF reader, not Pinocchio's
    (urdfdom's) parser: descriptions it refuses (a ``<limit>`` without ``effort``, say) load
    here as they load in PyBullet. Joints in ``movable`` become Pinocchio joints (continuous
    ones as one angle, like revolute); every other joint is folded at position zero into the
    body it hangs from. Links and joints get frames under their own names.

    Args:
        urdf: the parsed description.
        root_link: the link the model starts at (its world frame).
        movable: names of the joints that move.
    """
    model = pin.Model()
    model.name = urdf.robot.name
    # Each link: (pinocchio joint it rides on, its placement in that joint's frame).
    stack = [(root_link, 0, np.eye(4))]
    frame_parent = {0: 0}
    while stack:
        link_name, owner, placement = stack.pop()
        inertia = _inertia(urdf.link(link_name))
        if inertia is not None and owner != 0:
            model.appendBodyToJoint(owner, inertia, _se3(placement))
        model.addFrame(pin.Frame(link_name, owner, frame_parent[owner], _se3(placement),
                                 pin.FrameType.BODY))
        for joint in urdf.child_joints(link_name):
            origin = placement @ _origin(joint)
            if joint.name in movable:
                lower, upper, velocity, effort = _limits_of(joint)
                joint_id = model.addJoint(
                    owner, _joint_model(joint), _se3(origin), joint.name,
                    np.array([min(effort, 1e9)]), np.array([min(velocity, 1e9)]),
                    np.array([max(lower, -1e9)]), np.array([min(upper, 1e9)]))
                frame_parent[joint_id] = model.addFrame(
                    pin.Frame(joint.name, joint_id, frame_parent[owner], pin.SE3.Identity(),
                              pin.FrameType.JOINT))
                stack.append((joint.child, joint_id, np.eye(4)))
            else:
                stack.append((joint.child, owner, origin))
    return model


def chain_table(model: pin.Model, tip_frame_id: int, columns: Sequence[int]) -> np.ndarray:
    """The table of :mod:`.kernels.chain` for a serial Pinocchio model and its tip frame.

    One row per joint (its placement, unit axis, kind, and ``columns[i]``: its command index,
    or −1 where it is not controlled, held at 0 until set) and one for the tip frame's
    placement on the last joint.
    """
    kinds = {'R': chain_kernel.REVOLUTE, 'P': chain_kernel.PRISMATIC}
    if (any(model.parents[i] != i - 1 for i in range(1, model.njoints))
            or model.frames[tip_frame_id].parentJoint != model.njoints - 1):
        raise ValueError('chain_table takes a serial chain whose tip is on the last joint')
    table = np.zeros((model.njoints, chain_kernel.ROW))
    for i in range(1, model.njoints):
        joint = model.joints[i]
        name = joint.shortname()[len('JointModel'):]
        if name.endswith('Unaligned'):
            axis = np.asarray(joint.extract().axis, dtype=float)
        else:
            axis = np.eye(3)['XYZ'.index(name[-1])]
        placement = model.jointPlacements[i]
        row = table[i - 1]
        row[:chain_kernel.TRANSLATION] = placement.rotation.reshape(-1)
        row[chain_kernel.TRANSLATION:chain_kernel.AXIS] = placement.translation
        row[chain_kernel.AXIS:chain_kernel.KIND] = axis
        row[chain_kernel.KIND] = kinds[name[0]]
        row[chain_kernel.COLUMN] = columns[i - 1]
    tip = model.frames[tip_frame_id].placement
    table[-1, :chain_kernel.TRANSLATION] = tip.rotation.reshape(-1)
    table[-1, chain_kernel.TRANSLATION:chain_kernel.AXIS] = tip.translation
    table[-1, chain_kernel.KIND] = chain_kernel.TIP
    table[-1, chain_kernel.COLUMN] = -1.0
    return table


class RobotModel:
    """Kinematics and dynamics of the chain of a URDF from ``base_frame`` to ``tip_frame``.

    Configuration vectors ``q`` are the controlled joints' positions in command order, the
    order of :attr:`joint_names`; the chain's uncontrolled movable joints take the positions
    last given to :meth:`set_uncontrolled_positions` (0 until then).

    Attributes:
        urdf_xml: the URDF text the model came from; urdf: the parsed :class:`~.urdf.URDF`.
        robot_name: the robot's name in the URDF.
        base_frame: link the poses are expressed in.
        tip_frame: link whose pose is tracked (the hand).
        joint_names: controlled joints, in command order; dof: their number.
        uncontrolled_joint_names: the movable joints of the chain that are not controlled,
            base first (they move the hand, but another controller moves them).
        limits: the controlled joints' :class:`JointLimits`.
        joint_types: the controlled joints' URDF types.
        model, data: the Pinocchio model (in chain order: every movable joint of the chain)
            and its workspace; tip_frame_id: the tip's frame there.

    The tip's pose and Jacobian may be asked from several threads at once; :meth:`frame_pose`
    and :meth:`inverse_dynamics` use the one Pinocchio workspace, one thread at a time.
    """

    def __init__(self, urdf_xml: str, *, base_frame: str = '', tip_frame: str = '',
                 joints: Sequence[str] = ()):
        self.urdf_xml = urdf_xml
        self.urdf = parse_urdf(urdf_xml)
        self.robot_name = self.urdf.robot.name
        self.base_frame = base_frame or self.urdf.root
        self.tip_frame = tip_frame or self.urdf.default_tip(self.base_frame)
        path = self.urdf.path(self.base_frame, self.tip_frame)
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
            raise RobotModelError(f"the chain from '{self.base_frame}' to '{self.tip_frame}' "
                                  'has no movable joints')
        self.joint_names = list(joints)
        self.dof = len(joints)
        self.uncontrolled_joint_names = [name for name in chain_movable if name not in joints]
        self.model = build_pinocchio_model(self.urdf, self.base_frame, set(chain_movable))
        # Chain (Pinocchio) order of each controlled joint, in command order; of the others.
        order = {self.model.names[i]: i - 1 for i in range(1, self.model.njoints)}
        self._pin_index = np.array([order[name] for name in self.joint_names])
        self._held_index = np.array([order[name] for name in self.uncontrolled_joint_names],
                                    dtype=int)
        by_name = {j.name: j for j in self.urdf.robot.joints}
        rows = np.array([_limits_of(by_name[name]) for name in self.joint_names], dtype=float)
        # Contiguous copies: the compiled IK step takes them as they are.
        lower, upper, velocity, effort = (np.ascontiguousarray(column) for column in rows.T)
        self.limits = JointLimits(lower=lower, upper=upper, velocity=velocity, effort=effort)
        self.joint_types = [by_name[name].type for name in self.joint_names]
        self.tip_frame_id = self.model.getFrameId(self.tip_frame)
        self.data = self.model.createData()
        # The chain configuration: the uncontrolled joints' positions stay here between calls.
        self._q_pin = np.zeros(self.model.nq)
        self._identity_order = bool(np.array_equal(self._pin_index, np.arange(self.model.nq)))
        columns = np.full(self.model.nq, -1)
        columns[self._pin_index] = np.arange(self.dof)
        self._chain = chain_table(self.model, self.tip_frame_id, columns)

    @classmethod
    def from_file(cls, path: str, **kwargs) -> 'RobotModel':
        """Load a model from a URDF file path (keyword arguments as for the constructor)."""
        return cls(read_urdf_file(path), **kwargs)

    # -- the uncontrolled joints of the chain ---------------------------------------------------

    @property
    def uncontrolled_positions(self) -> np.ndarray:
        """Positions of :attr:`uncontrolled_joint_names` in use [rad or m] (a copy)."""
        return self._q_pin[self._held_index]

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
        self._q_pin[index] = values
        self._chain[index, chain_kernel.HELD] = values

    # -- kinematics -----------------------------------------------------------------------------

    def _to_pin(self, q) -> np.ndarray:
        """The chain configuration with the controlled joints at ``q`` (command order)."""
        if self._identity_order:
            self._q_pin[:] = q
        else:
            self._q_pin[self._pin_index] = q
        return self._q_pin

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
        pin.framesForwardKinematics(self.model, self.data, self._to_pin(q))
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
        tau = pin.rnea(self.model, self.data, self._to_pin(q).copy(), v_pin, a_pin)
        return np.asarray(tau)[self._pin_index]

    def middle_of_range(self) -> np.ndarray:
        """The middle of each joint's range (0 for unlimited joints)."""
        lower = np.where(np.isfinite(self.limits.lower), self.limits.lower, 0.0)
        upper = np.where(np.isfinite(self.limits.upper), self.limits.upper, 0.0)
        return 0.5 * (lower + upper)
