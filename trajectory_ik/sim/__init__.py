"""The simulated robot: PyBullet stepped by velocity commands or pliantly (§7), without ROS.

:class:`ArmSimulation` is the robot in a physics client of its own; :mod:`.pliant` is the
note's §7 (soft joints with offsets from a test simulation); the other modules are its parts
(the body, its drives and held joints, meshes made loadable, obstacles, the lock-step
handshake with a controller), :class:`DriveSettings` (drives that answer late and softly) and
:class:`ArmRenderer`, PyBullet's software renderer.
"""
from trajectory_ik.sim.arm_simulation import ArmSimulation
from trajectory_ik.sim.command_groups import command_groups
from trajectory_ik.sim.command_groups import group_chains
from trajectory_ik.sim.drive_model import DRIVE_PRESETS
from trajectory_ik.sim.drive_model import DriveSettings
from trajectory_ik.sim.drive_model import with_preset
from trajectory_ik.sim.meshes import prepare_for_pybullet
from trajectory_ik.sim.obstacles import SimulatedObstacles
from trajectory_ik.sim.pliant.drive import PliantDrive
from trajectory_ik.sim.pliant.reference import PliantFollower
from trajectory_ik.sim.rendering import ArmRenderer
from trajectory_ik.sim.rendering import CameraView

__all__ = ['ArmRenderer', 'ArmSimulation', 'CameraView', 'DRIVE_PRESETS', 'DriveSettings',
           'PliantDrive', 'PliantFollower', 'SimulatedObstacles', 'command_groups',
           'group_chains', 'prepare_for_pybullet', 'with_preset']
