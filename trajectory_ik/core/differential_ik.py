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

How it is computed. With G = J D² Jᵀ (m×m) and the pull p = ω_pb Δt, the step above is exactly

    Δθ = D² Jᵀ [ (G + λ²I)⁻¹ Δr − G⁻¹ J p ] + p          (G invertible, as away from singularities)

so a tick needs one m×m Cholesky factorisation per matrix and no SVD. :func:`solve_step` takes
that path whenever it can vouch for the result: G (or G + λ²I) positive definite with a
condition number provably below :data:`FAST_CONDITION_LIMIT` (κ ≤ tr G · tr G⁻¹), which keeps it
within about 1e-12 of the SVD form; everywhere else (near singularities, rank-deficient
Jacobians, ε = 0 there, other row counts) it computes the SVD form itself. The small factorisations
are straight-line Python generated once per row count m (:func:`_kernels`): for m ≤ 6 that is
faster than any call into LAPACK. Where Numba is installed, the whole fast path (clamp-and-resolve
included) runs instead as one compiled call, :func:`compiled_ik.solve_fast`, with the same
arithmetic. The smallest singular value and the manipulability reported in
:class:`IKStep` come from the SVD of JD, computed when first read.

Units: Δr in metres (position rows) and radians (orientation rows); θ in radians (or metres for
prismatic joints); Δt in seconds; k_pb in 1/s.
"""
from __future__ import annotations

from dataclasses import dataclass
import enum
import math
from typing import Optional

import numpy as np

from trajectory_ik.core.kernels import ik_step as compiled_ik
from trajectory_ik.core.kernels import jit

# Singular values below this (relative to 1) count as zero for the null-space projector.
RANK_TOLERANCE = 1e-9
# The Cholesky path is used only where the m×m matrix it factorises provably has a condition
# number below this (κ ≤ tr·tr⁻¹); its results then agree with the SVD form to about 1e-12.
FAST_CONDITION_LIMIT = compiled_ik.FAST_CONDITION_LIMIT   # 1e4, shared with the compiled path
# Row counts m with a generated Cholesky kernel; other m always take the SVD form.
FAST_ROWS = (1, 2, 3, 4, 5, 6)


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


class IKStep:
    """The result of one step.

    Attributes:
        delta_theta: Δθ [rad], command order.
        damping: λ used.
        smallest_singular_value: σ_min of the weighted Jacobian JD.
        manipulability: w = Π σ_i of JD (√det(JD(JD)ᵀ) when m ≤ n).
        locked_joints: indices of joints locked at a position limit this step.

    The two diagnostics come from an SVD of JD that runs when one of them is first read, so a
    step whose caller never looks at them does not pay for it.
    """

    __slots__ = ('delta_theta', 'damping', 'locked_joints', '_sigma_min', '_manipulability',
                 '_source')

    def __init__(self, delta_theta: np.ndarray, damping: float,
                 smallest_singular_value: Optional[float] = None,
                 manipulability: Optional[float] = None, locked_joints: Optional[list] = None,
                 *, weighted_source: Optional[tuple] = None):
        self.delta_theta = delta_theta
        self.damping = damping
        self.locked_joints = [] if locked_joints is None else locked_joints
        self._sigma_min = smallest_singular_value
        self._manipulability = manipulability
        # (rows, first, last, D²) with J D² = rows[first:last]: the weighted Jacobian JD is
        # (J D²)·D⁻¹ where D > 0, 0 where locked.
        self._source = weighted_source

    def _diagnose(self) -> None:
        rows, first, last, w_inv = self._source
        jw = rows[first:last]
        scale = np.sqrt(w_inv)
        weighted = np.divide(jw, scale, out=np.zeros_like(jw), where=scale > 0.0)
        s = np.linalg.svd(weighted, compute_uv=False)
        self._sigma_min = float(s[-1]) if s.size else 0.0
        self._manipulability = float(np.prod(s))
        self._source = None

    @property
    def smallest_singular_value(self) -> float:
        """σ_min of the weighted Jacobian JD."""
        if self._sigma_min is None:
            self._diagnose()
        return self._sigma_min

    @smallest_singular_value.setter
    def smallest_singular_value(self, value: float) -> None:
        self._sigma_min = value

    @property
    def manipulability(self) -> float:
        """The manipulability w = Π σ_i of JD."""
        if self._manipulability is None:
            self._diagnose()
        return self._manipulability

    @manipulability.setter
    def manipulability(self, value: float) -> None:
        self._manipulability = value

    def __repr__(self) -> str:
        return (f'IKStep(delta_theta={self.delta_theta!r}, damping={self.damping!r}, '
                f'smallest_singular_value={self.smallest_singular_value!r}, '
                f'manipulability={self.manipulability!r}, '
                f'locked_joints={self.locked_joints!r})')


# -- the SVD form (the note's formulas as written; used wherever the fast path is not) ----------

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


def _solve_step_svd(jacobian, delta_r, theta, dt, settings, lower, upper) -> IKStep:
    """:func:`solve_step` by the SVD form throughout."""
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
    return IKStep(delta, damping, sigma_min, manipulability, locked)


# -- the fast path: m×m Cholesky kernels -----------------------------------------------------

_MODES = {DampingMode.CONSTANT: 0, DampingMode.MANIPULABILITY: 1, DampingMode.SINGULAR_VALUE: 2}


def _kernel_source(m: int) -> str:
    """Python source of the straight-line m×m kernels of :func:`_kernels`."""
    def add(terms):
        return ' + '.join(terms) if terms else '0.0'

    def names(prefix, count):
        return ', '.join(f'{prefix}{i}' for i in range(count)) + ','

    def cholesky(shift, tag):
        # L Lᵀ = G + shift·I, row by row; l{tag}i_j, with h{tag}j = 1/l{tag}j_j.
        out = []
        for j in range(m):
            known = [f'l{tag}{j}_{k} * l{tag}{j}_{k}' for k in range(j)]
            out += [f'    d = g{j}_{j}{shift}' + (f' - ({add(known)})' if known else ''),
                    '    if not d > 0.0:', '        return None',
                    f'    l{tag}{j}_{j} = sqrt(d)', f'    h{tag}{j} = 1.0 / l{tag}{j}_{j}']
            for i in range(j + 1, m):
                known = [f'l{tag}{i}_{k} * l{tag}{j}_{k}' for k in range(j)]
                out.append(f'    l{tag}{i}_{j} = (g{i}_{j}'
                           + (f' - ({add(known)})' if known else '') + f') * h{tag}{j}')
        return out

    def substitute(tag, v, out):
        # (L Lᵀ)⁻¹ v by forward and back substitution into {out}0…
        lines = []
        for i in range(m):
            terms = [f'l{tag}{i}_{k} * y{k}' for k in range(i)]
            lines.append(f'    y{i} = ({v}{i}' + (f' - ({add(terms)})' if terms else '')
                         + f') * h{tag}{i}')
        for j in reversed(range(m)):
            terms = [f'l{tag}{i}_{j} * {out}{i}' for i in range(j + 1, m)]
            lines.append(f'    {out}{j} = (y{j}' + (f' - ({add(terms)})' if terms else '')
                         + f') * h{tag}{j}')
        return lines

    unpack = [f'    ({", ".join(f"g{i}_{j}" for j in range(m))},) = g[{i}]' for i in range(m)]
    # X = L⁻¹ (lower triangular): x_ii = 1/l_ii, x_ij = −(Σ_{k=j}^{i−1} l_ik x_kj)/l_ii; then
    # tr G⁻¹ = ‖X‖²_F and κ(G) ≤ tr G · tr G⁻¹.
    inverse = []
    entries = []
    for i in range(m):
        for j in range(i + 1):
            terms = [f'l{i}_{k} * x{k}_{j}' for k in range(j, i)]
            inverse.append(f'    x{i}_{i} = h{i}' if i == j else
                           f'    x{i}_{j} = -({add(terms)}) * h{i}')
            entries.append(f'x{i}_{j}')
    lines = [
        'def step(g, r, p, kdt, mode, epsilon, threshold):',
        '    """x = (G + λ²I)⁻¹ r − kdt·G⁻¹ p, and λ; None where G is not safely PD."""']
    lines += unpack
    lines += [f'    ({names("r", m)}) = r', f'    ({names("p", m)}) = p']
    lines += cholesky('', '') + inverse
    lines += [f'    tr = {add([f"g{i}_{i}" for i in range(m)])}',
              f'    tr_inv = {add([f"{e} * {e}" for e in entries])}',
              '    if not tr * tr_inv <= limit:', '        return None',
              '    if mode == 0:', '        damping = epsilon', '    elif mode == 1:',
              f'        w = {" * ".join(f"l{i}_{i}" for i in range(m))}',
              '        damping = epsilon * (1.0 - w / threshold) if w < threshold else 0.0',
              '    elif tr_inv * threshold * threshold <= 1.0:',
              '        damping = 0.0   # σ_min² ≥ 1/tr G⁻¹ ≥ σ₀²', '    else:',
              '        return None     # σ_min may be below σ₀: the exact σ_min is needed',
              '    if damping == 0.0:']
    lines += [f'        v{i} = r{i} - kdt * p{i}' for i in range(m)]
    lines += [f'        y{i} = {add([f"x{i}_{j} * v{j}" for j in range(i + 1)])}'
              for i in range(m)]
    lines += [f'        z{j} = {add([f"x{i}_{j} * y{i}" for i in range(j, m)])}'
              for j in range(m)]
    lines += [f'        return ({names("z", m)} kdt), 0.0']
    lines += [f'    y{i} = {add([f"x{i}_{j} * p{j}" for j in range(i + 1)])}' for i in range(m)]
    lines += [f'    b{j} = {add([f"x{i}_{j} * y{i}" for i in range(j, m)])}' for j in range(m)]
    lines += ['    shift = damping * damping']
    lines += cholesky(' + shift', 's') + substitute('s', 'r', 'a')
    lines += [f'    return ({", ".join(f"a{j} - kdt * b{j}" for j in range(m))}, kdt), damping',
              '',
              'def damped(g, r, shift):',
              '    """(G + shift·I)⁻¹ r, where shift alone keeps it well conditioned."""']
    lines += unpack + [f'    ({names("r", m)}) = r',
                       f'    if not {add([f"g{i}_{i}" for i in range(m)])} + {m} * shift'
                       ' <= limit * shift:', '        return None']
    lines += cholesky(' + shift', '') + substitute('', 'r', 'a')
    lines += [f'    return ({names("a", m)})', '']
    return '\n'.join(lines)


_KERNELS: dict = {}


def _kernels(m: int) -> tuple:
    """The m×m kernels ``(step, damped)`` for Jacobians of m rows, built on first use.

    ``step(g, r, p, kdt, mode, ε, threshold)`` factorises G = L Lᵀ (and G + λ²I once λ is
    known) and returns ``((x₀ … x_{m−1}, kdt), λ)`` with x = (G + λ²I)⁻¹ r − kdt·G⁻¹ p; ``damped(g,
    r, λ²)`` returns (G + λ²I)⁻¹ r. Both return None where they cannot vouch for the result
    (not positive definite, or κ possibly above :data:`FAST_CONDITION_LIMIT`). They are
    straight-line Python generated for each m: a 6×6 Cholesky written out that way costs a few
    microseconds, less than one LAPACK call through NumPy.
    """
    kernels = _KERNELS.get(m)
    if kernels is None:
        namespace = {'sqrt': math.sqrt, 'limit': FAST_CONDITION_LIMIT}
        exec(compile(_kernel_source(m), f'<differential_ik kernels, m={m}>', 'exec'), namespace)
        kernels = _KERNELS[m] = namespace['step'], namespace['damped']
    return kernels


_WEIGHTS: dict = {}


def _weights(weights, n: int) -> tuple:
    """``(D², diag(D²) or None for unit weights)`` for joint weights W (None: all 1), cached."""
    if weights is None:
        key = n
    elif type(weights) is np.ndarray and weights.dtype.char == 'd':
        key = weights.tobytes()
    else:
        w_inv = 1.0 / np.asarray(weights, dtype=float)
        return w_inv, np.diag(w_inv)
    cached = _WEIGHTS.get(key)
    if cached is None:
        w_inv = np.ones(n) if weights is None else 1.0 / weights
        cached = (w_inv, None if np.all(w_inv == 1.0) else np.diag(w_inv))
        if len(_WEIGHTS) >= 64:
            _WEIGHTS.clear()
        _WEIGHTS[key] = cached
    return cached


def _fast_solve(jacobian, r, w_inv, w_diag, offset, kdt, mode, settings, kernels):
    """The step by the Cholesky path, or None where it cannot vouch for the result.

    ``w_inv`` is D² (0 for locked joints) and ``w_diag`` diag(D²) or None when D = I;
    ``offset`` is θ_rest − θ (0 for locked joints) or None without pullback, the pull being
    ``kdt · offset``. Returns ``(Δθ, λ, J D²)``.
    """
    m = len(r)
    jw = jacobian if w_diag is None else jacobian.dot(w_diag)      # J D²
    if offset is None and mode == 0 and settings.epsilon != 0.0:
        # No pullback and constant λ > 0: only (G + λ²I)⁻¹ Δr is needed.
        damping = settings.epsilon
        x = kernels[1](jw.dot(jacobian.T).tolist(), r, damping * damping)
        if x is not None:
            return np.array(x).dot(jw), damping, jw
    stacked = np.empty((m + 1, jacobian.shape[1]))
    stacked[:m] = jw
    stacked[m] = 0.0 if offset is None else offset
    # One product gives G = J D² Jᵀ and J·(θ_rest − θ): [J D²; offsetᵀ] Jᵀ.
    product = stacked.dot(jacobian.T).tolist()
    pulled = product.pop()
    solved = kernels[0](product, r, pulled, kdt, mode, settings.epsilon,
                        settings.damping_threshold)
    if solved is None:
        return None
    # Δθ = (J D²)ᵀ x + kdt·offset, again as one product with the stacked rows.
    return np.array(solved[0]).dot(stacked), solved[1], stacked[:m]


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
    if _COMPILED is not None:
        # The compiled fast path takes plain float64 arrays only; anything else (lists, other
        # dtypes, strides, unknown damping modes) goes on to the Python path below.
        try:
            m, n = jacobian.shape
            weights = settings.joint_weights
            w_inv = (_WEIGHTS.get(n if weights is None else weights.tobytes())
                     or _weights(weights, n))[0]
            rest = settings.rest_pose
            gain = settings.pullback_gain
            use_pull = rest is not None and gain > 0.0
            use_limits = lower is not None and upper is not None
            out = np.empty((m + 2, n))
            status, damping = _COMPILED(
                jacobian, delta_r, theta, w_inv, rest if use_pull else theta, use_pull,
                gain * dt if use_pull else 0.0,
                0 if settings.damping_threshold <= 0.0 else _MODES[settings.damping],
                settings.epsilon, settings.damping_threshold, lower if use_limits else theta,
                upper if use_limits else theta, use_limits, out)
        except (AttributeError, TypeError, ValueError, KeyError):
            status = compiled_ik.INVALID
        if status == compiled_ik.SOLVED:
            return IKStep(out[0], damping, weighted_source=(out, 1, m + 1, w_inv))
        if status == compiled_ik.SOLVED_LOCKED:
            locked = out[m + 1] != 0.0
            return IKStep(out[0], damping, locked_joints=np.flatnonzero(locked).tolist(),
                          weighted_source=(out, 1, m + 1, np.where(locked, 0.0, w_inv)))
        if status == compiled_ik.REFUSED:
            return _solve_step_svd(jacobian, delta_r, theta, dt, settings, lower, upper)
    try:
        m, n = jacobian.shape
        kernels = _KERNELS[m]
        r = delta_r.tolist()
    except (AttributeError, ValueError, KeyError):   # not arrays, or no kernel for m rows
        r = None
    mode = 0 if settings.damping_threshold <= 0.0 else _MODES.get(settings.damping, -1)
    if r is None or len(r) != m or mode < 0:
        return _solve_step_svd(np.asarray(jacobian), delta_r, theta, dt, settings, lower, upper)
    weights = settings.joint_weights
    cached = _WEIGHTS.get(n if weights is None else weights.tobytes()) if (
        weights is None or type(weights) is np.ndarray and weights.dtype.char == 'd') else None
    w_inv, w_diag = cached or _weights(weights, n)
    if w_inv.shape != (n,):   # a length mismatch: let the SVD form raise as NumPy does
        return _solve_step_svd(jacobian, delta_r, theta, dt, settings, lower, upper)
    rest = settings.rest_pose
    gain = settings.pullback_gain
    offset = None
    kdt = 0.0
    if rest is not None and gain > 0.0:
        offset = rest - theta
        kdt = gain * dt
    fast = _fast_solve(jacobian, r, w_inv, w_diag, offset, kdt, mode, settings, kernels)
    if fast is None:
        return _solve_step_svd(jacobian, delta_r, theta, dt, settings, lower, upper)
    delta, damping, jw = fast
    if lower is None or upper is None:
        return IKStep(delta, damping, weighted_source=(jw, 0, len(jw), w_inv))
    target = theta + delta
    for t, low, high in zip(target.tolist(), lower.tolist(), upper.tolist()):
        if t < low or t > high:
            break
    else:
        return IKStep(delta, damping, weighted_source=(jw, 0, len(jw), w_inv))
    # Springhead's clamp-and-resolve: lock the joints that would cross a limit just at it, and
    # let the others make up the rest of Δr.
    outside = (target < lower) | (target > upper)
    locked = list(np.flatnonzero(outside))
    stop = np.clip(target, lower, upper) - theta
    stop[~outside] = 0.0
    w_free = np.where(outside, 0.0, w_inv)
    offset_free = None if offset is None else np.where(outside, 0.0, offset)
    fast = _fast_solve(jacobian, (delta_r - jacobian @ stop).tolist(), w_free, np.diag(w_free),
                       offset_free, kdt, mode, settings, kernels)
    if fast is None:
        return _solve_step_svd(jacobian, delta_r, theta, dt, settings, lower, upper)
    delta, damping, jw = fast
    delta = np.clip(theta + (delta + stop), lower, upper) - theta
    return IKStep(delta, damping, locked_joints=locked, weighted_source=(jw, 0, len(jw), w_free))


for _m in FAST_ROWS:
    _kernels(_m)
del _m


# The compiled fast path (Numba), where it is available; else the Python one below it is used.
_COMPILED = compiled_ik.solve_fast if jit.AVAILABLE else None


def scale_to_velocity_limits(velocity: np.ndarray, limits: np.ndarray) -> tuple:
    """Scale a joint-velocity vector as a whole so no joint exceeds its limit.

    Keeps the direction of the motion (so the hand stays on its path, only slower).
    Returns ``(scaled velocity, scale factor in (0, 1])``.
    """
    try:
        ratios = [abs(v) / limit for v, limit in zip(velocity.tolist(), limits.tolist())]
    except (ZeroDivisionError, AttributeError):   # a zero limit, or not arrays
        with np.errstate(divide='ignore', invalid='ignore'):
            ratios = (np.abs(velocity) / limits).tolist()
    # Any NaN or infinite ratio makes the sum so (ratios are ≥ 0): then leave it alone.
    if not ratios or not math.isfinite(sum(ratios)):
        return velocity, 1.0
    worst = max(ratios)
    if worst <= 1.0:
        return velocity, 1.0
    return velocity / worst, 1.0 / worst


def position_safe_velocity(velocity: np.ndarray, position: np.ndarray, dt: float,
                           lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Clip each joint's velocity so one period of it does not carry the joint past a limit.

    A joint already outside its range may only move back toward it (or stay).
    """
    most_down = np.minimum(0.0, (lower - position) / dt)
    most_up = np.maximum(0.0, (upper - position) / dt)
    return np.minimum(np.maximum(velocity, most_down), most_up)
