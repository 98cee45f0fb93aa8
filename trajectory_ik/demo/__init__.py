"""``make demo``: both nodes as processes, the hand drawing a circle and a figure-eight.

Run it with ``python -m trajectory_ik.demo`` (:mod:`.run`); :mod:`.example_paths` makes the
paths, which tests and the bench use too; :mod:`.recording` records a run and reads it back,
and :mod:`.animation` renders a recording into the animated picture.
"""
__all__ = ['animation', 'example_paths', 'recording', 'run']
