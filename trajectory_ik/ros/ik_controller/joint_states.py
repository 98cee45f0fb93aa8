"""The joint states ik_controller ticks from: taken in, kept, and (in lock-step) answered.

:class:`JointStateInput` takes ``/joint_states`` into the controller: decoded, checked, kept as
the measured joints q_n. What cannot be used is dropped with a warning (missing joints,
mismatched arrays, non-finite positions, a state older than the last); the positions of joints
upstream on the chain that others move (a torso lift) go to the robot model, whose kinematics
follow them.

:class:`MeasuredJoints` (ROS-free) keeps the latest positions and their stamp, says when they
went stale, and notes when the arm must be taken up again from where it is (a simulator reset,
a restarted simulator, somebody moving the arm).

:class:`LockstepTicks` (ROS-free) says which joint state the controller answers with a tick in
lock-step, and when the simulator is gone: the controller ticks once per joint state, at its
stamp (simulation time); the simulator offers the same state again until it hears the answer
(its handshake), and waits meanwhile, so only a long silence means it is gone.
"""
from __future__ import annotations

import math
import time
from typing import Callable, Optional

import numpy as np

from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.tracking_controller import TrackingController
from trajectory_ik.ros.joint_state_decoding import JointStateDecoder
from trajectory_ik.ros.joint_state_decoding import JointStateError
from trajectory_ik.ros.throttled_log import ThrottledWarnings


#: Measured joints this far from θ_n mean the arm was reset or moved by someone else [rad].
RESYNC_JOINT_JUMP_RAD = 0.5
#: Stamps this far back in time mean a simulator reset, not a late message [s].
RESYNC_TIME_JUMP_S = 0.5


class MeasuredJoints:
    """The latest good measurement q_n with its stamp, and why to resynchronise, if so.

    Args:
        timeout: measurements older than this (wall time) are stale [s].
        lockstep: stamps are simulation time and every state is answered (no reordering).

    Attributes:
        q: the latest measured positions (command order) or None before the first.
        stamp: its header stamp [s].
        received: when it came (monotonic clock) [s].
        resync_reason: why the controller must restart from q (None: it need not).
    """

    def __init__(self, timeout: float, lockstep: bool = False):
        self.timeout = timeout
        self.lockstep = lockstep
        self.q: Optional[np.ndarray] = None
        self.stamp: Optional[float] = None
        self.received = -math.inf
        self.resync_reason: Optional[str] = None

    def take(self, q: np.ndarray, stamp: float, theta: Optional[np.ndarray]) -> Optional[str]:
        """Use a measurement; return why it is rejected, or None if it was taken.

        Args:
            q: measured positions, command order.
            stamp: their stamp [s].
            theta: the controller's θ_n, if it has one (a big jump from it means a reset).
        """
        if not np.isfinite(q).all():
            return 'joint state ignored: non-finite positions'
        last = self.stamp
        if not self.lockstep and stamp > 0.0 and last and stamp < last:
            if last - stamp < RESYNC_TIME_JUMP_S:
                return 'joint state ignored: older than the last one'
            self.resync_reason = 'joint state time went backwards'
        if theta is not None and self.resync_reason is None:
            jump = float(np.abs(q - theta).max())
            if jump > RESYNC_JOINT_JUMP_RAD:
                self.resync_reason = f'the measured joints jumped {jump:.2f} rad'
        self.q = q
        self.stamp = stamp
        self.received = time.monotonic()
        return None

    def take_resync_reason(self, *, fault: bool = False, stale: bool = False) -> Optional[str]:
        """Why the controller must restart from q now (None: it need not); the reason is cleared.

        Args:
            fault: the controller stopped for an internal error.
            stale: it stopped for stale joint states (off lock-step the arm may have moved
                meanwhile; in lock-step it cannot have).
        """
        reason, self.resync_reason = self.resync_reason, None
        if fault or (stale and not self.lockstep):
            return reason or 'joint states are back'
        return reason

    def stale(self, now: Optional[float] = None) -> bool:
        """Whether the latest measurement is older than the timeout (monotonic ``now``)."""
        return (time.monotonic() if now is None else now) - self.received > self.timeout

    def silence(self) -> float:
        """Seconds since the latest measurement came (monotonic clock)."""
        return time.monotonic() - self.received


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


class JointStateInput:
    """Serialized sensor_msgs/JointState messages into :class:`MeasuredJoints`.

    Args:
        model: the robot model: its joints in command order, and those upstream it follows.
        controller: the controller (a measurement far from its θ_n means the arm was moved).
        measured: where the measurements go.
        warnings: where what is dropped is said.

    Attributes:
        decoder: the :class:`JointStateDecoder`.
    """

    def __init__(self, model: RobotModel, controller: TrackingController,
                 measured: MeasuredJoints, warnings: ThrottledWarnings):
        self._model = model
        self._controller = controller
        self._measured = measured
        self._warnings = warnings
        self.decoder = JointStateDecoder(model.joint_names, model.uncontrolled_joint_names)

    def take(self, data: bytes) -> bool:
        """Take one message's bytes; return whether its positions became q_n."""
        try:
            reading = self.decoder.decode_bytes(data)
        except JointStateError as exc:
            self._warnings.warn('joint_state', str(exc))
            return False
        if reading.note:
            self._warnings.warn('joint_state_arrays', reading.note)
        error = self._measured.take(reading.positions, reading.stamp, self._controller.theta)
        if error:
            self._warnings.warn('joint_state_order', error)
            return False
        if reading.optional:   # finite ones only: a NaN torso must not poison the model
            self._model.set_uncontrolled_positions(
                {name: value for name, value in reading.optional.items() if np.isfinite(value)})
        return True
