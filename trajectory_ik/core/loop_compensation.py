"""Commanding for the moment a command takes effect, on an arm that answers late and softly.

The controller's command reaches a real arm's joints some time L after it is sent (transport,
the drive's cycle, the age of the state it was computed from), and the joint velocity follows it
with a lag τ. Uncompensated, the hand trails its reference by about v·(L + τ). Knowing L and τ
(measured by :class:`~.loop_response.LoopResponse`, or fixed by the settings),
:class:`LoopCompensation` makes the controller:

* aim the virtual trajectory at the reference L ahead: the tick at time t samples traj(t + L +
  Δt), so the arm, L behind its commands, is where the reference is when it gets there (the
  *lead*, eased in and out at :data:`LEAD_SLEW` so that a new estimate never makes the
  reference jump);
* feed the lag's inverse forward: u = ω + g·(ω_n − ω_{n−1}) with g = 1/(e^{Δt/τ} − 1), the
  exact inverse of a first-order lag over a period the command is held for (about τ·dω/dt),
  so the velocity that comes out of the lag is ω at the end of each period; within it, the
  velocity still trails by τ − g·Δt on average, which the lead takes in too;
* aim the virtual hand beyond the reference's curve by the lag's inverse's sag: undone over
  held commands, the lag leaves the joint velocity ramping from one period's end value to the
  next, so each period moves the joints by the trapezoid rule of their velocity, which cuts a
  curve short by about q̈·T²/12 for a hold of T (T = 2 ms, 0.25 m/s² of hand acceleration:
  0.08 µm; on PyBullet's KUKA iiwa on a ur_like drive with exact encoders the hand ran 0.11 µm
  inside its 4 cm circle, 0.035 µm with the aim). The virtual hand is aimed at r − J·q̈·T²/12,
  with q̈ from the virtual trajectory's last change of velocity;
* compare the measured joints with the virtual trajectory where it was when they were measured
  (:meth:`theta_at` the measurement's time minus L), not where it is now: the joint feedback
  then corrects only what really went astray, and the state it corrects is the present one
  predicted from the delayed measurement.

With no delay and no lag (the ideal arm) all four are what the controller did without them.

A command is held until the next one, so the tick plans for the time it will really be held:
:attr:`LoopCompensation.period`, Δt, or the measured time between ticks where they steadily come
at another (a controller at 1 kHz ticked by a 500 Hz drive's states in lock-step). Planned for Δt
and held for 2Δt, every command would carry the arm twice as far as meant, and the hand would
saw about its path by v·Δt.

Units: seconds, radians.
"""
from __future__ import annotations

from bisect import bisect_right
import math
from typing import Optional

import numpy as np

from trajectory_ik.core.loop_response import agrees
from trajectory_ik.core.loop_response import LoopResponse

#: The lead and the lag in use move toward new values at most at this rate [s per s]: the
#: reference then runs at most 10 % fast or slow while the lead changes ...
LEAD_SLEW = 0.1
#: ... and within it they settle with this time constant [s].
SETTLE_S = 0.2
#: A measured τ is taken up when it is this share away from the one in use. A τ 15 % off tracks
#: as well as the true one, but each new τ costs the hand micrometres for a fraction of a second,
#: and on some arms (a Franka Panda from mid-range) the estimate of τ wanders by ±15 % as a
#: circle goes round.
RETUNE_LAG = 0.3
#: Below this share of a period a measured delay or lag is taken as none (the ideal arm).
NEGLIGIBLE = 0.25
#: The virtual trajectory is kept this long, for the feedback's look-up [s].
HISTORY_S = 0.25
#: Past this many periods since the last tick the arm is taken to have stopped (the node
#: commands zero when joint states go stale; the simulator holds after command_timeout), and
#: no command is planned to be held for longer.
MAX_ELAPSED_PERIODS = 20.0
#: A measured time between ticks less than this share of Δt below Δt is Δt (rounding) ...
PERIOD_TOLERANCE = 0.1
#: ... and less than this share above it too (a busy timer's jitter: medians of 1.12 ms).
JITTER_SHARE = 0.5
#: The ways a compensation can be set (``latency_compensation``).
MODES = ('measured', 'fixed', 'none')


def ease(change: float, elapsed: float) -> float:
    """The part of ``change`` [s] taken over ``elapsed`` [s].

    Toward it with the time constant :data:`SETTLE_S`, at most at :data:`LEAD_SLEW`.
    """
    most = LEAD_SLEW * elapsed
    return min(max(change * -math.expm1(-elapsed / SETTLE_S), -most), most)


class LoopCompensation:
    """The lead, the lag's inverse and the delayed comparison (see the module docstring).

    Args:
        dof: the number of joints.
        dt: the control period Δt [s].

    Attributes:
        response: the :class:`LoopResponse` measuring the loop.
        lead: the lead L in use [s]; lag: the lag τ in use [s]; total: the L + τ in use [s]
            (the lead and the lag's inverse together).
        state_age: how old the last measurement was when it was used [s].
        in_use: the measured :class:`~.loop_response.ResponseEstimate` the lead and lag follow.
        period: the time a command is held for, which the tick plans for [s] (see the module
            docstring).
        sag: the hand's sag J·q̈·T²/12 the virtual hand is aimed beyond [m, rad]; None
            without the lag's inverse.
        lag_shares: each joint's lag over the lag in use (ones but where the measured joints
            lag differently: a drive whose joints differ).
    """

    def __init__(self, dof: int, dt: float):
        self.dt = dt
        self.period = dt
        self.response = LoopResponse(dof)
        self.lead = 0.0
        self.lag = 0.0
        self.total = 0.0
        self.state_age = 0.0
        self.in_use = None
        self._times: list = []
        self._thetas: list = []
        self.sag = None
        self._sag_before = None
        self._omega_before = None
        self._alike = np.ones(dof)
        self.lag_shares = self._alike
        self._shares_of = None
        self._shares = self._alike
        self._no_gains = np.zeros(dof)

    def wanted(self, mode: str, fixed_delay: float, fixed_lag: float) -> tuple:
        """``(L + τ, τ)`` the settings ask for: measured, fixed, or none [s]."""
        if mode == 'none':
            return 0.0, 0.0
        if mode == 'fixed':
            lag = self.fixed_lag(fixed_lag)
            return fixed_delay + lag, lag
        estimate = self.response.estimate
        if estimate is None:
            return 0.0, 0.0
        # The split of L + τ into L and τ is second order for the hand (it moves the lead and
        # the lag's inverse the opposite ways), and each change costs a transient: a new τ is
        # taken up only when it is another. L + τ itself follows every estimate.
        if self.in_use is None or not agrees(estimate, self.in_use, RETUNE_LAG):
            self.in_use = estimate
        negligible = NEGLIGIBLE * self.dt
        total = estimate.delay + estimate.time_constant
        lag = self.in_use.time_constant
        return (total if total > negligible else 0.0, lag if lag > negligible else 0.0)

    def update(self, mode: str, fixed_delay: float, fixed_lag: float, elapsed: float,
               age: float) -> None:
        """Before a tick: the measurement's ``age`` [s]; ease the lead toward what is wanted.

        Args:
            mode: one of :data:`MODES`.
            fixed_delay: L when fixed [s].
            fixed_lag: τ when fixed [s].
            elapsed: the time since the last tick [s].
            age: how old the measurement is (now minus its stamp) [s].
        """
        self.state_age = max(age, 0.0)
        self.period = self.held_for()
        total, lag = self.wanted(mode, fixed_delay, fixed_lag)
        self.lag_shares = self.shares(mode, fixed_lag)
        if total == self.total == 0.0 and lag == self.lag == 0.0:
            return   # nothing to compensate (the ideal arm, or none): the common case, quickly
        elapsed = max(elapsed, 0.0)
        # Eased in: a lag's inverse switched on at once would jolt the command, and a lead that
        # jumps shifts the reference under the arm. The lead is then what the eased L + τ
        # leaves to it beside the eased lag's inverse, so that the two add up to L + τ while
        # they ease: eased each on its own, they parted for a while, and the hand trailed by v
        # times their gap.
        self.total += ease(total - self.total, elapsed)
        self.lag += ease(lag - self.lag, elapsed)
        self.lead = max(self.total - (self.lag_gain() * self.period if self.lag > 0.0 else 0.0),
                        0.0)

    def held_for(self) -> float:
        """How long a command is held [s]: the measured time between ticks, or Δt near it.

        Near it: from :data:`PERIOD_TOLERANCE` below Δt to :data:`JITTER_SHARE` above. Ticked
        by a drive's states, or by a /clock with ticks skipped, the ticks come whole periods
        apart (2 ms for a UR's 500 Hz with Δt 1 ms); a busy machine's timer scatters them late,
        and a median of 1.12 ms is jitter, not a rate: planned for, each batch's plan changed
        with it, and an arm resting out of reach moved again each time (0.13 rad/s, 3 sign flips
        in a held second, in real time).
        """
        measured = self.response.tick_period
        dt = self.dt
        if measured is None or (1.0 - PERIOD_TOLERANCE) * dt <= measured < (
                1.0 + JITTER_SHARE) * dt:
            return dt
        return min(measured, MAX_ELAPSED_PERIODS * dt)

    def restart(self) -> None:
        """The virtual trajectory starts afresh (a resync): forget its past and the commands'."""
        self.response.reset()
        self._times.clear()
        self._thetas.clear()
        self.sag = None
        self._sag_before = None
        self._omega_before = None

    def update_sag(self, jacobian: np.ndarray, omega: np.ndarray) -> None:
        """Before the IK step: the sag s = J·q̈·T²/12 the next held command's path will have.

        Args:
            jacobian: the task's rows of the Jacobian at θ_n.
            omega: ω_{n−1}, the virtual trajectory's velocity of the last tick [rad/s]; with
                the one before it, q̈ ≈ (ω_{n−1} − ω_{n−2})/T.

        Without the lag's inverse in use there is none (a velocity source's path is its chords
        between the states, which the states never see): :attr:`sag` is then None.
        """
        before = self._omega_before
        self._omega_before = omega   # the controller replaces ω each tick, never edits it
        self._sag_before = self.sag
        self.sag = (jacobian @ ((omega - before) * (self.period / 12.0))
                    if self.lag > 0.0 and before is not None else None)

    def sag_aim(self, closed: float) -> Optional[np.ndarray]:
        """What Δr gains by aiming at r − s instead of r [m, rad]; None: nothing.

        The aim's own change, −(s_{n+1} − s_n), and, where the step closes the share ``closed``
        of the virtual hand's distance from the reference (model correction), that share of the
        aim at r_n, −closed·s_n.
        """
        new, old = self.sag, self._sag_before
        if new is None and old is None:
            return None   # no lag (the ideal arm): the common case, quickly
        if old is None or (new is not None and old.shape != new.shape):
            old = np.zeros_like(new)   # the aim starts (or the task changed its rows)
        if new is None:
            new = np.zeros_like(old)   # the aim ends
        return (old - new) - closed * old

    def record(self, t: float, theta: np.ndarray) -> None:
        """θ_n at tick time ``t`` [s], for :meth:`theta_at`."""
        if self._times and t <= self._times[-1]:   # time went back: a new run
            self.restart()
        self._times.append(t)
        self._thetas.append(theta)   # the controller replaces θ_n each tick, never edits it
        if len(self._times) > 64 and self._times[0] < t - 2.0 * HISTORY_S:
            cut = bisect_right(self._times, t - HISTORY_S) - 1
            del self._times[:cut], self._thetas[:cut]

    def theta_at(self, t: float, current: np.ndarray) -> np.ndarray:
        """The virtual trajectory at time ``t`` [s] (interpolated; ``current`` past its end)."""
        times = self._times
        if not times or t >= times[-1]:
            return current
        k = bisect_right(times, t)
        if k == 0:
            return self._thetas[0]
        t0, t1 = times[k - 1], times[k]
        share = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        return self._thetas[k - 1] + share * (self._thetas[k] - self._thetas[k - 1])

    @staticmethod
    def fixed_lag(value) -> float:
        """The lag in use from ``drive_time_constant``: it, or the largest of one per joint."""
        return float(max(value)) if isinstance(value, (list, tuple, np.ndarray)) else float(value)

    def shares(self, mode: str, fixed_lag) -> np.ndarray:
        """Each joint's lag over the lag in use: its own where the joints differ.

        Fixed one per joint (``drive_time_constant``), or measured so (the estimate in use's
        ``time_constants``); else ones.
        """
        if mode == 'fixed' and isinstance(fixed_lag, (list, tuple, np.ndarray)):
            lags, lag = fixed_lag, self.fixed_lag(fixed_lag)
        elif mode == 'measured' and self.in_use is not None and self.in_use.time_constants:
            lags, lag = self.in_use.time_constants, self.in_use.time_constant
        else:
            return self._alike
        if lags is not self._shares_of:   # worked out once per setting or estimate
            self._shares_of = lags
            self._shares = np.maximum(np.asarray(lags, dtype=float) / max(lag, 1e-9), 1e-6)
        return self._shares

    def lag_gains(self) -> np.ndarray:
        """Each joint's g_j = 1/(e^{Δt/τ_j} − 1), τ_j the lag in use times its share."""
        if not self.lag > 0.0:
            return self._no_gains
        x = self.period / (self.lag * self.lag_shares)
        return np.exp(-x) / -np.expm1(-x)

    def lag_gain(self) -> float:
        """The share g = 1/(e^{Δt/τ} − 1) of ω's change fed forward (0 without a lag)."""
        if not self.lag > 0.0:
            return 0.0
        # Written so that a lag far shorter than the period (one easing out) gives 0, not an
        # overflow of e^{Δt/τ}.
        x = self.period / self.lag
        return math.exp(-x) / -math.expm1(-x)
