"""Pliant tracking (the note's §7): soft joints driven by offsets a test simulation finds.

:mod:`.drive` is the drive (:class:`~.drive.PliantDrive`: the test step, the offsets, the soft
joints); :mod:`.reference` evaluates the controller's stamped joint references at each step's
time, with when the controller reads a step's state (the reference's lead) and the target
that re-joins a wall-clock reference after a stall.
"""
