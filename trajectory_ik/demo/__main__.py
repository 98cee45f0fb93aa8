"""``python -m trajectory_ik.demo``: the arm's demo, its pliant variant, or two arms'.

See :mod:`trajectory_ik.demo.run` (``--help`` lists every option), :mod:`.motions` and
:mod:`trajectory_ik.demo.dual_arm`.
"""
from trajectory_ik.demo.run import main

main()
