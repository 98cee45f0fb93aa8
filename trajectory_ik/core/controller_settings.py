"""The run-time settings of the tracking controller, each declared once.

:class:`ControllerSettings` is what :class:`~trajectory_ik.core.tracking_controller.
TrackingController` reads every tick; ``ik_controller`` declares one ROS parameter per field
from the same declarations (:mod:`trajectory_ik.core.declarations`), so the defaults, ranges
and descriptions here are the ones users see. Section numbers (§4, §5, §6) are the note's (see
docs/method.md).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from trajectory_ik.core.declarations import PerJoint
from trajectory_ik.core.declarations import setting
from trajectory_ik.core.declarations import UNSET
from trajectory_ik.core.differential_ik import DampingMode
from trajectory_ik.core.loop_compensation import MODES as COMPENSATION_MODES


@dataclass(frozen=True)
class ControllerSettings:
    """Settings of the tracking controller; every field is a ROS parameter of ik_controller.

    Arrays are per joint, in command order (``joint_weights`` None: all 1; ``rest_pose``
    None: the first measured pose). Frozen: new settings reach a running controller through
    ``TrackingController.update_settings(dataclasses.replace(settings, ...))``, which also
    blends them in.
    """

    epsilon: float = setting(
        0.02, 'Tikhonov damping ε of §4 (largest damping for adaptive modes)', low=0.0,
        high=10.0)
    damping: str = setting(
        'constant', 'damping mode: constant | manipulability | singular_value',
        choices=tuple(mode.value for mode in DampingMode))
    damping_threshold: float = setting(
        0.01, 'w₀ (manipulability) or σ₀ (singular_value): damping fades out above it',
        low=0.0, strict_low=True, high=100.0)
    joint_weights: Optional[np.ndarray] = setting(
        PerJoint(1.0), 'joint weights W_ii of §6, one per joint, > 0; heavier joints move less',
        kind='double[]', per_joint=True, low=0.0, strict_low=True, high=1e9,
        default_text='[1.0 × n]')
    rest_pose: Optional[np.ndarray] = setting(
        UNSET, 'rest pose θ_normal of §5 [rad], one per joint, within the joint limits; '
        'unset: the first measured pose', kind='double[]', per_joint=True)
    pullback_gain: float = setting(
        1.0, 'rest-pose pullback gain k_pb of §5 [1/s]', low=0.0, high=1000.0)
    model_correction: bool = setting(
        True, "Δr against the model hand f(θ_n) (no drift); false: the note's literal "
        'r_{n+1} − r_n')
    joint_feedback_gain: float = setting(
        10.0, 'K_q [1/s]: ω += K_q (θ_n − q_n)', low=0.0, high=10000.0)
    track_orientation: bool = setting(
        False, 'also track the hand orientation (6-D task)')
    max_linear_speed: float = setting(
        0.25, 'speed limit for ~/target_pose [m/s]', low=0.0, strict_low=True, high=100.0)
    max_linear_acceleration: float = setting(
        2.0, 'acceleration limit for ~/target_pose and ~/target_twist [m/s²]', low=0.0,
        strict_low=True, high=1000.0)
    max_angular_acceleration: float = setting(
        10.0, 'acceleration limit of the rotation for ~/target_twist [rad/s²]', low=0.0,
        strict_low=True, high=10000.0)
    max_angular_speed: float = setting(
        1.0, 'rotation speed limit for ~/target_pose [rad/s]', low=0.0, strict_low=True,
        high=100.0)
    orientation_weight: float = setting(
        1.0, 'weight of orientation against position errors when both cannot be met [m/rad]; '
        '< 1 favours position', low=0.0, strict_low=True, high=1000.0)
    correction_gain: float = setting(
        0.5, "share of the virtual hand's distance to the reference closed each control "
        'period (a tick planned for k periods closes min(k·x, 1); 1: dead-beat; < 1 '
        'tolerates late ticks)', low=0.0, strict_low=True, high=1.0)
    max_joint_acceleration: float = setting(
        20.0, 'largest change of the joint velocity targets [rad/s²]', low=0.0,
        strict_low=True, high=1e6)
    max_hand_speed: float = setting(
        1.5, 'the hand closes its distance to the reference at no more than this (Δr clamped '
        'per tick), and ~/target_twist is limited to it [m/s]', low=0.0, strict_low=True,
        high=100.0)
    max_hand_acceleration: float = setting(
        5.0, 'a far reference is approached at a speed the hand can brake from at this '
        'deceleration [m/s²]', low=0.0, strict_low=True, high=1000.0)
    max_hand_angular_speed: float = setting(
        3.0, 'likewise for the orientation error, and the limit of ~/target_twist [rad/s]',
        low=0.0, strict_low=True, high=1000.0)
    max_joint_jerk: float = setting(
        0.0, "largest change of a joint command's acceleration [rad/s³], one for all joints or "
        'one per joint; 0: off. No command sequence then exceeds the velocity, acceleration '
        '(max_joint_acceleration) or jerk limits, stops and switches included',
        kind='double or double[]', per_joint=True, low=0.0, high=1e9)
    latency_compensation: str = setting(
        'measured', 'command for the moment the command takes effect: measured (the delay and '
        'lag found from the commands and the stamped states that follow them), fixed '
        '(loop_delay, drive_time_constant), none', choices=COMPENSATION_MODES)
    loop_delay: float = setting(
        0.0, 'latency_compensation fixed: from sending a command to its effect at the joints '
        "[s] (the state's age is taken from its stamp; in lock-step, where the controller's "
        "clock is the stamps', the state delay counts here too)", low=0.0, high=1.0)
    drive_time_constant: float = setting(
        0.0, "latency_compensation fixed: the joint velocity's first-order lag behind its "
        'command [s], one for all joints or one per joint', kind='double or double[]',
        per_joint=True, low=0.0, high=1.0)
    settings_blend_time: float = setting(
        0.25, 'changes of the settings above are cross-faded in over this time, so commands '
        'never jump [s]; 0: at once', low=0.0, high=60.0)
    start_tolerance: list = setting(
        [0.005, 0.05], 'a waypoint at time 0 this close to the reference or to the measured '
        'hand is accepted and folded into the first segment [m, rad]', kind='double[]',
        length=2, low=0.0, high=1.0)
    twist_timeout: float = setting(
        0.1, 'a ~/target_twist older than this brings the hand to a smooth stop [s]', low=0.0,
        strict_low=True, high=60.0)
