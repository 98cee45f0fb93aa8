"""Where the hand reference traj(t) comes from: trajectories, streamed targets, jogging.

:mod:`.trajectory` makes timed waypoints a C1 curve; :mod:`.streamed` approaches a streamed
target within limits and jogs at a commanded twist; :mod:`.hand_reference` says which of them
the reference comes from, and switches between them without a jump.
"""
