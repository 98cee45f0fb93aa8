"""The ``arm_view`` executable: the robot in 3-D in a browser, posed from the topics.

:mod:`.node` is the node; :mod:`.scene` the viser scene it serves; :mod:`.urdf_frames` the
joint frames a new pose moves.
"""
from trajectory_ik.ros.arm_view.node import ArmViewNode
from trajectory_ik.ros.arm_view.node import main

__all__ = ['ArmViewNode', 'main']
