"""Robot model: a serial chain of a URDF as a Pinocchio model (§8.1, §8.4 of the note).

yourdfpy parses and validates the URDF; the chain from ``base_frame`` to ``tip_frame`` is then
built joint by joint into a Pinocchio model whose configuration is exactly the controlled joints
(one coordinate each, continuous joints included), so ``q`` vectors never carry hidden entries.
Everything hanging rigidly off a chain link (fixed joints, and movable joints that are not
controlled, held at zero) is folded into that link's body, so masses stay right for dynamics.

Units: metres, radians, seconds, kilograms, newtons.
"""
from __future__ import annotations

from dataclasses import dataclass
import io
import math
import os
import re
from typing import Optional, Sequence

from lxml import etree
import numpy as np
import pinocchio as pin
import yourdfpy

from trajectory_ik.core.errors import RobotModelError

MOVABLE_TYPES = ('revolute', 'continuous', 'prismatic')
_LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
# Speed limits for joints whose URDF gives none (a continuous joint may omit <limit>): no
# command is ever unbounded [rad/s, m/s].
FALLBACK_VELOCITY_LIMIT = {'revolute': 2.0, 'continuous': 2.0, 'prismatic': 0.5}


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


def parse_urdf(urdf_xml: str) -> yourdfpy.URDF:
    """Parse and validate URDF XML text with yourdfpy, raising :class:`RobotModelError`."""
    if not urdf_xml or not urdf_xml.strip():
        raise RobotModelError('the robot description is empty')
    # lxml refuses text that declares an encoding (common in real files): drop the
    # declaration; and check well-formedness first, for lxml's own message.
    urdf_xml = re.sub(r'^\s*<\?xml[^>]*\?>', '', urdf_xml, count=1)
    try:
        etree.fromstring(urdf_xml)
    except etree.XMLSyntaxError as exc:
        raise RobotModelError(f'the robot description is not valid URDF XML: {exc}') from None
    try:
        urdf = yourdfpy.URDF.load(io.StringIO(urdf_xml), load_meshes=False,
                                  build_scene_graph=False, build_collision_scene_graph=False)
    except Exception as exc:  # lxml and yourdfpy raise many types; all mean "unreadable"
        raise RobotModelError(f'the robot description is not valid URDF XML: {exc}') from None
    if not urdf.robot.links:
        raise RobotModelError('the robot description has no links')
    link_names = {link.name for link in urdf.robot.links}
    for joint in urdf.robot.joints:
        for role, name in (('parent', joint.parent), ('child', joint.child)):
            if name not in link_names:
                raise RobotModelError(
                    f"joint '{joint.name}' names {role} link '{name}', which does not exist")
    return urdf


def read_urdf_file(path: str) -> str:
    """Read a URDF file's text, raising :class:`RobotModelError` if it cannot be read."""
    try:
        with open(os.path.expanduser(path), encoding='utf-8') as handle:
            return handle.read()
    except OSError as exc:
        raise RobotModelError(f"cannot read URDF file '{path}': {exc.strerror}") from None


def _origin(joint_or_inertial) -> np.ndarray:
    origin = getattr(joint_or_inertial, 'origin', None)
    return np.eye(4) if origin is None else np.asarray(origin, dtype=float)


def _se3(matrix: np.ndarray) -> pin.SE3:
    return pin.SE3(matrix[:3, :3].copy(), matrix[:3, 3].copy())


def root_link(urdf: yourdfpy.URDF) -> str:
    """The link that is no joint's child (the URDF's root)."""
    children = {joint.child for joint in urdf.robot.joints}
    roots = [link.name for link in urdf.robot.links if link.name not in children]
    if len(roots) != 1:
        raise RobotModelError(f'the URDF must have exactly one root link, found {roots}')
    return roots[0]


def default_tip_frame(urdf: yourdfpy.URDF, base_frame: str) -> str:
    """The end of the longest serial chain below ``base_frame``.

    From the base, follow the only child; where the tree branches, follow the one branch that
    still has movable joints (an arm next to a fixed sensor mount); stop where several branches
    have movable joints (the fingers of a hand). Past the last movable joint, where only fixed
    frames branch off, follow the deepest chain of them (a flange and its tool0, not the
    force-torque sensor frame beside them, as in UR descriptions); stop where two are equally
    deep.
    """
    children: dict = {}
    for joint in urdf.robot.joints:
        children.setdefault(joint.parent, []).append(joint)

    def has_movable(link: str) -> bool:
        return any(j.type in MOVABLE_TYPES or has_movable(j.child)
                   for j in children.get(link, []))

    def depth(link: str) -> int:
        return max((1 + depth(j.child) for j in children.get(link, [])), default=0)

    link = base_frame
    while True:
        below = children.get(link, [])
        if len(below) == 1:
            link = below[0].child
            continue
        moving = [j for j in below if j.type in MOVABLE_TYPES or has_movable(j.child)]
        if len(below) > 1 and len(moving) == 1:
            link = moving[0].child
            continue
        if len(below) > 1 and not moving:
            depths = [depth(j.child) for j in below]
            if depths.count(max(depths)) == 1:
                link = below[depths.index(max(depths))].child
                continue
        return link


def chain_joints(urdf: yourdfpy.URDF, base_frame: str, tip_frame: str) -> list:
    """Joints (yourdfpy objects) on the path from ``base_frame`` down to ``tip_frame``."""
    link_names = {link.name for link in urdf.robot.links}
    for role, name in (('base_frame', base_frame), ('tip_frame', tip_frame)):
        if name not in link_names:
            raise RobotModelError(f"{role} '{name}' is not a link of the URDF")
    parent_joint = {joint.child: joint for joint in urdf.robot.joints}
    path = []
    link = tip_frame
    while link != base_frame:
        joint = parent_joint.get(link)
        if joint is None:
            raise RobotModelError(f"there is no chain from base_frame '{base_frame}' down to "
                                  f"tip_frame '{tip_frame}'")
        path.append(joint)
        link = joint.parent
    return path[::-1]


def _joint_model(joint) -> pin.JointModel:
    axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=float)
    norm = np.linalg.norm(axis)
    if not np.isfinite(norm) or norm < 1e-9:
        raise RobotModelError(f"joint '{joint.name}' has a zero axis")
    axis = axis / norm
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
    if inertial is None or inertial.mass is None or inertial.mass <= 0.0:
        return None
    frame = _origin(inertial)
    rotation = frame[:3, :3]
    tensor = np.asarray(inertial.inertia if inertial.inertia is not None else np.zeros((3, 3)))
    return pin.Inertia(float(inertial.mass), frame[:3, 3].copy(),
                       rotation @ tensor @ rotation.T)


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


class RobotModel:
    """Kinematics and dynamics of the controlled chain of a URDF.

    Configuration vectors ``q`` are in command order, the order of :attr:`joint_names`.

    Attributes:
        urdf_xml: the URDF text the model came from.
        base_frame: link the poses are expressed in.
        tip_frame: link whose pose is tracked (the hand).
        joint_names: controlled joints, in command order.
        limits: their :class:`JointLimits`.
        model, data: the Pinocchio model (in chain order) and its workspace.
    """

    def __init__(self, urdf_xml: str, *, base_frame: str = '', tip_frame: str = '',
                 joints: Sequence[str] = ()):
        self.urdf_xml = urdf_xml
        self.urdf = parse_urdf(urdf_xml)
        self.robot_name = self.urdf.robot.name
        self.base_frame = base_frame or root_link(self.urdf)
        self.tip_frame = tip_frame or default_tip_frame(self.urdf, self.base_frame)
        chain = chain_joints(self.urdf, self.base_frame, self.tip_frame)
        chain_movable = [j.name for j in chain if j.type in MOVABLE_TYPES]
        unsupported = [f"'{j.name}' ({j.type})" for j in chain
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
        self._build(set(joints))
        # Command order -> Pinocchio (chain) order.
        pin_names = [self.model.names[i] for i in range(1, self.model.njoints)]
        self._pin_index = np.array([pin_names.index(name) for name in self.joint_names])
        by_name = {j.name: j for j in self.urdf.robot.joints}
        rows = np.array([_limits_of(by_name[name]) for name in self.joint_names], dtype=float)
        # Contiguous copies: the compiled IK step takes them as they are.
        lower, upper, velocity, effort = (np.ascontiguousarray(column) for column in rows.T)
        self.limits = JointLimits(lower=lower, upper=upper, velocity=velocity, effort=effort)
        self.joint_types = [by_name[name].type for name in self.joint_names]
        self.tip_frame_id = self.model.getFrameId(self.tip_frame)
        self.data = self.model.createData()
        self._q_pin = np.zeros(self.dof)
        self._identity_order = bool(np.array_equal(self._pin_index, np.arange(self.dof)))

    @classmethod
    def from_file(cls, path: str, **kwargs) -> 'RobotModel':
        """Load a model from a URDF file path (keyword arguments as for the constructor)."""
        return cls(read_urdf_file(path), **kwargs)

    def _build(self, controlled: set) -> None:
        """Build the Pinocchio model by walking the link tree from the base."""
        model = pin.Model()
        model.name = self.urdf.robot.name
        children: dict = {}
        for joint in self.urdf.robot.joints:
            children.setdefault(joint.parent, []).append(joint)
        links = {link.name: link for link in self.urdf.robot.links}
        # Each link: (pinocchio joint it rides on, its placement in that joint's frame).
        stack = [(self.base_frame, 0, np.eye(4))]
        frame_parent = {0: 0}
        while stack:
            link_name, owner, placement = stack.pop()
            inertia = _inertia(links[link_name])
            if inertia is not None and owner != 0:
                model.appendBodyToJoint(owner, inertia, _se3(placement))
            model.addFrame(pin.Frame(link_name, owner, frame_parent[owner], _se3(placement),
                                     pin.FrameType.BODY))
            for joint in children.get(link_name, []):
                origin = placement @ _origin(joint)
                if joint.name in controlled:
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
        self.model = model

    # -- conversions between command order and Pinocchio order ---------------------------------

    def _to_pin(self, q: np.ndarray) -> np.ndarray:
        if self._identity_order:
            self._q_pin[:] = q
        else:
            self._q_pin[self._pin_index] = q
        return self._q_pin

    # -- kinematics ---------------------------------------------------------------------------

    def forward_kinematics(self, q: np.ndarray) -> pin.SE3:
        """Pose of ``tip_frame`` in ``base_frame`` at joint positions ``q`` (a copy)."""
        pin.forwardKinematics(self.model, self.data, self._to_pin(q))
        return pin.updateFramePlacement(self.model, self.data, self.tip_frame_id).copy()

    def frame_pose(self, q: np.ndarray, frame: str) -> pin.SE3:
        """Pose of any link ``frame`` of the model in ``base_frame`` at ``q`` (a copy)."""
        pin.framesForwardKinematics(self.model, self.data, self._to_pin(q))
        return pin.SE3(self.data.oMf[self.model.getFrameId(frame)])

    def tip_pose_and_jacobian(self, q: np.ndarray) -> tuple:
        """Tip pose and its 6×n Jacobian at ``q``, in one pass.

        The Jacobian is in LOCAL_WORLD_ALIGNED: rows 0–2 are the tip origin's linear velocity
        and rows 3–5 the angular velocity, both in ``base_frame`` axes; columns in command
        order. Returns ``(pose, jacobian)``.
        """
        # One call: forward kinematics along the chain, the tip placement and its Jacobian.
        jacobian = pin.computeFrameJacobian(self.model, self.data, self._to_pin(q),
                                            self.tip_frame_id, _LOCAL_WORLD_ALIGNED)
        pose = self.data.oMf[self.tip_frame_id].copy()
        return pose, jacobian if self._identity_order else jacobian[:, self._pin_index]

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """The 6×n tip Jacobian at ``q`` (see :meth:`tip_pose_and_jacobian`)."""
        return self.tip_pose_and_jacobian(q)[1]

    # -- dynamics -----------------------------------------------------------------------------

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                         gravity: Sequence[float] = (0.0, 0.0, -9.81)) -> np.ndarray:
        """Joint torques [N·m] for motion (q, v, a) under ``gravity`` (RNEA), command order."""
        self.model.gravity.linear = np.asarray(gravity, dtype=float)
        v_pin = np.empty(self.dof)
        a_pin = np.empty(self.dof)
        v_pin[self._pin_index] = v
        a_pin[self._pin_index] = a
        tau = pin.rnea(self.model, self.data, self._to_pin(q).copy(), v_pin, a_pin)
        return np.asarray(tau)[self._pin_index]

    def middle_of_range(self) -> np.ndarray:
        """The middle of each joint's range (0 for unlimited joints)."""
        lower = np.where(np.isfinite(self.limits.lower), self.limits.lower, 0.0)
        upper = np.where(np.isfinite(self.limits.upper), self.limits.upper, 0.0)
        return 0.5 * (lower + upper)
