"""The pliant drive's variants kept for the note's §7.2 study, and the tests that compare with them.

:class:`StudyDrive` is :class:`~trajectory_ik.sim.pliant.drive.PliantDrive` with the two
variants the package itself does not use: Springhead's test drive taken literally
(``literal_drive``: v* = ω_{n+1}, whose offset holds a damper of M/Δt that no soft gain can
soften) and the soft spring-damper alone (``offset=False``: no offset at all).
:func:`save_restore_offset` takes the test step in the world itself, between PyBullet's
``saveState`` and ``restoreState``: slow, and it sees the world's contacts, but it is the
reference the drive's robot-only replica is checked against (bit-equal offsets).

Units: radians, seconds, newton-metres; vectors in command order.
"""
from __future__ import annotations

import numpy as np
import pybullet as p

from trajectory_ik.sim import PliantDrive


class StudyDrive(PliantDrive):
    """A :class:`PliantDrive` with the study's variants (see the module docstring).

    Args:
        sim: the robot.
        literal_drive: v* = ω_{n+1}, Springhead's sample taken literally.
        offset: False: the soft spring-damper alone, no offset torque.
        save_restore: take each test step in the world (:func:`save_restore_offset`).
        **options: as :class:`PliantDrive` takes them.
    """

    def __init__(self, sim, *, literal_drive: bool = False, offset: bool = True,
                 save_restore: bool = False, **options):
        super().__init__(sim, **options)
        self.literal_drive = literal_drive
        self.with_offset = offset
        self.save_restore = save_restore

    def drive_velocity(self, omega, velocities, acceleration):
        """v* = ω_{n+1} with the literal drive, else the drive's own."""
        if self.literal_drive:
            return np.array(omega, dtype=float)
        return super().drive_velocity(omega, velocities, acceleration)

    def offset(self, drive_velocity, state):
        """Zero without the offset, else the drive's own."""
        if not self.with_offset:
            return np.zeros(self.dof)
        if self.save_restore and self.offset_source == 'test_simulation':
            return save_restore_offset(self, drive_velocity)
        return super().offset(drive_velocity, state)


def save_restore_offset(drive: PliantDrive, drive_velocity) -> np.ndarray:
    """The offset of a test step taken in the world itself, then rolled back (saveState).

    The drive's test iterations and warm start are used; the world is left exactly as it was.
    """
    sim = drive.sim
    state = p.saveState(physicsClientId=sim.client)
    real_iterations = sim.solver_iterations
    try:
        sim.set_solver_iterations(drive.test_iterations)
        return sim.step_drive(drive_velocity, drive.warm_torques())
    finally:
        p.restoreState(state, physicsClientId=sim.client)
        p.removeState(state, physicsClientId=sim.client)
        sim.set_solver_iterations(real_iterations)
