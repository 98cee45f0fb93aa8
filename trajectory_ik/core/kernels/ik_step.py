"""The IK step's fast path compiled to machine code with Numba (optional).

:func:`solve_fast` is the Cholesky path of :mod:`trajectory_ik.core.differential_ik`, operation for
operation, with clamp-and-resolve included, in one compiled call: a whole step costs about 3 µs
from Python on a 7-DOF arm, against about 8 µs (3-D) and 13 µs (6-D) for the same arithmetic in
NumPy and straight-line Python. The
math and its refusals are the same as the Python path's (same factorisations, same condition
bound κ ≤ tr G · tr G⁻¹ ≤ FAST_CONDITION_LIMIT, same damping rules); where it refuses, the caller
takes the SVD form.

Numba is optional (:mod:`.jit`): without it, :mod:`differential_ik` uses its own
Python path rather than these loops uncompiled, which would be slower than that.

:func:`solve_fast` takes C-contiguous float64 arrays only (anything else raises TypeError) and
checks their shapes itself.
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.kernels.jit import compiled
from trajectory_ik.core.kernels.jit import helper

# The fast path is taken only where κ(G) ≤ tr G · tr G⁻¹ stays below this (see differential_ik).
FAST_CONDITION_LIMIT = 1e4

# Status codes of solve_fast.
SOLVED = 0           # Δθ in the result, no joint locked
SOLVED_LOCKED = 1    # Δθ in the result, some joints locked at a limit
REFUSED = -1         # the fast path cannot vouch for the result: use the SVD form
INVALID = -2         # shapes that do not match: let the Python path deal with them
# Most rows of J the fast path takes (a full 6-D task).
MAX_ROWS = 6


@helper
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


@helper
def _substitute(lower, inverse_diagonal, v, out):
    """Solve (L Lᵀ) out = v by forward and back substitution."""
    m = v.shape[0]
    y = np.empty(m)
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
def _coefficients(jacobian, r, w_inv, offset, use_pull, kdt, mode, epsilon, threshold, jw, x):
    """Find x with Δθ = (J D²)ᵀ x + kdt·offset; fill jw = J D². Returns (ok, λ)."""
    m, n = jacobian.shape
    for i in range(m):
        for k in range(n):
            jw[i, k] = jacobian[i, k] * w_inv[k]
    g = np.empty((m, m))
    for i in range(m):
        for j in range(m):
            total = 0.0
            for k in range(n):
                total += jw[i, k] * jacobian[j, k]
            g[i, j] = total
    lower = np.zeros((m, m))
    inverse_diagonal = np.empty(m)
    trace = 0.0
    for i in range(m):
        trace += g[i, i]
    if not use_pull and mode == 0 and epsilon != 0.0:
        # No pullback and constant λ > 0: only (G + λ²I)⁻¹ Δr is needed.
        shift = epsilon * epsilon
        if (trace + m * shift <= FAST_CONDITION_LIMIT * shift
                and _cholesky(g, shift, lower, inverse_diagonal)):
            _substitute(lower, inverse_diagonal, r, x)
            return True, epsilon
    p = np.zeros(m)
    if use_pull:
        for i in range(m):
            total = 0.0
            for k in range(n):
                total += offset[k] * jacobian[i, k]
            p[i] = total
    if not _cholesky(g, 0.0, lower, inverse_diagonal):
        return False, 0.0
    # X = L⁻¹; tr G⁻¹ = ‖X‖²_F, and κ(G) ≤ tr G · tr G⁻¹.
    inverse = np.zeros((m, m))
    trace_inverse = 0.0
    for i in range(m):
        for j in range(i + 1):
            if i == j:
                inverse[i, i] = inverse_diagonal[i]
            else:
                known = 0.0
                for k in range(j, i):
                    known += lower[i, k] * inverse[k, j]
                inverse[i, j] = -known * inverse_diagonal[i]
            trace_inverse += inverse[i, j] * inverse[i, j]
    if not trace * trace_inverse <= FAST_CONDITION_LIMIT:
        return False, 0.0
    if mode == 0:
        damping = epsilon
    elif mode == 1:
        w = 1.0
        for i in range(m):
            w *= lower[i, i]
        damping = epsilon * (1.0 - w / threshold) if w < threshold else 0.0
    elif trace_inverse * threshold * threshold <= 1.0:
        damping = 0.0   # σ_min² ≥ 1/tr G⁻¹ ≥ σ₀²
    else:
        return False, 0.0   # σ_min may be below σ₀: the exact σ_min is needed
    y = np.empty(m)
    if damping == 0.0:
        # x = G⁻¹ (Δr − kdt·J offset) = Xᵀ X v.
        for i in range(m):
            total = 0.0
            for j in range(i + 1):
                total += inverse[i, j] * (r[j] - kdt * p[j])
            y[i] = total
        for j in range(m):
            total = 0.0
            for i in range(j, m):
                total += inverse[i, j] * y[i]
            x[j] = total
        return True, 0.0
    # x = (G + λ²I)⁻¹ Δr − kdt·G⁻¹ J offset.
    for i in range(m):
        total = 0.0
        for j in range(i + 1):
            total += inverse[i, j] * p[j]
        y[i] = total
    b = np.empty(m)
    for j in range(m):
        total = 0.0
        for i in range(j, m):
            total += inverse[i, j] * y[i]
        b[j] = total
    lower[:, :] = 0.0
    if not _cholesky(g, damping * damping, lower, inverse_diagonal):
        return False, 0.0
    _substitute(lower, inverse_diagonal, r, x)
    for j in range(m):
        x[j] -= kdt * b[j]
    return True, damping


@helper
def _delta(jw, x, offset, use_pull, kdt, out):
    """Set out = (J D²)ᵀ x + kdt·offset."""
    m, n = jw.shape
    for k in range(n):
        total = 0.0
        for i in range(m):
            total += x[i] * jw[i, k]
        out[k] = total + kdt * offset[k] if use_pull else total


@compiled('Tuple((int64, float64))(float64[:, ::1], float64[::1], float64[::1], float64[::1], '
          'float64[::1], boolean, float64, int64, float64, float64, float64[::1], float64[::1], '
          'boolean, float64[:, ::1])')
def solve_fast(jacobian, delta_r, theta, w_inv, rest, use_pull, kdt, mode, epsilon, threshold,
               lower, upper, use_limits, out):
    """One step by the Cholesky path into ``out``; returns ``(status, λ)``.

    ``w_inv`` is D² (1/W); ``rest`` θ_rest (read only when ``use_pull``), the pull being
    kdt·(θ_rest − θ) with kdt = k_pb Δt; ``mode`` 0, 1, 2 for constant, manipulability and
    singular-value damping; ``lower``/``upper`` are read only when ``use_limits``. ``out`` is
    (m + 2, n): it receives Δθ (row 0), J D² with locked columns zeroed (rows 1…m) and 1.0 for
    each locked joint (row m + 1). ``status`` is :data:`SOLVED`, :data:`SOLVED_LOCKED` or
    :data:`REFUSED` or :data:`INVALID` (then ``out`` is meaningless).
    """
    m, n = jacobian.shape
    # Shapes are checked here, where it costs nothing (compiled code has no bounds checks).
    if (m == 0 or m > MAX_ROWS or delta_r.shape[0] != m or theta.shape[0] != n
            or w_inv.shape[0] != n or (use_pull and rest.shape[0] != n)
            or (use_limits and (lower.shape[0] != n or upper.shape[0] != n))
            or out.shape[0] != m + 2 or out.shape[1] != n):
        return INVALID, 0.0
    delta = out[0]
    jw = out[1:m + 1]
    locked = out[m + 1]
    offset = np.empty(n)
    if use_pull:
        for k in range(n):
            offset[k] = rest[k] - theta[k]
    x = np.empty(m)
    ok, damping = _coefficients(jacobian, delta_r, w_inv, offset, use_pull, kdt, mode, epsilon,
                                threshold, jw, x)
    if not ok:
        return REFUSED, 0.0
    _delta(jw, x, offset, use_pull, kdt, delta)
    any_outside = False
    for k in range(n):
        locked[k] = 0.0
        if use_limits:
            target = theta[k] + delta[k]
            if target < lower[k] or target > upper[k]:
                locked[k] = 1.0
                any_outside = True
    if not any_outside:
        return SOLVED, damping
    # Springhead's clamp-and-resolve: lock the joints that would cross a limit just at it, and
    # let the others make up the rest of Δr.
    stop = np.zeros(n)
    w_free = np.empty(n)
    for k in range(n):
        if locked[k] != 0.0:
            target = theta[k] + delta[k]
            stop[k] = min(max(target, lower[k]), upper[k]) - theta[k]
            w_free[k] = 0.0
            offset[k] = 0.0
        else:
            w_free[k] = w_inv[k]
    remaining = np.empty(m)
    for i in range(m):
        total = 0.0
        for k in range(n):
            total += jacobian[i, k] * stop[k]
        remaining[i] = delta_r[i] - total
    ok, damping = _coefficients(jacobian, remaining, w_free, offset, use_pull, kdt, mode,
                                epsilon, threshold, jw, x)
    if not ok:
        return REFUSED, 0.0
    _delta(jw, x, offset, use_pull, kdt, delta)
    for k in range(n):
        delta[k] = min(max(theta[k] + (delta[k] + stop[k]), lower[k]), upper[k]) - theta[k]
    return SOLVED_LOCKED, damping
