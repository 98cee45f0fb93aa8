"""The constrained IK step's small QP, solved exactly by an active-set method (compiled).

The problem is

    minimise ½ (x − x*)ᵀ M (x − x*)   subject to   A x ≥ b,   lo ≤ x ≤ hi,

with M symmetric positive definite (n ≤ a dozen joints, a few dozen constraints). With
M = L Lᵀ and z = Lᵀ (x − x*) it becomes a least-distance problem, minimise ‖z‖ subject to
G z ≥ h (G = C L⁻ᵀ, h = d − C x* for all rows C x ≥ d), which Lawson and Hanson (Solving Least
Squares Problems, ch. 23) solve through one non-negative least-squares problem on its dual:
u ≥ 0 minimising ‖[Gᵀ; hᵀ] u − e_{n+1}‖, then z = −r_{1..n} / r_{n+1} from the residual r.
NNLS is an active-set method that ends in finitely many steps at the exact optimum (up to
rounding); a zero residual means the constraints cannot all hold.

Plain loops and small NumPy calls that Numba compiles (:mod:`.jit`); without Numba the same code
runs as Python, slower.
"""
from __future__ import annotations

import numpy as np

from trajectory_ik.core.kernels.jit import compiled
from trajectory_ik.core.kernels.jit import helper

SOLVED = 0
INFEASIBLE = 1
FAILED = 2       # did not converge, or the result misses a constraint (rounding)
# A constraint row (normalised) may be missed by this much and still count as met.
FEASIBILITY_TOLERANCE = 1e-9


@helper
def _nnls(e, f, u, max_iterations):
    """The u ≥ 0 minimising ‖e u − f‖ (Lawson–Hanson); returns whether it converged."""
    rows, columns = e.shape
    passive = np.zeros(columns, dtype=np.bool_)
    blocked = np.zeros(columns, dtype=np.bool_)
    for j in range(columns):
        u[j] = 0.0
    residual = f.copy()
    for _ in range(max_iterations):
        gradient = e.T @ residual
        best = -1
        largest = 1e-13
        for j in range(columns):
            if not passive[j] and not blocked[j] and gradient[j] > largest:
                best = j
                largest = gradient[j]
        if best < 0:
            return True
        passive[best] = True
        first = True
        while True:
            count = 0
            for j in range(columns):
                if passive[j]:
                    count += 1
            index = np.empty(count, dtype=np.int64)
            sub = np.empty((rows, count))
            k = 0
            for j in range(columns):
                if passive[j]:
                    index[k] = j
                    for i in range(rows):
                        sub[i, k] = e[i, j]
                    k += 1
            s = np.linalg.lstsq(sub, f)[0]
            if first:
                first = False
                entered = 0
                for k in range(count):
                    if index[k] == best:
                        entered = k
                if s[entered] <= 0.0:
                    # Rounding: the column chosen cannot enter after all; try the next one.
                    passive[best] = False
                    blocked[best] = True
                    break
            smallest = np.inf
            for k in range(count):
                if s[k] > 0.0:
                    continue
                j = index[k]
                step = u[j] / (u[j] - s[k])
                if step < smallest:
                    smallest = step
            if smallest == np.inf:
                for j in range(columns):
                    u[j] = 0.0
                for k in range(count):
                    u[index[k]] = s[k]
                for j in range(columns):
                    blocked[j] = False
                break
            for k in range(count):
                j = index[k]
                u[j] += smallest * (s[k] - u[j])
                if u[j] <= 1e-15:
                    u[j] = 0.0
                    passive[j] = False
        residual = f - e @ u
    return False


@compiled('int64(float64[:, :], float64[:], float64[:, :], float64[:], float64[:], float64[:], '
          'float64[:])')
def constrained_step(m_matrix, x_star, a_rows, b, lo, hi, out):
    """The x minimising ½ (x − x*)ᵀ M (x − x*) with A x ≥ b and lo ≤ x ≤ hi, into ``out``.

    Infinite bounds are left out. Returns :data:`SOLVED`, :data:`INFEASIBLE` (``out`` is then
    x*) or :data:`FAILED`.
    """
    n = x_star.shape[0]
    lower = np.linalg.cholesky(m_matrix)
    back = np.linalg.inv(lower).T                       # L⁻ᵀ: x = x* + L⁻ᵀ z
    total = a_rows.shape[0]
    for k in range(n):
        if lo[k] > -np.inf:
            total += 1
        if hi[k] < np.inf:
            total += 1
    e = np.empty((n + 1, total))        # column j: (g_j, h_j), normalised
    g_rows = np.empty((total, n))
    h = np.empty(total)
    row = 0
    for i in range(a_rows.shape[0]):
        g_rows[row] = a_rows[i] @ back
        h[row] = b[i] - a_rows[i] @ x_star
        row += 1
    for k in range(n):
        if lo[k] > -np.inf:
            g_rows[row] = back[k]
            h[row] = lo[k] - x_star[k]
            row += 1
        if hi[k] < np.inf:
            g_rows[row] = -back[k]
            h[row] = x_star[k] - hi[k]
            row += 1
    for j in range(total):
        norm = np.sqrt(g_rows[j] @ g_rows[j])
        if norm < 1e-300:
            # A row that no x changes: met by every x, or by none.
            if h[j] > 0.0:
                out[:] = x_star
                return INFEASIBLE
            h[j] = 0.0
            for i in range(n + 1):
                e[i, j] = 0.0
            continue
        for i in range(n):
            e[i, j] = g_rows[j, i] / norm
        e[n, j] = h[j] / norm
        h[j] = h[j] / norm
        g_rows[j] = g_rows[j] / norm
    f = np.zeros(n + 1)
    f[n] = 1.0
    u = np.empty(total)
    if not _nnls(e, f, u, 3 * total + 10):
        out[:] = x_star
        return FAILED
    residual = e @ u - f
    if -residual[n] < 1e-12:
        out[:] = x_star
        return INFEASIBLE
    z = -residual[:n] / residual[n]
    for j in range(total):
        if g_rows[j] @ z < h[j] - FEASIBILITY_TOLERANCE:
            out[:] = x_star
            return FAILED
    out[:] = x_star + back @ z
    return SOLVED
