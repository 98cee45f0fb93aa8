"""The per-joint arithmetic of a controller tick, as loops compiled where Numba is installed.

These are the inner steps of a
:class:`~trajectory_ik.core.tracking_controller.TrackingController` tick, compiled by
:mod:`.jit`. Each function is what the controller did before in a handful of
NumPy operations (a test keeps those forms and compares), done in one pass: compiled, a call
costs about half a microsecond instead of several per operation. NaN propagates as it does
through NumPy's ``minimum`` and ``maximum``, so the controller's finiteness guards see the same
values.

Units: positions [m or rad], velocities [per s], Δt [s], accelerations [per s²].
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.kernels.jit import compiled
from trajectory_ik.core.kernels.jit import helper


@helper
def _clamped(x, y, z, largest):
    """(x, y, z) scaled down to length ``largest`` if it is longer."""
    norm = math.sqrt(x * x + y * y + z * z)
    if norm > largest:
        ratio = largest / norm
        return x * ratio, y * ratio, z * ratio
    return x, y, z


@compiled('void(float64[:], float64[:], float64[:], float64, float64, boolean, float64, '
          'float64, float64[:])')
def hand_displacement(reference, previous, hand, dt, max_hand_speed, model_correction,
                      correction_gain, max_hand_acceleration, out):
    """The position rows of Δr into ``out[:3]``.

    Δr = (r_{n+1} − r_n) clamped to max_hand_speed·Δt (feed-forward), plus, with model
    correction, correction_gain·(r_n − f(θ_n)) clamped to v·Δt with v = min(max_hand_speed,
    √(2·a·d)): a far reference is closed at a speed the hand can brake from.

    Args:
        reference: r_{n+1}, the reference position this tick aims at [m] (3,).
        previous: r_n, the reference position now [m] (3,).
        hand: f(θ_n), the virtual hand's position [m] (3,).
        dt: Δt [s].
        max_hand_speed: the largest hand speed [m/s].
        model_correction: add the correction term (False: the note's literal form).
        correction_gain: the share of the distance closed per tick, (0, 1].
        max_hand_acceleration: the deceleration the approach can brake at [m/s²].
        out: receives Δr's position rows in ``out[:3]``.
    """
    x, y, z = _clamped(reference[0] - previous[0], reference[1] - previous[1],
                       reference[2] - previous[2], max_hand_speed * dt)
    if model_correction:
        ex = correction_gain * (previous[0] - hand[0])
        ey = correction_gain * (previous[1] - hand[1])
        ez = correction_gain * (previous[2] - hand[2])
        distance = math.sqrt(ex * ex + ey * ey + ez * ez)
        speed = min(max_hand_speed, math.sqrt(2.0 * max_hand_acceleration * distance))
        ex, ey, ez = _clamped(ex, ey, ez, speed * dt)
        x += ex
        y += ey
        z += ez
    out[0] = x
    out[1] = y
    out[2] = z


@compiled('void(float64[:], float64[:], float64[:], float64, float64, float64[:], float64[:])')
def step_bounds(theta, lower, upper, max_joint_acceleration, dt, step_lower, step_upper):
    """How far each joint may go this tick, as positions, into ``step_lower``/``step_upper``.

    Up to its limit, but no faster near it than it can brake from at the acceleration limit:
    a step of at most min(d, √(2·a·d)·Δt) for a distance d to the limit.
    """
    brake = 2.0 * max_joint_acceleration
    for k in range(theta.shape[0]):
        room_up = np.maximum(upper[k] - theta[k], 0.0)
        room_down = np.maximum(theta[k] - lower[k], 0.0)
        step_upper[k] = theta[k] + np.minimum(room_up, math.sqrt(brake * room_up) * dt)
        step_lower[k] = theta[k] - np.minimum(room_down, math.sqrt(brake * room_down) * dt)


@compiled('void(float64[:], float64[:], float64[:])')
def encoder_steps(q, last, step):
    """The smallest change seen in each measured joint [rad or m], kept in ``step``.

    An encoder's step, once the joint has moved by one (0 until a change is seen; a
    measurement that is not quantised gives a step far below anything that matters). ``last``
    holds the previous measurement, and takes ``q``.
    """
    for k in range(q.shape[0]):
        change = abs(q[k] - last[k])
        if change > 0.0 and (step[k] == 0.0 or change < step[k]):
            step[k] = change
        last[k] = q[k]


@helper(inline=True)
def _finest_step(step):
    """The smallest encoder step any joint has shown [rad or m] (inf: none yet)."""
    finest = math.inf
    for k in range(step.shape[0]):
        if step[k] > 0.0 and step[k] < finest:
            finest = step[k]
    return finest


@compiled('void(float64[:], float64[:], float64[:], float64[:], float64[:])')
def encoder_offsets(theta_measured, q, step, offset, out):
    """θ_m for the joint feedback into ``out``: q less each joint's offset from θ_m, as known.

    A rounding encoder says only that its joint is within half a ``step`` of the reading. Taken
    at its word, the rounding (±half a step, near white while a joint moves many steps a
    period) passed through the feedback into the commands: PyBullet's KUKA iiwa on a UR-like
    drive tracked a circle at 2.04× the ideal arm's RMS, against 1.09× on exact encoders.
    But a joint's offset from the virtual trajectory changes slowly: ``offset`` carries it from
    tick to tick (in place), and each reading moves it only as far as it must, into
    [q − step/2, q + step/2] − θ_m. Moved, it lands on the nearer edge, between where it was
    and the truth, so it closes on the true offset as readings come; and it is never more than
    half a step from the reading, so an offset that really jumps (a late tick in real time) is
    followed at once. (Intersecting the readings' bounds over time had lagged the joints in
    real time.) A joint with no step seen keeps its reading: offset q − θ_m, ``out`` θ_m.
    The feedback K_q (out − q) is then −K_q·offset.

    A joint's step is the smallest change its readings have shown, too large while it has only
    moved fast (several steps a reading), and then the offset would go uncorrected within it:
    no step wider than the finest any joint has shown is taken (one too narrow only keeps the
    offset nearer the reading).
    """
    finest = _finest_step(step)
    for k in range(q.shape[0]):
        gap = q[k] - theta_measured[k]
        if step[k] > 0.0:
            half = 0.5 * min(step[k], finest)
            offset[k] = min(max(offset[k], gap - half), gap + half)
        else:
            offset[k] = gap
        out[k] = q[k] - offset[k]


@compiled('void(float64[:], float64[:], float64[:], float64, float64[:], float64, float64[:])')
def rest_deadband(theta_measured, q, omega, dt, step, gain, out):
    """θ_m for the joint feedback ``gain`` (K_q) into ``out``: at rest, none within a step.

    While the virtual trajectory rests (no joint moves, or less than its encoder ``step`` a
    period), a joint measured within one step of where it should be is taken as there: the
    feedback would otherwise chase the encoder's rounding, and the command flip sign about
    zero. Past the step, the feedback may slow a creeping joint (ω_k ≠ 0) to half its pace but
    not turn it back (half, so that ω_{n+1}, a little below ω_n, keeps its sign too): a joint
    that came to rest up to a step ahead reads two steps ahead when its encoder next rounds the
    other way, and turned back for that tick (a Franka-like drive's 1e-6 rad encoders, a null
    space settling: 34 sign flips in its first second). While the arm moves, the rounding
    averages out and the feedback keeps it all.

    A joint whose measurement has not changed yet (step 0) is judged by the finest step the
    others have shown: one with its ω at rounding level (1e-19 rad/s) had kept the feedback
    chasing the others' rounding, forty sign flips a second, for good.
    """
    n = q.shape[0]
    finest = _finest_step(step)
    resting = True
    for k in range(n):
        unit = step[k] if step[k] > 0.0 else finest
        if omega[k] != 0.0 and not abs(omega[k]) * dt < unit:
            resting = False
    for k in range(n):
        out[k] = theta_measured[k]
        if not resting:
            continue
        if abs(theta_measured[k] - q[k]) <= step[k]:
            out[k] = q[k]
        elif gain > 0.0 and omega[k] > 0.0:   # ω + K_q (θ_m − q) ≥ ω/2
            out[k] = max(theta_measured[k], q[k] - 0.5 * omega[k] / gain)
        elif gain > 0.0 and omega[k] < 0.0:
            out[k] = min(theta_measured[k], q[k] - 0.5 * omega[k] / gain)


@compiled('float64(float64[:], float64[:, :], float64[:])')
def step_shortfall(delta_r, jacobian, delta_theta):
    """|Δr_p − J_p Δθ| / |Δr_p| for the position rows p (0 where Δr_p is about zero)."""
    wanted = 0.0
    missed = 0.0
    for i in range(3):
        reached = 0.0
        for k in range(delta_theta.shape[0]):
            reached += jacobian[i, k] * delta_theta[k]
        wanted += delta_r[i] * delta_r[i]
        missed += (delta_r[i] - reached) * (delta_r[i] - reached)
    wanted = math.sqrt(wanted)
    return math.sqrt(missed) / wanted if wanted > 1e-12 else 0.0


@helper
def _limit_speed(velocity, limits):
    """Divide ``velocity`` in place by its worst ratio |v|/limit where that exceeds 1.

    The vector is scaled as a whole, so its direction is kept. Where any ratio is not finite
    (a NaN, a zero limit), it is left alone for the caller's finiteness guard. Returns the
    scale applied, in (0, 1].
    """
    total = 0.0
    worst = 0.0
    for k in range(velocity.shape[0]):
        ratio = abs(velocity[k]) / limits[k] if limits[k] != 0.0 else math.inf
        total += ratio
        if ratio > worst:
            worst = ratio
    if not math.isfinite(total) or worst <= 1.0:
        return 1.0
    for k in range(velocity.shape[0]):
        velocity[k] = velocity[k] / worst
    return 1.0 / worst


@compiled('UniTuple(float64, 2)(float64[:], float64[:], float64[:], float64[:], float64[:], '
          'float64[:], float64[:], float64, float64, float64, float64[:], float64[:, :], '
          'float64[:], float64[:], float64[:], float64[:], float64[:])')
def joint_motion(delta_theta, omega_before, theta, q, lower, upper, velocity_limits, dt,
                 max_joint_acceleration, feedback_gain, reach, jacobian, theta_measured,
                 lag_gain, omega, theta_next, command):
    """From the IK step to the target motion and the command: ``(velocity scale, residual)``.

    ω = Δθ/Δt scaled as a whole into the velocity limits (0 if not finite), then its change
    from ``omega_before`` scaled as a whole to max_joint_acceleration·Δt; θ_{n+1} = θ_n + ω·Δt
    clipped into the position limits, and ω recomputed from it. The command is
    ω + lag_gain·(ω − omega_before) + K_q (θ_m − q) (``lag_gain`` one per joint: each joint's
    own lag), θ_m being where the virtual trajectory was
    when ``q`` was measured (θ_n on an arm that answers at once), scaled into the velocity
    limits and clipped so one period of it cannot carry a joint past a position limit; 0 if not
    finite. Fills ``omega``, ``theta_next`` and ``command``.

    Returns the velocity scale (1 unlimited, < 1 limited, 0 not finite) and the virtual hand's
    remaining distance |reach − J_p ω Δt| from the reference, ``reach`` being r_{n+1} − f(θ_n)
    (J_p: the first three rows of ``jacobian``).
    """
    n = theta.shape[0]
    for k in range(n):
        omega[k] = delta_theta[k] / dt
    scale = _limit_speed(omega, velocity_limits)
    finite = True
    for k in range(n):
        if not math.isfinite(omega[k]):
            finite = False
    if not finite:
        scale = 0.0
        for k in range(n):
            omega[k] = 0.0
    # The change of ω, scaled as a whole: ω stays between the last ω and the wanted one.
    worst = 0.0
    for k in range(n):
        worst = np.maximum(worst, abs(omega[k] - omega_before[k]))
    worst = worst / (max_joint_acceleration * dt)
    if worst > 1.0:
        for k in range(n):
            omega[k] = omega_before[k] + (omega[k] - omega_before[k]) / worst
        scale = min(scale, 1.0 - 1e-12)   # limited: say so
    for k in range(n):
        theta_next[k] = np.minimum(np.maximum(theta[k] + omega[k] * dt, lower[k]), upper[k])
        omega[k] = (theta_next[k] - theta[k]) / dt
        command[k] = (omega[k] + lag_gain[k] * (omega[k] - omega_before[k])
                      + feedback_gain * (theta_measured[k] - q[k]))
    residual = 0.0
    for i in range(3):
        reached = 0.0
        for k in range(n):
            reached += jacobian[i, k] * (omega[k] * dt)
        residual += (reach[i] - reached) * (reach[i] - reached)
    _limit_speed(command, velocity_limits)
    finite = True
    for k in range(n):
        # One period of the command never carries a joint past a limit (from outside, only
        # back toward it).
        most_down = np.minimum(0.0, (lower[k] - q[k]) / dt)
        most_up = np.maximum(0.0, (upper[k] - q[k]) / dt)
        command[k] = np.minimum(np.maximum(command[k], most_down), most_up)
        if not math.isfinite(command[k]):
            finite = False
    if not finite:
        for k in range(n):
            command[k] = 0.0
    return scale, math.sqrt(residual)


@compiled('void(float64[:], float64[:], float64[:], float64, float64[:], float64, float64[:])')
def limit_command_rate(command, previous, acceleration, dt, velocity_limits,
                       max_acceleration, max_jerk):
    """The command brought, joint by joint, within the velocity, acceleration and jerk limits.

    Against the last command ``previous`` and its acceleration ``acceleration`` (both updated
    in place to this command's): the acceleration moves toward the one that reaches the wanted
    command with the acceleration back at zero, no faster than max_jerk·Δt a period, never past
    ±max_acceleration, and never so far that, braking at max_jerk from there, the velocity
    would pass its limit. Where no sequence keeps all three (the limiter switched on, or
    max_acceleration lowered, while a joint accelerates toward its velocity limit: braking at
    max_jerk would overshoot it), the velocity limit is kept. A joint whose max_jerk is not > 0
    is left as it is (its acceleration taken from the difference). A command that is not finite
    is taken as 0 wanted.

    Args:
        command: the wanted command [rad/s]; receives the limited one.
        previous: the last command sent [rad/s]; receives this one.
        acceleration: the last command's change per second [rad/s²]; receives this one's.
        dt: Δt [s].
        velocity_limits: per joint [rad/s].
        max_acceleration: [rad/s²].
        max_jerk: per joint [rad/s³] (not > 0: off for that joint).
    """
    for k in range(command.shape[0]):
        jerk = max_jerk[k]
        wanted = command[k] if math.isfinite(command[k]) else 0.0
        if not jerk > 0.0:
            acceleration[k] = (wanted - previous[k]) / dt
            previous[k] = wanted
            command[k] = wanted
            continue
        error = wanted - previous[k]
        # Toward the wanted command with the acceleration back at zero on arrival.
        reach = math.sqrt(2.0 * jerk * abs(error))
        aim = min(max_acceleration, reach, abs(error) / dt)
        aim = aim if error >= 0.0 else -aim
        a = np.minimum(np.maximum(aim, acceleration[k] - jerk * dt), acceleration[k] + jerk * dt)
        a = np.minimum(np.maximum(a, -max_acceleration), max_acceleration)
        # Braking from a at the jerk limit must not carry the velocity past its limit.
        limit = velocity_limits[k]
        room_up = np.maximum(limit - previous[k], 0.0)
        room_down = np.maximum(limit + previous[k], 0.0)
        most = -jerk * dt + math.sqrt((jerk * dt) ** 2 + 2.0 * jerk * room_up)
        least = jerk * dt - math.sqrt((jerk * dt) ** 2 + 2.0 * jerk * room_down)
        a = np.minimum(np.maximum(a, np.minimum(least, acceleration[k] + jerk * dt)),
                       np.maximum(most, acceleration[k] - jerk * dt))
        # Where no sequence keeps all three (an acceleration taken over from the limiter off,
        # or kept from a higher max_acceleration, toward the velocity limit), that one wins.
        next_command = np.minimum(np.maximum(previous[k] + a * dt, -limit), limit)
        acceleration[k] = (next_command - previous[k]) / dt
        previous[k] = next_command
        command[k] = next_command
