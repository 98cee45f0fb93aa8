"""One differential-IK step (§3–§6 of the note).

It has Tikhonov damping, joint weights and the rest-pose pullback through an exact
null-space projector:

    Δθ = D [ (JD)# Δr + P̃ D⁻¹ ω_pb Δt ],   D = diag(1/√W_ii),   P̃ = I − (JD)⁺(JD),
    (JD)# = V diag(σ_i / (σ_i² + λ²)) Uᵀ   (SVD of JD; equal to (JD)ᵀ((JD)(JD)ᵀ + λ²I)⁻¹),
    ω_pb = k_pb (θ_rest − θ).

The projector is built from the undamped null space of JD, so the pullback never moves the hand
(J·D·P̃ = 0), whatever the damping. Joints about to cross a position limit are locked and the step
is solved again without them (Springhead's clamp-and-resolve), so the rest of the arm keeps the
hand on its path.

Units: Δr in metres (position rows) and radians (orientation rows); θ in radians (or metres for
prismatic joints); Δt in seconds; k_pb in 1/s.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import enum
import math
from typing import Optional

import numpy as np

# Singular values below this (relative to 1) count as zero for the null-space projector.
RANK_TOLERANCE = 1e-9


class DampingMode(str, enum.Enum):
    """How λ, the Tikhonov damping of §4, is chosen each step."""

    CONSTANT = 'constant'              # λ = ε always (the note)
    MANIPULABILITY = 'manipulability'  # λ² = ε²(1 − w/w₀)² for w < w₀, else 0
    SINGULAR_VALUE = 'singular_value'  # λ² = ε²(1 − (σ_min/σ₀)²) for σ_min < σ₀, else 0 (KDL)


def damped_pseudo_inverse(jacobian: np.ndarray, damping: float) -> np.ndarray:
    """Return Jᵀ (J Jᵀ + λ² I)⁻¹, the m×m-solve form of the Tikhonov-damped inverse.

    λ must be > 0 where J loses rank.
    """
    m = jacobian.shape[0]
    gram = jacobian @ jacobian.T + (damping * damping) * np.eye(m)
    return np.linalg.solve(gram, jacobian).T


def damped_pseudo_inverse_svd(jacobian: np.ndarray, damping: float) -> np.ndarray:
    """V diag(σ/(σ² + λ²)) Uᵀ, the SVD form of §4 (zero singular values map to zero)."""
    u, s, vt = np.linalg.svd(jacobian, full_matrices=False)
    return vt.T @ np.diag(_damped_reciprocal(s, damping)) @ u.T


def null_space_projector(jacobian: np.ndarray) -> np.ndarray:
    """I − J⁺J from the SVD: the exact projector onto J's null space."""
    _, s, vt = np.linalg.svd(jacobian, full_matrices=True)
    rank = int(np.sum(s > RANK_TOLERANCE * max(1.0, s[0] if s.size else 0.0)))
    range_basis = vt[:rank].T
    return np.eye(jacobian.shape[1]) - range_basis @ range_basis.T


def _damped_reciprocal(s: np.ndarray, damping: float) -> np.ndarray:
    denominator = s * s + damping * damping
    safe = np.where(denominator > 0.0, denominator, 1.0)
    return np.where(denominator > 0.0, s / safe, 0.0)


def damping_in_use(mode: DampingMode, epsilon: float, singular_values: np.ndarray,
                   threshold: float) -> float:
    """λ for this step (§4 and the adaptive modes beyond it).

    Args:
        mode: the :class:`DampingMode`.
        epsilon: ε, the largest damping [same unit as J's singular values].
        singular_values: σ of the (weighted) Jacobian, largest first.
        threshold: w₀ (manipulability mode) or σ₀ (singular-value mode); damping fades to 0
            above it.
    """
    if mode == DampingMode.CONSTANT or threshold <= 0.0:
        return epsilon
    if mode == DampingMode.MANIPULABILITY:
        w = float(np.prod(singular_values))
        return epsilon * (1.0 - w / threshold) if w < threshold else 0.0
    sigma_min = float(singular_values[-1]) if singular_values.size else 0.0
    if sigma_min >= threshold:
        return 0.0
    return epsilon * math.sqrt(1.0 - (sigma_min / threshold) ** 2)


@dataclass
class IKSettings:
    """What shapes a step. Arrays are per joint, in command order.

    Attributes:
        epsilon: ε of §4 (≥ 0).
        damping: a :class:`DampingMode`.
        damping_threshold: w₀ or σ₀ for the adaptive modes (> 0).
        joint_weights: W_ii of §6 (> 0); heavier joints move less.
        rest_pose: θ_normal of §5 [rad]; None disables the pullback.
        pullback_gain: k_pb of §5 [1/s] (≥ 0).
    """

    epsilon: float = 0.02
    damping: DampingMode = DampingMode.CONSTANT
    damping_threshold: float = 0.01
    joint_weights: Optional[np.ndarray] = None
    rest_pose: Optional[np.ndarray] = None
    pullback_gain: float = 0.0


@dataclass
class IKStep:
    """The result of one step.

    Attributes:
        delta_theta: Δθ [rad], command order.
        damping: λ used.
        smallest_singular_value: σ_min of the weighted Jacobian JD.
        manipulability: w = Π σ_i of JD (√det(JD(JD)ᵀ) when m ≤ n).
        locked_joints: indices of joints locked at a position limit this step.
    """

    delta_theta: np.ndarray
    damping: float
    smallest_singular_value: float
    manipulability: float
    locked_joints: list = field(default_factory=list)


def _solve(jacobian, delta_r, scale, pull, settings):
    """The weighted, damped step with pullback for column scales ``scale`` (D; 0 = locked)."""
    weighted = jacobian * scale
    u, s, vt = np.linalg.svd(weighted, full_matrices=True)
    k = min(weighted.shape)
    s_task = s[:k]
    damping = damping_in_use(settings.damping, settings.epsilon, s_task,
                             settings.damping_threshold)
    v_task = vt[:k].T
    step = v_task @ (_damped_reciprocal(s_task, damping) * (u[:, :k].T @ delta_r))
    if pull is not None:
        rank = int(np.sum(s_task > RANK_TOLERANCE * max(1.0, s_task[0] if k else 0.0)))
        range_basis = vt[:rank].T
        free_pull = np.where(scale > 0.0, pull / np.where(scale > 0.0, scale, 1.0), 0.0)
        step = step + free_pull - range_basis @ (range_basis.T @ free_pull)
    return scale * step, damping, float(s_task[-1]) if k else 0.0, float(np.prod(s_task))


def solve_step(jacobian: np.ndarray, delta_r: np.ndarray, theta: np.ndarray, dt: float,
               settings: IKSettings, *, lower: Optional[np.ndarray] = None,
               upper: Optional[np.ndarray] = None) -> IKStep:
    """One step of §3–§6: Δθ that moves the hand by Δr from joint angles θ.

    Args:
        jacobian: J(θ), m×n (m = 3 position-only, 6 with orientation).
        delta_r: the wanted hand displacement Δr (m,).
        theta: θ_n, the controller's target joint angles (n,).
        dt: Δt, the control period [s] (scales the pullback).
        settings: :class:`IKSettings`.
        lower: lowest joint positions; a joint the step would carry past one is locked there
            and the step solved once more without it.
        upper: highest joint positions, likewise.
    """
    n = jacobian.shape[1]
    weights = settings.joint_weights if settings.joint_weights is not None else np.ones(n)
    scale = 1.0 / np.sqrt(weights)
    pull = None
    if settings.rest_pose is not None and settings.pullback_gain > 0.0:
        pull = settings.pullback_gain * (settings.rest_pose - theta) * dt
    delta, damping, sigma_min, manipulability = _solve(jacobian, delta_r, scale, pull, settings)
    locked = []
    if lower is not None and upper is not None:
        target = theta + delta
        outside = (target < lower) | (target > upper)
        if np.any(outside):
            locked = list(np.flatnonzero(outside))
            # Move locked joints just to their limit, and let the others make up the rest.
            stop = np.clip(target, lower, upper) - theta
            stop[~outside] = 0.0
            scale = np.where(outside, 0.0, scale)
            delta, damping, sigma_min, manipulability = _solve(
                jacobian, delta_r - jacobian @ stop, scale, pull, settings)
            delta = delta + stop
            delta = np.clip(theta + delta, lower, upper) - theta
    return IKStep(delta_theta=delta, damping=damping, smallest_singular_value=sigma_min,
                  manipulability=manipulability, locked_joints=locked)


def scale_to_velocity_limits(velocity: np.ndarray, limits: np.ndarray) -> tuple:
    """Scale a joint-velocity vector as a whole so no joint exceeds its limit.

    Keeps the direction of the motion (so the hand stays on its path, only slower).
    Returns ``(scaled velocity, scale factor in (0, 1])``.
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = np.abs(velocity) / limits
    worst = float(np.max(ratio, initial=0.0))
    if not math.isfinite(worst) or worst <= 1.0:
        return velocity, 1.0
    return velocity / worst, 1.0 / worst


def position_safe_velocity(velocity: np.ndarray, position: np.ndarray, dt: float,
                           lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Clip each joint's velocity so one period of it does not carry the joint past a limit.

    A joint already outside its range may only move back toward it (or stay).
    """
    most_down = np.minimum(0.0, (lower - position) / dt)
    most_up = np.maximum(0.0, (upper - position) / dt)
    return np.clip(velocity, most_down, most_up)
