"""The IK step in its reference form: the SVD of the note's formulas (§4–§6), as written.

    Δθ = D [ (JD)# Δr + P̃ D⁻¹ ω_pb Δt ],   D = diag(1/√W_ii),   P̃ = I − (JD)⁺(JD),
    (JD)# = V diag(σ_i / (σ_i² + λ²)) Uᵀ     (JD = U Σ Vᵀ),     ω_pb = k_pb (θ_rest − θ).

The projector is built from the undamped null space of JD, so the pullback never moves the hand
(J·D·P̃ = 0), whatever the damping. Joints about to cross a position limit are locked at it and
the step is solved again without them (Springhead's clamp-and-resolve), so the rest of the arm
keeps the hand on its path.

One full SVD of JD per solve: plain and robust at any rank. It is what
:func:`trajectory_ik.core.differential_ik.solve_step` falls back to where its fast path refuses
(near singularities), and what the tests and the bench compare that fast path against.

Settings are read by attribute (``epsilon``, ``damping``, ``damping_threshold``,
``joint_weights``, ``rest_pose``, ``pullback_gain``; an ``IKSettings``). Units: Δr in metres
(position rows) and radians (orientation rows); θ in radians (metres for prismatic joints);
Δt in seconds; k_pb in 1/s.
"""
from __future__ import annotations

import math
from typing import List, NamedTuple

import numpy as np

# Singular values below this (relative to 1) count as zero for the null-space projector.
RANK_TOLERANCE = 1e-9


class ReferenceStep(NamedTuple):
    """One step of the reference form (the attributes of an ``IKStep``).

    Attributes:
        delta_theta: Δθ [rad].
        damping: λ used.
        smallest_singular_value: σ_min of the weighted Jacobian JD.
        manipulability: w = Π σ_i of JD.
        locked_joints: indices of joints locked at a position limit.
    """

    delta_theta: np.ndarray
    damping: float
    smallest_singular_value: float
    manipulability: float
    locked_joints: List[int]


def damped_reciprocal(s: np.ndarray, damping: float) -> np.ndarray:
    """σ/(σ² + λ²), with 0 where both are 0."""
    denominator = s * s + damping * damping
    safe = np.where(denominator > 0.0, denominator, 1.0)
    return np.where(denominator > 0.0, s / safe, 0.0)


def damped_pseudo_inverse_svd(jacobian: np.ndarray, damping: float) -> np.ndarray:
    """V diag(σ/(σ² + λ²)) Uᵀ, the SVD form of §4 (zero singular values map to zero)."""
    u, s, vt = np.linalg.svd(jacobian, full_matrices=False)
    return vt.T @ np.diag(damped_reciprocal(s, damping)) @ u.T


def row_space_basis(s: np.ndarray, vt: np.ndarray) -> np.ndarray:
    """An orthonormal basis (columns) of J's row space, from its SVD's σ (largest first) and Vᵀ.

    Singular values below :data:`RANK_TOLERANCE` (relative to max(1, σ_max)) count as zero.
    """
    rank = int(np.sum(s > RANK_TOLERANCE * max(1.0, s[0] if s.size else 0.0)))
    return vt[:rank].T


def null_space_projector(jacobian: np.ndarray) -> np.ndarray:
    """I − J⁺J from the SVD: the exact projector onto J's null space."""
    _, s, vt = np.linalg.svd(jacobian, full_matrices=True)
    basis = row_space_basis(s, vt)
    return np.eye(jacobian.shape[1]) - basis @ basis.T


def damping_in_use(mode: str, epsilon: float, singular_values: np.ndarray,
                   threshold: float) -> float:
    """λ for this step (§4 and the adaptive modes beyond it).

    Args:
        mode: 'constant' (λ = ε), 'manipulability' (λ = ε(1 − w/w₀) below w₀, else 0) or
            'singular_value' (λ² = ε²(1 − (σ_min/σ₀)²) below σ₀, else 0; as KDL); or the
            ``DampingMode`` of that value.
        epsilon: ε, the largest damping [same unit as J's singular values].
        singular_values: σ of the (weighted) Jacobian, largest first.
        threshold: w₀ (manipulability mode) or σ₀ (singular-value mode); damping fades to 0
            above it. At or below 0: constant damping.
    """
    if mode == 'constant' or threshold <= 0.0:
        return epsilon
    if mode == 'manipulability':
        w = float(np.prod(singular_values))
        return epsilon * (1.0 - w / threshold) if w < threshold else 0.0
    sigma_min = float(singular_values[-1]) if singular_values.size else 0.0
    if sigma_min >= threshold:
        return 0.0
    return epsilon * math.sqrt(1.0 - (sigma_min / threshold) ** 2)


def solve_weighted(jacobian, delta_r, scale, pull, settings) -> tuple:
    """The weighted, damped step with pullback for column scales ``scale`` (D; 0 = locked).

    Returns ``(Δθ, λ, σ_min, w)``.
    """
    weighted = jacobian * scale
    u, s, vt = np.linalg.svd(weighted, full_matrices=True)
    k = min(weighted.shape)
    s_task = s[:k]
    damping = damping_in_use(settings.damping, settings.epsilon, s_task,
                             settings.damping_threshold)
    v_task = vt[:k].T
    step = v_task @ (damped_reciprocal(s_task, damping) * (u[:, :k].T @ delta_r))
    if pull is not None:
        range_basis = row_space_basis(s_task, vt)
        free_pull = np.where(scale > 0.0, pull / np.where(scale > 0.0, scale, 1.0), 0.0)
        step = step + free_pull - range_basis @ (range_basis.T @ free_pull)
    return scale * step, damping, float(s_task[-1]) if k else 0.0, float(np.prod(s_task))


def solve_step(jacobian, delta_r, theta, dt, settings, *, lower=None,
               upper=None) -> ReferenceStep:
    """One step of §3–§6: Δθ that moves the hand by Δr from joint angles θ.

    Args:
        jacobian: J(θ), m×n (m = 3 position-only, 6 with orientation).
        delta_r: the wanted hand displacement Δr (m,).
        theta: θ_n, the controller's target joint angles (n,).
        dt: Δt, the control period [s] (scales the pullback).
        settings: what shapes the step (see the module notes).
        lower: lowest joint positions; a joint the step would carry past one is locked there
            and the step solved once more without it.
        upper: highest joint positions, likewise.
    """
    jacobian = np.asarray(jacobian, dtype=float)
    delta_r = np.asarray(delta_r, dtype=float)
    n = jacobian.shape[1]
    weights = settings.joint_weights if settings.joint_weights is not None else np.ones(n)
    scale = 1.0 / np.sqrt(np.asarray(weights, dtype=float))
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
            locked = np.flatnonzero(outside).tolist()
            # Move locked joints just to their limit, and let the others make up the rest.
            stop = np.clip(target, lower, upper) - theta
            stop[~outside] = 0.0
            scale = np.where(outside, 0.0, scale)
            delta, damping, sigma_min, manipulability = solve_weighted(
                jacobian, delta_r - jacobian @ stop, scale, pull, settings)
            delta = delta + stop
            delta = np.clip(theta + delta, lower, upper) - theta
    return ReferenceStep(delta, damping, sigma_min, manipulability, locked)
