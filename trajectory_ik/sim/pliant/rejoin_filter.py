"""The target a pliant group follows on the wall clock: its reference, re-joined smoothly.

Soft joints correct a deviation from their target only at the gains' own pace (K = 50 N·m/rad
and D = 20 N·m·s/rad take about D/K = 0.4 s): what makes them track like stiff ones is the
offset torque, which feeds the target's acceleration forward. So the target must be a motion
the arm can follow, with the acceleration that gets it there. On the wall clock the reference
is not one: after a stall of either process it resumes somewhere else than where it was
extrapolated to, and fed as it is, that jump either kicks the arm (its "acceleration" spikes)
or stays in the arm for the best part of a second (not fed).

:class:`RejoinFilter` gives the drive a target x that follows the reference r by a stiff,
critically damped second-order law with the reference's own acceleration fed forward,

    ẍ = a_r + ω_n² (θ_r − x) + 2 ω_n (ω_r − ẋ),

integrated once per step (semi-implicit Euler, the errors taken after a_r's own step). When r
is smooth and x is on it, x = r exactly; a jump is taken up in a few 1/ω_n, by a motion whose
acceleration the offset feeds forward, so the arm stays on x.
(Pushes still meet the soft joints: x does not depend on where the arm is.)

Units: radians, seconds.
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

#: ω_n of the re-join [rad/s]: a jump is 80 % taken up in 3/ω_n (30 ms), 95 % in 60 ms.
REJOIN_FREQUENCY = 100.0


class RejoinFilter:
    """Second-order tracking of a reference by the target (see the module docstring).

    Args:
        time_step: the simulator's Δt [s].
        natural_frequency: ω_n [rad/s].
    """

    def __init__(self, time_step: float, natural_frequency: float = REJOIN_FREQUENCY):
        self._dt = time_step
        self._kp = natural_frequency * natural_frequency
        self._kd = 2.0 * natural_frequency
        self.theta: Optional[np.ndarray] = None
        self.omega: Optional[np.ndarray] = None

    def reset(self) -> None:
        """Forget the target: the next :meth:`step` starts on the reference."""
        self.theta = self.omega = None

    def step(self, theta: np.ndarray, omega: np.ndarray,
             acceleration: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The target at the end of this step, for the reference (θ_r, ω_r, a_r) there.

        Returns:
            ``(theta, omega, acceleration)`` of the target: where it is, how fast it moves and
            the acceleration that took it there this step (the drive's feedforward).
        """
        if self.theta is None:
            self.theta, self.omega = np.array(theta, dtype=float), np.array(omega, dtype=float)
            return self.theta.copy(), self.omega.copy(), np.zeros_like(self.theta)
        dt = self._dt
        # Where the reference's own acceleration alone takes the target this step; the
        # correction acts on what is left, so a target on a smooth reference stays on it.
        omega_fed = self.omega + dt * acceleration
        theta_fed = self.theta + dt * omega_fed
        correction = self._kp * (theta - theta_fed) + self._kd * (omega - omega_fed)
        self.omega = omega_fed + dt * correction
        self.theta = theta_fed + dt * dt * correction
        return self.theta.copy(), self.omega.copy(), acceleration + correction
