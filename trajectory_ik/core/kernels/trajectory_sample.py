"""One sample of a :class:`~..trajectory.HandTrajectory` segment, as one compiled call.

The segment's position and rotation-vector tangent are cubic Hermite polynomials in τ; this
evaluates them and their rates, and maps the tangent φ onto SO(3) about the segment's start
rotation R_i (quaternion q_i):

    orientation = q_i ⊗ exp(φ),     ω = R_i J_l(φ) φ̇,
    J_l(φ) = I + (1 − cos θ)/θ² [φ]× + (θ − sin θ)/θ³ [φ]×²      (θ = |φ|)

(R_i exp3(φ) Jexp3(φ) = R_i J_l(φ): the left Jacobian of SO(3)). Compiled by
:mod:`.jit` where Numba is installed; a test compares it with the Pinocchio form.
"""
from __future__ import annotations

import math

from trajectory_ik.core.kernels.jit import compiled

# Below this angle [rad] series expansions replace the exact formulas (their error is ~θ⁴).
SMALL_ANGLE = 1e-4
# Below this angle [rad], (θ − sin θ)/θ³ comes from its series (error ~θ⁶/362880).
SERIES_ANGLE = 1e-2


@compiled('void(float64[:, :], float64, float64, float64[:, :], float64[:], float64[:])')
def sample_segment(coefficients, tau, duration, rotation, quaternion, out):
    """Fill ``out`` (13,) with position, orientation (xyzw), linear and angular velocity.

    Args:
        coefficients: (4, 6) power-basis coefficients in τ of [position, tangent φ].
        tau: (t − t_i)/h in [0, 1].
        duration: h, the segment's length [s].
        rotation: R_i, the segment's start rotation (3, 3).
        quaternion: q_i, the same as an xyzw quaternion (4,).
        out: receives [p (3), q (4), v (3), ω (3)] in m, -, m/s, rad/s.
    """
    tau2 = tau * tau
    value = (1.0, tau, tau2, tau2 * tau)
    rate = (0.0, 1.0 / duration, 2.0 * tau / duration, 3.0 * tau2 / duration)
    phi = [0.0, 0.0, 0.0]
    phi_rate = [0.0, 0.0, 0.0]
    for j in range(6):
        v = 0.0
        r = 0.0
        for k in range(4):
            v += value[k] * coefficients[k, j]
            r += rate[k] * coefficients[k, j]
        if j < 3:
            out[j] = v
            out[7 + j] = r
        else:
            phi[j - 3] = v
            phi_rate[j - 3] = r
    x, y, z = phi[0], phi[1], phi[2]
    angle2 = x * x + y * y + z * z
    angle = math.sqrt(angle2)
    # exp(φ) as a quaternion, then q_i ⊗ exp(φ).
    if angle < SMALL_ANGLE:
        half_sinc = 0.5 - angle2 / 48.0
        first = 0.5 - angle2 / 24.0
    else:
        half_sinc = math.sin(0.5 * angle) / angle
        first = 2.0 * half_sinc * half_sinc   # (1 − cos θ)/θ², without the cancellation
    if angle < SERIES_ANGLE:   # θ − sin θ cancels badly for small θ: its series instead
        second = 1.0 / 6.0 - angle2 / 120.0 + angle2 * angle2 / 5040.0
    else:
        second = (angle - math.sin(angle)) / (angle2 * angle)
    bx, by, bz, bw = half_sinc * x, half_sinc * y, half_sinc * z, math.cos(0.5 * angle)
    ax, ay, az, aw = quaternion[0], quaternion[1], quaternion[2], quaternion[3]
    out[3] = aw * bx + ax * bw + ay * bz - az * by
    out[4] = aw * by - ax * bz + ay * bw + az * bx
    out[5] = aw * bz + ax * by - ay * bx + az * bw
    out[6] = aw * bw - ax * bx - ay * by - az * bz
    # ω = R_i J_l(φ) φ̇ = R_i (φ̇ + a φ×φ̇ + b φ×(φ×φ̇)).
    u0, u1, u2 = phi_rate[0], phi_rate[1], phi_rate[2]
    c0, c1, c2 = y * u2 - z * u1, z * u0 - x * u2, x * u1 - y * u0
    d0, d1, d2 = y * c2 - z * c1, z * c0 - x * c2, x * c1 - y * c0
    w0 = u0 + first * c0 + second * d0
    w1 = u1 + first * c1 + second * d1
    w2 = u2 + first * c2 + second * d2
    for i in range(3):
        out[10 + i] = rotation[i, 0] * w0 + rotation[i, 1] * w1 + rotation[i, 2] * w2
