"""How late and how soft the loop answers, measured from the commands and the states that follow.

A real arm answers a velocity command late (transport, the drive's cycle) and softly (its
velocity follows the command with a lag). The controller can command for the moment its
command takes effect only if it knows how late and how soft that is; :class:`LoopResponse`
identifies it from what the controller has anyway: the commands it sent, u(t), and the joint
positions θ(s) the states report, each at its stamp s.

For a dead time L and a first-order lag τ (τ·v̇ + v = u(t − L), θ̇ = v), integrating once gives
θ(s) + τ·v(s) = U(s − L) + c, U being the integral of the commands sent. Expanded for a command
that changes smoothly (to fourth order in L and τ), the commands' integral runs ahead of the
joints by

    e(s) = U(s) − θ(s) = α·u(s) − β·u̇(s) + γ·ü(s) − δ·u⃛(s) − c,

the coefficients being those of (1 − e^{−Ls}/(1 + τs))/s in powers of s (:func:`coefficient`):
α = L + τ, β = τ·L + τ² + L²/2, γ, δ, so that τ = √(2β − α²) and L = α − τ. e and the
commands' u and derivatives are known exactly (the regressors come from the commands
themselves, so no measurement noise enters them and the fit is unbiased); α, β and a constant c
per joint are fitted by least squares over every joint at once, old states forgotten (half-life
:data:`HALF_LIFE_S`). γ and δ are not fitted but taken from the fit's own L and τ, in a few
rounds: on a circle ü = −Ω²·u and u⃛ = −Ω²·u̇, so that left out, they shorten α by γ·Ω² (7 µs
on a UR's 12 ms loop, which the hand pays as v·7 µs) and β by δ·Ω². The derivatives come from
the commands over :data:`DIFFERENCE_SPAN` periods either side, so that the feedback's noise in
them hardly enters them (between neighbouring commands it dilutes u̇, and with it β and τ).
A command held for a tick h answers, sampled, as if β were h²/12 more (the spread of a hold
of h, which the lag smears), and that comes off before τ is taken. Only positions are used:
encoders quantise them finely, while a velocity differenced from them is noisy. A circle tells
L from τ only through β (the second-order term), which is why the fit waits for commands that
vary enough (:data:`MIN_ACCELERATION`) and for residuals that are small (:data:`MIN_FIT`), and
leaves out the states just after a command that turns sharply (a start, a stop, a switch:
:data:`KINK_SHARE`), where the expansion fails.
An estimate is published once two fits in a row agree (:func:`agrees`). The ideal arm fits
α = β = 0.

Units: seconds, radians.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import replace
import math
import statistics
from typing import Optional

import numpy as np

#: Old states count half after this long [s].
HALF_LIFE_S = 2.0
#: The commands are fitted, and the estimate refreshed, every this many (the tick only keeps
#: them: the arithmetic is one pass over the batch) ...
BATCH = 160
#: ... the last this many staying as the next batch's context (states come late, and the
#: commands' derivatives are taken over 2 · :data:`DIFFERENCE_SPAN` periods either side).
CONTEXT = 40
#: A slower drive's batch is full when its commands span this long [s] (what BATCH + CONTEXT
#: span at 500 Hz), and at least CONTEXT are new: a UR CB3's 125 Hz was first measured 2.4 s
#: into a circle, against 0.9 s at 500 Hz; now 1.1 s.
BATCH_S = 0.4
#: Least share of the joints' lead over the commands' integral the fit must explain.
MIN_FIT = 0.99
#: Least root-mean-square change of the commands [rad/s²] for a fit to tell L from τ.
MIN_ACCELERATION = 0.05
#: A joint whose own α is further than this share from the joints' median is left out.
ALPHA_SPREAD = 0.02
#: A joint whose own α is further than this share from the pooled joints' lags by its own τ.
LAG_APART = 0.1
#: Two estimates tell the same loop when their L + τ are this share apart, or less ...
ALPHA_TOLERANCE = 0.005
#: ... and their τ this share.
LAG_TOLERANCE = 0.03
#: [s] Below this, delays and lags are told apart absolutely, not as shares.
TOLERANCE_FLOOR_S = 0.001
#: A command that turns more sharply than this share of its last change, plus
#: :data:`KINK_FLOOR`, is a kink (a start, a stop, a switch): the expansion does not hold there.
KINK_SHARE = 0.25
#: [rad/s per period] the command noise a kink stands out from (the feedback of quantised
#: encoders moves the command by far less).
KINK_FLOOR = 2e-4
#: The states this long after a kink are not fitted: the lag's transient [s].
SETTLE_S = 0.1
#: The commands' derivatives are their differences over this many periods (and twice as many
#: for u⃛) either side.
DIFFERENCE_SPAN = 8
#: Rounds of the fit, each with γ and δ from the L and τ of the round before.
ROUNDS = 3


@dataclass(frozen=True)
class ResponseEstimate:
    """What the loop's answer was found to be.

    Attributes:
        delay: L, the dead time from sending a command to its effect [s].
        time_constant: τ, the velocity's first-order lag [s].
        fit: the share of the variation of e the model explains.
        time_constants: each joint's own τ_j [s] where the joints lag differently (a joint
            whose α is not the pooled joints' one: α_j − L); empty: τ for every joint.
    """

    delay: float
    time_constant: float
    fit: float
    time_constants: tuple = ()


class LoopResponse:
    """The loop's delay and lag, identified as it runs (see the module docstring).

    Args:
        dof: the number of joints.

    Attributes:
        estimate: the latest :class:`ResponseEstimate`, or None until there is one.
        tick_period: the median time between the commands of the last batch [s], or None
            before the first batch: how long a command is really held for.
    """

    def __init__(self, dof: int):
        self.dof = dof
        self.estimate: Optional[ResponseEstimate] = None
        self.tick_period: Optional[float] = None
        self.reset()

    def reset(self) -> None:
        """Forget every command and state seen (the estimate stays until a new one is found)."""
        self._sent: list = []             # (t, u_k) since the last batch, and its context
        self._states: list = []           # (stamp, θ) not fitted yet
        self._integral: Optional[np.ndarray] = None   # U at the first command kept
        self._kinks = np.empty(0)         # when the commands turned sharply [s]
        self._sums = None
        self._candidate: Optional[ResponseEstimate] = None
        self._last_stamp: Optional[float] = None
        self._newest: Optional[float] = None

    def sent(self, t: float, command: np.ndarray) -> None:
        """The command sent at time ``t`` [s] (kept; fitted in batches, :data:`BATCH_S`)."""
        sent = self._sent
        if sent and t <= sent[-1][0]:   # time went back: a new run
            self.reset()
            sent = self._sent
        sent.append((t, command.copy()))
        spans = len(sent) >= 2 * CONTEXT and t - sent[0][0] >= BATCH_S
        if spans or len(sent) >= BATCH + CONTEXT:
            self._fit_batch()

    def observe(self, stamp: float, positions: np.ndarray) -> None:
        """A fresh state: the joint positions [rad] measured at ``stamp`` [s]."""
        if self._newest is None or stamp > self._newest:
            self._newest = stamp
            self._states.append((stamp, positions.copy()))

    def _fit_batch(self) -> None:
        """Fits the states the commands kept so far surround, then refits.

        Per state at stamp s: the command in effect, u and u̇ through the middles of the periods
        the commands were held for (a held command is, to second order, the smooth one), and
        e = U(s) − θ(s). States within :data:`SETTLE_S` after a kink are left out.
        """
        times = np.array([t for t, _ in self._sent])
        commands = np.array([u for _, u in self._sent])
        self.tick_period = float(np.median(np.diff(times)))
        if self._integral is None:
            self._integral = np.zeros(self.dof)
        # U at each command: the first one's, then the held commands' integral.
        integrals = self._integral + np.vstack([np.zeros((1, self.dof)), np.cumsum(
            commands[:-1] * np.diff(times)[:, None], axis=0)])
        change = np.diff(commands, axis=0)
        turn = change[1:] - change[:-1]
        sharp = np.any(np.abs(turn) > KINK_SHARE * np.abs(change[:-1]) + KINK_FLOOR, axis=1)
        self._kinks = np.concatenate([self._kinks[self._kinks > times[0] - SETTLE_S],
                                      times[1:-1][sharp]])
        stamps = np.array([stamp for stamp, _ in self._states]) if self._states else np.empty(0)
        # A state is fitted once the commands 2 · DIFFERENCE_SPAN periods after it are in.
        last = times[-1] - (2 * DIFFERENCE_SPAN + 1) * self.tick_period
        ready = (stamps >= times[0]) & (stamps <= last)
        keep = [state for state, late in zip(self._states, stamps > last) if late]
        if np.any(ready) and np.all(np.isfinite(commands)):
            positions = np.array([q for (_, q), r in zip(self._states, ready) if r])
            self._fit_states(stamps[ready], positions, times, commands, integrals)
        self._states = keep
        # The last commands stay as the next batch's context, with their integral.
        self._integral = integrals[-CONTEXT]
        del self._sent[:-CONTEXT]

    def _fit_states(self, stamps, positions, times, commands, integrals) -> None:
        middles = 0.5 * (times[:-1] + times[1:])

        def through_middles(at):
            """The held commands as the smooth curve through their periods' middles, at ``at``."""
            j = np.clip(np.searchsorted(middles, at, 'right') - 1, 0, len(middles) - 2)
            share = (at - middles[j]) / (middles[j + 1] - middles[j])
            return commands[j] + (commands[j + 1] - commands[j]) * share[:, None]

        period = (times[-1] - times[0]) / (len(times) - 1)
        reach = DIFFERENCE_SPAN * period
        smooth = through_middles(stamps)
        ahead, behind = through_middles(stamps + reach), through_middles(stamps - reach)
        far_ahead = through_middles(stamps + 2.0 * reach)
        far_behind = through_middles(stamps - 2.0 * reach)
        rate = (ahead - behind) / (2.0 * reach)
        curvature = (ahead - 2.0 * smooth + behind) / reach ** 2
        jerk = (far_ahead - 2.0 * ahead + 2.0 * behind - far_behind) / (2.0 * reach ** 3)
        k = np.searchsorted(times, stamps, 'right') - 1
        lead = integrals[k] + commands[k] * (stamps - times[k])[:, None] - positions
        kinks = np.sort(self._kinks)
        settled = (np.searchsorted(kinks, stamps + 2.0 * reach + 2.0 * period, 'right')
                   == np.searchsorted(kinks, stamps - SETTLE_S, 'left'))
        settled &= stamps >= middles[0] + 2.0 * reach
        good = settled & np.all(np.isfinite(lead), axis=1)
        if not np.any(good):
            return
        stamps, smooth, rate, curvature, jerk, lead = (
            stamps[good], smooth[good], rate[good], curvature[good], jerk[good], lead[good])
        newest = float(stamps[-1])
        weights = 0.5 ** ((newest - stamps) / HALF_LIFE_S)
        rows = np.stack([smooth, -rate, curvature, -jerk, np.ones_like(smooth), lead])
        columns = rows.transpose(2, 0, 1)                                # (dof, 6, n)
        products = (columns * weights) @ columns.transpose(0, 2, 1)     # (dof, 6, 6)
        if self._sums is None:
            self._sums = products
        else:
            self._sums = self._sums * 0.5 ** ((newest - self._last_stamp) / HALF_LIFE_S) \
                + products
        self._last_stamp = newest
        self._refit()

    def _refit(self) -> None:
        sums = self._sums
        weight = sums[:, 4, 4]
        # Centred per joint (the constant c of each joint drops out).
        centred = sums - sums[:, :, 4, None] * sums[:, None, 4, :] / weight[:, None, None]
        lead = higher_orders_off(self._candidate)
        # A joint that moves too little to tell, or that does not follow its commands (pushed by
        # the others, against its effort limit), is left out; the others are pooled.
        moving = centred[:, 1, 1] >= MIN_ACCELERATION ** 2 * weight
        if not np.any(moving):
            return
        normal = centred[:, :2, :2]
        moment, energy = fitted_moments(centred, lead)
        determinant = normal[:, 0, 0] * normal[:, 1, 1] - normal[:, 0, 1] ** 2
        solvable = (determinant > 1e-12 * normal[:, 0, 0] * normal[:, 1, 1]) & (energy > 0.0)
        joints = np.flatnonzero(solvable)
        if not len(joints):
            return
        centred, normal = centred[solvable], normal[solvable]
        moment, energy = moment[solvable], energy[solvable]
        each = np.linalg.solve(normal, moment[:, :, None])[:, :, 0]
        fits = np.einsum('ji,ji->j', each, moment) / energy
        # Pooled over the joints that follow their commands: a joint pushed about by the
        # others' motion (at its effort limit) fits badly or leads by another α, and is left out.
        # A joint that moves too little to tell L from τ still tells its own α.
        told = fits >= MIN_FIT
        follows = told & moving[solvable]
        if not np.any(follows):
            return
        # Of a few numbers: sorted in Python (np.median's overhead is a tick's worth).
        typical = statistics.median(each[follows, 0].tolist())
        near = follows & (np.abs(each[:, 0] - typical) <= ALPHA_SPREAD * abs(typical))
        if not np.any(near):
            # The joints lag each by its own τ (a drive whose joints differ), so their α part:
            # the loop of the joint that tells it best (the most u̇) stands for them.
            typical = float(each[np.argmax(np.where(follows, centred[:, 1, 1], -1.0)), 0])
            near = follows & (np.abs(each[:, 0] - typical) <= ALPHA_SPREAD * abs(typical))
        # Joints that follow their commands with clearly another α (noise moves it by far less).
        apart = told & (np.abs(each[:, 0] - typical) > LAG_APART * abs(typical))
        follows = near
        if not typical > 0.0 or not np.any(follows):
            return
        pooled = centred[follows].sum(axis=0)
        for _ in range(ROUNDS):
            moment, energy = fitted_moments(pooled, lead)
            alpha, beta = np.linalg.solve(pooled[:2, :2], moment)
            if not (alpha > 0.0 and math.isfinite(beta) and energy > 0.0):
                return
            # The hold's h²/12 comes off (see the module docstring).
            held = beta - self.tick_period ** 2 / 12.0
            tau = min(math.sqrt(max(2.0 * held - alpha * alpha, 0.0)), alpha)
            candidate = ResponseEstimate(alpha - tau, tau,
                                         float(alpha * moment[0] + beta * moment[1]) / energy)
            lead = higher_orders_off(candidate)
        if np.any(apart):
            # The delay is the loop's (transport, the drive's cycle), the lag each joint's own:
            # a joint apart lags by its α less the pooled joints' L.
            lags = np.full(self.dof, candidate.time_constant)
            lags[joints[apart]] = np.maximum(each[apart, 0] - candidate.delay, 0.0)
            candidate = replace(candidate, time_constants=tuple(lags.tolist()))
        if self._candidate is not None and agrees(candidate, self._candidate):
            self.estimate = candidate    # two fits in a row tell the same: it has settled
        self._candidate = candidate


def coefficient(delay: float, lag: float, order: int) -> float:
    """The coefficient of s^order in 1 − e^{−Ls}/(1 + τs), sign aside [s^order].

    Σ over i + j = order of L^i/i! · τ^j: α, β, γ, δ for orders 1 to 4.
    """
    return sum(delay ** i / math.factorial(i) * lag ** (order - i) for i in range(order + 1))


def higher_orders_off(estimate: Optional[ResponseEstimate]) -> np.ndarray:
    """The weights of the rows (u, −u̇, ü, −u⃛, 1, e) that make e less its γ and δ terms."""
    if estimate is None:
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    delay, lag = estimate.delay, estimate.time_constant
    return np.array([0.0, 0.0, -coefficient(delay, lag, 3), -coefficient(delay, lag, 4),
                     0.0, 1.0])


def fitted_moments(centred: np.ndarray, lead: np.ndarray) -> tuple:
    """The moments of (u, −u̇) with the lead ``lead`` · rows, and its energy, from centred sums."""
    moment = centred[..., :2, :] @ lead
    energy = np.einsum('...ij,i,j->...', centred, lead, lead)
    return moment, energy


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
