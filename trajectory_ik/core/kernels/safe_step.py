"""The constrained step of a tick, its check and its fallbacks, in one compiled call.

:func:`safe_step` finds the step nearest today's Δθ* in the IK's metric M = JᵀJ + λ² W under the
damper rows :func:`.pair_bounds.scan` made and per-joint bounds (:mod:`.least_distance`), checks
it against the pairs' bounds at θ + Δθ (:func:`.pair_bounds.check`'s arithmetic: the bound
itself, not its linearisation), adds a row linearised there for each pair that fell short and
solves again, a few rounds at most; a step still failing is shortened until it passes (Δθ = 0
always does, for pairs not asked to separate). When the constraints cannot all hold, safety
before smoothness, in this order (:data:`LEVELS`): the damper's rows within the acceleration
bounds; the rows relaxed to the safety distance itself (inside it: no closer); the relaxed rows
within 4, 16 and 64 times the acceleration bounds; then within the hard bounds only (position
and velocity limits).

A pair whose row binds the step found (or that fell short on the way) must have a bound it can
trust (:func:`.pair_bounds._tight`): if one has not, the answer is :data:`.pair_bounds.QUERY`,
with the pairs to query in ``need``; the caller queries them and scans again.

Units: metres, radians, seconds.
"""
from __future__ import annotations

import numpy as np

from trajectory_ik.core.kernels.jit import compiled
from trajectory_ik.core.kernels.jit import helper
from trajectory_ik.core.kernels.least_distance import solve
from trajectory_ik.core.kernels.least_distance import SOLVED
from trajectory_ik.core.kernels.pair_bounds import _short
from trajectory_ik.core.kernels.pair_bounds import _step_range
from trajectory_ik.core.kernels.pair_bounds import _tight
from trajectory_ik.core.kernels.pair_bounds import C_ACTIVE
from trajectory_ik.core.kernels.pair_bounds import C_NEED
from trajectory_ik.core.kernels.pair_bounds import C_RELEASED
from trajectory_ik.core.kernels.pair_bounds import C_SHORTENED
from trajectory_ik.core.kernels.pair_bounds import G_INFLUENCE
from trajectory_ik.core.kernels.pair_bounds import G_TICK
from trajectory_ik.core.kernels.pair_bounds import I_ACTIVE
from trajectory_ik.core.kernels.pair_bounds import I_NEED
from trajectory_ik.core.kernels.pair_bounds import QUERY
from trajectory_ik.core.kernels.pair_bounds import V_CHANGE
from trajectory_ik.core.kernels.pair_bounds import V_FLOOR
from trajectory_ik.core.kernels.pair_bounds import VALUES

#: Rounds of "solve, check the bounds, add the rows that were missed".
MAX_ROUNDS = 4
#: The levels, in order: the factor on the acceleration bounds (0: none, the hard bounds only),
#: and whether the rows are the damper's (1) or relaxed to the safety distance (0).
LEVEL_FACTORS = (1.0, 1.0, 4.0, 16.0, 64.0, 0.0)
LEVEL_DAMPER = (1, 0, 0, 0, 0, 0)
LEVELS = 6
#: Levels from this one on widen or drop the acceleration bounds.
RELEASING = 2
#: Shortening factors tried when the rounds do not settle it (the last is a full stop).
SHORTENING = (0.5, 0.25, 0.125, 0.0625, 0.0)
#: A row met to within this [m] binds the step.
BINDING = 1e-9
#: :func:`safe_step`'s answer when it found a step (else :data:`.pair_bounds.QUERY`).
FOUND = 0


@helper
def _trusted(state, ints, out, count, a_rows, rhs, step, touched, settings, counts):
    """:data:`FOUND`, or :data:`.pair_bounds.QUERY` if a pair that binds the step is loose."""
    tick = settings[G_TICK]
    influence = settings[G_INFLUENCE]
    queries = 0
    for i in range(count):
        rate = 0.0
        for j in range(step.shape[0]):
            rate += a_rows[i, j] * step[j]
        k = ints[i, I_ACTIVE]
        if (touched[i] or rate <= rhs[i] + BINDING) and not _tight(state[k], out[i], tick,
                                                                   influence):
            ints[queries, I_NEED] = k
            queries += 1
    counts[C_NEED] = queries
    return QUERY if queries else FOUND


@compiled('int64(float64[:], float64[:], float64[:, :], float64[:], float64, float64[:], '
          'float64[:], float64[:], float64[:, ::1], float64[::1], float64[:, ::1], '
          'float64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, :, ::1], '
          'float64[:, :, ::1], float64[:, ::1], int64[::1], float64[::1])')
def safe_step(theta, x_star, jacobian, weights, damping, lower, upper, omega, chain, settings,
              bodies, vertices, ints, state, frames, poses, out, counts, step_out):
    """The constrained step into ``step_out`` (see the module docstring).

    Args:
        theta, lower, upper, omega, chain: as :func:`.pair_bounds.scan` took them.
        x_star: Δθ*, the unconstrained optimum (n,).
        jacobian: the task Jacobian of the IK's metric (m×n).
        weights: the joint weights W (n,).
        damping: λ of the metric (> 0).
        settings, bodies, vertices, ints, state, frames, poses, out, counts: as
            :func:`.pair_bounds.scan` left them; ``counts`` receives the pairs to query and
            whether the acceleration bounds were widened or dropped, or the step shortened.
        step_out: receives the step [rad] (n,).

    Returns:
        :data:`FOUND` or :data:`.pair_bounds.QUERY` (the pairs in ``ints``' need column).
    """
    n = x_star.shape[0]
    count = counts[C_ACTIVE]
    metric = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            value = 0.0
            for r in range(jacobian.shape[0]):
                value += jacobian[r, i] * jacobian[r, j]
            metric[i, j] = value
        metric[i, i] += damping * damping * weights[i]
    capacity = count * (MAX_ROUNDS + 1)
    a_rows = np.empty((capacity, n))
    rhs = np.empty(capacity)
    for i in range(count):
        for j in range(n):
            a_rows[i, j] = out[i, VALUES + j]
    short_rows = np.empty((count, n))
    short_rhs = np.empty(count + n)
    which = np.empty(count, dtype=np.int64)
    touched = np.zeros(count, dtype=np.bool_)
    low = np.empty(n)
    high = np.empty(n)
    step = np.empty(n)
    level = 0
    extra = 0
    found = False
    asked = out[:, V_CHANGE]
    counts[C_NEED] = 0
    counts[C_RELEASED] = 1
    counts[C_SHORTENED] = 1
    for _ in range(MAX_ROUNDS):
        found = False
        while not found and level < LEVELS:
            for j in range(n):
                low[j], high[j] = _step_range(j, theta, lower, upper, omega, settings,
                                              LEVEL_FACTORS[level])
            asked = out[:, V_CHANGE] if LEVEL_DAMPER[level] == 1 else out[:, V_FLOOR]
            for i in range(count):
                rhs[i] = asked[i]
            feasible = True
            for j in range(n):
                if not low[j] <= high[j]:
                    feasible = False
            if feasible:
                found = solve(metric, x_star, a_rows[:count + extra], rhs[:count + extra],
                              low, high, step) == SOLVED
            if not found:
                # A looser level: the rows added for the stricter one no longer apply.
                level += 1
                extra = 0
        if not found:
            break
        short = _short(chain, theta, step, settings, bodies, vertices, ints, state, frames,
                       poses, out, count, asked, short_rows, short_rhs, which)
        if short == 0:
            for j in range(n):
                step_out[j] = step[j]
            counts[C_RELEASED] = 1 if level >= RELEASING else 0
            counts[C_SHORTENED] = 0
            return _trusted(state, ints, out, count, a_rows, rhs, step, touched, settings,
                            counts)
        for s in range(short):
            for j in range(n):
                a_rows[count + extra, j] = short_rows[s, j]
            rhs[count + extra] = short_rhs[s]
            touched[which[s]] = True
            extra += 1
    if found:   # the rounds did not settle it: shorten the last step until it passes
        trial = np.empty(n)
        for factor in SHORTENING:
            for j in range(n):
                trial[j] = factor * step[j]
            if _short(chain, theta, trial, settings, bodies, vertices, ints, state, frames,
                      poses, out, count, asked, short_rows, short_rhs, which) == 0:
                for j in range(n):
                    step_out[j] = trial[j]
                return FOUND
    for j in range(n):
        step_out[j] = 0.0
    return FOUND
