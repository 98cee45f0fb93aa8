"""The ``ik_controller`` executable: hand waypoints in, joint velocity commands out.

:mod:`.node` is the node (wiring and the tick); :mod:`.parameters` declares and applies its
parameters; :mod:`.joint_states` and :mod:`.references` take its inputs, :mod:`.trajectory_intake`
checks and converts trajectories; :mod:`.outputs` and :mod:`.status` publish what it says;
:mod:`.state` names its states.
"""
from trajectory_ik.ros.ik_controller.node import IKControllerNode
from trajectory_ik.ros.ik_controller.node import main

__all__ = ['IKControllerNode', 'main']
