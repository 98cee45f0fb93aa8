"""``python -m trajectory_ik.ros.recorder``: run the node."""
from trajectory_ik.ros.recorder.node import main

main()
