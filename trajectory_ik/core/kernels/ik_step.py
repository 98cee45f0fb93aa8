"""The IK step's fast path (§3–§6 of the note), clamp-and-resolve included, as one call.

With G = J D² Jᵀ (m×m), D² = W⁻¹ and the pull p = k_pb Δt (θ_rest − θ), the step

    Δθ = D [ (JD)# Δr + P̃ D⁻¹ p ],   P̃ = I − (JD)⁺(JD)

of :func:`trajectory_ik.core.differential_ik.reference_step` (the SVD of the note's formulas)
is exactly

    Δθ = D² Jᵀ [ (G + λ²I)⁻¹ Δr − G⁻¹ J p ] + p          (G invertible)

so a step needs one m×m Cholesky factorisation per matrix and no SVD. It is taken only where it
can vouch for the result: G (or G + λ²I) positive definite with a condition number provably
below :data:`FAST_CONDITION_LIMIT` (κ ≤ tr G · tr G⁻¹), which keeps it within about 1e-12 of
the SVD form; elsewhere (near singularities, rank-deficient Jacobians, ε = 0 there) it refuses
and the caller takes the SVD form: :func:`solve_svd`, the reference form's formulas on a
one-sided Jacobi SVD (an arm held out of reach is there every tick). Joints the step would
carry past a position limit are locked at it and the step solved again without them
(Springhead's clamp-and-resolve).

:func:`solve_fast` takes the Jacobian; :func:`solve_toward` computes it with the pose from θ
(:mod:`.chain`) and takes Δr = (target − hand position, log(R* Rᵀ)), one iteration of an IK
toward a target pose. Both fill ``out`` (m + 3, n): Δθ (row 0), J D² with locked columns
zeroed (rows 1…m), 1.0 for each locked joint (row m + 1) and D² with 0 for locked joints
(row m + 2). They check shapes themselves and return a status; compiled as :mod:`.jit` says.
An empty array for the joint weights, the rest pose or the limits means "none" (W = I, no
pullback, no limits): one argument each, where a flag would be a second.
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.kernels.chain import _fits
from trajectory_ik.core.kernels.chain import _tip_kinematics
from trajectory_ik.core.kernels.jit import compiled
from trajectory_ik.core.kernels.jit import helper

# The fast path is taken only where κ(G) ≤ tr G · tr G⁻¹ stays below this.
FAST_CONDITION_LIMIT = 1e4

# Status codes.
SOLVED = 0           # Δθ in the result, no joint locked
SOLVED_LOCKED = 1    # Δθ in the result, some joints locked at a limit
REFUSED = -1         # the fast path cannot vouch for the result: use the SVD form
INVALID = -2         # shapes that do not match, or more rows than MAX_ROWS: use the SVD form
# Most rows of J the fast path takes (a full 6-D task).
MAX_ROWS = 6
# Damping modes (DampingMode): constant, manipulability, singular value.
CONSTANT, MANIPULABILITY, SINGULAR_VALUE = 0, 1, 2
# Below this rotation angle [rad], log(R) comes from its series.
SMALL_ANGLE = 1e-6
# The SVD form (solve_svd): singular values below this (relative to max(1, σ_max)) count as
# zero for the null-space projector, as in differential_ik; columns whose cosine is below
# JACOBI_TOLERANCE count as orthogonal, and columns shorter than JACOBI_NEGLIGIBLE of the
# whole as rounding; at most JACOBI_SWEEPS sweeps (a few are needed).
RANK_TOLERANCE = 1e-9
JACOBI_TOLERANCE = 1e-15
JACOBI_NEGLIGIBLE = 1e-20
JACOBI_SWEEPS = 30
# solve_svd takes a step only where λ or σ_min is at least σ_max over this.
SVD_CONDITION_LIMIT = 1e8


@helper(inline=True)
def _cholesky(g, shift, lower, inverse_diagonal):
    """L Lᵀ = G + shift·I into ``lower`` (and 1/L_jj); False where not positive definite."""
    m = g.shape[0]
    for j in range(m):
        known = 0.0
        for k in range(j):
            known += lower[j, k] * lower[j, k]
        d = g[j, j] + shift - known
        if not d > 0.0:
            return False
        lower[j, j] = math.sqrt(d)
        inverse_diagonal[j] = 1.0 / lower[j, j]
        for i in range(j + 1, m):
            known = 0.0
            for k in range(j):
                known += lower[i, k] * lower[j, k]
            lower[i, j] = (g[i, j] - known) * inverse_diagonal[j]
    return True


@helper(inline=True)
def _invert_lower(lower, inverse_diagonal, inverse):
    """X = L⁻¹ into the lower triangle of ``inverse`` (L lower triangular); returns ‖X‖²_F."""
    m = inverse_diagonal.shape[0]
    total = 0.0
    for i in range(m):
        for j in range(i + 1):
            if i == j:
                inverse[i, i] = inverse_diagonal[i]
            else:
                known = 0.0
                for k in range(j, i):
                    known += lower[i, k] * inverse[k, j]
                inverse[i, j] = -known * inverse_diagonal[i]
            total += inverse[i, j] * inverse[i, j]
    return total


@helper(inline=True)
def _substitute(lower, inverse_diagonal, v, out, y):
    """Solve (L Lᵀ) out = v by forward and back substitution (``y``: scratch, m)."""
    m = v.shape[0]
    for i in range(m):
        known = 0.0
        for k in range(i):
            known += lower[i, k] * y[k]
        y[i] = (v[i] - known) * inverse_diagonal[i]
    for j in range(m - 1, -1, -1):
        known = 0.0
        for i in range(j + 1, m):
            known += lower[i, j] * out[i]
        out[j] = (y[j] - known) * inverse_diagonal[j]


@helper
def _coefficients(jacobian, r, w_inv, offset, use_pull, kdt, mode, epsilon, threshold, jw, x,
                  matrices, vectors):
    """Find x with Δθ = (J D²)ᵀ x + kdt·offset; fill jw = J D². Returns (ok, λ).

    ``matrices`` (3, ≥m, ≥m) and ``vectors`` (5, ≥m) are scratch space (one allocation per
    step, not one per array: the step is only a few hundred operations).
    """
    m, n = jacobian.shape
    g = matrices[0, :m, :m]
    lower = matrices[1, :m, :m]
    inverse = matrices[2, :m, :m]
    inverse_diagonal = vectors[0, :m]
    p = vectors[1, :m]
    b = vectors[2, :m]
    y = vectors[3, :m]
    trace = 0.0
    for i in range(m):
        for k in range(n):
            jw[i, k] = jacobian[i, k] * w_inv[k]
        for j in range(i + 1):   # the lower triangle: all the factorisation reads
            total = 0.0
            for k in range(n):
                total += jw[i, k] * jacobian[j, k]
            g[i, j] = total
        trace += g[i, i]
    if not use_pull and mode == CONSTANT and epsilon != 0.0:
        # No pullback and constant λ > 0: only (G + λ²I)⁻¹ Δr is needed.
        shift = epsilon * epsilon
        if (trace + m * shift <= FAST_CONDITION_LIMIT * shift
                and _cholesky(g, shift, lower, inverse_diagonal)):
            _substitute(lower, inverse_diagonal, r, x, y)
            return True, epsilon
    for i in range(m):
        total = 0.0
        if use_pull:
            for k in range(n):
                total += offset[k] * jacobian[i, k]
        p[i] = total
    if not _cholesky(g, 0.0, lower, inverse_diagonal):
        return False, 0.0
    # X = L⁻¹ (lower triangular; only that part is read); tr G⁻¹ = ‖X‖²_F, and
    # κ(G) ≤ tr G · tr G⁻¹.
    trace_inverse = _invert_lower(lower, inverse_diagonal, inverse)
    if not trace * trace_inverse <= FAST_CONDITION_LIMIT:
        return False, 0.0
    if mode == CONSTANT:
        damping = epsilon
    elif mode == MANIPULABILITY:
        w = 1.0
        for i in range(m):
            w *= lower[i, i]
        damping = epsilon * (1.0 - w / threshold) if w < threshold else 0.0
    elif trace_inverse * threshold * threshold <= 1.0:
        damping = 0.0   # σ_min² ≥ 1/tr G⁻¹ ≥ σ₀²
    else:
        return False, 0.0   # σ_min may be below σ₀: the exact σ_min is needed
    if damping == 0.0:
        # x = G⁻¹ (Δr − kdt·J offset).
        for i in range(m):
            b[i] = r[i] - kdt * p[i]
        _substitute(lower, inverse_diagonal, b, x, y)
        return True, 0.0
    # x = (G + λ²I)⁻¹ Δr − kdt·G⁻¹ J offset.
    _substitute(lower, inverse_diagonal, p, b, y)
    if not _cholesky(g, damping * damping, lower, inverse_diagonal):
        return False, 0.0
    _substitute(lower, inverse_diagonal, r, x, y)
    for j in range(m):
        x[j] -= kdt * b[j]
    return True, damping


@helper(inline=True)
def _delta(jw, x, offset, use_pull, kdt, out):
    """Set out = (J D²)ᵀ x + kdt·offset."""
    m, n = jw.shape
    for k in range(n):
        total = 0.0
        for i in range(m):
            total += x[i] * jw[i, k]
        out[k] = total + kdt * offset[k] if use_pull else total


@helper(inline=True)
def _shapes_fit(m, n, theta, weights, rest, lower, upper, out):
    """Whether the arrays have the shapes of an m-row, n-joint step (unchecked when compiled)."""
    for size in (weights.shape[0], rest.shape[0], lower.shape[0]):
        if size != 0 and size != n:
            return False
    return not (m == 0 or m > MAX_ROWS or n == 0 or theta.shape[0] != n
                or upper.shape[0] != lower.shape[0] or out.shape[0] != m + 3
                or out.shape[1] != n)


@helper(inline=True)
def _lock_outside(theta, delta, lower, upper, locked):
    """Mark in ``locked`` (1.0) each joint θ + Δθ carries past a limit; whether any."""
    any_outside = False
    for k in range(theta.shape[0]):
        target = theta[k] + delta[k]
        if target < lower[k] or target > upper[k]:
            locked[k] = 1.0
            any_outside = True
    return any_outside


@helper(inline=True)
def _stop_at_limits(jacobian, delta_r, theta, delta, lower, upper, locked, stop, remaining):
    """The first half of Springhead's clamp-and-resolve, into ``stop`` and ``remaining``.

    Each locked joint's step just to its limit (0 for the others), and the Δr the others must
    make.
    """
    m, n = jacobian.shape
    for k in range(n):
        stop[k] = 0.0
        if locked[k] != 0.0:
            stop[k] = min(max(theta[k] + delta[k], lower[k]), upper[k]) - theta[k]
    for i in range(m):
        total = 0.0
        for k in range(n):
            total += jacobian[i, k] * stop[k]
        remaining[i] = delta_r[i] - total


@helper
def _solve(jacobian, delta_r, theta, weights, rest, kdt, mode, epsilon, threshold, lower, upper,
           out):
    """The step into ``out``, shapes checked; returns ``(status, λ)``."""
    m, n = jacobian.shape
    use_weights = weights.shape[0] > 0
    use_pull = rest.shape[0] > 0
    use_limits = lower.shape[0] > 0
    rule = CONSTANT if threshold <= 0.0 else mode
    delta = out[0]
    jw = out[1:m + 1]
    locked = out[m + 1]
    w_inv = out[m + 2]
    matrices = np.empty((3, m, m))
    vectors = np.empty((6, m))
    x = vectors[4]
    joints = np.empty((2, n))
    offset = joints[0]
    for k in range(n):
        w_inv[k] = 1.0 / weights[k] if use_weights else 1.0
        locked[k] = 0.0
        offset[k] = rest[k] - theta[k] if use_pull else 0.0
    ok, damping = _coefficients(jacobian, delta_r, w_inv, offset, use_pull, kdt, rule, epsilon,
                                threshold, jw, x, matrices, vectors)
    if not ok:
        return REFUSED, 0.0
    _delta(jw, x, offset, use_pull, kdt, delta)
    if not (use_limits and _lock_outside(theta, delta, lower, upper, locked)):
        return SOLVED, damping
    stop = joints[1]
    remaining = vectors[5]
    _stop_at_limits(jacobian, delta_r, theta, delta, lower, upper, locked, stop, remaining)
    for k in range(n):
        if locked[k] != 0.0:
            w_inv[k] = 0.0
            offset[k] = 0.0
    ok, damping = _coefficients(jacobian, remaining, w_inv, offset, use_pull, kdt, rule,
                                epsilon, threshold, jw, x, matrices, vectors)
    if not ok:
        return REFUSED, 0.0
    _delta(jw, x, offset, use_pull, kdt, delta)
    for k in range(n):
        delta[k] = min(max(theta[k] + (delta[k] + stop[k]), lower[k]), upper[k]) - theta[k]
    return SOLVED_LOCKED, damping


_STEP_ARGUMENTS = ('float64[:], float64[:], float64, int64, float64, float64, float64[:], '
                   'float64[:], float64[:, ::1]')


@compiled('Tuple((int64, float64))(float64[:, :], float64[:], float64[:], ' + _STEP_ARGUMENTS
          + ')')
def solve_fast(jacobian, delta_r, theta, weights, rest, kdt, mode, epsilon, threshold, lower,
               upper, out):
    """One step by the Cholesky path into ``out``; returns ``(status, λ)``.

    ``weights`` is W (empty: W = I); ``rest`` θ_rest (empty: no pullback), the pull being
    kdt·(θ_rest − θ) with kdt = k_pb Δt; ``mode`` one of CONSTANT, MANIPULABILITY,
    SINGULAR_VALUE (constant where ``threshold`` ≤ 0); ``lower``/``upper`` the limits (empty:
    none). ``status`` is :data:`SOLVED`, :data:`SOLVED_LOCKED`, :data:`REFUSED` or
    :data:`INVALID` (then ``out`` is meaningless).
    """
    m, n = jacobian.shape
    if not _shapes_fit(m, n, theta, weights, rest, lower, upper, out) or delta_r.shape[0] != m:
        return INVALID, 0.0
    return _solve(jacobian, delta_r, theta, weights, rest, kdt, mode, epsilon, threshold, lower,
                  upper, out)


@helper(inline=True)
def _rows_dot(a, i, b, j):
    """Row i of ``a`` times row j of ``b`` (the first three columns)."""
    return a[i, 0] * b[j, 0] + a[i, 1] * b[j, 1] + a[i, 2] * b[j, 2]


@helper
def _rotation_error(target, pose, out):
    """out[0:3] = log(R* Rᵀ), the rotation vector [rad] from the pose's rotation R to R*."""
    e00, e01, e02 = _rows_dot(target, 0, pose, 0), _rows_dot(target, 0, pose, 1), _rows_dot(
        target, 0, pose, 2)
    e10, e11, e12 = _rows_dot(target, 1, pose, 0), _rows_dot(target, 1, pose, 1), _rows_dot(
        target, 1, pose, 2)
    e20, e21, e22 = _rows_dot(target, 2, pose, 0), _rows_dot(target, 2, pose, 1), _rows_dot(
        target, 2, pose, 2)
    cosine = min(max(0.5 * (e00 + e11 + e22 - 1.0), -1.0), 1.0)
    angle = math.acos(cosine)
    vx, vy, vz = e21 - e12, e02 - e20, e10 - e01   # 2 sin θ · axis
    if angle < 3.0:
        scale = 0.5 + angle * angle / 12.0 if angle < SMALL_ANGLE else (
            0.5 * angle / math.sin(angle))
        out[0], out[1], out[2] = scale * vx, scale * vy, scale * vz
        return
    # Near π, sin θ loses the axis: take it from the symmetric part, (1 − cos θ) a aᵀ (the
    # column of its largest diagonal entry), its sign from the antisymmetric one.
    if e00 >= e11 and e00 >= e22:
        ax, ay, az = e00 - cosine, 0.5 * (e10 + e01), 0.5 * (e20 + e02)
    elif e11 >= e22:
        ax, ay, az = 0.5 * (e01 + e10), e11 - cosine, 0.5 * (e21 + e12)
    else:
        ax, ay, az = 0.5 * (e02 + e20), 0.5 * (e12 + e21), e22 - cosine
    norm = math.sqrt(ax * ax + ay * ay + az * az)
    scale = angle / norm if ax * vx + ay * vy + az * vz >= 0.0 else -angle / norm
    out[0], out[1], out[2] = scale * ax, scale * ay, scale * az


@compiled('Tuple((int64, float64))(float64[:, ::1], float64[:], float64[:], float64[:, :], '
          'float64[:, ::1], float64[::1], float64[:, ::1])')
def solve_toward(chain, theta, position, rotation, joints, settings, out):
    """One step from θ toward the hand pose (``position``, ``rotation``) into ``out``.

    The tip pose and Jacobian come from the chain table (:mod:`.chain`) at ``theta``; Δr is
    the position error, and where ``rotation`` is (3, 3), not empty, the rotation error
    log(R* Rᵀ) too (6 rows). The settings come packed, for a caller that makes many steps
    with the same ones (seven arguments where :func:`solve_fast` has twelve): ``joints``
    (4, n) holds W, θ_rest and the lower and upper limits, ``settings`` (7,) holds kdt, the
    damping mode, ε, the threshold, and 1.0 or 0.0 for "W used", "pullback on" and "limits
    used". The result as for :func:`solve_fast`.
    """
    n = theta.shape[0]
    rows = 6 if rotation.shape[0] > 0 else 3
    if (joints.shape[0] != 4 or joints.shape[1] != n or settings.shape[0] != 7
            or not _fits(chain, n) or position.shape[0] != 3
            or (rows == 6 and (rotation.shape[0] != 3 or rotation.shape[1] != 3))
            or out.shape[0] != rows + 3 or out.shape[1] != n):
        return INVALID, 0.0
    weights = joints[0] if settings[4] != 0.0 else joints[0, :0]
    rest = joints[1] if settings[5] != 0.0 else joints[1, :0]
    lower = joints[2] if settings[6] != 0.0 else joints[2, :0]
    upper = joints[3] if settings[6] != 0.0 else joints[3, :0]
    kinematics = np.empty(6 * n + 18)   # J (6, n), Δr (6), the pose (4, 3)
    jacobian = kinematics[:6 * n].reshape((6, n))
    delta_r = kinematics[6 * n:6 * n + 6]
    pose = kinematics[6 * n + 6:].reshape((4, 3))
    _tip_kinematics(chain, theta, pose, jacobian)
    for i in range(3):
        delta_r[i] = position[i] - pose[3, i]
    if rows == 6:
        _rotation_error(rotation, pose, delta_r[3:])
    return _solve(jacobian[:rows], delta_r[:rows], theta, weights, rest, settings[0],
                  int(settings[1]), settings[2], settings[3], lower, upper, out)


# -- where the fast path refuses: the SVD form, by one-sided Jacobi ---------------------------

@helper
def _jacobi_svd(a, v, sigma):
    """JD = U Σ Vᵀ by one-sided Jacobi, from ``a`` = JD (m×n), in place.

    The columns of ``a`` are turned, two at a time, until they are orthogonal: then column i
    is σ_i u_i (n − m of them about zero when n > m), ``v`` (n×n) holds the same turns applied
    to I (column i: v_i, a right singular vector) and ``sigma`` (n) the column norms σ_i,
    unsorted. V is a product of rotations, so orthogonal to rounding however small a σ_i: the
    null-space projector needs its v_i exactly where σ_i is small (a singularity), and a
    v_i = (JD)ᵀ u_i / σ_i would have lost κ(JD) of its digits there.
    """
    m, n = a.shape
    total = 0.0
    for i in range(n):
        for j in range(n):
            v[i, j] = 1.0 if i == j else 0.0
        for k in range(m):
            total += a[k, i] * a[k, i]
    # A column this short is rounding (JD's n − m null columns): turning it would never end.
    negligible = JACOBI_NEGLIGIBLE * JACOBI_NEGLIGIBLE * total
    for _ in range(JACOBI_SWEEPS):
        turned = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for k in range(m):
                    alpha += a[k, p] * a[k, p]
                    beta += a[k, q] * a[k, q]
                    gamma += a[k, p] * a[k, q]
                if (not abs(gamma) > JACOBI_TOLERANCE * math.sqrt(alpha * beta)
                        or not min(alpha, beta) > negligible):
                    continue
                turned = True
                difference = beta - alpha
                if abs(difference) > 1e150 * abs(gamma):   # ζ² would overflow: t ≈ 1/(2ζ)
                    t = gamma / difference
                else:
                    zeta = difference / (2.0 * gamma)
                    t = math.copysign(1.0, zeta) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for k in range(m):
                    x = a[k, p]
                    y = a[k, q]
                    a[k, p] = c * x - s * y
                    a[k, q] = s * x + c * y
                for k in range(n):
                    x = v[k, p]
                    y = v[k, q]
                    v[k, p] = c * x - s * y
                    v[k, q] = s * x + c * y
        if not turned:
            break
    for i in range(n):
        total = 0.0
        for k in range(m):
            total += a[k, i] * a[k, i]
        sigma[i] = math.sqrt(total)


@helper
def _svd_solve(jacobian, r, scale, pull, mode, epsilon, threshold, a, v, sigma, order, y):
    """The weighted, damped step with pullback, as the reference form's ``solve_weighted``.

    D = ``scale`` (0: locked), the pull p in joint space; fills ``y`` with Δθ and returns
    ``(λ, σ_min, w, posed)`` of JD, ``posed`` False where neither λ nor σ_min is above
    σ_max / :data:`SVD_CONDITION_LIMIT`. Scratch: ``a`` (m×n), ``v`` (n×n), ``sigma`` and
    ``order`` (n).
    """
    m, n = jacobian.shape
    for i in range(m):
        for k in range(n):
            a[i, k] = jacobian[i, k] * scale[k]
    _jacobi_svd(a, v, sigma)
    # σ largest first (a selection sort of n ≤ a dozen); the first min(m, n) are JD's.
    for i in range(n):
        order[i] = i
    for i in range(n):
        best = i
        for j in range(i + 1, n):
            if sigma[order[j]] > sigma[order[best]]:
                best = j
        order[i], order[best] = order[best], order[i]
    count = min(m, n)
    largest = sigma[order[0]]
    smallest = sigma[order[count - 1]]
    w = 1.0
    for i in range(count):
        w *= sigma[order[i]]
    if mode == CONSTANT or threshold <= 0.0:
        damping = epsilon
    elif mode == MANIPULABILITY:
        damping = epsilon * (1.0 - w / threshold) if w < threshold else 0.0
    elif smallest >= threshold:
        damping = 0.0
    else:
        damping = epsilon * math.sqrt(1.0 - (smallest / threshold) ** 2)
    # In D⁻¹ units: Σ v_i (a_iᵀ Δr)/(σ_i² + λ²) (a_i = σ_i u_i), plus the pull less its part
    # in the row space (the v_i with σ_i above the rank tolerance).
    for k in range(n):
        y[k] = pull[k] / scale[k] if scale[k] > 0.0 else 0.0
    rank_floor = RANK_TOLERANCE * max(1.0, largest)
    for j in range(count):
        i = order[j]
        if sigma[i] > rank_floor:
            along = 0.0
            for k in range(n):
                along += v[k, i] * y[k]
            for k in range(n):
                y[k] -= along * v[k, i]
    for j in range(count):
        i = order[j]
        denominator = sigma[i] * sigma[i] + damping * damping
        if not denominator > 0.0:
            continue
        along = 0.0
        for row in range(m):
            along += a[row, i] * r[row]
        along /= denominator
        for k in range(n):
            y[k] += along * v[k, i]
    for k in range(n):
        y[k] *= scale[k]
    # Undamped at a singularity, Δθ is rounding over σ_min: the caller is told to take the
    # reference form, whose rounding it has always had there.
    posed = max(damping, smallest) * SVD_CONDITION_LIMIT >= largest
    return damping, smallest, w, posed


@compiled('Tuple((int64, float64, float64, float64))(float64[:, :], float64[:], float64[:], '
          + _STEP_ARGUMENTS + ')')
def solve_svd(jacobian, delta_r, theta, weights, rest, kdt, mode, epsilon, threshold, lower,
              upper, out):
    """The step of :func:`solve_fast` by the SVD form, where that refuses (a singularity).

    The arguments are :func:`solve_fast`'s; fills Δθ (row 0 of ``out``) and 1.0 for each
    locked joint (row m + 1), and returns ``(status, λ, σ_min, w)``: the diagnostics of JD
    come with it. The same step as
    :func:`~trajectory_ik.core.differential_ik.reference_step` (to about 1e-12), without
    NumPy's SVD and the Python around it: out of reach, where the fast path refuses every
    tick, that was half the tick. Non-finite inputs: :data:`INVALID` (the reference form
    says what is wrong); undamped at a singularity: :data:`REFUSED`.
    """
    m, n = jacobian.shape
    if not _shapes_fit(m, n, theta, weights, rest, lower, upper, out) or delta_r.shape[0] != m:
        return INVALID, 0.0, 0.0, 0.0
    for i in range(m):
        if not math.isfinite(delta_r[i]):
            return INVALID, 0.0, 0.0, 0.0
        for k in range(n):
            if not math.isfinite(jacobian[i, k]):
                return INVALID, 0.0, 0.0, 0.0
    use_pull = rest.shape[0] > 0
    joints = np.empty((4, n))
    scale = joints[0]
    pull = joints[1]
    stop = joints[2]
    delta = out[0]
    locked = out[m + 1]
    for k in range(n):
        scale[k] = 1.0 / math.sqrt(weights[k]) if weights.shape[0] > 0 else 1.0
        pull[k] = kdt * (rest[k] - theta[k]) if use_pull else 0.0
        locked[k] = 0.0
    a = np.empty((m, n))
    v = np.empty((n, n))
    sigma = np.empty(n)
    order = np.empty(n, dtype=np.int64)
    damping, smallest, w, posed = _svd_solve(jacobian, delta_r, scale, pull, mode, epsilon,
                                             threshold, a, v, sigma, order, delta)
    if not posed:
        return REFUSED, 0.0, 0.0, 0.0
    if not (lower.shape[0] > 0 and _lock_outside(theta, delta, lower, upper, locked)):
        return SOLVED, damping, smallest, w
    remaining = np.empty(m)
    _stop_at_limits(jacobian, delta_r, theta, delta, lower, upper, locked, stop, remaining)
    for k in range(n):
        if locked[k] != 0.0:
            scale[k] = 0.0
    damping, smallest, w, posed = _svd_solve(jacobian, remaining, scale, pull, mode, epsilon,
                                             threshold, a, v, sigma, order, delta)
    if not posed:
        return REFUSED, 0.0, 0.0, 0.0
    for k in range(n):
        delta[k] = min(max(theta[k] + (delta[k] + stop[k]), lower[k]), upper[k]) - theta[k]
    return SOLVED_LOCKED, damping, smallest, w
