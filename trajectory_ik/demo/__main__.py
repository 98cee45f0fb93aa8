"""``python -m trajectory_ik.demo``: the arm's demo, or with ``--robot dual_arm`` two arms'.

See :mod:`trajectory_ik.demo.run` and :mod:`trajectory_ik.demo.dual_arm`.
"""
import sys

from trajectory_ik.demo import dual_arm
from trajectory_ik.demo.run import main

if dual_arm.chosen(sys.argv[1:]):
    dual_arm.main(sys.argv[1:])
else:
    main()
