"""Lock-step: which joint state ik_controller answers with a tick, and when the simulator is gone.

ROS-free. In lock-step the controller ticks once per joint state, at its stamp (simulation
time); the simulator offers the same state again until it hears the answer (its handshake), and
waits meanwhile, so only a long silence means it is gone.
"""
from __future__ import annotations

from typing import Callable, Optional

from trajectory_ik.ros.measured_joints import MeasuredJoints

#: Joint states missing this long (wall time) mean the simulator is gone [s].
LOCKSTEP_SILENCE_S = 1.0


class LockstepTicks:
    """The ticks of a controller in lock-step with a simulator.

    Args:
        measured: the measured joints, stamped in simulation time.
        listeners: how many subscribe to the command (no one: an answer would be lost).
        silence: joint states missing this long, and longer than the joint-state timeout,
            mean the simulator is gone [s].

    Attributes:
        last_stamp: the stamp of the last state answered [s] (None before the first).
    """

    def __init__(self, measured: MeasuredJoints, listeners: Callable[[], int],
                 silence: float = LOCKSTEP_SILENCE_S):
        self._measured = measured
        self._listeners = listeners
        self.silence = silence
        self.last_stamp: Optional[float] = None

    def due(self) -> Optional[float]:
        """The time [s] to tick at for the latest joint state, or None to leave it unanswered.

        A state answered already (offered again) and a state no one would hear the answer to
        (the simulator offers it again) get no tick; a stamp before the last one (the
        simulation was reset) makes the controller restart from the measured joints.
        """
        stamp, last = self._measured.stamp, self.last_stamp
        if last is not None and stamp == last:
            return None
        if self._listeners() == 0:
            return None
        if last is not None and stamp < last:
            self._measured.resync_reason = 'simulation time went backwards'
        self.last_stamp = stamp
        return stamp

    def gone(self) -> bool:
        """Whether joint states stopped long enough to mean the simulator is gone."""
        measured = self._measured
        # A slow round trip on a loaded machine is not a lost simulator; only a long silence
        # is (and the simulator, waiting for us, has not moved meanwhile).
        return measured.q is not None and measured.silence() > max(measured.timeout,
                                                                   self.silence)
