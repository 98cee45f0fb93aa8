"""The plain reference IK step: the NumPy SVD implementation the fast path must reproduce.

This is ``trajectory_ik.core.differential_ik.solve_step`` as it was before it was optimised (commit
7ee9856), kept verbatim in its maths: one full SVD of the weighted Jacobian per solve, the
damped inverse V diag(σ/(σ² + λ²)) Uᵀ, the exact null-space projector from the SVD's range
basis, and Springhead's clamp-and-resolve at joint limits. The benchmarks time it as the
straightforward baseline, and ``test/test_differential_ik.py`` loads it to check that
the fast path gives the same results.

It reads the settings by attribute (``epsilon``, ``damping``, ``damping_threshold``,
``joint_weights``, ``rest_pose``, ``pullback_gain``), so it takes the package's ``IKSettings``.
"""
from __future__ import annotations

import math

import numpy as np

RANK_TOLERANCE = 1e-9


def damped_reciprocal(s, damping):
    """σ/(σ² + λ²), with 0 where both are 0."""
    denominator = s * s + damping * damping
    safe = np.where(denominator > 0.0, denominator, 1.0)
    return np.where(denominator > 0.0, s / safe, 0.0)


def damping_in_use(mode, epsilon, singular_values, threshold):
    """λ for this step: constant ε, or ramped in near singularities."""
    mode = getattr(mode, 'value', mode)
    if mode == 'constant' or threshold <= 0.0:
        return epsilon
    if mode == 'manipulability':
        w = float(np.prod(singular_values))
        return epsilon * (1.0 - w / threshold) if w < threshold else 0.0
    sigma_min = float(singular_values[-1]) if singular_values.size else 0.0
    if sigma_min >= threshold:
        return 0.0
    return epsilon * math.sqrt(1.0 - (sigma_min / threshold) ** 2)


def solve_weighted(jacobian, delta_r, scale, pull, settings):
    """The weighted, damped step with pullback for column scales ``scale`` (D; 0 = locked)."""
    weighted = jacobian * scale
    u, s, vt = np.linalg.svd(weighted, full_matrices=True)
    k = min(weighted.shape)
    s_task = s[:k]
    damping = damping_in_use(settings.damping, settings.epsilon, s_task,
                             settings.damping_threshold)
    v_task = vt[:k].T
    step = v_task @ (damped_reciprocal(s_task, damping) * (u[:, :k].T @ delta_r))
    if pull is not None:
        rank = int(np.sum(s_task > RANK_TOLERANCE * max(1.0, s_task[0] if k else 0.0)))
        range_basis = vt[:rank].T
        free_pull = np.where(scale > 0.0, pull / np.where(scale > 0.0, scale, 1.0), 0.0)
        step = step + free_pull - range_basis @ (range_basis.T @ free_pull)
    return scale * step, damping, float(s_task[-1]) if k else 0.0, float(np.prod(s_task))


def solve_step(jacobian, delta_r, theta, dt, settings, *, lower=None, upper=None):
    """One step of §3–§6; returns ``(Δθ, λ, σ_min, w, locked joints)``."""
    n = jacobian.shape[1]
    weights = settings.joint_weights if settings.joint_weights is not None else np.ones(n)
    scale = 1.0 / np.sqrt(weights)
    pull = None
    if settings.rest_pose is not None and settings.pullback_gain > 0.0:
        pull = settings.pullback_gain * (settings.rest_pose - theta) * dt
    delta, damping, sigma_min, manipulability = solve_weighted(
        jacobian, delta_r, scale, pull, settings)
    locked = []
    if lower is not None and upper is not None:
        target = theta + delta
        outside = (target < lower) | (target > upper)
        if np.any(outside):
            locked = list(np.flatnonzero(outside))
            stop = np.clip(target, lower, upper) - theta
            stop[~outside] = 0.0
            scale = np.where(outside, 0.0, scale)
            delta, damping, sigma_min, manipulability = solve_weighted(
                jacobian, delta_r - jacobian @ stop, scale, pull, settings)
            delta = delta + stop
            delta = np.clip(theta + delta, lower, upper) - theta
    return delta, damping, sigma_min, manipulability, locked
