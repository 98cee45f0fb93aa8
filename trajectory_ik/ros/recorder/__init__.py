"""The recorder: the loop's topics as a rosbag2 recording (MCAP), for the demo and users.

:mod:`.node` is the node; :mod:`.bag_writer` writes the file.
"""
from trajectory_ik.ros.recorder.node import main
from trajectory_ik.ros.recorder.node import RecorderNode

__all__ = ['RecorderNode', 'main']
