"""A robot description as the standard reads it: urdfdom's parser, through Pinocchio.

:class:`KinematicTree` is the whole robot as ``pinocchio.buildModelFromXML`` (urdfdom) builds
it: every movable joint a Pinocchio joint, every link and fixed joint a frame, masses on the
joints they ride on. What urdfdom accepts, the nodes accept, and where urdfdom refuses a file
its own words become the one sentence of the error.

Before urdfdom sees a description, :func:`urdfdom_text` mends the few things real robots ship
that urdfdom refuses or silently drops, each named in :data:`FIXUPS` and noted when applied:

* ``limit_without_effort``, ``limit_without_velocity``: a ``<limit>`` without ``effort`` or
  ``velocity`` (urdfdom refuses the whole file; PyBullet reads it) gets ``0``, which urdfdom
  and Pinocchio read as "not given";
* ``scalar_mesh_scale``: ``<mesh scale="0.001"/>``, one number for all three axes (urdfdom
  drops the element with an error; PyBullet and RViz scale by it);
* ``unknown_collision_shape``: a collision shape URDF does not define (``<capsule>``): urdfdom
  drops it with an error; here it is dropped quietly, and noted, because it is not checked.

``<visual>`` elements are left out of urdfdom's text: neither the kinematics nor the collision
model reads them (the view and the simulator read the description as it came), so a visual
urdfdom would complain about (a material without a name) costs nothing.

:func:`with_resolved_meshes` makes every mesh filename an absolute path (``package://``,
``file://`` and relative ones, :func:`.resources.resolve_uri`) and folds a COLLADA file's
``<unit meter>`` into the mesh's scale: coal, like trimesh, reads COLLADA vertices as written,
where RViz and PyBullet apply the unit.

Units: metres, radians, kilograms.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
import re
from typing import Dict, List, Optional, Sequence, Tuple
import xml.etree.ElementTree as ElementTree

import numpy as np
import pinocchio as pin

from trajectory_ik.core.c_output import captured_c_output
from trajectory_ik.core.errors import MeshError
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.resources import collada_unit
from trajectory_ik.core.resources import resolve_uri

#: What :func:`urdfdom_text` mends, by name (the note it leaves is the text).
FIXUPS = {
    'limit_without_effort': 'a <limit> without effort is read as giving none',
    'limit_without_velocity': 'a <limit> without velocity is read as giving none',
    'scalar_mesh_scale': 'a mesh scale of one number scales all three axes',
    'unknown_collision_shape': 'a collision shape URDF does not define is not checked',
}
#: The joint types of URDF that move along one coordinate (continuous: revolute, unlimited).
MOVABLE_TYPES = ('revolute', 'continuous', 'prismatic')
#: URDF's collision shapes.
URDF_SHAPES = ('box', 'cylinder', 'sphere', 'mesh')

_XML_DECLARATION = re.compile(r'^\s*<\?xml[^>]*\?>')
_URDFDOM_ERROR = re.compile(r'^Error:\s*(.*)$')


def _document(urdf_xml: str, error=RobotModelError) -> ElementTree.Element:
    """The ``<robot>`` element of ``urdf_xml``, or ``error`` with one sentence."""
    if not urdf_xml or not urdf_xml.strip():
        raise error('the robot description is empty')
    try:
        # ElementTree refuses text that declares an encoding (common in real files): drop it.
        root = ElementTree.fromstring(_XML_DECLARATION.sub('', urdf_xml, count=1))
    except ElementTree.ParseError as exc:
        raise error(f'the robot description is not valid URDF XML: {exc}') from None
    if root.tag != 'robot':
        raise error('the robot description is not valid URDF XML: its root element is '
                    f'<{root.tag}>, not <robot>')
    return root


@dataclass(frozen=True)
class UrdfdomText:
    """A description as urdfdom is given it.

    Attributes:
        xml: the text (no ``<visual>`` elements; the fix-ups applied).
        fixes: the fix-ups applied, one sentence each, naming the elements.
    """

    xml: str
    fixes: Tuple[str, ...]


def urdfdom_text(urdf_xml: str) -> UrdfdomText:
    """The description as urdfdom is given it (see the module docstring).

    Raises:
        RobotModelError: text that is empty, not XML or not a ``<robot>`` (one sentence).
    """
    root = _document(urdf_xml)
    fixed: Dict[str, List[str]] = {name: [] for name in FIXUPS}
    for joint in root.iter('joint'):
        limit = joint.find('limit')
        if limit is None:
            continue
        for key in ('effort', 'velocity'):
            if limit.get(key) is None:
                limit.set(key, '0')
                fixed[f'limit_without_{key}'].append(joint.get('name', '?'))
    for link in root.iter('link'):
        for visual in link.findall('visual'):
            link.remove(visual)
        for collision in link.findall('collision'):
            shapes = [shape for shape in collision.iterfind('geometry/*')]
            if shapes and shapes[0].tag not in URDF_SHAPES:
                link.remove(collision)
                fixed['unknown_collision_shape'].append(
                    f"<{shapes[0].tag}> of link '{link.get('name', '?')}'")
                continue
            for mesh in collision.iterfind('geometry/mesh'):
                scale = (mesh.get('scale') or '').split()
                if len(scale) == 1:
                    mesh.set('scale', ' '.join(scale * 3))
                    fixed['scalar_mesh_scale'].append(f"link '{link.get('name', '?')}'")
    fixes = tuple(f"{FIXUPS[name]}: {', '.join(which)}" for name, which in fixed.items()
                  if which)
    return UrdfdomText(ElementTree.tostring(root, encoding='unicode'), fixes)


def urdfdom_error(said: str) -> str:
    """The first error urdfdom reported in ``said`` (console_bridge's lines), or ''."""
    for line in said.splitlines():
        match = _URDFDOM_ERROR.match(line.strip())
        if match:
            return match.group(1).strip()
    return ''


def parse_urdf(urdf_xml: str) -> Tuple[pin.Model, UrdfdomText]:
    """Pinocchio's model of the whole robot (urdfdom's parse) and the text it read.

    Raises:
        RobotModelError: one sentence, urdfdom's own, when it refuses the description.
    """
    text = urdfdom_text(urdf_xml)
    with captured_c_output() as said:
        try:
            model = pin.buildModelFromXML(text.xml)
        except (ValueError, RuntimeError) as exc:
            model, failure = None, str(exc)
    if model is None:
        reason = urdfdom_error(said[0]) or failure.strip().splitlines()[-1]
        raise RobotModelError(f'the robot description is not valid URDF: {reason}')
    return model, text


# -- the link tree ------------------------------------------------------------------------------

@dataclass(frozen=True)
class TreeJoint:
    """A joint of the link tree.

    Attributes:
        name: its name.
        type: its URDF type ('revolute', 'continuous', 'prismatic', 'fixed', 'floating',
            'planar').
        parent, child: the links it joins.
        index: its Pinocchio joint index in :attr:`KinematicTree.model` (0 for fixed joints).
    """

    name: str
    type: str
    parent: str
    child: str
    index: int


def urdf_type(joint_model) -> str:
    """The URDF type of a Pinocchio joint model, as urdfdom's parse makes them."""
    name = joint_model.shortname()[len('JointModel'):]
    if name.startswith('RUB') or name.startswith('RevoluteUnbounded'):
        return 'continuous'
    if name.startswith('R'):
        return 'revolute'
    if name.startswith('P') and name != 'Planar':
        return 'prismatic'
    return {'FreeFlyer': 'floating', 'Planar': 'planar'}.get(name, name.lower())


def joint_axis(joint_model) -> np.ndarray:
    """The axis of a one-coordinate Pinocchio joint in its own frame (its motion subspace)."""
    data = joint_model.createData()
    neutral = np.zeros(joint_model.nq)
    neutral[0] = 1.0 if joint_model.nq == 2 else 0.0   # (cos, sin) of a continuous joint
    joint_model.calc(data, neutral)
    motion = np.asarray(data.S, dtype=float).reshape(-1)
    return motion[:3] if urdf_type(joint_model) == 'prismatic' else motion[3:]


class KinematicTree:
    """The whole robot as urdfdom reads it: its Pinocchio model and its link tree.

    Args:
        urdf_xml: the robot description (URDF text).

    Attributes:
        model: the Pinocchio model of every movable joint (fixed base at the root link).
        fixes: the fix-ups :func:`urdfdom_text` applied (sentences for a node to log once).
        root: the root link's name.
        links: every link, in Pinocchio's (depth-first) order.
        joints: every joint by name, in that order.

    Raises:
        RobotModelError: a description urdfdom refuses, or a movable joint whose axis is zero
            (urdfdom keeps it; the joint could not move anything).
    """

    def __init__(self, urdf_xml: str):
        self.model, text = parse_urdf(urdf_xml)
        self.fixes = text.fixes
        frames = self.model.frames
        self.links: List[str] = []
        self.joints: Dict[str, TreeJoint] = {}
        self._children: Dict[str, List[TreeJoint]] = {}
        self._parent: Dict[str, TreeJoint] = {}
        self.root = ''
        for frame in frames:
            if frame.type != pin.FrameType.BODY:
                continue
            self.links.append(frame.name)
            above = frames[frame.parentFrame]
            if above.type == pin.FrameType.BODY or frame.parentFrame == 0:
                self.root = self.root or frame.name   # the root hangs from the universe
                continue
            kind = ('fixed' if above.type == pin.FrameType.FIXED_JOINT
                    else urdf_type(self.model.joints[above.parentJoint]))
            joint = TreeJoint(above.name, kind, frames[above.parentFrame].name, frame.name,
                              0 if kind == 'fixed' else int(above.parentJoint))
            self.joints[joint.name] = joint
            self._parent[frame.name] = joint
            self._children.setdefault(joint.parent, []).append(joint)
        for joint in self.joints.values():
            if joint.type in MOVABLE_TYPES and not np.linalg.norm(
                    joint_axis(self.model.joints[joint.index])) > 0.0:
                raise RobotModelError(f"joint '{joint.name}' has a zero axis")

    @property
    def movable_joint_names(self) -> List[str]:
        """The joints that move along one coordinate, in tree order."""
        return [j.name for j in self.joints.values() if j.type in MOVABLE_TYPES]

    def child_joints(self, link: str) -> List[TreeJoint]:
        """The joints whose parent is ``link``."""
        return self._children.get(link, [])

    def parent_joint(self, link: str) -> Optional[TreeJoint]:
        """The joint whose child is ``link`` (None for the root)."""
        return self._parent.get(link)

    def subtree_links(self, link: str) -> List[str]:
        """``link`` and every link below it, in tree order."""
        below, stack = set(), [link]
        while stack:
            name = stack.pop()
            below.add(name)
            stack.extend(j.child for j in self.child_joints(name))
        return [name for name in self.links if name in below]

    def default_tip(self, base: str) -> str:
        """The end of the longest serial chain below the link ``base``.

        From the base, follow the only child; where the tree branches, follow the one branch
        that still has movable joints (an arm next to a fixed sensor mount); stop where several
        branches have movable joints (the fingers of a hand). Past the last movable joint,
        where only fixed frames branch off, follow the deepest chain of them (a flange and its
        tool0, not the force-torque sensor frame beside them, as in UR descriptions); stop
        where two are equally deep.
        """
        def depth(link: str) -> int:
            return max((1 + depth(j.child) for j in self.child_joints(link)), default=0)

        link = base
        while True:
            below = self.child_joints(link)
            if len(below) == 1:
                link = below[0].child
                continue
            moving = [j for j in below if self.moves(j)]
            if len(below) > 1 and len(moving) == 1:
                link = moving[0].child
                continue
            if len(below) > 1 and not moving:
                depths = [depth(j.child) for j in below]
                if depths.count(max(depths)) == 1:
                    link = below[depths.index(max(depths))].child
                    continue
            return link

    def branch_ends(self, link: str) -> List[str]:
        """Where each branch below ``link`` that has movable joints ends (:meth:`default_tip`).

        What to offer as ``tip_frame`` when the robot branches at ``link`` (a quadruped's trunk
        into its legs, a mobile base into its wheels and its arm).
        """
        return [self.default_tip(j.child) for j in self.child_joints(link) if self.moves(j)]

    def moves(self, joint: TreeJoint) -> bool:
        """Whether ``joint`` or a joint below it is movable."""
        return joint.type in MOVABLE_TYPES or any(
            self.moves(below) for below in self.child_joints(joint.child))

    def path(self, base: str, tip: str) -> List[TreeJoint]:
        """The joints from link ``base`` down to link ``tip``, base first.

        Raises:
            RobotModelError: if either is not a link, or ``tip`` is not below ``base``.
        """
        for role, name in (('base_frame', base), ('tip_frame', tip)):
            if name not in self.links:
                raise RobotModelError(f"{role} '{name}' is not a link of the URDF")
        path = []
        link = tip
        while link != base:
            joint = self._parent.get(link)
            if joint is None:
                raise RobotModelError(f"there is no chain from base_frame '{base}' down to "
                                      f"tip_frame '{tip}'")
            path.append(joint)
            link = joint.parent
        return path[::-1]

    def link_masses(self) -> Dict[str, float]:
        """Each link's own mass [kg], as the URDF gives it (0 where it gives none).

        urdfdom's parse keeps a link on a fixed joint as the inertia of that joint's frame,
        and adds it to the movable joint it rides on, whose inertia holds its own link's too.
        """
        frames = self.model.frames
        masses = {}
        fixed_on_joint = np.zeros(self.model.njoints)
        for frame in frames:
            if frame.type == pin.FrameType.FIXED_JOINT and frame.name in self.joints:
                masses[self.joints[frame.name].child] = frame.inertia.mass
                fixed_on_joint[frame.parentJoint] += frame.inertia.mass
        for link in self.links:
            joint = self._parent.get(link)
            if joint is None or joint.type != 'fixed':
                index = 0 if joint is None else joint.index
                masses[link] = max(self.model.inertias[index].mass - fixed_on_joint[index],
                                   0.0)
        return masses


# -- the chain as a model of its own -----------------------------------------------------------

def configuration(model: pin.Model, positions: Sequence[float]) -> np.ndarray:
    """Pinocchio's configuration of one position per joint (velocity order) [rad or m].

    A continuous joint is one angle to ROS and to PyBullet, and (cos, sin) to Pinocchio.
    """
    positions = np.asarray(positions, dtype=float)
    if model.nq == model.nv:
        return positions.copy()
    return pin.integrate(model, pin.neutral(model), positions)


def locked_joints(tree: KinematicTree, keep: Sequence[str]) -> List[int]:
    """The Pinocchio indices of every joint of ``tree`` not in ``keep`` (to lock at zero)."""
    keep = set(keep)
    return [i for i in range(1, tree.model.njoints) if tree.model.names[i] not in keep]


def reroot(model: pin.Model, base_frame: str) -> pin.SE3:
    """Make ``base_frame`` the world of ``model``, in place; return the change of frame.

    ``base_frame`` must ride on the universe (every joint above it locked): what is placed on
    the universe, joints and frames, is then re-expressed in its frame. The returned transform
    (world → base_frame) re-expresses geometry (:func:`reroot_geometry`).
    """
    frame = model.frames[model.getFrameId(base_frame, pin.FrameType.BODY)]
    if frame.parentJoint != 0:
        raise ValueError(f"'{base_frame}' moves: it cannot be the world")
    to_base = frame.placement.inverse()
    for joint in range(1, model.njoints):
        if model.parents[joint] == 0:
            model.jointPlacements[joint] = to_base * model.jointPlacements[joint]
    for placed in model.frames:
        if placed.parentJoint == 0:
            placed.placement = to_base * placed.placement
    model.inertias[0] = to_base.act(model.inertias[0])
    return to_base


def reroot_geometry(geometry: pin.GeometryModel, to_base: pin.SE3) -> None:
    """Re-express what ``geometry`` places on the universe as :func:`reroot` did, in place."""
    for item in geometry.geometryObjects:
        if item.parentJoint == 0:
            item.placement = to_base * item.placement


def read_urdf_file(path: str) -> str:
    """Read a URDF file's text, raising :class:`RobotModelError` if it cannot be read."""
    try:
        with open(os.path.expanduser(path), encoding='utf-8') as handle:
            return handle.read()
    except OSError as exc:
        raise RobotModelError(f"cannot read URDF file '{path}': {exc.strerror}") from None


def with_resolved_meshes(urdf_xml: str, urdf_directory: Optional[str] = None, *,
                         roles: Sequence[str] = ('visual', 'collision')) -> str:
    """``urdf_xml`` with every mesh filename an absolute path, COLLADA units in the scale.

    Args:
        urdf_xml: the description.
        urdf_directory: where relative filenames start (the URDF file's directory; default:
            the working directory).
        roles: the elements whose meshes are resolved (``collision`` alone for a collision
            model: a visual mesh that is missing does not matter to it); the others are left.

    Raises:
        MeshError: one sentence naming the mesh, its link and its package, for a package
            the ament index does not know or a file that does not exist.
    """
    root = _document(urdf_xml, MeshError)
    resolved: Dict[str, Tuple[str, float]] = {}
    for link in root.iter('link'):
        for role in roles:
            for mesh in link.iterfind(f'{role}/geometry/mesh'):
                uri = mesh.get('filename') or ''
                if uri not in resolved:
                    path = resolve_uri(uri, urdf_directory, error=MeshError,
                                       what=f"the {role} mesh of link '{link.get('name')}'")
                    unit = collada_unit(path) if path.lower().endswith('.dae') else 1.0
                    resolved[uri] = (path, unit)
                path, unit = resolved[uri]
                mesh.set('filename', path)
                if unit != 1.0:
                    scale = (mesh.get('scale') or '1 1 1').split()   # one number: all axes
                    mesh.set('scale', ' '.join(repr(float(v) * unit) for v in scale))
    return ElementTree.tostring(root, encoding='unicode')


def without_missing_visuals(urdf_xml: str,
                            urdf_directory: Optional[str] = None) -> Tuple[str, List[str]]:
    """``urdf_xml`` without the ``<visual>`` elements whose mesh cannot be found.

    A visual only draws the robot, and PyBullet and Pinocchio load a description whose visual
    mesh is missing (a wrong relative path, a package not installed); so does the simulator,
    without that visual, saying so.

    Returns:
        The description (``urdf_xml`` itself when nothing is missing), and a sentence naming
        the links of the visuals left out and where the first was looked for (or none).
    """
    root = _document(urdf_xml, MeshError)
    missing = []
    for link in root.iter('link'):
        for visual in link.findall('visual'):
            for mesh in visual.iterfind('geometry/mesh'):
                try:
                    resolve_uri(mesh.get('filename') or '', urdf_directory, error=MeshError,
                                what=f"the visual mesh of link '{link.get('name')}'")
                except MeshError as exc:
                    link.remove(visual)
                    missing.append((link.get('name'), str(exc)))
                    break
    if not missing:
        return urdf_xml, []
    links = sorted({name for name, _ in missing})
    note = (f'visuals whose mesh cannot be found are left out (a visual only draws the robot): '
            f'{len(missing)} on links {", ".join(links)}; the first: {missing[0][1]}')
    return ElementTree.tostring(root, encoding='unicode'), [note]
