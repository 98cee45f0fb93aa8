"""The ``arm_sim`` executable: the robot in PyBullet, commanded and observed over ROS.

:mod:`.node` is the node; :mod:`.parameters` declares its parameters and builds the robot
they describe; :mod:`.messages` reads the commands and joint references it takes.
"""
from trajectory_ik.ros.arm_sim.node import ArmSimNode
from trajectory_ik.ros.arm_sim.node import main

__all__ = ['ArmSimNode', 'main']
