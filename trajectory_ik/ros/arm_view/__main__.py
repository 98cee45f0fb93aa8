"""``python -m trajectory_ik.ros.arm_view``: run the node."""
from trajectory_ik.ros.arm_view.node import main

main()
