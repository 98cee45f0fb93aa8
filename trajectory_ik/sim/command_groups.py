"""Command groups: the joints each velocity controller of a robot commands, as chains.

ros2_control runs a JointGroupVelocityController per group of joints (an arm, the other arm, a
torso lift); each takes its commands on a topic of its own, in its joints' order. Here each
group is a chain of the robot, from the URDF root down to the deepest of its joints' links, as
a :class:`~trajectory_ik.core.robot_model.RobotModel` whose joints are the group's: its limits
are the controller's, and the simulator's command order is the groups' joints in turn.
:class:`ControlledJoints` holds that order, the joints' limits (the chains' own, as the
controllers see them) and the checks of vectors in it.

:class:`CommandIntake` keeps the groups' velocity commands, checked, with their age: each
group's controller sends its joints' velocities on its own topic; a group whose commands stop
coming (for ``command_timeout``, wall time) holds still while the others move, as
ros2_control's velocity controllers do when their commands go stale. ROS-free: the node hands
in the values it decoded and asks, every step, for the command to apply.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import List, Optional, Sequence, Tuple

import numpy as np

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.description import KinematicTree
from trajectory_ik.core.description import MOVABLE_TYPES
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.core.robot_model import JointLimits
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


def default_positions(chains: Sequence[RobotModel]) -> np.ndarray:
    """Start positions of the chains' joints: a bundled arm's ready pose, else mid-range."""
    poses = []
    for chain in chains:
        ready = bundled.ready_pose(chain.robot_name, chain.dof)
        poses.append(ready if ready is not None else chain.middle_of_range())
    return np.concatenate(poses)


class ControlledJoints:
    """The joints of several chains of one robot, in command order, with their limits.

    Args:
        chains: models of the same robot description, in command order.

    Attributes:
        chains: as given.
        joint_names: the joints, command order; dof: their number.
        limits: their :class:`~trajectory_ik.core.robot_model.JointLimits`.

    Raises:
        SimulationError: a joint in two chains.
    """

    def __init__(self, chains: Sequence[RobotModel]):
        self.chains = list(chains)
        self.joint_names = [name for chain in self.chains for name in chain.joint_names]
        self.dof = len(self.joint_names)
        if len(set(self.joint_names)) != self.dof:
            raise SimulationError(f'a joint is in two chains: {self.joint_names}')
        self.limits = JointLimits(*(
            np.ascontiguousarray(np.concatenate([getattr(chain.limits, field)
                                                 for chain in self.chains]))
            for field in ('lower', 'upper', 'velocity', 'effort')))

    def _shaped(self, values, what: str) -> np.ndarray:
        """``values`` as ``dof`` floats (a new array), or a SimulationError saying why not."""
        try:
            vector = np.array(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise SimulationError(f'{what} must be a list of numbers, got {values!r}') from None
        if vector.shape != (self.dof,):
            raise SimulationError(f'{what} has {vector.size} values but the arm has {self.dof} '
                                  f'joints ({", ".join(self.joint_names)})')
        return vector

    def vector(self, values, what: str) -> np.ndarray:
        """``values`` as ``dof`` finite floats, or a :class:`SimulationError` saying why not."""
        vector = self._shaped(values, what)
        if not np.isfinite(vector).all():
            raise SimulationError(f'{what} has non-finite values: {vector.tolist()}')
        return vector

    def positions(self, positions, what: str) -> np.ndarray:
        """``positions`` checked: ``dof`` values for :func:`within_limits`."""
        return within_limits(self._shaped(positions, what), self.joint_names, self.limits, what)


def within_limits(q: np.ndarray, names: Sequence[str], limits: JointLimits,
                  what: str) -> np.ndarray:
    """``q`` [rad or m], if it is finite and within the limits of the joints ``names``.

    Raises:
        SimulationError: one sentence naming the first joint that is wrong.
    """
    bad = [name for name, value in zip(names, q) if not math.isfinite(value)]
    if bad:
        raise SimulationError(f'{what} must be finite, but is not for {", ".join(bad)}')
    outside = ~limits.contains(q, tolerance=1e-9)
    if np.any(outside):
        i = int(np.flatnonzero(outside)[0])
        raise SimulationError(f"{what} puts joint '{names[i]}' at {q[i]:.6g}, outside its "
                              f'limits [{limits.lower[i]:.6g}, {limits.upper[i]:.6g}]')
    return q


class CommandIntake:
    """The latest velocity command of each group and when it came.

    Args:
        groups: the command groups, in the simulator's command order.

    Attributes:
        groups: as given.
    """

    def __init__(self, groups: Sequence[CommandGroup]):
        self.groups = list(groups)
        self._dof = sum(group.dof for group in self.groups)
        self.clear()

    def take(self, group: int, values: Sequence[float],
             now: Optional[float] = None) -> Optional[str]:
        """Take a command for group number ``group``; return why it is refused, or None.

        A refused command (wrong length, non-finite values) makes the group hold still: it
        replaces the last one, so that a controller sending garbage does not leave its arm
        moving on an old command.

        Args:
            group: the group's index in :attr:`groups`.
            values: the joint velocities [rad/s or m/s], in the group's joint order.
            now: monotonic time of receipt [s] (default: now).
        """
        spec = self.groups[group]
        command = np.array(values, dtype=float)
        error = None
        if command.shape != (spec.dof,) or not np.isfinite(command).all():
            error = (f'command ignored: need {spec.dof} finite values in the order '
                     f'{list(spec.joint_names)}, got {[float(v) for v in command.ravel()]}')
            command = None
        self._commands[group] = command
        self._received[group] = time.monotonic() if now is None else now
        return error

    def clear(self) -> None:
        """Forget every command (after a reset: hold still until new ones come)."""
        self._commands: List[Optional[np.ndarray]] = [None] * len(self.groups)
        self._received = [-math.inf] * len(self.groups)      # monotonic time [s]

    def ever_commanded(self, group: int) -> bool:
        """Whether group ``group`` has been sent a command (since the last :meth:`clear`)."""
        return self._received[group] > -math.inf

    def silence(self, group: int, now: Optional[float] = None) -> float:
        """Seconds since group ``group``'s last command came (inf: none yet)."""
        return (time.monotonic() if now is None else now) - self._received[group]

    def command(self, timeout: Optional[float], now: Optional[float] = None) -> np.ndarray:
        """The velocities to apply now, command order: each group's latest, or zero if stale.

        Args:
            timeout: a command older than this [s] is stale; None: commands never go stale
                (lock-step, where time is the simulator's).
            now: monotonic time [s] (default: now).
        """
        now = time.monotonic() if now is None else now
        omega = np.zeros(self._dof)
        for spec, command, received in zip(self.groups, self._commands, self._received):
            if command is not None and (timeout is None or now - received <= timeout):
                omega[spec.start:spec.stop] = command
        return omega
