"""arm_sim's parameters, each declared once (see core.declarations), and the robot they describe.

Besides the fixed ones (:class:`ArmSimOptions`), a robot with several command groups has one
parameter per group, ``<group>.joints`` (string array), and each held joint (in no group) one,
``held_positions.<joint>`` (double): in a parameter file::

    arm_sim:
      ros__parameters:
        controllers: [left_arm_controller, right_arm_controller]
        left_arm_controller:
          joints: [left_joint_1, ...]
        held_positions:
          torso_lift_joint: 0.2

With the default single group (``controllers: [forward_velocity_controller]``) the controlled
joints are the shared ``joints`` parameter (default: the chain from ``base_frame`` to
``tip_frame``), as for the controller. With named groups each group's joints are
``<group>.joints`` and each group is a chain from the URDF root
(:func:`~trajectory_ik.sim.command_groups.group_chains`); ``joints`` and ``tip_frame`` are not
needed then (``tip_frame`` defaults to the first group's last link: the link
``~/end_effector_pose`` reports). Movable joints in no group are held, each at
``held_positions.<joint>`` (:func:`load_simulated_robot`).
"""
from __future__ import annotations

from dataclasses import dataclass
import re
from typing import Dict, List, Sequence

from trajectory_ik.core.declarations import Declaration
from trajectory_ik.core.declarations import PerJoint
from trajectory_ik.core.declarations import setting
from trajectory_ik.core.declarations import UNSET
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.ros.parameter_table import ParameterTable
from trajectory_ik.ros.robot_description import load_robot_model
from trajectory_ik.ros.robot_description import robot_xml
from trajectory_ik.sim.arm_simulation import SOLVERS
from trajectory_ik.sim.command_groups import command_groups
from trajectory_ik.sim.command_groups import CommandGroup
from trajectory_ik.sim.command_groups import DEFAULT_GROUP
from trajectory_ik.sim.command_groups import group_chains
from trajectory_ik.sim.drive_model import DRIVE_PRESETS
from trajectory_ik.sim.pliant.drive import OFFSET_SOURCES


#: The largest pliant gain accepted [N·m/rad, N·m·s/rad].
MAX_GAIN = 1e6
CONTROL_MODES = ('velocity', 'pliant')


@dataclass
class ArmSimOptions:
    """Command groups, physics, pacing, the drives and pliant tracking of the simulated arm."""

    controllers: list = setting(
        [DEFAULT_GROUP], 'command groups (velocity controllers): each takes '
        'Float64MultiArray on <group>/commands for its joints <group>.joints; initial_positions '
        'lists their joints in this order', kind='string[]', read_only=True,
        default_text=f"['{DEFAULT_GROUP}'] (its joints: joints)")

    time_step: float = setting(
        0.001, 'physics time step [s]', read_only=True, low=1e-5, high=0.1)
    real_time_factor: float = setting(
        1.0, 'simulated seconds per wall second; 0: as fast as possible', low=0.0, high=1000.0)
    lockstep: bool = setting(
        False, 'step once per received command (deterministic closed loops)', read_only=True)
    solver_iterations: int = setting(
        50, 'constraint solver iterations per step', low=1, high=10000)
    solver: str = setting(
        'iterative', "iterative (PyBullet's default, solver_iterations apply) | direct (exact "
        'MLCP solve per step)', read_only=True, choices=tuple(SOLVERS))
    gravity: list = setting(
        [0.0, 0.0, -9.81], 'gravity [m/s²], world frame', kind='double[]', length=3)
    gui: bool = setting(False, 'open a PyBullet window', read_only=True)
    publish_clock: bool = setting(
        True, 'publish simulation time on /clock', read_only=True)
    initial_positions: list = setting(
        PerJoint(0.0), 'joint positions at start and after ~/reset [rad], within the joint '
        'limits', kind='double[]', per_joint=True,
        default_text='ready pose of a bundled arm, else mid-range')
    gravity_compensation: bool = setting(
        True, 'velocity mode: the joint drives compensate gravity within the URDF efforts, so '
        'a commanded-zero arm holds still (false: the servos alone hold it up)')
    command_timeout: float = setting(
        0.1, 'hold still when no command (pliant mode: no joint reference) came for this long '
        '(wall time) [s]', low=0.0, strict_low=True, high=3600.0)
    drive_preset: str = setting(
        'ideal', "velocity mode: the drives of a real arm, from the makers' figures: ideal (a "
        'perfect velocity source) | ur_like (UR e-Series) | franka_like (Franka FCI); each drive '
        "figure below that is not 0 replaces the preset's", choices=tuple(DRIVE_PRESETS))
    command_delay: float = setting(
        0.0, 'drive: from the drive sampling a command to its effect [s], one number or one per '
        'joint', kind='double or double[]', per_joint=True, low=0.0, high=1.0)
    state_delay: float = setting(
        0.0, 'drive: from measuring a state to publishing it (its stamp is the measurement) [s]',
        low=0.0, high=1.0)
    velocity_time_constant: float = setting(
        0.0, "drive: the joint velocity's first-order lag behind the command [s], one number or "
        'one per joint', kind='double or double[]', per_joint=True, low=0.0, high=10.0)
    encoder_resolution: float = setting(
        0.0, 'drive: the step the published positions are rounded to [rad or m] (velocities are '
        'then differenced from them), one number or one per joint', kind='double or double[]',
        per_joint=True, low=0.0, high=1.0)
    drive_rate: float = setting(
        0.0, 'drive: commands sampled and joint states published per second [Hz]; 0: every '
        'time_step', low=0.0, high=1e6)
    control_mode: str = setting(
        'velocity', 'velocity (stiff servos take the commands) | pliant (soft joints follow '
        'ik_controller/joint_reference plus an offset torque)', choices=CONTROL_MODES)
    stiffness: float = setting(
        50.0, 'pliant mode: joint spring [N·m/rad], one number or one per joint',
        kind='double or double[]', per_joint=True, low=0.0, high=MAX_GAIN)
    damping_gain: float = setting(
        20.0, 'pliant mode: joint damper [N·m·s/rad], one number or one per joint',
        kind='double or double[]', per_joint=True, low=0.0, high=MAX_GAIN)
    test_solver_iterations: int = setting(
        100, 'pliant mode: solver iterations of the test simulation', low=1, high=10000)
    test_warm_start: bool = setting(
        True, 'pliant mode: start the test solver from the previous offset (false: from '
        'zero, as the note)')
    offset_source: str = setting(
        'test_simulation', 'pliant mode: test_simulation | inverse_dynamics (Pinocchio RNEA)',
        choices=OFFSET_SOURCES)


#: What a parameter name may hold of a joint's name (other joints keep their default pose).
PARAMETER_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')


def group_declarations(groups: Sequence[str]) -> Dict[str, Declaration]:
    """``<group>.joints`` for each command group (read back as the joints in use)."""
    def declaration(group: str) -> Declaration:
        default = ' (default: joints)' if group == DEFAULT_GROUP else ''
        return Declaration(kind='string[]', default=UNSET, read_only=True,
                           name=f'{group}.joints', description=f'the joints command group '
                           f'{group} commands, in its command order{default}')
    return {f'{group}.joints': declaration(group) for group in groups}


def held_declarations(joints: Sequence[str]) -> Dict[str, Declaration]:
    """``held_positions.<joint>`` for each held joint (read back as where it is held)."""
    def declaration(joint: str) -> Declaration:
        return Declaration(kind='double', default=UNSET, read_only=True,
                           name=f'held_positions.{joint}', description=f'where joint {joint}, '
                           'in no command group, is held [rad or m]; default 0, or the nearest '
                           'limit')
    return {f'held_positions.{joint}': declaration(joint) for joint in joints
            if PARAMETER_NAME.match(joint)}


@dataclass
class SimulatedRobot:
    """What the parameters say to simulate.

    Attributes:
        model: the robot with the ``base_frame`` and ``tip_frame`` poses are reported in.
        chains: one model per command group, in ``controllers`` order.
        groups: the command groups, placed in the simulator's command order.
        held_positions: the held positions the user gave, by joint name (the
            ``held_positions.*`` parameters, resolved once the simulator is up).
    """

    model: RobotModel
    chains: List[RobotModel]
    groups: List[CommandGroup]
    held_positions: Dict[str, float]


def load_simulated_robot(node, table: ParameterTable, robot_values: dict,
                         controllers: List[str]) -> SimulatedRobot:
    """Declare the groups' and held joints' parameters and build the robot they describe.

    Args:
        node: the arm_sim node.
        table: its parameter table (the robot parameters declared).
        robot_values: the shared robot parameters' values.
        controllers: the command groups' names.

    Raises:
        RobotModelError: a description or a group that cannot be used (one sentence).
        ParameterError: a parameter value that cannot be used.
    """
    given = table.declare(group_declarations(controllers),
                          resolved_later=tuple(f'{g}.joints' for g in controllers))
    if controllers == [DEFAULT_GROUP] and not given[f'{DEFAULT_GROUP}.joints']:
        model = load_robot_model(node, robot_values)
        chains = [model]
    else:
        xml = robot_xml(node, robot_values)
        named = [(group, given[f'{group}.joints']
                  or (robot_values['joints'] if group == DEFAULT_GROUP else []) or [])
                 for group in controllers]
        chains = group_chains(xml, named, robot_values['base_frame'])
        model = chains[0]
        if robot_values['tip_frame'] or robot_values['base_frame']:
            model = RobotModel(xml, base_frame=robot_values['base_frame'],
                               tip_frame=robot_values['tip_frame'] or chains[0].tip_frame)
    table.resolve({f'{group}.joints': list(chain.joint_names)
                   for group, chain in zip(controllers, chains)})
    groups = command_groups([(group, chain.joint_names)
                             for group, chain in zip(controllers, chains)])
    controlled = {name for chain in chains for name in chain.joint_names}
    held = [name for name in model.tree.movable_joint_names if name not in controlled]
    declarations = held_declarations(held)
    held_values = table.declare(declarations, resolved_later=tuple(declarations))
    held_positions = {name[len('held_positions.'):]: value
                      for name, value in held_values.items() if value is not None}
    return SimulatedRobot(model, chains, groups, held_positions)
