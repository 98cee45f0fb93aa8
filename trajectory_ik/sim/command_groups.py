"""Command groups: the joints each velocity controller of a robot commands, as chains.

ros2_control runs a JointGroupVelocityController per group of joints (an arm, the other arm, a
torso lift); each takes its commands on a topic of its own, in its joints' order. Here each
group is a chain of the robot, from the URDF root down to the deepest of its joints' links, as
a :class:`~trajectory_ik.core.robot_model.RobotModel` whose joints are the group's: its limits
are the controller's, and the simulator's command order is the groups' joints in turn.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Sequence, Tuple

from trajectory_ik.core.description import KinematicTree
from trajectory_ik.core.description import MOVABLE_TYPES
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.robot_model import RobotModel

#: The one group of a robot whose controller is not named (ros2_control's usual name).
DEFAULT_GROUP = 'forward_velocity_controller'


@dataclass(frozen=True)
class CommandGroup:
    """One group's name and its joints' place in the simulator's command order.

    Attributes:
        name: the controller's name; commands come on ``<name>/commands``.
        joint_names: its joints, in its command order.
        start: where its joints begin in the simulator's command order.
    """

    name: str
    joint_names: Tuple[str, ...]
    start: int

    @property
    def stop(self) -> int:
        """Where its joints end in the simulator's command order (exclusive)."""
        return self.start + len(self.joint_names)

    @property
    def dof(self) -> int:
        """How many joints it commands."""
        return len(self.joint_names)


def command_groups(named_joints: Sequence[Tuple[str, Sequence[str]]]) -> List[CommandGroup]:
    """Groups from ``(name, joints)`` pairs, placed one after the other."""
    groups, start = [], 0
    for name, joints in named_joints:
        groups.append(CommandGroup(name, tuple(joints), start))
        start += len(joints)
    return groups


def _past_fixed_joints(tree: KinematicTree, link: str) -> str:
    """From ``link``, down its fixed joints to the end (the deepest branch): the tool frame."""
    def depth(name: str) -> int:
        return max((1 + depth(j.child) for j in tree.child_joints(name) if j.type == 'fixed'),
                   default=0)
    while True:
        fixed = [j for j in tree.child_joints(link) if j.type == 'fixed']
        if not fixed:
            return link
        link = max(fixed, key=lambda j: depth(j.child)).child


def group_chains(urdf_xml: str, named_joints: Sequence[Tuple[str, Sequence[str]]],
                 base_frame: str = '') -> List[RobotModel]:
    """The chain of each group: from ``base_frame`` (default the root) to past its last joint.

    The chain ends at the deepest of the group's joints' links, and from there down its fixed
    joints (a flange, a tool frame), as a hand's tip frame does.

    Args:
        urdf_xml: the robot description.
        named_joints: ``(group name, its joints in command order)`` pairs.
        base_frame: where every chain starts (default: the URDF root).

    Returns:
        One model per group, whose ``joint_names`` are the group's joints.

    Raises:
        RobotModelError: a group with no joints, a joint that is not a movable joint of the
            robot or is in two groups, or a group whose joints are not on one chain (one
            sentence naming the group).
    """
    tree = KinematicTree(urdf_xml)
    by_name = tree.joints
    seen: dict = {}
    chains = []
    for name, group in named_joints:
        group = list(group)
        if not group:
            raise RobotModelError(f"command group '{name}' has no joints (set {name}.joints)")
        for joint in group:
            if joint not in by_name or by_name[joint].type not in MOVABLE_TYPES:
                raise RobotModelError(f"command group '{name}' names '{joint}', which is not a "
                                      'movable joint of the robot')
            if joint in seen:
                raise RobotModelError(f"joint '{joint}' is in command groups '{seen[joint]}' "
                                      f"and '{name}'")
            seen[joint] = name
        tip = _past_fixed_joints(tree, max((by_name[joint].child for joint in group),
                                           key=lambda link: len(tree.path(tree.root, link))))
        try:
            chains.append(RobotModel(urdf_xml, base_frame=base_frame, tip_frame=tip,
                                     joints=group))
        except RobotModelError as exc:
            raise RobotModelError(f"command group '{name}': its joints must lie on one chain "
                                  f'from the root ({exc})') from None
    return chains
