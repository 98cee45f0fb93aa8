"""The per-tick arithmetic of collision avoidance, compiled where Numba is installed (:mod:`.jit`).

:func:`broad_phase` places every body's bounding capsule from its joint's pose and keeps the
pairs whose capsules come within reach of each other; :func:`distance_rows` turns a pair's witness
points and normal into the row J_d of d' = J_d θ'. Both are a handful of loops over bodies,
pairs and joints: compiled, one call costs about a microsecond.

Units: metres; poses are 4×4 homogeneous matrices in ``base_frame``.
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.kernels.jit import compiled
from trajectory_ik.core.kernels.jit import helper


@helper
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@helper
def segment_distance(p, q, r, t):
    """Distance between the segments p→q and r→t (Ericson, Real-Time Collision Detection)."""
    d1x, d1y, d1z = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    d2x, d2y, d2z = t[0] - r[0], t[1] - r[1], t[2] - r[2]
    rx, ry, rz = p[0] - r[0], p[1] - r[1], p[2] - r[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if a <= 1e-18 and e <= 1e-18:
        u, v = 0.0, 0.0
    elif a <= 1e-18:
        u, v = 0.0, _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= 1e-18:
            u, v = _clamp01(-c / a), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denominator = a * e - b * b
            u = _clamp01((b * f - c * e) / denominator) if denominator > 0.0 else 0.0
            v = (b * u + f) / e
            if v < 0.0:
                u, v = _clamp01(-c / a), 0.0
            elif v > 1.0:
                u, v = _clamp01((b - c) / a), 1.0
    dx = rx + d1x * u - d2x * v
    dy = ry + d1y * u - d2y * v
    dz = rz + d1z * u - d2z * v
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@compiled('int64(float64[:, :, :], int64[:], float64[:, :], float64[:, :], float64[:], '
          'int64[:], int64[:], float64, float64[:], float64[:, :], float64[:], float64[:, :], '
          'int64[:], float64[:])')
def broad_phase(joint_poses, body_joint, segment_start, segment_end, body_radius, pair_a,
                pair_b, reach, theta, known_theta, known_distance, levers, candidates, gaps):
    """The pairs that may be within ``reach``: by their bounding capsules, and by memory.

    A pair whose exact distance d was known at joint angles θ' is at least
    d − Σ_j levers_j·|θ_j − θ'_j| apart now (its distance changes by at most levers_j per
    radian or metre of joint j): while that stays beyond ``reach``, it is no candidate.

    Args:
        joint_poses: the pose of every Pinocchio joint (joint 0: the base) (J×4×4).
        body_joint: the joint each body rides on (B,).
        segment_start: one end of each body's capsule axis, in its joint's frame [m] (B×3).
        segment_end: the other end [m] (B×3).
        body_radius: each capsule's radius [m] (B,).
        pair_a: the first body of each pair to check (P,).
        pair_b: the second body of each pair (P,).
        reach: the distance [m] within which a pair is a candidate.
        theta: the joint angles now [rad] (n,).
        known_theta: per pair, the joint angles its distance was last known at (P×n).
        known_distance: per pair, that distance [m] (−inf: none known) (P,).
        levers: per pair and joint, how fast its distance can change [m per rad] (P×n).
        candidates: receives the indices of the candidate pairs, in order (P,).
        gaps: receives every pair's lower bound of its distance [m] (P,).

    Returns:
        How many candidates were written.
    """
    bodies = body_joint.shape[0]
    ends = np.empty((bodies, 2, 3))
    for b in range(bodies):
        pose = joint_poses[body_joint[b]]
        for i in range(3):
            ends[b, 0, i] = (pose[i, 0] * segment_start[b, 0] + pose[i, 1] * segment_start[b, 1]
                             + pose[i, 2] * segment_start[b, 2] + pose[i, 3])
            ends[b, 1, i] = (pose[i, 0] * segment_end[b, 0] + pose[i, 1] * segment_end[b, 1]
                             + pose[i, 2] * segment_end[b, 2] + pose[i, 3])
    count = 0
    for k in range(pair_a.shape[0]):
        a = pair_a[k]
        b = pair_b[k]
        gap = segment_distance(ends[a, 0], ends[a, 1], ends[b, 0], ends[b, 1]) \
            - body_radius[a] - body_radius[b]
        if known_distance[k] > gap:
            moved = 0.0
            for j in range(theta.shape[0]):
                moved += levers[k, j] * abs(theta[j] - known_theta[k, j])
            remembered = known_distance[k] - moved
            if remembered > gap:
                gap = remembered
        gaps[k] = gap
        if gap < reach:
            candidates[count] = k
            count += 1
    return count


@compiled('void(float64[:, :], int64[:], int64[:], float64[:, :], float64[:, :], float64[:, :], '
          'boolean[:, :], int64[:], float64[:, :])')
def distance_rows(jacobian, joint_a, joint_b, points_a, points_b, normals, supports, column,
                  rows):
    """The rows J_d = nᵀ (J_b(p_b) − J_a(p_a)) of the pairs' distance rates d' = J_d θ'.

    n is the unit normal from body a's witness point p_a to body b's p_b (so d = n·(p_b − p_a));
    J(p) is the Jacobian of the material point at p of the body: Σ over the joints carrying it
    of v_k + ω_k × p, with (v_k, ω_k) joint k's column of Pinocchio's WORLD-frame joint
    Jacobian.

    Args:
        jacobian: Pinocchio's joint Jacobian ``data.J`` (6×nv), WORLD frame.
        joint_a: the joint each pair's body a rides on (K,).
        joint_b: the joint each pair's body b rides on (K,).
        points_a: the witness points on the bodies a [m] (K×3).
        points_b: the witness points on the bodies b [m] (K×3).
        normals: the unit normals (K×3).
        supports: supports[j, v]: whether velocity v moves joint j (J×nv).
        column: the command-order column of each velocity index, −1 for one not commanded
            (nv,).
        rows: receives the K rows, command order (K×n).
    """
    for i in range(rows.shape[0]):
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        pa = points_a[i]
        pb = points_b[i]
        # ω·(p × n) is n·(ω × p): the angular part of n·v(p).
        ma0 = pa[1] * n2 - pa[2] * n1
        ma1 = pa[2] * n0 - pa[0] * n2
        ma2 = pa[0] * n1 - pa[1] * n0
        mb0 = pb[1] * n2 - pb[2] * n1
        mb1 = pb[2] * n0 - pb[0] * n2
        mb2 = pb[0] * n1 - pb[1] * n0
        for k in range(rows.shape[1]):
            rows[i, k] = 0.0
        for v in range(jacobian.shape[1]):
            linear = n0 * jacobian[0, v] + n1 * jacobian[1, v] + n2 * jacobian[2, v]
            value = 0.0
            if supports[joint_b[i], v]:
                value += linear + mb0 * jacobian[3, v] + mb1 * jacobian[4, v] \
                    + mb2 * jacobian[5, v]
            if supports[joint_a[i], v]:
                value -= linear + ma0 * jacobian[3, v] + ma1 * jacobian[4, v] \
                    + ma2 * jacobian[5, v]
            if column[v] >= 0:   # a joint the controller commands
                rows[i, column[v]] = value
