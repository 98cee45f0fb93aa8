"""The states of ik_controller, as /diagnostics reports them."""
from __future__ import annotations

import enum
from typing import Optional, Tuple

from diagnostic_msgs.msg import DiagnosticStatus


#: The virtual hand this far from its reference, not for want of speed: out of reach [m].
REACH_TOLERANCE_M = 1e-3


class ControllerState(str, enum.Enum):
    """What the controller is doing (its value is the word /diagnostics shows)."""

    WAITING = 'waiting'                     # no joint state yet
    PREPARING = 'preparing'                 # the collision model is being built: holding
    HOLDING = 'holding'                     # the reference is at rest
    TRACKING = 'tracking'                   # following a moving reference
    VELOCITY_LIMITED = 'velocity_limited'   # catching up, slower than the reference
    OUT_OF_REACH = 'out_of_reach'           # the hand goes as close as it can
    STALE = 'stale'                         # joint states stopped: commanding zero
    FAULT = 'fault'                         # an internal error: commanding zero

    def diagnostic(self, joint_state_timeout: float) -> tuple:
        """The /diagnostics (level, message) of this state."""
        level, message = {
            ControllerState.WAITING: (DiagnosticStatus.WARN, 'waiting for joint_states'),
            ControllerState.PREPARING: (DiagnosticStatus.WARN, 'building the collision model: '
                                        'commanding zero velocity'),
            ControllerState.STALE: (DiagnosticStatus.ERROR, 'no joint state for more than '
                                    f'{joint_state_timeout:g} s: commanding zero velocity'),
            ControllerState.FAULT: (DiagnosticStatus.ERROR,
                                    'internal error: commanding zero velocity'),
            ControllerState.OUT_OF_REACH: (DiagnosticStatus.WARN, 'reference out of reach: '
                                           'the hand goes as close as it can'),
            ControllerState.VELOCITY_LIMITED: (DiagnosticStatus.WARN, 'velocity-limited: '
                                               'catching up with the reference'),
        }.get(self, (DiagnosticStatus.OK, self.value))
        return level, message


def state_after_tick(result, state: ControllerState, moving: bool,
                     avoidance=None) -> Tuple[ControllerState, Optional[str]]:
    """The state after a tick, and a warning when the reference has just gone out of reach.

    Args:
        result: the tick's :class:`~trajectory_ik.core.tick_result.TickResult`.
        state: the state before the tick.
        moving: whether the reference moves now.
        avoidance: the controller's collision avoidance, if any: when it held the tick's step
            back, the warning names its closest pair.
    """
    if result.reference_residual > REACH_TOLERANCE_M:
        if result.step_shortfall < 0.5:
            return ControllerState.VELOCITY_LIMITED, None   # it could go there, not at once
        warning = None
        closest = avoidance.closest if avoidance is not None and avoidance.constrained else None
        if state != ControllerState.OUT_OF_REACH:
            why = ('held back by collision avoidance '
                   f'({closest.body_a} – {closest.body_b} {closest.distance:.3f} m apart)'
                   if closest else 'out of reach')
            warning = (f'the reference is {why}: the hand goes as close as it can '
                       f'({1e3 * result.reference_residual:.1f} mm short)')
        return ControllerState.OUT_OF_REACH, warning
    return (ControllerState.TRACKING if moving else ControllerState.HOLDING), None
