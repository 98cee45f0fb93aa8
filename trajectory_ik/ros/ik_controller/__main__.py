"""``python -m trajectory_ik.ros.ik_controller``: run the node."""
from trajectory_ik.ros.ik_controller.node import main

main()
