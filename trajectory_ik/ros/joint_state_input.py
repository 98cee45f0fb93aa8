"""``/joint_states`` into ik_controller: decoded, checked, kept as the measured joints q_n.

What cannot be used is dropped with a warning (missing joints, mismatched arrays, non-finite
positions, a state older than the last); the positions of joints upstream on the chain that
others move (a torso lift) go to the robot model, whose kinematics follow them.
"""
from __future__ import annotations

import numpy as np

from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.tracking_controller import TrackingController
from trajectory_ik.ros.joint_state_decoding import JointStateDecoder
from trajectory_ik.ros.joint_state_decoding import JointStateError
from trajectory_ik.ros.measured_joints import MeasuredJoints
from trajectory_ik.ros.throttled_log import ThrottledWarnings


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
