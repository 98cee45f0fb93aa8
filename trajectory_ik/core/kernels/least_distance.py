"""The constrained IK step's small QP, solved exactly by an active-set method (compiled).

The problem is

    minimise ½ (x − x*)ᵀ M (x − x*)   subject to   A x ≥ b,   lo ≤ x ≤ hi,

with M symmetric positive definite (n ≤ a dozen joints, a few dozen constraints). With
M = L Lᵀ and z = Lᵀ (x − x*) it becomes a least-distance problem, minimise ‖z‖ subject to
G z ≥ h (G = C L⁻ᵀ, h = d − C x* for all rows C x ≥ d), which Lawson and Hanson (Solving Least
Squares Problems, ch. 23) solve through one non-negative least-squares problem on its dual:
u ≥ 0 minimising ‖[Gᵀ; hᵀ] u − e_{n+1}‖, then z = −r_{1..n} / r_{n+1} from the residual r.
NNLS is an active-set method that ends in finitely many steps at the exact optimum (up to
rounding); a zero residual means the constraints cannot all hold. Its least-squares
subproblems are solved by Householder QR.

Plain loops over small arrays, which Numba compiles (:mod:`.jit`): no LAPACK call, no
allocation in the inner loops. Without Numba the same code runs as Python, much slower.
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.kernels.ik_step import _cholesky
from trajectory_ik.core.kernels.ik_step import _invert_lower
from trajectory_ik.core.kernels.jit import compiled
from trajectory_ik.core.kernels.jit import helper

SOLVED = 0
INFEASIBLE = 1
FAILED = 2       # M not positive definite, no convergence, or a constraint missed (rounding)
# A constraint row (normalised) may be missed by this much and still count as met.
FEASIBILITY_TOLERANCE = 1e-9
# Rows shorter than this are taken as zero (no joint changes them): met by every x or none.
ZERO_ROW = 1e-12


@helper
def _least_squares(e, passive, f, work, vector, s):
    """The s minimising ‖e_P s − f‖ over the passive columns P (others 0), by Householder QR.

    Columns that are (numerically) dependent on earlier ones get 0. ``work`` (rows ×
    columns) and ``vector`` (rows) are scratch space.
    """
    rows, columns = e.shape
    count = 0
    for j in range(columns):
        s[j] = 0.0
        if passive[j]:
            for i in range(rows):
                work[i, count] = e[i, j]
            count += 1
    for i in range(rows):
        vector[i] = f[i]
    rank = min(count, rows)
    for k in range(rank):
        norm = 0.0
        for i in range(k, rows):
            norm += work[i, k] * work[i, k]
        norm = math.sqrt(norm)
        if norm < 1e-14:
            continue
        alpha = -norm if work[k, k] > 0.0 else norm
        # v = x − α e_k, stored in place of the column (v_k apart), β = 2/(vᵀv).
        vk = work[k, k] - alpha
        vnorm = vk * vk
        for i in range(k + 1, rows):
            vnorm += work[i, k] * work[i, k]
        if vnorm == 0.0:
            continue
        beta = 2.0 / vnorm
        for j in range(k + 1, count):
            dot = vk * work[k, j]
            for i in range(k + 1, rows):
                dot += work[i, k] * work[i, j]
            dot *= beta
            work[k, j] -= dot * vk
            for i in range(k + 1, rows):
                work[i, j] -= dot * work[i, k]
        dot = vk * vector[k]
        for i in range(k + 1, rows):
            dot += work[i, k] * vector[i]
        dot *= beta
        vector[k] -= dot * vk
        for i in range(k + 1, rows):
            vector[i] -= dot * work[i, k]
        work[k, k] = alpha
    # Back substitution on R (rank × count); the solution goes to the passive columns.
    solution = np.zeros(count)
    for k in range(rank - 1, -1, -1):
        if abs(work[k, k]) < 1e-12:
            continue
        value = vector[k]
        for j in range(k + 1, rank):
            value -= work[k, j] * solution[j]
        solution[k] = value / work[k, k]
    count = 0
    for j in range(columns):
        if passive[j]:
            s[j] = solution[count]
            count += 1


@helper
def _nnls(e, f, u, max_iterations):
    """The u ≥ 0 minimising ‖e u − f‖ (Lawson–Hanson); returns whether it converged."""
    rows, columns = e.shape
    passive = np.zeros(columns, dtype=np.bool_)
    blocked = np.zeros(columns, dtype=np.bool_)
    work = np.empty((rows, columns))
    vector = np.empty(rows)
    s = np.empty(columns)
    residual = np.empty(rows)
    for j in range(columns):
        u[j] = 0.0
    for i in range(rows):
        residual[i] = f[i]
    for _ in range(max_iterations):
        best = -1
        largest = 1e-13
        for j in range(columns):
            if passive[j] or blocked[j]:
                continue
            gradient = 0.0
            for i in range(rows):
                gradient += e[i, j] * residual[i]
            if gradient > largest:
                best = j
                largest = gradient
        if best < 0:
            return True
        passive[best] = True
        first = True
        while True:
            _least_squares(e, passive, f, work, vector, s)
            if first:
                first = False
                if s[best] <= 0.0:
                    # Rounding: the column chosen cannot enter after all; try the next one.
                    passive[best] = False
                    blocked[best] = True
                    break
            smallest = np.inf
            for j in range(columns):
                if passive[j] and s[j] <= 0.0:
                    step = u[j] / (u[j] - s[j])
                    if step < smallest:
                        smallest = step
            if smallest == np.inf:
                for j in range(columns):
                    u[j] = s[j]
                    blocked[j] = False
                break
            for j in range(columns):
                if passive[j]:
                    u[j] += smallest * (s[j] - u[j])
                    if u[j] <= 1e-15:
                        u[j] = 0.0
                        passive[j] = False
        for i in range(rows):
            value = f[i]
            for j in range(columns):
                value -= e[i, j] * u[j]
            residual[i] = value
    return False


@helper
def _back_transform(m_matrix, back):
    """L⁻ᵀ of the Cholesky factor L of M into ``back``; False if M is not positive definite."""
    n = m_matrix.shape[0]
    lower = np.empty((n, n))
    inverse = np.zeros((n, n))
    diagonal = np.empty(n)
    if not _cholesky(m_matrix, 0.0, lower, diagonal):
        return False
    _invert_lower(lower, diagonal, inverse)   # X = L⁻¹, then back = Xᵀ
    for i in range(n):
        for j in range(n):
            back[i, j] = inverse[j, i]
    return True


@helper
def solve(m_matrix, x_star, a_rows, b, lo, hi, out):
    """:func:`constrained_step`, for other compiled kernels to call."""
    n = x_star.shape[0]
    for i in range(n):
        out[i] = x_star[i]
    back = np.empty((n, n))                  # L⁻ᵀ: x = x* + L⁻ᵀ z
    if not _back_transform(m_matrix, back):
        return FAILED
    total = a_rows.shape[0]
    for k in range(n):
        if lo[k] > -np.inf:
            total += 1
        if hi[k] < np.inf:
            total += 1
    g = np.empty((total, n))                 # the rows G z ≥ h, normalised
    h = np.empty(total)
    row = 0
    for i in range(a_rows.shape[0]):
        value = b[i]
        for k in range(n):
            value -= a_rows[i, k] * x_star[k]
            acc = 0.0
            for j in range(k + 1):           # (A L⁻ᵀ)_ik = Σ_j a_ij back_jk, back upper
                acc += a_rows[i, j] * back[j, k]
            g[row, k] = acc
        h[row] = value
        row += 1
    for k in range(n):
        if lo[k] > -np.inf:
            for j in range(n):
                g[row, j] = back[k, j]
            h[row] = lo[k] - x_star[k]
            row += 1
        if hi[k] < np.inf:
            for j in range(n):
                g[row, j] = -back[k, j]
            h[row] = x_star[k] - hi[k]
            row += 1
    e = np.zeros((n + 1, total))             # column j: (g_j, h_j)
    for j in range(total):
        norm = 0.0
        for k in range(n):
            norm += g[j, k] * g[j, k]
        norm = math.sqrt(norm)
        if norm < ZERO_ROW:
            # A row that no x changes: met by every x, or by none.
            if h[j] > FEASIBILITY_TOLERANCE:
                return INFEASIBLE
            h[j] = 0.0
            continue
        for k in range(n):
            g[j, k] /= norm
            e[k, j] = g[j, k]
        h[j] /= norm
        e[n, j] = h[j]
    f = np.zeros(n + 1)
    f[n] = 1.0
    u = np.empty(total)
    if not _nnls(e, f, u, 3 * total + 10):
        return FAILED
    residual = np.empty(n + 1)
    for i in range(n + 1):
        value = -f[i]
        for j in range(total):
            value += e[i, j] * u[j]
        residual[i] = value
    if -residual[n] < 1e-12:
        return INFEASIBLE
    z = np.empty(n)
    for k in range(n):
        z[k] = -residual[k] / residual[n]
    for j in range(total):
        value = 0.0
        for k in range(n):
            value += g[j, k] * z[k]
        if value < h[j] - FEASIBILITY_TOLERANCE:
            return FAILED
    for i in range(n):
        value = x_star[i]
        for k in range(i, n):
            value += back[i, k] * z[k]
        out[i] = value
    return SOLVED


@compiled('int64(float64[:, ::1], float64[::1], float64[:, ::1], float64[::1], float64[::1], '
          'float64[::1], float64[::1])')
def constrained_step(m_matrix, x_star, a_rows, b, lo, hi, out):
    """The x minimising ½ (x − x*)ᵀ M (x − x*) with A x ≥ b and lo ≤ x ≤ hi, into ``out``.

    Every array C-contiguous. Infinite bounds are left out. Returns :data:`SOLVED`,
    :data:`INFEASIBLE` (``out`` is then x*) or :data:`FAILED` (likewise).
    """
    return solve(m_matrix, x_star, a_rows, b, lo, hi, out)
