"""How late and how soft the loop answers, measured from the commands and the states that follow.

A real arm answers a velocity command late (transport, the drive's cycle) and softly (its
velocity follows the command with a lag). The controller can command for the moment its
command takes effect only if it knows how late and how soft that is; :class:`LoopResponse`
identifies it from what the controller has anyway: the commands it sent, u(t), and the joint
positions θ(s) the states report, each at its stamp s.

For a dead time L and a first-order lag τ (τ·v̇ + v = u(t − L), θ̇ = v), integrating once gives
θ(s) + τ·v(s) = U(s − L) + c, U being the integral of the commands sent. Expanded for a command
that changes smoothly (to second order in L and τ), the commands' integral runs ahead of the
joints by

    e(s) = U(s) − θ(s) = α·u(s) − β·u̇(s) − c,   α = L + τ,   β = τ·L + τ² + L²/2,

so that τ = √(2β − α²) and L = α − τ. e, u and u̇ are known exactly (u and u̇ from the commands
themselves, so no measurement noise enters the regressors and the fit is unbiased); α, β and a
constant c per joint are fitted by least squares over every joint at once, old states forgotten
(half-life :data:`HALF_LIFE_S`). Only positions are used: encoders quantise them finely, while a
velocity differenced from them is noisy. A circle tells L from τ only through β (the second-order
term), which is why the fit waits for commands that vary enough (:data:`MIN_ACCELERATION`) and for
residuals that are small (:data:`MIN_FIT`), and leaves out the states just after a command
that turns sharply (a start, a stop, a switch: :data:`KINK_SHARE`), where the expansion fails.
An estimate is published once two fits in a row agree (:func:`agrees`). The ideal arm fits
α = β = 0.

Units: seconds, radians.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Optional

import numpy as np

#: Old states count half after this long [s].
HALF_LIFE_S = 2.0
#: The estimate is refreshed every this many states.
REFIT_EVERY = 100
#: Least share of the joints' lead over the commands' integral the fit must explain.
MIN_FIT = 0.99
#: Least root-mean-square change of the commands [rad/s²] for a fit to tell L from τ.
MIN_ACCELERATION = 0.05
#: A joint whose own α is further than this share from the joints' median is left out.
ALPHA_SPREAD = 0.02
#: Two estimates tell the same loop when their L + τ are this share apart, or less ...
ALPHA_TOLERANCE = 0.005
#: ... and their τ this share.
LAG_TOLERANCE = 0.03
#: [s] Below this, delays and lags are told apart absolutely, not as shares.
TOLERANCE_FLOOR_S = 0.001
#: The commands are kept this long, for the states that come late [s].
HISTORY_S = 0.5
#: A command that turns more sharply than this share of its last change, plus
#: :data:`KINK_FLOOR`, is a kink (a start, a stop, a switch): the expansion does not hold there.
KINK_SHARE = 0.25
#: [rad/s per period] the command noise a kink stands out from (the feedback of quantised
#: encoders moves the command by far less).
KINK_FLOOR = 2e-4
#: The states this long after a kink are not fitted: the lag's transient [s].
SETTLE_S = 0.1


@dataclass(frozen=True)
class ResponseEstimate:
    """What the loop's answer was found to be.

    Attributes:
        delay: L, the dead time from sending a command to its effect [s].
        time_constant: τ, the velocity's first-order lag [s].
        fit: the share of the variation of e the model explains.
    """

    delay: float
    time_constant: float
    fit: float


class LoopResponse:
    """The loop's delay and lag, identified as it runs (see the module docstring).

    Args:
        dof: the number of joints.

    Attributes:
        estimate: the latest :class:`ResponseEstimate`, or None until there is one.
    """

    def __init__(self, dof: int):
        self.dof = dof
        self.estimate: Optional[ResponseEstimate] = None
        self.reset()

    def reset(self) -> None:
        """Forget every command and state seen (the estimate stays until a new one is found)."""
        self._times: deque = deque()      # when each command was sent [s]
        self._commands: deque = deque()   # u_k
        self._integrals: deque = deque()  # U(t_k), the commands' integral when u_k was sent
        self._pending: deque = deque()    # (stamp, θ) waiting for the commands around them
        self._kinks: deque = deque()      # when the commands turned sharply [s]
        self._sums = None
        self._count = 0
        self._candidate: Optional[ResponseEstimate] = None
        self._last_stamp: Optional[float] = None

    def sent(self, t: float, command: np.ndarray) -> None:
        """The command sent at time ``t`` [s]; states older than the one before it are fitted."""
        command = np.asarray(command, dtype=float)
        if not np.all(np.isfinite(command)):
            return
        times = self._times
        if times and t <= times[-1]:   # time went back: a new run
            self.reset()
            times = self._times
        integral = np.zeros(self.dof)
        if times:
            integral = self._integrals[-1] + self._commands[-1] * (t - times[-1])
        if len(times) >= 2:
            change = self._commands[-1] - self._commands[-2]
            turn = command - self._commands[-1] - change
            if np.any(np.abs(turn) > KINK_SHARE * np.abs(change) + KINK_FLOOR):
                self._kinks.append(times[-2])
        while self._kinks and self._kinks[0] < t - HISTORY_S:
            self._kinks.popleft()
        times.append(t)
        self._commands.append(command.copy())
        self._integrals.append(integral)
        while len(times) > 3 and times[1] < t - HISTORY_S:
            times.popleft()
            self._commands.popleft()
            self._integrals.popleft()
        while self._pending and len(times) >= 3 and self._pending[0][0] <= times[-2]:
            self._fit_state(*self._pending.popleft())

    def observe(self, stamp: float, positions: np.ndarray) -> None:
        """A fresh state: the joint positions [rad] measured at ``stamp`` [s]."""
        positions = np.asarray(positions, dtype=float)
        newest = self._pending[-1][0] if self._pending else self._last_stamp
        if (newest is None or stamp > newest) and np.all(np.isfinite(positions)):
            self._pending.append((float(stamp), positions.copy()))
            if len(self._pending) > 1000:
                self._pending.popleft()

    def _fit_state(self, stamp: float, positions: np.ndarray) -> None:
        times = self._times
        if stamp < times[0] or stamp > times[-2]:
            return
        if any(stamp - SETTLE_S <= kink for kink in self._kinks):
            return
        # k: the command in effect at the stamp; u and u̇ through the middles of the periods
        # the commands were held for (a held command is, to second order, the smooth one).
        k = next(i for i in range(len(times) - 2, -1, -1) if times[i] <= stamp)
        u, u_next = self._commands[k], self._commands[k + 1]
        middle = 0.5 * (times[k] + times[k + 1])
        if stamp < middle and k > 0:
            k -= 1
            u, u_next = self._commands[k], self._commands[k + 1]
            middle = 0.5 * (times[k] + times[k + 1])
        middle_next = 0.5 * (times[k + 1] + times[k + 2])
        span = middle_next - middle
        if not span > 0.0:
            return
        rate = (u_next - u) / span
        smooth = u + rate * (stamp - middle)
        # U(stamp): the integral up to the command in effect, and that command since.
        j = k + 1 if times[k + 1] <= stamp else k
        lead = self._integrals[j] + self._commands[j] * (stamp - times[j]) - positions
        self._accumulate(stamp, smooth, -rate, lead)

    def _accumulate(self, stamp: float, x1: np.ndarray, x2: np.ndarray, y: np.ndarray) -> None:
        """Adds one state's rows (per joint: e = α·x1 + β·x2 − c) to the forgetting sums."""
        rows = np.stack([x1, x2, np.ones(self.dof), y], axis=1)     # (dof, 4)
        products = rows[:, :, None] * rows[:, None, :]              # (dof, 4, 4)
        if self._sums is None:
            self._sums = products
        else:
            self._sums *= 0.5 ** ((stamp - self._last_stamp) / HALF_LIFE_S)
            self._sums += products
        self._last_stamp = stamp
        self._count += 1
        if self._count % REFIT_EVERY == 0:
            self._refit()

    def _refit(self) -> None:
        sums = self._sums
        weight = sums[:, 2, 2]
        # Centred per joint (the constant c of each joint drops out).
        centred = sums - sums[:, :, 2, None] * sums[:, None, 2, :] / weight[:, None, None]
        normal = centred[:, :2, :2]
        moment = centred[:, :2, 3]
        energy = centred[:, 3, 3]
        # A joint that moves too little to tell, or that does not follow its commands (pushed by
        # the others, against its effort limit), is left out; the others are pooled.
        moving = normal[:, 1, 1] >= MIN_ACCELERATION ** 2 * weight
        if not np.any(moving):
            return
        normal, moment, energy = normal[moving], moment[moving], energy[moving]
        determinant = normal[:, 0, 0] * normal[:, 1, 1] - normal[:, 0, 1] ** 2
        solvable = (determinant > 1e-12 * normal[:, 0, 0] * normal[:, 1, 1]) & (energy > 0.0)
        normal, moment, energy = normal[solvable], moment[solvable], energy[solvable]
        if not len(energy):
            return
        each = np.linalg.solve(normal, moment[:, :, None])[:, :, 0]
        fits = np.einsum('ji,ji->j', each, moment) / energy
        # Pooled over the joints that follow their commands: a joint pushed about by the
        # others' motion (at its effort limit) fits badly or leads by another α, and is left out.
        follows = fits >= MIN_FIT
        if not np.any(follows):
            return
        typical = float(np.median(each[follows, 0]))
        follows &= np.abs(each[:, 0] - typical) <= ALPHA_SPREAD * abs(typical)
        if not typical > 0.0 or not np.any(follows):
            return
        normal, moment, energy = normal[follows].sum(axis=0), moment[follows].sum(axis=0), \
            float(energy[follows].sum())
        alpha, beta = np.linalg.solve(normal, moment)
        fit = float(alpha * moment[0] + beta * moment[1]) / energy
        if not (alpha > 0.0 and math.isfinite(beta)):
            return
        tau = min(math.sqrt(max(2.0 * beta - alpha * alpha, 0.0)), alpha)
        candidate = ResponseEstimate(alpha - tau, tau, fit)
        if self._candidate is not None and agrees(candidate, self._candidate):
            self.estimate = candidate    # two fits in a row tell the same: it has settled
        self._candidate = candidate


def agrees(one: ResponseEstimate, other: ResponseEstimate,
           lag_tolerance: float = LAG_TOLERANCE) -> bool:
    """Whether two estimates tell the same loop.

    L + τ within :data:`ALPHA_TOLERANCE`, τ within ``lag_tolerance`` (each a share of the
    larger, or of :data:`TOLERANCE_FLOOR_S`).
    """
    alpha, alpha_other = one.delay + one.time_constant, other.delay + other.time_constant
    return (abs(alpha - alpha_other)
            <= ALPHA_TOLERANCE * max(alpha, alpha_other, TOLERANCE_FLOOR_S)
            and abs(one.time_constant - other.time_constant)
            <= lag_tolerance * max(one.time_constant, other.time_constant, TOLERANCE_FLOOR_S))
