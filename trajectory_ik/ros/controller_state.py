"""The states of ik_controller, as /diagnostics reports them."""
from __future__ import annotations

import enum

from diagnostic_msgs.msg import DiagnosticStatus


class ControllerState(str, enum.Enum):
    """What the controller is doing (its value is the word /diagnostics shows)."""

    WAITING = 'waiting'                     # no joint state yet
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
