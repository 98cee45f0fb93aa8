"""The simulated arm: PyBullet stepped by velocity commands or pliantly (§7), without ROS."""
from trajectory_ik.sim.arm_simulation import ArmSimulation
from trajectory_ik.sim.lockstep_harness import run_lockstep
from trajectory_ik.sim.lockstep_harness import TrackingRecord
from trajectory_ik.sim.meshes import prepare_for_pybullet
from trajectory_ik.sim.pliant_drive import PliantDrive
from trajectory_ik.sim.pliant_drive import PliantStep
from trajectory_ik.sim.rendering import ArmRenderer
from trajectory_ik.sim.rendering import CameraView

__all__ = ['ArmRenderer', 'ArmSimulation', 'CameraView', 'PliantDrive', 'PliantStep',
           'TrackingRecord', 'prepare_for_pybullet', 'run_lockstep']
