"""A small URDF reader: the links, joints and materials of a robot description, checked.

It reads what the robot model and the simulator use (:mod:`.urdf_elements`), with the standard
library's XML parser:
links with their inertial, visual and collision elements (box, cylinder, sphere and mesh
geometry, mesh filename and scale, materials), and joints with type, parent, child, origin,
axis, limit, dynamics and mimic. Everything else in the file (``<gazebo>``, ``<transmission>``,
``<ros2_control>``, sensors) is left alone. Errors are one sentence each, raised as
:class:`~trajectory_ik.core.errors.RobotModelError`.

Poses (``origin``) are 4×4 homogeneous matrices, from URDF's ``xyz`` [m] and ``rpy`` [rad]
(fixed axes: R = Rz(yaw) Ry(pitch) Rx(roll)); ``None`` where the element has no ``<origin>``.
Units as in URDF: metres, radians, kilograms, kg·m², newtons (N·m), m/s (rad/s).
"""
from __future__ import annotations

import math
import os
import re
from typing import Dict, List, Optional, Tuple
import xml.etree.ElementTree as ElementTree

import numpy as np

from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.urdf_elements import Box
from trajectory_ik.core.urdf_elements import Collision
from trajectory_ik.core.urdf_elements import Cylinder
from trajectory_ik.core.urdf_elements import Dynamics
from trajectory_ik.core.urdf_elements import Geometry
from trajectory_ik.core.urdf_elements import Inertial
from trajectory_ik.core.urdf_elements import Joint
from trajectory_ik.core.urdf_elements import Limit
from trajectory_ik.core.urdf_elements import Link
from trajectory_ik.core.urdf_elements import Material
from trajectory_ik.core.urdf_elements import Mesh
from trajectory_ik.core.urdf_elements import Mimic
from trajectory_ik.core.urdf_elements import Robot
from trajectory_ik.core.urdf_elements import Sphere
from trajectory_ik.core.urdf_elements import Visual

#: Joint types that move (one coordinate each; continuous is revolute without limits).
MOVABLE_TYPES = ('revolute', 'continuous', 'prismatic')
#: Every joint type URDF defines.
JOINT_TYPES = MOVABLE_TYPES + ('fixed', 'floating', 'planar')

_XML_DECLARATION = re.compile(r'^\s*<\?xml[^>]*\?>')


# -- reading elements ----------------------------------------------------------------------------

def _parse_numbers(text: str, attribute: str, count: int, what: str) -> list:
    """``count`` finite numbers from the space-separated ``text`` of ``attribute``."""
    try:
        values = [float(word) for word in text.split()]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(value) for value in values):
        raise RobotModelError(f"{what}: {attribute}='{text}' must be {count} finite "
                              f"number{'s' if count > 1 else ''}")
    return values


def _numbers(element, attribute: str, count: int, what: str,
             default: Optional[Tuple[float, ...]] = None) -> Optional[np.ndarray]:
    """``count`` numbers from an element's attribute (``default``, or None, where absent)."""
    text = element.get(attribute) if element is not None else None
    if text is None:
        return None if default is None else np.array(default, dtype=float)
    return np.array(_parse_numbers(text, attribute, count, what))


def _number(element, attribute: str, what: str, required: bool = False) -> Optional[float]:
    if element is None or element.get(attribute) is None:
        if required:
            raise RobotModelError(f'{what} has no {attribute} attribute')
        return None
    return _parse_numbers(element.get(attribute), attribute, 1, what)[0]


def _name(element, what: str) -> str:
    name = element.get('name')
    if not name:
        raise RobotModelError(f'{what} has no name attribute')
    return name


def rotation_from_rpy(rpy) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), URDF's fixed-axis roll-pitch-yaw [rad]."""
    roll, pitch, yaw = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _origin(element, what: str) -> Optional[np.ndarray]:
    origin = element.find('origin')
    if origin is None:
        return None
    pose = np.eye(4)
    pose[:3, 3] = _numbers(origin, 'xyz', 3, f'the origin of {what}', (0.0, 0.0, 0.0))
    pose[:3, :3] = rotation_from_rpy(_numbers(origin, 'rpy', 3, f'the origin of {what}',
                                              (0.0, 0.0, 0.0)))
    return pose


def _material(element, what: str) -> Material:
    color = element.find('color')
    texture = element.find('texture')
    return Material(name=element.get('name', ''),
                    color=None if color is None else _numbers(color, 'rgba', 4, what),
                    texture=None if texture is None else texture.get('filename'))


def _geometry(element, what: str) -> Geometry:
    geometry = element.find('geometry')
    shapes = [] if geometry is None else [child for child in geometry
                                          if isinstance(child.tag, str)]
    if len(shapes) != 1:
        raise RobotModelError(f'{what} must have one <geometry> with one shape in it')
    shape = shapes[0]
    if shape.tag == 'box':
        if shape.get('size') is None:
            raise RobotModelError(f'{what}: <box> has no size attribute')
        return Geometry(box=Box(_numbers(shape, 'size', 3, what)))
    if shape.tag == 'cylinder':
        return Geometry(cylinder=Cylinder(_number(shape, 'radius', what, True),
                                          _number(shape, 'length', what, True)))
    if shape.tag == 'sphere':
        return Geometry(sphere=Sphere(_number(shape, 'radius', what, True)))
    if shape.tag == 'mesh':
        filename = shape.get('filename')
        if not filename:
            raise RobotModelError(f'{what}: <mesh> has no filename attribute')
        scale = shape.get('scale')
        if scale is not None and len(scale.split()) == 1:   # one number: the same on all axes
            scale = ' '.join([scale.strip()] * 3)
        return Geometry(mesh=Mesh(filename, None if scale is None else np.array(_parse_numbers(
            scale, 'scale', 3, what))))
    raise RobotModelError(f'{what} has geometry <{shape.tag}>, which URDF does not define '
                          '(box, cylinder, sphere or mesh)')


def _inertial(element, what: str) -> Optional[Inertial]:
    inertial = element.find('inertial')
    if inertial is None:
        return None
    mass = _number(inertial.find('mass'), 'value', f'the mass of {what}') or 0.0
    tensor = inertial.find('inertia')
    ixx, ixy, ixz, iyy, iyz, izz = (
        _number(tensor, key, f'the inertia of {what}') or 0.0
        for key in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz'))
    return Inertial(mass, _origin(inertial, f'the inertial of {what}'),
                    np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))


def _link(element, materials: Dict[str, Material]) -> Link:
    name = _name(element, 'a <link>')
    what = f"link '{name}'"
    visuals = []
    for visual in element.findall('visual'):
        material = visual.find('material')
        if material is not None:
            own = _material(material, f'the material of {what}')
            material = own if own.color is not None or own.texture is not None else (
                materials.get(own.name, own))
        visuals.append(Visual(visual.get('name'), _origin(visual, f'a visual of {what}'),
                              _geometry(visual, f'a visual of {what}'), material))
    collisions = tuple(Collision(c.get('name'), _origin(c, f'a collision of {what}'),
                                 _geometry(c, f'a collision of {what}'))
                       for c in element.findall('collision'))
    return Link(name, _inertial(element, what), tuple(visuals), collisions)


def _joint(element) -> Joint:
    name = _name(element, 'a <joint>')
    what = f"joint '{name}'"
    kind = element.get('type')
    if kind not in JOINT_TYPES:
        raise RobotModelError(f"{what} has type '{kind}'; URDF joint types are "
                              + ', '.join(JOINT_TYPES))
    links = {}
    for role in ('parent', 'child'):
        tag = element.find(role)
        if tag is None or not tag.get('link'):
            raise RobotModelError(f'{what} has no <{role} link="..."/>')
        links[role] = tag.get('link')
    axis = _numbers(element.find('axis'), 'xyz', 3, f'the axis of {what}')
    if axis is not None:
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise RobotModelError(f'{what} has a zero axis')
        axis = axis / norm
    limit = element.find('limit')
    dynamics = element.find('dynamics')
    mimic = element.find('mimic')
    if mimic is not None and not mimic.get('joint'):
        raise RobotModelError(f'{what} has a <mimic> without a joint attribute')
    return Joint(
        name, kind, links['parent'], links['child'], _origin(element, what), axis,
        None if limit is None else Limit(*(_number(limit, key, f'the limit of {what}')
                                           for key in ('effort', 'velocity', 'lower', 'upper'))),
        None if dynamics is None else Dynamics(
            _number(dynamics, 'damping', f'the dynamics of {what}'),
            _number(dynamics, 'friction', f'the dynamics of {what}')),
        None if mimic is None else Mimic(
            mimic.get('joint'), _number(mimic, 'multiplier', f'the mimic of {what}') or 1.0,
            _number(mimic, 'offset', f'the mimic of {what}') or 0.0))


# -- the document --------------------------------------------------------------------------------

class URDF:
    """A parsed robot description and its link tree.

    Args:
        robot: the :class:`Robot`.

    Attributes:
        robot: the :class:`Robot` (links, joints, materials).
        root: the root link's name (the one link that is no joint's child).
    """

    def __init__(self, robot: Robot):
        self.robot = robot
        self._links = {link.name: link for link in robot.links}
        self._parent_joint: Dict[str, Joint] = {}
        self._children: Dict[str, List[Joint]] = {}
        for joint in robot.joints:
            if joint.child in self._parent_joint:
                raise RobotModelError(f"link '{joint.child}' is the child of two joints, "
                                      f"'{self._parent_joint[joint.child].name}' and "
                                      f"'{joint.name}'")
            self._parent_joint[joint.child] = joint
            self._children.setdefault(joint.parent, []).append(joint)
        roots = [link.name for link in robot.links if link.name not in self._parent_joint]
        if len(roots) != 1:
            raise RobotModelError(f'the URDF must have exactly one root link, found {roots}')
        self.root = roots[0]
        reached, stack = set(), [self.root]
        while stack:
            link = stack.pop()
            reached.add(link)
            stack.extend(joint.child for joint in self._children.get(link, []))
        if len(reached) != len(self._links):
            loop = sorted(set(self._links) - reached)
            raise RobotModelError(f'the links {loop} form a loop, not a tree below the root '
                                  f"link '{self.root}'")

    def link(self, name: str) -> Link:
        """The link ``name`` (KeyError if there is none)."""
        return self._links[name]

    def has_link(self, name: str) -> bool:
        """Whether the robot has a link ``name``."""
        return name in self._links

    def child_joints(self, link: str) -> List[Joint]:
        """The joints whose parent is ``link``, in file order."""
        return self._children.get(link, [])

    def parent_joint(self, link: str) -> Optional[Joint]:
        """The joint whose child is ``link`` (None for the root)."""
        return self._parent_joint.get(link)

    def default_tip(self, base: str) -> str:
        """The end of the longest serial chain below the link ``base``.

        From the base, follow the only child; where the tree branches, follow the one branch
        that still has movable joints (an arm next to a fixed sensor mount); stop where several
        branches have movable joints (the fingers of a hand). Past the last movable joint,
        where only fixed frames branch off, follow the deepest chain of them (a flange and its
        tool0, not the force-torque sensor frame beside them, as in UR descriptions); stop
        where two are equally deep.
        """
        def has_movable(link: str) -> bool:
            return any(j.type in MOVABLE_TYPES or has_movable(j.child)
                       for j in self.child_joints(link))

        def depth(link: str) -> int:
            return max((1 + depth(j.child) for j in self.child_joints(link)), default=0)

        link = base
        while True:
            below = self.child_joints(link)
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

    def path(self, base: str, tip: str) -> List[Joint]:
        """The joints from link ``base`` down to link ``tip``, base first.

        Raises:
            RobotModelError: if either is not a link, or ``tip`` is not below ``base``.
        """
        for role, name in (('base_frame', base), ('tip_frame', tip)):
            if name not in self._links:
                raise RobotModelError(f"{role} '{name}' is not a link of the URDF")
        path = []
        link = tip
        while link != base:
            joint = self._parent_joint.get(link)
            if joint is None:
                raise RobotModelError(f"there is no chain from base_frame '{base}' down to "
                                      f"tip_frame '{tip}'")
            path.append(joint)
            link = joint.parent
        return path[::-1]


def parse_urdf(urdf_xml: str) -> URDF:
    """Parse and check URDF XML text.

    Raises:
        RobotModelError: one sentence saying what is wrong (empty, not XML, not a robot, a
            joint naming a link that does not exist, a malformed number...).
    """
    if not urdf_xml or not urdf_xml.strip():
        raise RobotModelError('the robot description is empty')
    try:
        # The parser refuses text that declares an encoding (common in real files): drop it.
        root = ElementTree.fromstring(_XML_DECLARATION.sub('', urdf_xml, count=1))
    except ElementTree.ParseError as exc:
        raise RobotModelError(f'the robot description is not valid URDF XML: {exc}') from None
    if root.tag != 'robot':
        raise RobotModelError('the robot description is not valid URDF XML: its root element '
                              f'is <{root.tag}>, not <robot>')
    materials = {}
    for element in root.findall('material'):
        material = _material(element, f"material '{element.get('name', '')}'")
        materials[material.name] = material
    links = tuple(_link(element, materials) for element in root.findall('link'))
    joints = tuple(_joint(element) for element in root.findall('joint'))
    if not links:
        raise RobotModelError('the robot description has no links')
    for kind, items in (('link', links), ('joint', joints)):
        seen = set()
        for item in items:
            if item.name in seen:
                raise RobotModelError(f"the URDF defines {kind} '{item.name}' twice")
            seen.add(item.name)
    names = {link.name for link in links}
    for joint in joints:
        for role, name in (('parent', joint.parent), ('child', joint.child)):
            if name not in names:
                raise RobotModelError(
                    f"joint '{joint.name}' names {role} link '{name}', which does not exist")
    return URDF(Robot(root.get('name', ''), links, joints, tuple(materials.values())))


def read_urdf_file(path: str) -> str:
    """Read a URDF file's text, raising :class:`RobotModelError` if it cannot be read."""
    try:
        with open(os.path.expanduser(path), encoding='utf-8') as handle:
            return handle.read()
    except OSError as exc:
        raise RobotModelError(f"cannot read URDF file '{path}': {exc.strerror}") from None
