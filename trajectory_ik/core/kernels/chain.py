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
def _rotate(pose, x, y, z, angle):
    """Set pose ← pose · exp(angle [a]×) for the unit axis a = (x, y, z) (Rodrigues)."""
    c = math.cos(angle)
    s = math.sin(angle)
    v = 1.0 - c
    m00, m01, m02 = c + v * x * x, v * x * y - s * z, v * x * z + s * y
    m10, m11, m12 = v * x * y + s * z, c + v * y * y, v * y * z - s * x
    m20, m21, m22 = v * x * z - s * y, v * y * z + s * x, c + v * z * z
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
