"""``make demo``: both nodes as processes, the hand drawing a circle and a figure-eight.

Run it with ``python -m trajectory_ik.demo`` (:mod:`.run`, which prints the table and draws
the plot; ``--pliant`` pushes the soft arm, :mod:`.motions`; ``--robot dual_arm`` drives two
arms); :mod:`.example_paths` makes the paths, which tests and the bench use too;
:mod:`.controller_client` talks to a controller; :mod:`.recording` records a run and reads it
back, and :mod:`.animation` renders a recording into the animated picture.
"""
__all__ = ['animation', 'controller_client', 'example_paths', 'motions', 'recording', 'run']
