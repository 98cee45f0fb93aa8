"""``python -m trajectory_ik.demo``: see :mod:`trajectory_ik.demo.run`."""
from trajectory_ik.demo.run import main

main()
