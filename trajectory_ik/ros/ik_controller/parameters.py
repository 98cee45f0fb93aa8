"""ik_controller's parameters: declared at start-up, checked together, applied between ticks.

The node declares the robot parameters, then :func:`controller_declarations` (the node's
options, the controller's and the collision avoidance's settings). At run time the node's
:class:`~trajectory_ik.ros.parameter_table.ParameterTable` checks each value and keeps the
values in use; :class:`ParameterChanges` (ROS-free) adds the check across parameters (the
collision pair lists against the robot's links) and hands new values to the controller, its
collision avoidance and the joint-state watch, never in the middle of a tick.

The node's own options are :class:`ControllerNodeOptions` (the IK settings are
:class:`~trajectory_ik.core.controller_settings.ControllerSettings`, the collision avoidance's
:class:`~trajectory_ik.core.collision.settings.CollisionSettings`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from trajectory_ik.core.collision.build import AvoidanceBuild
from trajectory_ik.core.collision.settings import CollisionSettings
from trajectory_ik.core.controller_settings import ControllerSettings
from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.declarations import from_values
from trajectory_ik.core.declarations import merged
from trajectory_ik.core.declarations import setting
from trajectory_ik.core.errors import ParameterError
from trajectory_ik.core.tracking_controller import TrackingController
from trajectory_ik.ros.ik_controller.joint_states import MeasuredJoints


COMMAND_INTERFACES = ('velocity', 'position')


@dataclass
class ControllerNodeOptions:
    """How the node runs: its rate, command interface, clocking and input checks."""

    control_rate: float = setting(
        1000.0, 'control ticks per second [Hz]', read_only=True, low=1.0, high=10000.0)
    command_interface: str = setting(
        'velocity', 'velocity: ω on forward_velocity_controller/commands; position: θ on '
        'forward_position_controller/commands (JointGroupPositionController)', read_only=True,
        choices=COMMAND_INTERFACES)
    lockstep: bool = setting(
        False, 'tick once per received joint_states message (stamped in simulation time) '
        'instead of on a timer: deterministic closed loops with arm_sim lockstep',
        read_only=True)
    max_start_delay: float = setting(
        60.0, 'trajectories stamped to start further ahead than this are rejected (a clock '
        'mix-up) [s]', low=0.0, strict_low=True, high=1e6)
    joint_state_timeout: float = setting(
        0.1, 'joint states older than this stop the arm [s]', low=0.0, strict_low=True,
        high=3600.0)
    reference_rate: float = setting(
        100.0, '~/reference_pose, ~/current_pose and ~/tracking_error per second [Hz] (at '
        'most control_rate: every tick; ~/joint_reference goes out every tick)',
        read_only=True, low=0.0, strict_low=True, high=10000.0)


#: The per-joint arrays of ControllerSettings (NumPy arrays, not the parameters' lists).
_ARRAYS = ('joint_weights', 'rest_pose')


def controller_declarations() -> dict:
    """ik_controller's parameters by name, the robot's apart.

    The node's options, the controller's settings and the collision avoidance's.
    """
    return merged(declarations(ControllerNodeOptions), declarations(ControllerSettings),
                  declarations(CollisionSettings))


def controller_settings(values: dict) -> ControllerSettings:
    """The :class:`ControllerSettings` of parameter values by name (per-joint arrays [rad])."""
    values = dict(values)
    for name in _ARRAYS:
        if values[name] is not None:
            values[name] = np.array(values[name], dtype=float)
    return from_values(ControllerSettings, values)


class ParameterChanges:
    """Parameter sets, checked across parameters and applied at the next tick.

    Args:
        values: the values in use by name (the node's ``ParameterTable.values``, which the
            table keeps up to date).
        controller: the controller whose settings they are.
        collision: its collision avoidance (built, or to be built).
        measured: the measured joints (``joint_state_timeout``).

    Attributes:
        due: parameters were set since the last :meth:`apply`.
    """

    def __init__(self, values: dict, controller: TrackingController,
                 collision: AvoidanceBuild, measured: MeasuredJoints):
        self._values = values
        self._controller = controller
        self._collision = collision
        self._measured = measured
        self.due = False

    def error(self, values: dict) -> Optional[str]:
        """Why ``values`` (all of them, after a set) cannot be used together, or None."""
        try:
            return self._collision.link_pairs_error(from_values(CollisionSettings, values))
        except ParameterError as exc:   # the settings refuse each other (influence ≤ safety)
            return str(exc)

    def taken(self, _parameters=None) -> None:
        """Note that parameters were set (the node's post-set callback)."""
        self.due = True

    def apply(self) -> None:
        """Hand the values set since the last call to their users (call between ticks)."""
        if self.due:
            self.due = False
            values = self._values
            self._measured.timeout = values['joint_state_timeout']
            self._controller.update_settings(controller_settings(values))
            self._collision.update_settings(from_values(CollisionSettings, values))
