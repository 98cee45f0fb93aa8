"""``python -m trajectory_ik.demo``: the arm's demo, its pliant variant, or two arms'.

See :mod:`trajectory_ik.demo.run` (``--help`` lists every option; ``run_dual_arm``, the two
arms') and :mod:`.motions`.
"""
from trajectory_ik.demo.run import main

main()
