"""The ik_controller node's own parameters (the IK settings are in core.controller_settings)."""
from __future__ import annotations

from dataclasses import dataclass

from trajectory_ik.core.declarations import setting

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
