"""The IK step nearest today's that keeps every close pair's distance where the damper allows.

Given today's step Δθ* (the unconstrained minimum of the damped least-squares objective), its
metric M = Jᵀ J + λ² W, linear rows A Δθ ≥ b (first-order distance rates) and per-joint bounds,
:func:`safe_step` returns the step minimising ½ (Δθ − Δθ*)ᵀ M (Δθ − Δθ*) under them, then checks
it against the true (non-linear) distances through a callback: a pair whose distance is not
smooth (a cylinder's rim parallel to a box edge: the witness point can jump from one end to the
other) or curves away can still come closer than its row promised. Each such pair adds a row
linearised at the trial step, and the QP is solved again, a few rounds at most; a step still
failing the check is shortened until it passes (Δθ = 0 always does, for pairs not asked to
separate).

Fallbacks when the constraints cannot all hold, safety before smoothness: the acceleration
bounds go first, then rows that ask a pair inside the safety distance to separate are relaxed
to "no closer", then the step is zero.

Units: as the rows are given (metres of distance, radians of joint motion).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Tuple

import numpy as np

from trajectory_ik.core.kernels import least_distance

# Rounds of "solve, check the true distances, add the rows that were missed".
MAX_ROUNDS = 4
# Shortening factors tried when the rounds do not settle it (the last is a full stop).
SHORTENING = (0.5, 0.25, 0.125, 0.0625, 0.0)


@dataclass
class StepBounds:
    """Per-joint bounds on the step Δθ [rad].

    Attributes:
        low, high: the hard bounds (position limits as the tick approaches them, velocity
            limits times Δt).
        low_accelerating, high_accelerating: the same, tightened by the acceleration limit
            around the last step (may be empty: then only the hard bounds are used).
    """

    low: np.ndarray
    high: np.ndarray
    low_accelerating: np.ndarray
    high_accelerating: np.ndarray


@dataclass
class SafeStep:
    """What :func:`safe_step` found.

    Attributes:
        delta_theta: the step [rad].
        releases_acceleration: the acceleration bounds had to go (the caller must not apply
            its own acceleration limit to this step either).
        rounds: QP solves used; shortened: whether the step had to be shortened.
    """

    delta_theta: np.ndarray
    releases_acceleration: bool
    rounds: int
    shortened: bool = False


def _solve(metric, x_star, rows, rhs,
           bounds: StepBounds) -> Optional[Tuple[np.ndarray, bool, np.ndarray]]:
    """The QP with its fallbacks: ``(Δθ, acceleration released, rhs used)`` or None."""
    n = x_star.shape[0]
    out = np.empty(n)
    metric, x_star, rows, rhs = (np.ascontiguousarray(a, dtype=float)
                                 for a in (metric, x_star, rows, rhs))
    relaxed = np.minimum(rhs, 0.0)
    attempts = ((rhs, bounds.low_accelerating, bounds.high_accelerating, False),
                (rhs, bounds.low, bounds.high, True), (relaxed, bounds.low, bounds.high, True))
    for b, low, high, released in attempts:
        if not np.all(low <= high):
            continue
        status = least_distance.constrained_step(metric, x_star, rows, b,
                                                 np.ascontiguousarray(low),
                                                 np.ascontiguousarray(high), out)
        if status == least_distance.SOLVED:
            return out.copy(), released, b
    return None


def safe_step(metric: np.ndarray, x_star: np.ndarray, rows: np.ndarray, rhs: np.ndarray,
              bounds: StepBounds, missed: Callable) -> SafeStep:
    """The step nearest ``x_star`` in ``metric`` meeting the rows, checked by ``missed``.

    Args:
        metric: M, symmetric positive definite (n×n).
        x_star: Δθ*, today's step (n,).
        rows: A of the rows A Δθ ≥ b (K×n).
        rhs: their b (K,).
        bounds: the :class:`StepBounds`.
        missed: ``missed(Δθ, relaxed) -> (rows, rhs)``: the pairs the true distances show
            coming closer than allowed at θ + Δθ, each as a row linearised there (empty
            arrays: none); ``relaxed`` says whether pairs inside the safety distance need
            only not come closer.
    """
    n = x_star.shape[0]
    solved = None
    for round_ in range(1, MAX_ROUNDS + 1):
        solved = _solve(metric, x_star, rows, rhs, bounds)
        if solved is None:
            break
        step, released, used = solved
        relaxed = not np.array_equal(used, rhs)
        extra_rows, extra_rhs = missed(step, relaxed)
        if not len(extra_rhs):
            return SafeStep(step, released, round_)
        rows = np.vstack([rows, extra_rows])
        rhs = np.concatenate([rhs, extra_rhs])
    step = solved[0] if solved is not None else np.zeros(n)
    for factor in SHORTENING:
        if not len(missed(factor * step, True)[1]):
            return SafeStep(factor * step, True, MAX_ROUNDS, shortened=True)
    return SafeStep(np.zeros(n), True, MAX_ROUNDS, shortened=True)
