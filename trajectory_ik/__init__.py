"""Cartesian hand-trajectory tracking for robot arms in ROS 2 (see README.md)."""
