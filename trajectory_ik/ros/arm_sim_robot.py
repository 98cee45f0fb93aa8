"""The robot arm_sim simulates: its description, command groups and held joints, from parameters.

With the default single group (``controllers: [forward_velocity_controller]``) the controlled
joints are the shared ``joints`` parameter (default: the chain from ``base_frame`` to
``tip_frame``), as for the controller. With named groups each group's joints are
``<group>.joints`` and each group is a chain from the URDF root
(:func:`~trajectory_ik.sim.command_groups.group_chains`); ``joints`` and ``tip_frame`` are not
needed then (``tip_frame`` defaults to the first group's last link: the link
``~/end_effector_pose`` reports). Movable joints in no group are held, each at
``held_positions.<joint>``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, List

from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.ros.arm_sim_options import group_declarations
from trajectory_ik.ros.arm_sim_options import held_declarations
from trajectory_ik.ros.parameters import ParameterTable
from trajectory_ik.ros.robot_description import load_robot_model
from trajectory_ik.ros.robot_description import robot_xml
from trajectory_ik.sim.command_groups import command_groups
from trajectory_ik.sim.command_groups import CommandGroup
from trajectory_ik.sim.command_groups import DEFAULT_GROUP
from trajectory_ik.sim.command_groups import group_chains


@dataclass
class SimulatedRobot:
    """What the parameters say to simulate.

    Attributes:
        model: the robot with the ``base_frame`` and ``tip_frame`` poses are reported in.
        chains: one model per command group, in ``controllers`` order.
        groups: the command groups, placed in the simulator's command order.
        held_positions: the held positions the user gave, by joint name.
        held_table: the ``held_positions.*`` parameters (resolved once the simulator is up).
    """

    model: RobotModel
    chains: List[RobotModel]
    groups: List[CommandGroup]
    held_positions: Dict[str, float]
    held_table: ParameterTable


def load_simulated_robot(node, robot_values: dict, controllers: List[str]) -> SimulatedRobot:
    """Declare the groups' and held joints' parameters and build the robot they describe.

    Args:
        node: the arm_sim node (its robot parameters are declared).
        robot_values: the shared robot parameters' values.
        controllers: the command groups' names.

    Raises:
        RobotModelError: a description or a group that cannot be used (one sentence).
        ParameterError: a parameter value that cannot be used.
    """
    table = ParameterTable(node, group_declarations(controllers),
                           resolved_later=tuple(f'{g}.joints' for g in controllers))
    given = table.declare()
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
    held_table = ParameterTable(node, declarations, resolved_later=tuple(declarations))
    held_values = held_table.declare()
    held_positions = {name[len('held_positions.'):]: value
                      for name, value in held_values.items() if value is not None}
    return SimulatedRobot(model, chains, groups, held_positions, held_table)
