"""What one control tick produced: the command, the new virtual trajectory, diagnostics."""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import math
from typing import Optional

import numpy as np
import pinocchio as pin

from trajectory_ik.core.differential_ik import IKStep
from trajectory_ik.core.references.trajectory import HandState
from trajectory_ik.core.robot_model import RobotModel


@dataclass
class TickResult:
    """What one tick produced.

    Attributes:
        command: ω to send [rad/s], command order; finite, within limits.
        theta: θ_{n+1}, the new target joint angles [rad].
        omega: (θ_{n+1} − θ_n)/Δt, the target joint velocities [rad/s].
        reference: the hand reference r_{n+1} (a HandState).
        measured_joints: q_n, the measured joint angles the tick started from [rad].
        measured_pose: hand pose f(q_n) from the measured joints (pin.SE3; computed on
            first read).
        tracking_error: |r_n − f(q_n)| [m], reference vs measured hand position (likewise).
        damping: λ used; smallest_singular_value, manipulability: of the weighted Jacobian.
        velocity_scale: factor (≤ 1) applied to keep within velocity limits.
        locked_joints: joints held at a position limit this tick.
        reference_residual: |r_{n+1} − f(θ_{n+1})| predicted to first order [m]: how far
            the virtual hand stays from the reference (out of reach, at a limit).
        step_shortfall: the part (0–1) of this tick's wanted hand step Δr the IK step itself
            cannot make, before speed limits: near 1 at the edge of the workspace.
        target_time: the time r_{n+1} and θ_{n+1} are for [s]: the end of this period, and
            on an arm that answers late, the moment the command takes effect.
    """

    command: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    reference: HandState
    measured_joints: np.ndarray
    damping: float
    ik: IKStep = field(repr=False)
    velocity_scale: float = 1.0
    locked_joints: list = field(default_factory=list)
    reference_residual: float = 0.0
    step_shortfall: float = 0.0
    target_time: float = 0.0
    # What measured_pose and tracking_error are computed from: the model and r_n's position.
    model: Optional[RobotModel] = field(default=None, repr=False, compare=False)
    reference_now: Optional[np.ndarray] = field(default=None, repr=False, compare=False)

    @property
    def measured_pose(self) -> pin.SE3:
        """Hand pose f(q_n) from the measured joints (forward kinematics on first read)."""
        pose = self.__dict__.get('_measured_pose')
        if pose is None:
            # Only when asked: a node publishes it a few times a second, not every tick.
            pose = self.__dict__['_measured_pose'] = self.model.forward_kinematics(
                self.measured_joints)
        return pose

    @property
    def tracking_error(self) -> float:
        """|r_n − f(q_n)| [m]: the reference now vs the measured hand position."""
        error = self.reference_now - self.measured_pose.translation
        return math.sqrt(error.dot(error))

    @property
    def smallest_singular_value(self) -> float:
        """σ_min of the weighted Jacobian (an SVD, computed on first read)."""
        return self.ik.smallest_singular_value

    @property
    def manipulability(self) -> float:
        """Manipulability of the weighted Jacobian (computed on first read)."""
        return self.ik.manipulability
