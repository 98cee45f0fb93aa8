"""The per-tick arithmetic of collision avoidance, compiled where Numba is installed (:mod:`.jit`).

:func:`broad_phase` places every collision body from its joint's pose and keeps the pairs whose
bounding spheres come within reach of each other; :func:`distance_rows` turns a pair's witness
points and normal into the row J_d of d' = J_d θ'. Both are a handful of loops over bodies,
pairs and joints: compiled, one call costs about a microsecond.

Units: metres; poses are 4×4 homogeneous matrices in ``base_frame``.
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.kernels.jit import compiled


@compiled('int64(float64[:, :, :], int64[:], float64[:, :, :], float64[:, :], float64[:], '
          'int64[:], int64[:], float64, float64[:, :, :], int64[:], float64[:])')
def broad_phase(joint_poses, body_joint, body_placement, body_center, body_radius, pair_a,
                pair_b, reach, body_poses, candidates, gaps):
    """Pose every body and list the pairs whose bounding spheres are within ``reach``.

    Args:
        joint_poses: the pose of every Pinocchio joint (joint 0: the base) (J×4×4).
        body_joint: the joint each body rides on (B,).
        body_placement: each body's pose in its joint's frame (B×4×4).
        body_center: each body's bounding-sphere centre in its own frame [m] (B×3).
        body_radius: each bounding sphere's radius [m] (B,).
        pair_a, pair_b: the two bodies of each pair to check (P,).
        reach: the distance [m] within which a pair is a candidate.
        body_poses: receives each body's pose in the base frame (B×4×4).
        candidates: receives the indices of the candidate pairs, in order (P,).
        gaps: receives every pair's bounding-sphere gap, a lower bound of its distance [m] (P,).

    Returns:
        How many candidates were written.
    """
    bodies = body_joint.shape[0]
    centers = np.empty((bodies, 3))
    for b in range(bodies):
        pose = joint_poses[body_joint[b]]
        for i in range(3):
            for j in range(4):
                value = pose[i, 3] if j == 3 else 0.0
                for k in range(3):
                    value += pose[i, k] * body_placement[b, k, j]
                body_poses[b, i, j] = value
        body_poses[b, 3, 0] = 0.0
        body_poses[b, 3, 1] = 0.0
        body_poses[b, 3, 2] = 0.0
        body_poses[b, 3, 3] = 1.0
        c = body_center[b]
        for i in range(3):
            centers[b, i] = (body_poses[b, i, 0] * c[0] + body_poses[b, i, 1] * c[1]
                             + body_poses[b, i, 2] * c[2] + body_poses[b, i, 3])
    count = 0
    for p in range(pair_a.shape[0]):
        a = pair_a[p]
        b = pair_b[p]
        dx = centers[a, 0] - centers[b, 0]
        dy = centers[a, 1] - centers[b, 1]
        dz = centers[a, 2] - centers[b, 2]
        gap = math.sqrt(dx * dx + dy * dy + dz * dz) - body_radius[a] - body_radius[b]
        gaps[p] = gap
        if gap < reach:
            candidates[count] = p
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
        column: the command-order column of each velocity index (nv,).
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
            rows[i, column[v]] = value
