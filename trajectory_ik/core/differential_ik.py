"""One differential-IK step (§3–§6 of the note): what shapes it, what it returns, how it is solved.

The step has Tikhonov damping, joint weights and the rest-pose pullback through an exact
null-space projector, and locks joints at their position limits (clamp-and-resolve):

    Δθ = D [ (JD)# Δr + P̃ D⁻¹ ω_pb Δt ],   D = diag(1/√W_ii),   P̃ = I − (JD)⁺(JD),
    (JD)# = V diag(σ_i / (σ_i² + λ²)) Uᵀ     (JD = U Σ Vᵀ),     ω_pb = k_pb (θ_rest − θ).

The projector is built from the undamped null space of JD, so the pullback never moves the hand
(J·D·P̃ = 0), whatever the damping. Joints about to cross a position limit are locked at it and
the step is solved again without them (Springhead's clamp-and-resolve), so the rest of the arm
keeps the hand on its path.

:func:`reference_step` is the reference form: one full SVD of JD per solve, the formulas as
written, plain and robust at any rank (what the tests and the bench compare the fast path
against). :func:`solve_step` computes the step by the compiled
Cholesky path of :mod:`.kernels.ik_step`, which agrees with the reference form to about 1e-12
where it runs, and takes the reference form itself where that path refuses (near
singularities, rank-deficient Jacobians, more than six rows). :func:`step_toward` (and
:class:`StepToward`, for many calls) does the same from joint angles and a target hand pose,
the forward kinematics and the Jacobian included in the one compiled call. The smallest
singular value and the manipulability reported in :class:`IKStep` of a fast step come from an
SVD of JD, computed when first read.

The kernels trust the dimensions and dtypes of their arrays (an ahead-of-time compiled one does
not check them), so every array is checked here first, inline: a helper function per check
would cost as much as the compiled step's arithmetic.

Units: Δr in metres (position rows) and radians (orientation rows); θ in radians (or metres for
prismatic joints); Δt in seconds; k_pb in 1/s.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import fields
import enum
import math
from typing import Optional

import numpy as np
import pinocchio as pin

from trajectory_ik.core.kernels import ik_step as kernels

# Singular values below this (relative to max(1, σ_max)) count as zero for the null-space
# projector (the compiled SVD form's too).
RANK_TOLERANCE = kernels.RANK_TOLERANCE


class DampingMode(str, enum.Enum):
    """How λ, the Tikhonov damping of §4, is chosen each step."""

    CONSTANT = 'constant'              # λ = ε always (the note)
    MANIPULABILITY = 'manipulability'  # λ² = ε²(1 − w/w₀)² for w < w₀, else 0
    SINGULAR_VALUE = 'singular_value'  # λ² = ε²(1 − (σ_min/σ₀)²) for σ_min < σ₀, else 0 (KDL)


@dataclass
class IKSettings:
    """What shapes a step. Arrays are per joint, in command order.

    The step reads these fields by name: any settings that have them shape it as well (the
    tracking controller's :class:`~.controller_settings.ControllerSettings`, whose ``damping``
    is the mode's value).

    Attributes:
        epsilon: ε of §4 (≥ 0).
        damping: a :class:`DampingMode` (or its value).
        damping_threshold: w₀ or σ₀ for the adaptive modes (> 0).
        joint_weights: W_ii of §6 (> 0); heavier joints move less. None: all 1.
        rest_pose: θ_normal of §5 [rad]; None disables the pullback.
        pullback_gain: k_pb of §5 [1/s] (≥ 0).
    """

    epsilon: float = 0.02
    damping: DampingMode = DampingMode.CONSTANT
    damping_threshold: float = 0.01
    joint_weights: Optional[np.ndarray] = None
    rest_pose: Optional[np.ndarray] = None
    pullback_gain: float = 0.0

    @classmethod
    def of(cls, settings, **changes) -> 'IKSettings':
        """The step's fields of any ``settings`` that have them, with ``changes``.

        A few microseconds, where ``dataclasses.replace`` of a whole ControllerSettings (which
        checks every field) took forty: a tick out of reach raises ε each tick.
        """
        values = {name: getattr(settings, name) for name in _IK_FIELDS}
        values.update(changes)
        return cls(**values)


_IK_FIELDS = tuple(field.name for field in fields(IKSettings))


class IKStep:
    """The result of one step.

    Args:
        delta_theta: Δθ [rad], command order.
        damping: λ used.
        locked_joints: indices of joints locked at a position limit this step.
        weighted_source: the fast path's output (m + 3, n), of which rows 1…m are J D² and
            row m + 2 is D² (0 where locked): JD = (J D²)·D⁻¹ where D > 0, 0 where locked.

    Attributes:
        delta_theta: Δθ [rad], command order.
        damping: λ used.
        smallest_singular_value: σ_min of the weighted Jacobian JD.
        manipulability: w = Π σ_i of JD (√det(JD(JD)ᵀ) when m ≤ n).
        locked_joints: indices of joints locked at a position limit this step.

    The two diagnostics of a fast step come from an SVD of JD that runs when one of them is
    first read, so a step whose caller never looks at them does not pay for it.
    """

    __slots__ = ('delta_theta', 'damping', 'locked_joints', '_sigma_min', '_manipulability',
                 '_source')

    def __init__(self, delta_theta: np.ndarray, damping: float, locked_joints: list,
                 weighted_source: Optional[np.ndarray]):
        # Positional and few: a step is made every tick.
        self.delta_theta = delta_theta
        self.damping = damping
        self.locked_joints = locked_joints
        self._source = weighted_source

    def _diagnose(self) -> None:
        out = self._source
        jw = out[1:-2]
        scale = np.sqrt(out[-1])
        weighted = np.divide(jw, scale, out=np.zeros_like(jw), where=scale > 0.0)
        s = np.linalg.svd(weighted, compute_uv=False)
        self._sigma_min = float(s[-1]) if s.size else 0.0
        self._manipulability = float(np.prod(s))
        self._source = None

    @property
    def smallest_singular_value(self) -> float:
        """σ_min of the weighted Jacobian JD."""
        if self._source is not None:
            self._diagnose()
        return self._sigma_min

    @property
    def manipulability(self) -> float:
        """The manipulability w = Π σ_i of JD."""
        if self._source is not None:
            self._diagnose()
        return self._manipulability

    def __repr__(self) -> str:
        return (f'IKStep(delta_theta={self.delta_theta!r}, damping={self.damping!r}, '
                f'smallest_singular_value={self.smallest_singular_value!r}, '
                f'manipulability={self.manipulability!r}, '
                f'locked_joints={self.locked_joints!r})')


# -- the reference form ------------------------------------------------------------------------

def damped_reciprocal(s: np.ndarray, damping: float) -> np.ndarray:
    """σ/(σ² + λ²), with 0 where both are 0."""
    denominator = s * s + damping * damping
    safe = np.where(denominator > 0.0, denominator, 1.0)
    return np.where(denominator > 0.0, s / safe, 0.0)


def row_space_basis(s: np.ndarray, vt: np.ndarray) -> np.ndarray:
    """An orthonormal basis (columns) of J's row space, from its SVD's σ (largest first) and Vᵀ.

    Singular values below :data:`RANK_TOLERANCE` (relative to max(1, σ_max)) count as zero.
    """
    rank = int(np.sum(s > RANK_TOLERANCE * max(1.0, s[0] if s.size else 0.0)))
    return vt[:rank].T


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


def column_scales(settings, n: int) -> np.ndarray:
    """D = diag(1/√W_ii) of §6, as a vector of ``n`` (all 1 without joint weights)."""
    if settings.joint_weights is None:
        return np.ones(n)
    return 1.0 / np.sqrt(np.asarray(settings.joint_weights, dtype=float))


def pullback(theta: np.ndarray, dt: float, settings) -> Optional[np.ndarray]:
    """The pullback's step k_pb (θ_rest − θ) Δt of §5 [rad]; None where it is off."""
    if settings.rest_pose is None or not settings.pullback_gain > 0.0:
        return None
    return settings.pullback_gain * (settings.rest_pose - theta) * dt


def pullback_where_lost(jacobian: np.ndarray, theta: np.ndarray, dt: float, settings,
                        damping: float) -> Optional[np.ndarray]:
    """The pullback [rad] along the directions the damping λ has all but lost; None: none.

    The step's pullback keeps to the exact null space. At a singularity the direction the
    task has lost (a stretched elbow's bend) is still in the row space, so nothing there says
    which way to leave it. This is the pullback along each right singular vector v_i of JD
    with σ_i < λ, weighted (1 − σ_i²/λ²)² (1 at the singularity, 0 from σ_i = λ on).
    """
    pull = pullback(theta, dt, settings)
    if pull is None or not damping > 0.0:
        return None
    scale = column_scales(settings, jacobian.shape[1])
    _, sigma, vt = np.linalg.svd(jacobian * scale, full_matrices=False)
    share = np.maximum(0.0, 1.0 - (sigma / damping) ** 2) ** 2
    if not share.any():
        return None
    return scale * (vt.T @ (share * (vt @ (pull / scale))))


def reference_step(jacobian, delta_r, theta, dt, settings, *, lower=None,
                   upper=None) -> IKStep:
    """The step of :func:`solve_step` (same arguments) in its reference form (module docstring).

    Its :class:`IKStep` has the diagnostics of the SVD already.
    """
    jacobian = np.asarray(jacobian, dtype=float)
    delta_r = np.asarray(delta_r, dtype=float)
    scale = column_scales(settings, jacobian.shape[1])
    pull = pullback(theta, dt, settings)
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
    step = IKStep(delta, damping, locked, None)
    step._sigma_min, step._manipulability = sigma_min, manipulability
    return step


# -- the fast path ------------------------------------------------------------------------------

_MODES = {}
for _mode, _code in ((DampingMode.CONSTANT, kernels.CONSTANT),
                     (DampingMode.MANIPULABILITY, kernels.MANIPULABILITY),
                     (DampingMode.SINGULAR_VALUE, kernels.SINGULAR_VALUE)):
    _MODES[_mode] = _MODES[_mode.value] = _code   # members and plain strings
del _mode, _code
_ARRAY = np.ndarray
_FLOAT = np.dtype(np.float64)
# What the kernels take for "none" (no weights, rest pose, limits or target rotation).
_NONE = np.zeros(0)
_NONE_2D = np.zeros((0, 0))


def _floats(value, ndim: int):
    """``value`` as a float64 array of ``ndim`` dimensions, or None where it is not one.

    The compiled kernels trust their arrays' dimensions and dtypes: nothing else reaches them.
    """
    try:
        value = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    return value if value.ndim == ndim else None


def _settings_arguments(dt, settings, lower, upper) -> Optional[tuple]:
    """The kernels' arguments after (J, Δr, θ) for ``settings``; None where they cannot take them.

    That is ``(W, θ_rest, k_pb Δt, mode, ε, threshold, lower, upper)``, an empty array standing
    for weights, a rest pose or limits not used.
    """
    weights = settings.joint_weights
    if weights is None:
        weights = _NONE
    elif not (type(weights) is _ARRAY and weights.dtype is _FLOAT and weights.ndim == 1):
        weights = _floats(weights, 1)
        if weights is None or weights.size == 0:
            return None
    rest = settings.rest_pose
    gain = settings.pullback_gain
    if rest is None or not gain > 0.0:
        rest = _NONE
        gain = 0.0
    elif not (type(rest) is _ARRAY and rest.dtype is _FLOAT and rest.ndim == 1):
        rest = _floats(rest, 1)
        if rest is None or rest.size == 0:
            return None
    if lower is None or upper is None:
        lower = upper = _NONE
    else:
        if not (type(lower) is _ARRAY and lower.dtype is _FLOAT and lower.ndim == 1):
            lower = _floats(lower, 1)
        if not (type(upper) is _ARRAY and upper.dtype is _FLOAT and upper.ndim == 1):
            upper = _floats(upper, 1)
        if lower is None or upper is None or lower.size == 0:
            return None
    mode = _MODES.get(settings.damping)
    if mode is None:
        return None
    return (weights, rest, gain * dt, mode, settings.epsilon, settings.damping_threshold,
            lower, upper)


_SOLVED = kernels.SOLVED
# Plain Python, the Jacobi SVD is slower than NumPy's: the reference form is taken instead.
_SVD_COMPILED = kernels.solve_svd.py_func is not kernels.solve_svd


def _locked(out: np.ndarray) -> list:
    """The joints a kernel call with status SOLVED_LOCKED locked."""
    return np.flatnonzero(out[-2]).tolist()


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
    # Fast checks for what callers normally pass (float64 arrays); the rest is converted.
    if not (type(jacobian) is _ARRAY and jacobian.dtype is _FLOAT and jacobian.ndim == 2):
        jacobian = _floats(jacobian, 2)
    if not (type(delta_r) is _ARRAY and delta_r.dtype is _FLOAT and delta_r.ndim == 1):
        delta_r = _floats(delta_r, 1)
    if not (type(theta) is _ARRAY and theta.dtype is _FLOAT and theta.ndim == 1):
        theta = _floats(theta, 1)
    arguments = None if jacobian is None or delta_r is None or theta is None else (
        _settings_arguments(dt, settings, lower, upper))
    if arguments is not None:
        out = np.empty((jacobian.shape[0] + 3, jacobian.shape[1]))
        status, damping = kernels.solve_fast(jacobian, delta_r, theta, *arguments, out)
        if status >= 0:
            return IKStep(out[0], damping, [] if status == _SOLVED else _locked(out), out)
        if status == kernels.REFUSED and _SVD_COMPILED:   # near a singularity: the SVD form
            status, damping, sigma_min, manipulability = kernels.solve_svd(
                jacobian, delta_r, theta, *arguments, out)
            if status >= 0:
                step = IKStep(out[0], damping, [] if status == _SOLVED else _locked(out), None)
                step._sigma_min, step._manipulability = sigma_min, manipulability
                return step
    return reference_step(jacobian, delta_r, theta, dt, settings, lower=lower, upper=upper)


class StepToward:
    """One step from joint angles θ toward a hand pose, kinematics included, in one call.

    Δr is the hand's error at θ: target position − tip position, and with a target rotation
    R* also log(R* R(θ)ᵀ) (6 rows); the step is :func:`solve_step`'s with J(θ). This is one
    iteration of an IK toward a target pose (what PyBullet's ``calculateInverseKinematics``
    does per iteration), forward kinematics and the Jacobian computed in the same compiled
    call. The model, Δt, settings and limits are taken once, here (copied: later changes to
    them do not count, the uncontrolled joints' positions of the model do); each call then
    costs little more than the compiled step itself. :func:`step_toward` is the same for one
    call.

    Args:
        model: the :class:`~trajectory_ik.core.robot_model.RobotModel` (its uncontrolled
            joints where they are set when called).
        dt, settings, lower, upper: as for :func:`solve_step`.

    Raises:
        ValueError: where the settings or limits do not fit the model.
    """

    def __init__(self, model, dt: float, settings: IKSettings, *,
                 lower: Optional[np.ndarray] = None, upper: Optional[np.ndarray] = None):
        self._model = model
        self._chain = model.kinematic_chain
        self._dt, self._settings, self._limits = dt, settings, (lower, upper)
        arguments = _settings_arguments(dt, settings, lower, upper)
        n = model.dof
        if arguments is None or any(array.shape[0] not in (0, n) for array in (
                arguments[0], arguments[1], arguments[6], arguments[7])):
            raise ValueError(f'StepToward: the settings and limits must be for {n} joints')
        weights, rest, kdt, mode, epsilon, threshold, low, high = arguments
        # The kernel's packed form (kernels.ik_step.solve_toward): per joint W, θ_rest and the
        # limits; then kdt, mode, ε, threshold and whether W, the pullback, the limits count.
        self._joints = np.zeros((4, n))
        for row, array in enumerate((weights, rest, low, high)):
            if array.size:
                self._joints[row] = array
        self._packed = np.array([kdt, mode, epsilon, threshold, weights.size > 0, rest.size > 0,
                                 low.size > 0], dtype=float)
        self._shapes = {True: (6, n), False: (9, n)}   # out: rows + 3, by "no rotation"

    def __call__(self, theta: np.ndarray, target_position: np.ndarray,
                 target_rotation: Optional[np.ndarray] = None) -> IKStep:
        """The step from ``theta`` [rad] (n,) toward a target pose.

        Args:
            theta: θ [rad], command order (n,).
            target_position: the tip's target position in ``base_frame`` [m] (3,).
            target_rotation: its target rotation (3, 3), or None for a position-only step.

        Raises:
            ValueError: where the arrays do not fit the model.
        """
        if not (type(theta) is _ARRAY and theta.dtype is _FLOAT and theta.ndim == 1):
            theta = _floats(theta, 1)
        position = target_position
        if not (type(position) is _ARRAY and position.dtype is _FLOAT and position.ndim == 1):
            position = _floats(position, 1)
        rotation = _NONE_2D if target_rotation is None else target_rotation
        if rotation is not _NONE_2D and not (type(rotation) is _ARRAY
                                             and rotation.dtype is _FLOAT and rotation.ndim == 2):
            rotation = _floats(rotation, 2)
        if theta is None or position is None or rotation is None:
            raise ValueError(self._misfit())
        out = np.empty(self._shapes[target_rotation is None])
        status, damping = kernels.solve_toward(self._chain, theta, position, rotation,
                                               self._joints, self._packed, out)
        if status >= 0:
            return IKStep(out[0], damping, [] if status == _SOLVED else _locked(out), out)
        if status != kernels.REFUSED:
            raise ValueError(self._misfit())
        pose, jacobian = self._model.tip_pose_and_jacobian(theta)
        delta_r = position - pose.translation
        if target_rotation is not None:
            delta_r = np.concatenate([delta_r, pin.log3(rotation @ pose.rotation.T)])
        lower, upper = self._limits
        return reference_step(jacobian[:len(delta_r)], delta_r, theta, self._dt, self._settings,
                              lower=lower, upper=upper)

    def _misfit(self) -> str:
        return (f'step_toward takes θ ({self._model.dof},), a position (3,) and a rotation '
                '(3, 3) or None')


def step_toward(model, theta: np.ndarray, target_position: np.ndarray,
                target_rotation: Optional[np.ndarray], dt: float, settings: IKSettings, *,
                lower: Optional[np.ndarray] = None,
                upper: Optional[np.ndarray] = None) -> IKStep:
    """One step from θ toward a hand pose, kinematics included: see :class:`StepToward`.

    Args:
        model: the :class:`~trajectory_ik.core.robot_model.RobotModel`.
        theta: θ [rad], command order (n,).
        target_position: the tip's target position in ``base_frame`` [m] (3,).
        target_rotation: its target rotation (3, 3), or None for a position-only step.
        dt, settings, lower, upper: as for :func:`solve_step`.

    Raises:
        ValueError: where the arrays, settings or limits do not fit the model.
    """
    return StepToward(model, dt, settings, lower=lower, upper=upper)(
        theta, target_position, target_rotation)
