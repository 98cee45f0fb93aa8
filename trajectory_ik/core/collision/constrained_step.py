"""The IK step nearest today's that keeps every close pair's distance where the damper allows.

Given today's step Δθ* (the unconstrained minimum of the damped least-squares objective), its
metric M = Jᵀ J + λ² W, linear rows A Δθ ≥ b (first-order distance rates) and per-joint bounds,
:func:`safe_step` returns the step minimising ½ (Δθ − Δθ*)ᵀ M (Δθ − Δθ*) under them, then checks
it against the distances (not their linearisation) through a callback: a pair whose distance is
not smooth (a cylinder's rim parallel to a box edge: the witness point can jump from one end to
the other) or curves away can still come closer than its row promised. Each such pair adds a
row linearised at the trial step, and the QP is solved again, a few rounds at most; a step
still failing the check is shortened until it passes (Δθ = 0 always does, for pairs not asked
to separate).

Fallbacks when the constraints cannot all hold, safety before smoothness: first the damper's
rows are relaxed to the safety distance itself (a pair may then close on it faster than the
damper's profile), then the acceleration bounds go, then the step is zero.

The controller's tick runs the same levels, rounds and shortening compiled, in one call, with
the pairs' distance bounds as the check (:mod:`.kernels.safe_step`); this is their Python form,
for any check, and what the compiled one is tested against.

Units: as the rows are given (metres of distance, radians of joint motion).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from trajectory_ik.core.kernels import least_distance
from trajectory_ik.core.kernels.safe_step import LEVEL_FACTORS
from trajectory_ik.core.kernels.safe_step import MAX_ROUNDS
from trajectory_ik.core.kernels.safe_step import SHORTENING

# How far the acceleration bounds are widened, in turn, before they are dropped.
RELEASE_FACTORS = LEVEL_FACTORS[2:5]


@dataclass
class StepBounds:
    """Per-joint bounds on the step Δθ [rad].

    Attributes:
        low, high: the hard bounds (position limits as the tick approaches them, velocity
            limits times Δt).
        last: the last step (ω_n Δt) [rad].
        change: how much the step may differ from the last one, per joint, at the
            acceleration limit (a Δt²) [rad].
    """

    low: np.ndarray
    high: np.ndarray
    last: np.ndarray
    change: float

    def accelerating(self, factor: float = 1.0) -> tuple:
        """``(low, high)``: the hard bounds within ``factor`` times the acceleration limit."""
        return (np.maximum(self.low, self.last - factor * self.change),
                np.minimum(self.high, self.last + factor * self.change))


@dataclass
class SafeStep:
    """What :func:`safe_step` found.

    Attributes:
        delta_theta: the step [rad].
        releases_acceleration: the acceleration bounds had to be widened or dropped (the
            caller must not apply its own acceleration limit to this step either).
        rounds: QP solves used; shortened: whether the step had to be shortened.
    """

    delta_theta: np.ndarray
    releases_acceleration: bool
    rounds: int
    shortened: bool = False


def _solve(metric, x_star, rows, rhs, low, high) -> Optional[np.ndarray]:
    """The QP's solution, or None when its constraints cannot all hold."""
    out = np.empty(x_star.shape[0])
    if not np.all(low <= high):
        return None
    status = least_distance.constrained_step(
        *(np.ascontiguousarray(a, dtype=float) for a in (metric, x_star, rows, rhs, low, high)),
        out)
    return out if status == least_distance.SOLVED else None


def safe_step(metric: np.ndarray, x_star: np.ndarray, rows: np.ndarray, rhs: np.ndarray,
              floor_rhs: np.ndarray, bounds: StepBounds, missed: Callable) -> SafeStep:
    """The step nearest ``x_star`` in ``metric`` meeting the rows, checked by ``missed``.

    Args:
        metric: M, symmetric positive definite (n×n).
        x_star: Δθ*, today's step (n,).
        rows: A of the rows A Δθ ≥ b (K×n).
        rhs: their b, the damper's (K,).
        floor_rhs: the least they may be relaxed to: the safety distance itself (K,).
        bounds: the :class:`StepBounds`.
        missed: ``missed(Δθ, b) -> (rows, rhs)``: the pairs whose true distances at θ + Δθ
            fall short of what the rows' ``b`` asked, each as a row linearised there (empty
            arrays: none).

    The levels tried, in order: the damper's rows within the acceleration bounds; the rows
    relaxed to the safety distance, within them; the relaxed rows within 4, 16 and 64 times
    the acceleration bounds (the smallest jump of the command that keeps the distance), then
    within the hard bounds only.
    """
    n = x_star.shape[0]
    levels = ((rhs,) + bounds.accelerating(), (floor_rhs,) + bounds.accelerating()) + tuple(
        (floor_rhs,) + bounds.accelerating(factor) for factor in RELEASE_FACTORS) + (
        (floor_rhs, bounds.low, bounds.high),)
    level, step = 0, None
    extra_rows, extra_rhs = np.empty((0, n)), np.empty(0)
    for round_ in range(1, MAX_ROUNDS + 1):
        step = None
        while step is None and level < len(levels):
            b, low, high = levels[level]
            step = _solve(metric, x_star, np.vstack([rows, extra_rows]),
                          np.concatenate([b, extra_rhs]), low, high)
            if step is None:
                # A looser level: the rows added for the stricter one no longer apply.
                level += 1
                extra_rows, extra_rhs = np.empty((0, n)), np.empty(0)
        if step is None:
            break
        more_rows, more_rhs = missed(step, levels[level][0])
        if not len(more_rhs):
            return SafeStep(step, level >= 2, round_)
        extra_rows = np.vstack([extra_rows, more_rows])
        extra_rhs = np.concatenate([extra_rhs, more_rhs])
    if step is not None:
        b = levels[min(level, len(levels) - 1)][0]
        for factor in SHORTENING:
            if not len(missed(factor * step, b)[1]):
                return SafeStep(factor * step, True, MAX_ROUNDS, shortened=True)
    return SafeStep(np.zeros(n), True, MAX_ROUNDS, shortened=True)
