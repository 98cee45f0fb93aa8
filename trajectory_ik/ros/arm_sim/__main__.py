"""``python -m trajectory_ik.ros.arm_sim``: run the node."""
from trajectory_ik.ros.arm_sim.node import main

main()
