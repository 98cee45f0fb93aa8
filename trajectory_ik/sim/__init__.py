"""The simulated robot: PyBullet stepped by velocity commands or pliantly (§7), without ROS."""
from trajectory_ik.sim.arm_simulation import ArmSimulation
from trajectory_ik.sim.command_groups import command_groups
from trajectory_ik.sim.command_groups import CommandGroup
from trajectory_ik.sim.command_groups import group_chains
from trajectory_ik.sim.command_intake import CommandIntake
from trajectory_ik.sim.lockstep_handshake import LockstepHandshake
from trajectory_ik.sim.lockstep_harness import PliantRecord
from trajectory_ik.sim.lockstep_harness import run_lockstep
from trajectory_ik.sim.lockstep_harness import run_lockstep_pliant
from trajectory_ik.sim.lockstep_harness import TrackingRecord
from trajectory_ik.sim.meshes import prepare_for_pybullet
from trajectory_ik.sim.pacing import Pacing
from trajectory_ik.sim.pliant_drive import PliantDrive
from trajectory_ik.sim.pliant_drive import PliantStep
from trajectory_ik.sim.pliant_reference import pliant_step
from trajectory_ik.sim.pliant_reference import PliantFollower
from trajectory_ik.sim.rendering import ArmRenderer
from trajectory_ik.sim.rendering import CameraView
from trajectory_ik.sim.robot_dynamics import RobotDynamics
from trajectory_ik.sim.unsynchronised_harness import ClockModel
from trajectory_ik.sim.unsynchronised_harness import run_unsynchronised

__all__ = ['ArmRenderer', 'ArmSimulation', 'CameraView', 'ClockModel', 'CommandGroup',
           'CommandIntake', 'LockstepHandshake', 'Pacing', 'PliantDrive', 'PliantFollower',
           'PliantRecord', 'PliantStep', 'RobotDynamics', 'TrackingRecord', 'command_groups',
           'group_chains', 'pliant_step', 'prepare_for_pybullet', 'run_lockstep',
           'run_lockstep_pliant', 'run_unsynchronised']
