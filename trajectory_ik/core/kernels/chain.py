"""Forward kinematics and the tip Jacobian of a serial chain, as one compiled call.

The chain is the robot model's Pinocchio model reduced to the path from ``base_frame`` to
``tip_frame`` (:class:`~trajectory_ik.core.robot_model.RobotModel`), written as a table with
one row per joint and one for the tip frame (:data:`ROW` numbers each):

    rotation R (9, row-major), translation t (3)   the placement in the previous joint's frame
    axis a (3), kind (1)                            the unit axis in the joint frame; REVOLUTE,
                                                    PRISMATIC (a joint row) or TIP (the last row)
    column (1), held position (1)                   the joint's command index, or −1 where it is
                                                    not controlled: then its position [rad or m]

Walking it from the base: M ← M · (R, t) · motion, the motion being the rotation exp(a q) for a
revolute joint and the translation a q for a prismatic one; the tip row's placement last. The
Jacobian is the tip frame's in LOCAL_WORLD_ALIGNED, as Pinocchio computes it: column k of a
revolute joint is (w × (p_tip − o), w), of a prismatic one (w, 0), with w = R_k a the joint's
axis and o its origin in the base frame. Joints of the chain that are not controlled (a torso
another controller moves) take their held positions from the table and have no column.
:func:`_frames` walks it for every joint's pose and axis, on which the collision kernels pose
their bodies (:mod:`.pair_bounds`); the tip's walk keeps only what the Jacobian needs (the
same walk through a frames table measured 35 % slower, 520 → 700 ns, on the 1 kHz path).

Units: metres, radians; positions q [rad or m].
"""
from __future__ import annotations

import math

from trajectory_ik.core.kernels.jit import compiled
from trajectory_ik.core.kernels.jit import helper

#: Numbers per row of the chain table, and where each part starts.
ROW = 18
TRANSLATION = 9
AXIS = 12
KIND = 15
COLUMN = 16
HELD = 17
#: The kind column's values.
REVOLUTE = 0.0
PRISMATIC = 1.0
TIP = -1.0
#: Numbers of a posed joint (a row of ``frames``): its rotation R (9, row-major) and origin p
#: (3), then its unit axis w (3), in the base frame. A chain row begins as a pose does (R, t).
FRAME_WIDTH = 15


@helper(inline=True)
def _compose(a, b, out):
    """Set out ← a · b, for poses stored as R (9, row-major), then t (3); out may be a."""
    for row in range(3):
        r0, r1, r2 = a[3 * row], a[3 * row + 1], a[3 * row + 2]
        out[9 + row] = r0 * b[9] + r1 * b[10] + r2 * b[11] + a[9 + row]
        for col in range(3):
            out[3 * row + col] = r0 * b[col] + r1 * b[3 + col] + r2 * b[6 + col]


@helper(inline=True)
def _turn(pose, x, y, z):
    """R v for the pose's rotation R and v = (x, y, z)."""
    return (pose[0] * x + pose[1] * y + pose[2] * z, pose[3] * x + pose[4] * y + pose[5] * z,
            pose[6] * x + pose[7] * y + pose[8] * z)


@helper(inline=True)
def _turn_back(pose, x, y, z):
    """Rᵀ v for the pose's rotation R and v = (x, y, z)."""
    return (pose[0] * x + pose[3] * y + pose[6] * z, pose[1] * x + pose[4] * y + pose[7] * z,
            pose[2] * x + pose[5] * y + pose[8] * z)


@helper(inline=True)
def _to_world(pose, x, y, z):
    """R v + p: the point v = (x, y, z) of the pose's frame, in the frame the pose is in."""
    rx, ry, rz = _turn(pose, x, y, z)
    return rx + pose[9], ry + pose[10], rz + pose[11]


@helper(inline=True)
def _place(chain, i, pose):
    """Set pose ← pose · (R_i, t_i), pose being (4, 3): R in rows 0–2, p in row 3."""
    r = chain[i]
    for row in range(3):
        a, b, c = pose[row, 0], pose[row, 1], pose[row, 2]
        pose[3, row] += a * r[9] + b * r[10] + c * r[11]
        pose[row, 0] = a * r[0] + b * r[3] + c * r[6]
        pose[row, 1] = a * r[1] + b * r[4] + c * r[7]
        pose[row, 2] = a * r[2] + b * r[5] + c * r[8]


@helper(inline=True)
def _rodrigues(x, y, z, angle):
    """exp(angle [a]×), row-major, for the unit axis a = (x, y, z) (Rodrigues)."""
    c = math.cos(angle)
    s = math.sin(angle)
    v = 1.0 - c
    return (c + v * x * x, v * x * y - s * z, v * x * z + s * y,
            v * x * y + s * z, c + v * y * y, v * y * z - s * x,
            v * x * z - s * y, v * y * z + s * x, c + v * z * z)


@helper(inline=True)
def _rotate(pose, x, y, z, angle):
    """Set pose ← pose · exp(angle [a]×) for the unit axis a = (x, y, z)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = _rodrigues(x, y, z, angle)
    for row in range(3):
        a, b, d = pose[row, 0], pose[row, 1], pose[row, 2]
        pose[row, 0] = a * m00 + b * m10 + d * m20
        pose[row, 1] = a * m01 + b * m11 + d * m21
        pose[row, 2] = a * m02 + b * m12 + d * m22


@helper
def _tip_kinematics(chain, q, pose, jacobian):
    """The tip pose into ``pose`` (4, 3: R, then p) and its Jacobian into ``jacobian`` (6, n).

    ``q`` holds the controlled positions in command order; shapes unchecked.
    """
    k = chain.shape[0] - 1
    for row in range(4):
        for col in range(3):
            pose[row, col] = 1.0 if row == col else 0.0
    for i in range(k):
        column = int(chain[i, COLUMN])
        position = chain[i, HELD] if column < 0 else q[column]
        _place(chain, i, pose)
        x, y, z = chain[i, AXIS], chain[i, AXIS + 1], chain[i, AXIS + 2]
        wx = pose[0, 0] * x + pose[0, 1] * y + pose[0, 2] * z
        wy = pose[1, 0] * x + pose[1, 1] * y + pose[1, 2] * z
        wz = pose[2, 0] * x + pose[2, 1] * y + pose[2, 2] * z
        if column >= 0:   # the axis w and the origin o, for the second pass
            jacobian[0, column] = pose[3, 0]
            jacobian[1, column] = pose[3, 1]
            jacobian[2, column] = pose[3, 2]
            jacobian[3, column] = wx
            jacobian[4, column] = wy
            jacobian[5, column] = wz
        if chain[i, KIND] == PRISMATIC:
            pose[3, 0] += wx * position
            pose[3, 1] += wy * position
            pose[3, 2] += wz * position
        else:
            _rotate(pose, x, y, z, position)
    _place(chain, k, pose)
    px, py, pz = pose[3, 0], pose[3, 1], pose[3, 2]
    for i in range(k):
        column = int(chain[i, COLUMN])
        if column < 0:
            continue
        wx, wy, wz = jacobian[3, column], jacobian[4, column], jacobian[5, column]
        if chain[i, KIND] == PRISMATIC:
            jacobian[0, column] = wx
            jacobian[1, column] = wy
            jacobian[2, column] = wz
            jacobian[3, column] = 0.0
            jacobian[4, column] = 0.0
            jacobian[5, column] = 0.0
        else:
            dx = px - jacobian[0, column]
            dy = py - jacobian[1, column]
            dz = pz - jacobian[2, column]
            jacobian[0, column] = wy * dz - wz * dy
            jacobian[1, column] = wz * dx - wx * dz
            jacobian[2, column] = wx * dy - wy * dx


@helper
def _frames(chain, q, frames):
    """Every joint's pose and axis at ``q`` into ``frames`` (row 0 the base, row i joint i).

    ``frames`` is (k + 1) × :data:`FRAME_WIDTH` for a chain of k joints; ``q`` holds the
    controlled positions in command order; shapes unchecked. The pose is kept in locals (a
    walk through memory costs twice as long).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px, py, pz = 0.0, 0.0, 0.0
    for c in range(FRAME_WIDTH):
        frames[0, c] = 0.0
    frames[0, 0] = 1.0
    frames[0, 4] = 1.0
    frames[0, 8] = 1.0
    for i in range(chain.shape[0] - 1):
        row = chain[i]
        column = int(row[COLUMN])
        position = row[HELD] if column < 0 else q[column]
        tx, ty, tz = row[TRANSLATION], row[TRANSLATION + 1], row[TRANSLATION + 2]
        px += r00 * tx + r01 * ty + r02 * tz
        py += r10 * tx + r11 * ty + r12 * tz
        pz += r20 * tx + r21 * ty + r22 * tz
        a00 = r00 * row[0] + r01 * row[3] + r02 * row[6]
        a01 = r00 * row[1] + r01 * row[4] + r02 * row[7]
        a02 = r00 * row[2] + r01 * row[5] + r02 * row[8]
        a10 = r10 * row[0] + r11 * row[3] + r12 * row[6]
        a11 = r10 * row[1] + r11 * row[4] + r12 * row[7]
        a12 = r10 * row[2] + r11 * row[5] + r12 * row[8]
        a20 = r20 * row[0] + r21 * row[3] + r22 * row[6]
        a21 = r20 * row[1] + r21 * row[4] + r22 * row[7]
        a22 = r20 * row[2] + r21 * row[5] + r22 * row[8]
        x, y, z = row[AXIS], row[AXIS + 1], row[AXIS + 2]
        wx = a00 * x + a01 * y + a02 * z
        wy = a10 * x + a11 * y + a12 * z
        wz = a20 * x + a21 * y + a22 * z
        if row[KIND] == PRISMATIC:
            px += wx * position
            py += wy * position
            pz += wz * position
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = a00, a01, a02, a10, a11, a12, \
                a20, a21, a22
        else:   # pose ← pose · exp(position [a]×)
            m00, m01, m02, m10, m11, m12, m20, m21, m22 = _rodrigues(x, y, z, position)
            r00 = a00 * m00 + a01 * m10 + a02 * m20
            r01 = a00 * m01 + a01 * m11 + a02 * m21
            r02 = a00 * m02 + a01 * m12 + a02 * m22
            r10 = a10 * m00 + a11 * m10 + a12 * m20
            r11 = a10 * m01 + a11 * m11 + a12 * m21
            r12 = a10 * m02 + a11 * m12 + a12 * m22
            r20 = a20 * m00 + a21 * m10 + a22 * m20
            r21 = a20 * m01 + a21 * m11 + a22 * m21
            r22 = a20 * m02 + a21 * m12 + a22 * m22
        f = frames[i + 1]
        f[0] = r00
        f[1] = r01
        f[2] = r02
        f[3] = r10
        f[4] = r11
        f[5] = r12
        f[6] = r20
        f[7] = r21
        f[8] = r22
        f[9] = px
        f[10] = py
        f[11] = pz
        f[12] = wx
        f[13] = wy
        f[14] = wz


@helper(inline=True)
def _fits(chain, n):
    """Whether ``chain`` is a chain table with n controlled joints, all columns below n."""
    if chain.shape[0] < 1 or chain.shape[1] != ROW:
        return False
    seen = 0
    for i in range(chain.shape[0] - 1):
        column = chain[i, COLUMN]
        if column >= n or (column < 0.0 and column != -1.0) or column != int(column):
            return False
        seen += column >= 0.0
    return seen == n


@compiled('boolean(float64[:, ::1], float64[:], float64[:, ::1], float64[:, ::1])')
def tip_kinematics(chain, q, pose, jacobian):
    """The tip pose into ``pose`` (4, 3: R, then p) and its 6×n Jacobian into ``jacobian``.

    Returns False (and computes nothing) where the arrays' shapes do not fit together.

    Args:
        chain: the chain table, (k + 1, :data:`ROW`).
        q: the controlled joints' positions, command order (n,) [rad or m].
        pose: receives the tip's rotation (rows 0–2) and position (row 3) in the base frame.
        jacobian: receives the LOCAL_WORLD_ALIGNED tip Jacobian, command order (6, n).
    """
    n = q.shape[0]
    if (not _fits(chain, n) or pose.shape[0] != 4 or pose.shape[1] != 3
            or jacobian.shape[0] != 6 or jacobian.shape[1] != n):
        return False
    _tip_kinematics(chain, q, pose, jacobian)
    return True
