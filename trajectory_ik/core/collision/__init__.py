"""Collision avoidance: the robot's own links and obstacles, kept apart in every step.

:mod:`.settings` are its parameters; :mod:`.geometry` reads the URDF's collision geometry
through coal and :mod:`.model` poses it with the arm; :mod:`.pairs` says which pairs are
checked; :mod:`.obstacles` holds the obstacles (and the RViz marker rules they arrive by);
:mod:`.avoidance` makes each IK step keep the pairs at least ``safety_distance`` apart, through
the compiled ``kernels.pair_bounds`` and ``kernels.safe_step``; :mod:`.build` builds all that in
the background while the arm holds.
"""
