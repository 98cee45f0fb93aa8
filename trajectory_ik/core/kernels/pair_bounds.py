"""Every pair's distance bounded from below without a query: the tick's collision arithmetic.

The exact distance of a pair of convex bodies A and B is the largest, over unit vectors n, of
their gap along n,

    gap_n = min_{y ∈ B} n·y − max_{x ∈ A} n·x      (support functions of the posed shapes),

so gap_n is at most the distance for every n, and equal to it at the witness normal (apart or
overlapping: the signed distance). A pair queried once (coal: distance, witness points p_a,
p_b, normal n) keeps n, fixed in the frame of one of its two bodies (:func:`remember`: the one
flat along n, as a box's face or a cylinder's side, else the one nearer the base; n snapped
onto such a face, GJK's normal being a little off one), and its gap along n, evaluated exactly
at the bodies' present poses, is the pair's distance as far as the tick is concerned: a
rigorous lower bound, tight while n stays near the witness normal. Its derivative is n times
the relative velocity of the other body's support point (Danskin), over the joints between
the two bodies: the damper rows are the exact linearisation of the bound, and the check after
a step (:func:`check`) evaluates the bound itself, not its linearisation.

:func:`scan` does a tick's common path in one call: the joint and body poses (the chain table
of :mod:`.chain`); every pair skipped while its last lower bound, less how far its bodies can
have moved since (Σ lever·|Δθ| ≤ its lever sum times the joints' travel), stays beyond the
influence distance d_i; for the others a bounding-capsule test, then the bound and its row;
the damper's allowed change per pair within reach; the check of today's step on the rows and
on the bound at θ + Δθ. It asks for exact queries first (:data:`QUERY`, the pairs in the
``need`` column) of a pair within reach never queried, of one whose bound puts it inside the
safety distance (so that "no closer" is measured from its true distance), of one whose bound
has fallen behind its capsule's, and, when today's step fails, of every failing pair whose
bound may have grown loose (:func:`_tight`). :func:`remember` stores a query's result.
:func:`capsule_gaps` is the broad phase of exact queries outside the tick (the bounding
capsules' distances of any pairs).

Shapes (:data:`CAPSULE`, :data:`BOX`, :data:`CYLINDER`, :data:`CONVEX`) are rows of a body
table (:data:`BODY_WIDTH` numbers each); support points at ties (a face along n) are the
body's last witness point where that is a support point, so that the rows of a flat contact
are those of its witness points.

The arrays (P pairs, n joints, J chain rows, B bodies): ``settings`` (:data:`G_FIXED` numbers,
then the last θ, the θ of the two last ticks, the velocity limits, each n, and the held
positions, J: :func:`settings_size`); ``ints`` (P×4: the two bodies, then the pairs within
reach, then the pairs to query, in order); ``state`` (P × :func:`state_width`: the
:data:`S_FIXED` numbers, then the levers, θ at the last query, and the tick's history of two
ticks, each the tick, the bound and its row); ``frames`` (2×J×:data:`.chain.FRAME_WIDTH`) and
``poses`` (2×B×:data:`POSE_WIDTH`), at θ and at a trial step; ``out`` (P × (:data:`VALUES` +
n)), per pair within reach, in order, its :data:`VALUES` then its row; ``counts`` (5).

Units: metres, radians; poses are rotation (9, row-major) and translation (3) in base_frame.
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.kernels.chain import _compose
from trajectory_ik.core.kernels.chain import _frames
from trajectory_ik.core.kernels.chain import _to_world
from trajectory_ik.core.kernels.chain import _turn
from trajectory_ik.core.kernels.chain import _turn_back
from trajectory_ik.core.kernels.chain import COLUMN
from trajectory_ik.core.kernels.chain import HELD
from trajectory_ik.core.kernels.chain import KIND
from trajectory_ik.core.kernels.chain import PRISMATIC
from trajectory_ik.core.kernels.jit import compiled
from trajectory_ik.core.kernels.jit import helper

#: Shape kinds of the body table. CAPSULE is the body's bounding capsule (its segment and
#: radius: exact for spheres and capsules, a bound around anything else); BOX takes half
#: sides, CYLINDER (radius, half length) along z, CONVEX vertices.
CAPSULE = 0.0
BOX = 1.0
CYLINDER = 2.0
CONVEX = 3.0
#: Columns of a body's row: its joint, kind, size (3), first vertex and vertex count, its
#: placement on the joint (rotation 9, translation 3), its capsule's segment ends in its own
#: frame (6) and radius.
B_JOINT = 0
B_KIND = 1
B_SIZE = 2
B_FIRST = 5
B_COUNT = 6
B_ROTATION = 7
B_TRANSLATION = 16
B_SEGMENT = 19
B_RADIUS = 25
BODY_WIDTH = 26
#: Columns of a posed body (``poses``): rotation, translation, capsule ends.
POSE_WIDTH = 18
#: ``settings``: d_s, d_i, ξ, Δt, the acceleration's reach a Δt² per joint, the tick's number,
#: the joints' travel (Σ over scans of max_j |Δθ_j|) [rad], and whether the bodies on the base
#: are posed (0: not yet, or the tables changed).
G_SAFETY = 0
G_INFLUENCE = 1
G_SPEED = 2
G_DT = 3
G_ACCELERATION = 4
G_TICK = 5
G_TRAVEL = 6
G_POSED = 7
G_FIXED = 8
#: ``ints`` columns.
I_A = 0
I_B = 1
I_ACTIVE = 2
I_NEED = 3
#: Columns of a pair's state: whether a query is known, its normal (in the frame of the body
#: that carries it), its witness points (each in its body's frame), the motion budget, the
#: tick of the query, the bound's last value, its tick, the joints' travel up to which the
#: pair is beyond the influence distance, and which body carries the normal (0: a, 1: b).
S_KNOWN = 0
S_NORMAL = 1
S_WITNESS_A = 4
S_WITNESS_B = 7
S_BUDGET = 10
S_QUERIED = 11
S_BOUND = 12
S_EVALUATED = 13
S_DEADLINE = 14
S_CARRIER = 15
S_FIXED = 16
#: ``out`` columns, per pair within reach: its bound, the allowed change, its floor (the change
#: that keeps d_s), the motion since its query, its upper bound; then its row.
V_BOUND = 0
V_CHANGE = 1
V_FLOOR = 2
V_MOTION = 3
V_UPPER = 4
VALUES = 5
#: ``counts``: pairs within reach, pairs to query, the closest one's place (−1: none), and
#: (:mod:`.safe_step`) whether the acceleration bounds went, whether the step was shortened.
C_ACTIVE = 0
C_NEED = 1
C_CLOSEST = 2
C_RELEASED = 3
C_SHORTENED = 4
COUNTS = 5
#: :func:`scan`'s answers.
NOTHING = 0        # no pair within the influence distance
UNCHANGED = 1      # pairs within it; today's step meets their rows and the check
CONSTRAINED = 2    # the step must change (the rows are ready for :mod:`.safe_step`)
QUERY = 3          # query the pairs listed in ``need`` exactly (:func:`remember`), then scan again

#: A step may end a pair this much closer than its damper row asked [m].
SAFETY_SLACK = 5e-6
#: A row met to within this [m] counts as met.
ROW_TOLERANCE = 1e-12
#: A bound this close to what it must reach counts as reaching it [m]. The bounds are computed,
#: not searched for (no GJK tolerance in them), and a query's bound is within ~2e-9 m of coal's
#: distance: so "no closer", judged on coal's distances, holds to 1e-8 m.
DISTANCE_TOLERANCE = 1e-9
#: The rows ask at most this much more than first order for the last step's curvature [m].
MAX_CURVATURE_MARGIN = 2e-5
#: A row added after the check aims this many times the shortfall.
AIM = 2.0
#: How loose a bound may grow before it is refreshed [m]: what its budget aims at.
LOOSENESS = 2e-6
#: A bound this far below its capsule's [m] is refreshed at once (the normal went stale).
STALE = 1e-3
#: Support values this close to the maximum count as ties [m per unit direction].
TIE = 1e-9
#: A direction this close to a shape's face (direction cosine) is along it (:func:`_flat`).
FLAT = 1e-4
#: Gap evaluations at most that :func:`remember` spends polishing a query's normal, and the
#: first step [rad].
POLISH = 80
POLISH_STEP = 1e-4
#: A bound that constrains the step is refreshed after this many ticks at the latest.
MAX_AGE = 20
#: The motion budget of a fresh query, and its largest value [m]: Σ lever·|Δθ| since it.
BUDGET_INITIAL = 1e-3
BUDGET_MAX = 0.05


def settings_size(dof: int, chain_rows: int) -> int:
    """How many numbers ``settings`` holds for ``dof`` joints and a chain of ``chain_rows``."""
    return G_FIXED + 4 * dof + chain_rows


def state_width(dof: int) -> int:
    """How many numbers a pair's ``state`` row holds for ``dof`` joints."""
    return S_FIXED + 2 * dof + 2 * (dof + 2)


@helper
def _pose_bodies(bodies, frames, poses, moving):
    """Each body's pose (joint pose · placement) and capsule ends into ``poses``.

    ``moving``: only the bodies that move (not on joint 0, the base).
    """
    for b in range(bodies.shape[0]):
        joint = int(bodies[b, B_JOINT])
        if moving and joint == 0:
            continue
        body = bodies[b]
        out = poses[b]
        _compose(frames[joint], body[B_ROTATION:B_SEGMENT], out)
        for e in range(2):
            s = B_SEGMENT + 3 * e
            x, y, z = _to_world(out, body[s], body[s + 1], body[s + 2])
            out[12 + 3 * e] = x
            out[13 + 3 * e] = y
            out[14 + 3 * e] = z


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
        u, v = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= 1e-18:
            u, v = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denominator = a * e - b * b
            u = min(max((b * f - c * e) / denominator, 0.0), 1.0) if denominator > 0.0 else 0.0
            v = (b * u + f) / e
            if v < 0.0:
                u, v = min(max(-c / a, 0.0), 1.0), 0.0
            elif v > 1.0:
                u, v = min(max((b - c) / a, 0.0), 1.0), 1.0
    dx = rx + d1x * u - d2x * v
    dy = ry + d1y * u - d2y * v
    dz = rz + d1z * u - d2z * v
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@helper(inline=True)
def _capsule_gap(pose_a, pose_b, radius_a, radius_b):
    """The distance between two posed capsules [m]."""
    return (segment_distance(pose_a[12:15], pose_a[15:18], pose_b[12:15], pose_b[15:18])
            - radius_a - radius_b)


@helper(inline=True)
def _support(body, vertices, vx, vy, vz, wx, wy, wz):
    """``(h, point)``: the shape's support value along (vx, vy, vz) and a support point.

    In the body's own frame. ``(wx, wy, wz)``: its last witness point, taken as the support
    point where it is one (a tie: a face or an edge along the direction).
    """
    kind = body[B_KIND]
    if kind == BOX:
        hx, hy, hz = body[B_SIZE], body[B_SIZE + 1], body[B_SIZE + 2]
        value = hx * abs(vx) + hy * abs(vy) + hz * abs(vz)
        sx = hx if vx >= 0.0 else -hx
        sy = hy if vy >= 0.0 else -hy
        sz = hz if vz >= 0.0 else -hz
    elif kind == CYLINDER:
        radius, half = body[B_SIZE], body[B_SIZE + 1]
        across = math.sqrt(vx * vx + vy * vy)
        value = half * abs(vz) + radius * across
        sz = half if vz >= 0.0 else -half
        if across > 0.0:
            sx, sy = radius * vx / across, radius * vy / across
        else:
            sx, sy = 0.0, 0.0
    elif kind == CONVEX:
        first = int(body[B_FIRST])
        best = first
        value = -np.inf
        for k in range(first, first + int(body[B_COUNT])):
            h = vx * vertices[k, 0] + vy * vertices[k, 1] + vz * vertices[k, 2]
            if h > value:
                value = h
                best = k
        sx, sy, sz = vertices[best, 0], vertices[best, 1], vertices[best, 2]
    else:   # CAPSULE: its segment and radius
        s = B_SEGMENT
        h0 = vx * body[s] + vy * body[s + 1] + vz * body[s + 2]
        h1 = vx * body[s + 3] + vy * body[s + 4] + vz * body[s + 5]
        e = s if h0 >= h1 else s + 3
        norm = math.sqrt(vx * vx + vy * vy + vz * vz)
        radius = body[B_RADIUS]
        value = (h0 if h0 >= h1 else h1) + radius * norm
        scale = radius / norm if norm > 0.0 else 0.0
        sx, sy, sz = body[e] + scale * vx, body[e + 1] + scale * vy, body[e + 2] + scale * vz
    if vx * wx + vy * wy + vz * wz >= value - TIE:
        sx, sy, sz = wx, wy, wz
    return value, sx, sy, sz


@helper(inline=True)
def _world_normal(poses, state, a, b):
    """A pair's stored normal in base_frame (kept in the frame of the body that carries it)."""
    f = poses[b] if state[S_CARRIER] != 0.0 else poses[a]
    return _turn(f, state[S_NORMAL], state[S_NORMAL + 1], state[S_NORMAL + 2])


@helper(inline=True)
def _posed_support(body, vertices, pose, nx, ny, nz, state, witness):
    """A posed body's support along the world direction (nx, ny, nz).

    Returns ``(h, x, y, z, ux, uy, uz)``: the support value, the support point and the witness
    point (``state[witness:witness + 3]``, in the body's frame) in the world. The direction
    goes into the body's frame as Rᵀ n.
    """
    vx, vy, vz = _turn_back(pose, nx, ny, nz)
    wx, wy, wz = state[witness], state[witness + 1], state[witness + 2]
    h, sx, sy, sz = _support(body, vertices, vx, vy, vz, wx, wy, wz)
    x, y, z = _to_world(pose, sx, sy, sz)
    ux, uy, uz = _to_world(pose, wx, wy, wz)
    return h, x, y, z, ux, uy, uz


@helper
def _bound(chain, frames, poses, bodies, vertices, a, b, state, row):
    """The gap of bodies a and b along the pair's normal, at ``poses``, and its row.

    Returns ``(gap, upper)``: the bound [m], and the distance of the two witness points
    carried by their bodies (an upper bound of the distance). ``row`` receives the gap's
    derivative over the joints (command order): the normal turns with the body that carries
    it, so only the other body's support point moves relative to it, by the joints between
    the two.
    """
    nx, ny, nz = _world_normal(poses, state, a, b)
    pa = poses[a]
    pb = poses[b]
    # Body a along +n, body b along −n.
    ha, xa, ya, za, uxa, uya, uza = _posed_support(bodies[a], vertices, pa, nx, ny, nz,
                                                   state, S_WITNESS_A)
    hb, xb, yb, zb, uxb, uyb, uzb = _posed_support(bodies[b], vertices, pb, -nx, -ny, -nz,
                                                   state, S_WITNESS_B)
    gap = (nx * (pb[9] - pa[9]) + ny * (pb[10] - pa[10]) + nz * (pb[11] - pa[11])) - ha - hb
    upper = math.sqrt((uxb - uxa) ** 2 + (uyb - uya) ** 2 + (uzb - uza) ** 2)
    # The row: n·(relative velocity of the other body's support point), over the joints that
    # move one body and not the other (+ where they carry the other, − the carrier).
    for k in range(row.shape[0]):
        row[k] = 0.0
    joint_a = int(bodies[a, B_JOINT])
    joint_b = int(bodies[b, B_JOINT])
    if state[S_CARRIER] != 0.0:   # b carries n: a's support point, entering with −
        carrier, other, px, py, pz, sign = joint_b, joint_a, xa, ya, za, -1.0
    else:
        carrier, other, px, py, pz, sign = joint_a, joint_b, xb, yb, zb, 1.0
    if carrier > other:
        sign = -sign
    for j in range(min(carrier, other) + 1, max(carrier, other) + 1):
        column = int(chain[j - 1, COLUMN])
        if column < 0:
            continue
        f = frames[j]
        if chain[j - 1, KIND] == PRISMATIC:
            rate = nx * f[12] + ny * f[13] + nz * f[14]
        else:   # n·(w × (p − o)) = w·((p − o) × n)
            dx, dy, dz = px - f[9], py - f[10], pz - f[11]
            rate = (f[12] * (dy * nz - dz * ny) + f[13] * (dz * nx - dx * nz)
                    + f[14] * (dx * ny - dy * nx))
        row[column] = sign * rate
    return gap, upper


@helper
def _flat(body, vertices, vx, vy, vz):
    """How far the shape's support set along the unit (vx, vy, vz) extends [m] (0: a point).

    A face or an edge along the normal (a box's face, a cylinder's side or end, a hull's
    face): the pair's normal should turn with this body, or a stale one loses to first order.
    """
    kind = body[B_KIND]
    extent = 0.0
    if kind == BOX:
        if abs(vx) < FLAT:
            extent += body[B_SIZE]
        if abs(vy) < FLAT:
            extent += body[B_SIZE + 1]
        if abs(vz) < FLAT:
            extent += body[B_SIZE + 2]
    elif kind == CYLINDER:
        if abs(vz) < FLAT:
            extent = body[B_SIZE + 1]
        if math.sqrt(vx * vx + vy * vy) < FLAT:
            extent = max(extent, body[B_SIZE])
    elif kind == CONVEX:
        first = int(body[B_FIRST])
        last = first + int(body[B_COUNT])
        value = -np.inf
        for k in range(first, last):
            value = max(value, vx * vertices[k, 0] + vy * vertices[k, 1] + vz * vertices[k, 2])
        anchor = -1
        for k in range(first, last):
            if vx * vertices[k, 0] + vy * vertices[k, 1] + vz * vertices[k, 2] >= value - 1e-9:
                if anchor < 0:
                    anchor = k
                dx = vertices[k, 0] - vertices[anchor, 0]
                dy = vertices[k, 1] - vertices[anchor, 1]
                dz = vertices[k, 2] - vertices[anchor, 2]
                extent = max(extent, 0.5 * math.sqrt(dx * dx + dy * dy + dz * dz))
    else:   # CAPSULE: along its segment
        s = B_SEGMENT
        dx, dy, dz = body[s + 3] - body[s], body[s + 4] - body[s + 1], body[s + 5] - body[s + 2]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length > 0.0 and abs(vx * dx + vy * dy + vz * dz) < FLAT * length:
            extent = 0.5 * length
    return extent


@helper(inline=True)
def _motion(state, theta):
    """Σ_j lever_j·|θ_j − θ_j at the pair's query|: how far its bodies can have moved [m]."""
    n = theta.shape[0]
    moved = 0.0
    for j in range(n):
        moved += state[S_FIXED + j] * abs(theta[j] - state[S_FIXED + n + j])
    return moved


@helper(inline=True)
def _see(state, bound, travel, influence, n):
    """The pair is at least ``bound`` apart now: skip it until its bodies could close that."""
    levers = 0.0
    for j in range(n):
        levers += state[S_FIXED + j]
    if bound < influence:
        state[S_DEADLINE] = -np.inf
    elif levers > 0.0:
        state[S_DEADLINE] = travel + (bound - influence) / levers
    else:   # nothing controlled moves one body against the other
        state[S_DEADLINE] = np.inf


@helper(inline=True)
def _tight(state, value, tick, influence):
    """Whether a pair's bound can be trusted to within :data:`LOOSENESS` (about).

    Queried this tick; or certainly within it (its old witness points, carried by their bodies,
    are at most that much farther apart); or queried at most :data:`MAX_AGE` ticks ago, moved
    less than its budget since, and its old witness points still within the influence distance
    (so that the pair certainly is, too).
    """
    queried = state[S_QUERIED]
    return queried == tick or value[V_UPPER] - value[V_BOUND] <= LOOSENESS or (
        tick - queried <= MAX_AGE and value[V_MOTION] <= state[S_BUDGET]
        and value[V_UPPER] < influence)


@helper(inline=True)
def _step_range(j, theta, lower, upper, omega, settings, factor):
    """``(low, high)``: the step joint j may take this tick [rad].

    Within its position limits (``lower``, ``upper``: how far it may go this tick, as
    positions) and its velocity limit, and within ``factor`` times the acceleration's reach of
    its last target step ω Δt (``factor`` 0: the limits alone).
    """
    dt = settings[G_DT]
    speed = settings[G_FIXED + 3 * theta.shape[0] + j] * dt
    low = max(lower[j] - theta[j], -speed)
    high = min(upper[j] - theta[j], speed)
    if factor > 0.0:
        reach = factor * settings[G_ACCELERATION]
        low = max(low, omega[j] * dt - reach)
        high = min(high, omega[j] * dt + reach)
    return low, high


@helper
def _short(chain, theta, trial, settings, bodies, vertices, ints, state, frames, poses, out,
           count, b, rows, rhs, which):
    """How many of the ``count`` pairs within reach fall short at θ + trial of what b asked.

    A pair at bound g asked for the change b must end at g + b − :data:`SAFETY_SLACK` or
    beyond; one inside the safety distance at min(g, g + b) or beyond: no closer. For each
    short pair (beyond :data:`DISTANCE_TOLERANCE`), in order: its place into ``which``, its row
    at θ + trial into ``rows`` and what that row must reach into ``rhs``,
    AIM·wanted − AIM·reached + row·trial (the shortfall, aimed :data:`AIM` times beyond).
    """
    n = theta.shape[0]
    q = rhs[count:count + n]   # scratch: rhs holds count + n numbers
    for j in range(n):
        q[j] = theta[j] + trial[j]
    there = frames[1]
    placed = poses[1]
    _frames(chain, q, there)
    _pose_bodies(bodies, there, placed, True)
    safety = settings[G_SAFETY]
    short = 0
    for i in range(count):
        k = ints[i, I_ACTIVE]
        bound = out[i, V_BOUND]
        if bound < safety:   # inside: no closer (asked to separate: as far as asked)
            wanted = min(bound, bound + b[i])
        else:
            wanted = bound + b[i] - SAFETY_SLACK
        row = rows[short]
        reached, _ = _bound(chain, there, placed, bodies, vertices, ints[k, I_A], ints[k, I_B],
                            state[k], row)
        if reached < wanted - DISTANCE_TOLERANCE:
            value = AIM * wanted - AIM * reached
            for j in range(n):
                value += row[j] * trial[j]
            rhs[short] = value
            which[short] = i
            short += 1
    return short


@compiled('int64(float64[:], float64[:], float64[:], float64[:], float64[:], float64[:, ::1], '
          'float64[::1], float64[:, ::1], float64[:, ::1], int64[:, ::1], float64[:, ::1], '
          'float64[:, :, ::1], float64[:, :, ::1], float64[:, ::1], int64[::1])')
def scan(theta, step, lower, upper, omega, chain, settings, bodies, vertices, ints, state,
         frames, poses, out, counts):
    """One tick's bounds, rows and checks for every pair (see the module docstring).

    Args:
        theta: θ_n, command order [rad] (n,).
        step: today's step Δθ* [rad] (n,).
        lower: how far down each joint may go this tick (positions) [rad] (n,).
        upper: how far up, likewise (n,).
        omega: the last target velocities ω_n [rad/s] (n,).
        chain: the chain table (:mod:`.chain`), held positions included.
        settings, bodies, vertices, ints, state, frames, poses, out, counts: as the module
            docstring says (``state``, ``frames``, ``poses``, ``out``, ``counts`` and the
            ``ints`` lists are written).

    Returns:
        :data:`NOTHING`, :data:`UNCHANGED`, :data:`CONSTRAINED` or :data:`QUERY`.
    """
    n = theta.shape[0]
    safety = settings[G_SAFETY]
    influence = settings[G_INFLUENCE]
    tick = settings[G_TICK]
    last = G_FIXED                     # the last θ scanned
    held = G_FIXED + 4 * n
    travel = 0.0
    for j in range(n):
        travel = max(travel, abs(theta[j] - settings[last + j]))
        settings[last + j] = theta[j]
    travel += settings[G_TRAVEL]
    settings[G_TRAVEL] = travel
    held_moved = False
    for i in range(chain.shape[0]):
        if settings[held + i] != chain[i, HELD]:
            held_moved = True
            settings[held + i] = chain[i, HELD]
    now = frames[0]
    placed = poses[0]
    _frames(chain, theta, now)
    if settings[G_POSED] == 0.0:   # the bodies on the base, once (for the trial steps too)
        _pose_bodies(bodies, now, placed, False)
        for b in range(bodies.shape[0]):
            if bodies[b, B_JOINT] == 0.0:
                for c in range(POSE_WIDTH):
                    poses[1, b, c] = placed[b, c]
        settings[G_POSED] = 1.0
    _pose_bodies(bodies, now, placed, True)
    count = 0
    queries = 0
    closest = -1
    for k in range(ints.shape[0]):
        pair = state[k]
        if held_moved:
            pair[S_DEADLINE] = -np.inf
        if travel < pair[S_DEADLINE]:   # certainly beyond d_i still
            continue
        a = ints[k, I_A]
        b = ints[k, I_B]
        capsule = _capsule_gap(placed[a], placed[b], bodies[a, B_RADIUS], bodies[b, B_RADIUS])
        if capsule >= influence or pair[S_KNOWN] == 0.0:
            _see(pair, capsule, travel, influence, n)
            if capsule < influence:
                ints[queries, I_NEED] = k
                queries += 1
            continue
        row = out[count, VALUES:]
        gap, top = _bound(chain, now, placed, bodies, vertices, a, b, pair, row)
        _see(pair, max(gap, capsule), travel, influence, n)
        moved = _motion(pair, theta)
        pair[S_BOUND] = gap
        pair[S_EVALUATED] = tick
        if gap >= influence:
            continue
        if pair[S_QUERIED] != tick and (gap < safety - SAFETY_SLACK or gap < capsule - STALE):
            ints[queries, I_NEED] = k
            queries += 1
            continue
        ints[count, I_ACTIVE] = k
        out[count, V_BOUND] = gap
        out[count, V_MOTION] = moved
        out[count, V_UPPER] = top
        if closest < 0 or gap < out[closest, V_BOUND]:
            closest = count
        count += 1
    counts[C_ACTIVE] = count
    counts[C_NEED] = queries
    counts[C_CLOSEST] = closest
    if queries:
        return QUERY
    # The damper's allowed change of each pair (CollisionAvoidance's docstring), with what the
    # last step lost to curvature.
    span = influence - safety
    speed = settings[G_SPEED]
    dt = settings[G_DT]
    slot = int(tick) % 2
    now_history = S_FIXED + 2 * n + slot * (n + 2)
    last_history = S_FIXED + 2 * n + (1 - slot) * (n + 2)
    last_theta = G_FIXED + n + (1 - slot) * n
    finite = True
    for j in range(n):
        if not math.isfinite(step[j]):
            finite = False
    failing = False
    for i in range(count):
        pair = state[ints[i, I_ACTIVE]]
        gap = out[i, V_BOUND]
        row = out[i, VALUES:]
        change = -speed * dt * (gap - safety) / span
        if change > 0.0:
            ramp = speed * speed / span * dt * dt
            reachable = 0.0
            for j in range(n):
                ramp += row[j] * omega[j] * dt
                low, high = _step_range(j, theta, lower, upper, omega, settings, 1.0)
                reachable += max(row[j] * low, row[j] * high)
            if not math.isfinite(reachable):
                reachable = 0.0
            change = max(min(min(change, ramp), 0.5 * reachable), 0.0)
        if pair[last_history] == tick - 1.0:
            predicted = pair[last_history + 1]
            for j in range(n):
                predicted += pair[last_history + 2 + j] * (theta[j] - settings[last_theta + j])
            change += min(max(predicted - gap, 0.0), MAX_CURVATURE_MARGIN)
        out[i, V_CHANGE] = change
        out[i, V_FLOOR] = min(safety - gap, 0.0)
        pair[now_history] = tick
        pair[now_history + 1] = gap
        rate = 0.0
        for j in range(n):
            pair[now_history + 2 + j] = row[j]
            rate += row[j] * step[j]
        if rate < change - ROW_TOLERANCE:
            failing = True
    for j in range(n):
        settings[G_FIXED + n + slot * n + j] = theta[j]
    if count == 0:
        return NOTHING
    if not finite:
        return UNCHANGED
    rows = np.empty((count, n))
    rhs = np.empty(count + n)
    which = np.empty(count, dtype=np.int64)
    short = _short(chain, theta, step, settings, bodies, vertices, ints, state, frames, poses,
                   out, count, out[:, V_CHANGE], rows, rhs, which)
    if not failing and short == 0:
        return UNCHANGED
    # The step must change: the pairs that change it first get bounds they can trust.
    for i in range(count):
        rate = 0.0
        for j in range(n):
            rate += out[i, VALUES + j] * step[j]
        fails = rate < out[i, V_CHANGE] - ROW_TOLERANCE
        for s in range(short):
            fails = fails or which[s] == i
        k = ints[i, I_ACTIVE]
        if fails and not _tight(state[k], out[i], tick, influence):
            ints[queries, I_NEED] = k
            queries += 1
    counts[C_NEED] = queries
    return QUERY if queries else CONSTRAINED


@compiled('int64(float64[:], float64[:], float64[:], float64[:, ::1], float64[::1], '
          'float64[:, ::1], float64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, :, ::1], '
          'float64[:, :, ::1], float64[:, ::1], int64[::1], float64[:, ::1], float64[::1], '
          'int64[::1])')
def check(theta, trial, b, chain, settings, bodies, vertices, ints, state, frames, poses, out,
          counts, rows, rhs, which):
    """The check of a trial step: which of the last scan's pairs within reach fall short.

    What each must reach, and what a short one gets, as :func:`_short` says.

    Args:
        theta: θ [rad] (n,).
        trial: the trial step [rad] (n,).
        b: what each pair's row asked (K,).
        chain, settings, bodies, vertices, ints, state, frames, poses, out, counts: as
            :func:`scan` left them (the trial's half of ``frames`` and ``poses`` is
            overwritten).
        rows: receives the short pairs' rows (K×n).
        rhs: receives their right-hand sides (K + n: the last n are scratch).
        which: receives their places among the pairs within reach (K,).

    Returns:
        How many pairs fell short.
    """
    return _short(chain, theta, trial, settings, bodies, vertices, ints, state, frames, poses,
                  out, counts[C_ACTIVE], b, rows, rhs, which)


@compiled('void(float64[:], float64[:, ::1], float64[:, ::1], float64[:, ::1], int64[:, ::1], '
          'float64[:, ::1], float64[:, :, ::1], float64[:, :, ::1], int64[:], float64[:, ::1])')
def evaluate(theta, chain, bodies, vertices, ints, state, frames, poses, pairs, out):
    """The bound, its upper bound and its row of each of ``pairs`` at θ, as :func:`scan` has them.

    Args:
        theta: θ [rad] (n,).
        chain: the chain table.
        bodies: the body table.
        vertices: the convex shapes' vertices.
        ints: the pairs' bodies (columns :data:`I_A`, :data:`I_B`).
        state: the pairs' state (their normals and witness points are read).
        frames: receives the joint frames at θ (first half).
        poses: receives the body poses at θ (first half).
        pairs: the pairs to evaluate (K,).
        out: receives, per pair, :data:`V_BOUND`, :data:`V_UPPER` and the row (K × (VALUES + n)).
    """
    _frames(chain, theta, frames[0])
    _pose_bodies(bodies, frames[0], poses[0], False)
    for i in range(pairs.shape[0]):
        k = pairs[i]
        gap, top = _bound(chain, frames[0], poses[0], bodies, vertices, ints[k, I_A],
                          ints[k, I_B], state[k], out[i, VALUES:])
        out[i, V_BOUND] = gap
        out[i, V_UPPER] = top


@compiled('int64(float64[:], float64[:, ::1], float64[:, ::1], int64[:], int64[:], float64, '
          'float64[:, ::1], float64[:, ::1], int64[:], float64[:])')
def capsule_gaps(theta, chain, bodies, pair_a, pair_b, reach, frames, poses, candidates, gaps):
    """The broad phase: the pairs whose bounding capsules come within ``reach`` at θ.

    Args:
        theta: θ, command order [rad] (n,).
        chain: the chain table (:mod:`.chain`), held positions included.
        bodies: the body table.
        pair_a: the first body of each pair to check (P,).
        pair_b: the second body of each pair (P,).
        reach: the distance [m] within which a pair is a candidate.
        frames: receives the joint frames at θ (J × :data:`.chain.FRAME_WIDTH`).
        poses: receives the body poses at θ (B × :data:`POSE_WIDTH`).
        candidates: receives the indices of the candidate pairs, in order (P,).
        gaps: receives every pair's capsule distance, a lower bound of its distance [m] (P,).

    Returns:
        How many candidates were written.
    """
    _frames(chain, theta, frames)
    _pose_bodies(bodies, frames, poses, False)
    count = 0
    for k in range(pair_a.shape[0]):
        a = pair_a[k]
        b = pair_b[k]
        gap = _capsule_gap(poses[a], poses[b], bodies[a, B_RADIUS], bodies[b, B_RADIUS])
        gaps[k] = gap
        if gap < reach:
            candidates[count] = k
            count += 1
    return count


@helper
def _gap_along(bodies, vertices, pa, pb, a, b, nx, ny, nz):
    """The gap of bodies a and b (posed at ``pa``, ``pb``) along the unit n [m]."""
    ax, ay, az = _turn_back(pa, nx, ny, nz)
    bx, by, bz = _turn_back(pb, -nx, -ny, -nz)
    ha, _, _, _ = _support(bodies[a], vertices, ax, ay, az, 0.0, 0.0, 0.0)
    hb, _, _, _ = _support(bodies[b], vertices, bx, by, bz, 0.0, 0.0, 0.0)
    return nx * (pb[9] - pa[9]) + ny * (pb[10] - pa[10]) + nz * (pb[11] - pa[11]) - ha - hb


@helper
def _hull_face(body, vertices, x, y, z):
    """The direction (x, y, z) onto the face (or off the edge) a hull's vertices tie on along it.

    Vertices within :data:`FLAT` (times the hull's size) of the support value tie; three that
    span the largest triangle give the face normal, taken where it is within 10 :data:`FLAT`
    of the direction; two give an edge, whose component is dropped where under :data:`FLAT`.
    """
    first = int(body[B_FIRST])
    last = first + int(body[B_COUNT])
    value = -np.inf
    size = 0.0
    for k in range(first, last):
        value = max(value, x * vertices[k, 0] + y * vertices[k, 1] + z * vertices[k, 2])
        size = max(size, math.sqrt(vertices[k, 0] ** 2 + vertices[k, 1] ** 2
                                   + vertices[k, 2] ** 2))
    tied = np.empty(16, dtype=np.int64)
    count = 0
    for k in range(first, last):
        if count < 16 and x * vertices[k, 0] + y * vertices[k, 1] + z * vertices[k, 2] >= \
                value - 2.0 * FLAT * size:
            tied[count] = k
            count += 1
    if count == 2:
        p, q = tied[0], tied[1]
        ex, ey, ez = vertices[q, 0] - vertices[p, 0], vertices[q, 1] - vertices[p, 1], \
            vertices[q, 2] - vertices[p, 2]
        length = math.sqrt(ex * ex + ey * ey + ez * ez)
        if length > 0.0:
            along = (x * ex + y * ey + z * ez) / length
            if abs(along) < FLAT:
                return x - along * ex / length, y - along * ey / length, z - along * ez / length
        return x, y, z
    best = 0.0
    fx, fy, fz = x, y, z
    for i in range(count):
        for j in range(i + 1, count):
            for m in range(j + 1, count):
                p, q, r = tied[i], tied[j], tied[m]
                ux, uy, uz = vertices[q, 0] - vertices[p, 0], vertices[q, 1] - vertices[p, 1], \
                    vertices[q, 2] - vertices[p, 2]
                wx, wy, wz = vertices[r, 0] - vertices[p, 0], vertices[r, 1] - vertices[p, 1], \
                    vertices[r, 2] - vertices[p, 2]
                cx, cy, cz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
                area = math.sqrt(cx * cx + cy * cy + cz * cz)
                if area > best:
                    best = area
                    fx, fy, fz = cx / area, cy / area, cz / area
    if best > 0.0:
        if fx * x + fy * y + fz * z < 0.0:
            fx, fy, fz = -fx, -fy, -fz
        norm = math.sqrt(x * x + y * y + z * z)
        off = (x / norm - fx) ** 2 + (y / norm - fy) ** 2 + (z / norm - fz) ** 2
        if off < (10.0 * FLAT) ** 2:
            return fx, fy, fz
    return x, y, z


@helper
def _snapped(body, vertices, pose, nx, ny, nz, sign):
    """The unit normal (base_frame) with the components along which the shape is flat dropped.

    ``sign``: +1 where the shape's support is taken along the normal (body a), −1 against it.
    A box's, a cylinder's or a capsule's direction components under :data:`FLAT` (a face or an
    edge along the normal) become 0; a hull's direction becomes the normal of the face (or
    loses its component along the edge) its vertices nearly tie on.
    """
    x, y, z = _turn_back(pose, sign * nx, sign * ny, sign * nz)
    kind = body[B_KIND]
    if kind == BOX:
        x = 0.0 if abs(x) < FLAT else x
        y = 0.0 if abs(y) < FLAT else y
        z = 0.0 if abs(z) < FLAT else z
    elif kind == CYLINDER:
        z = 0.0 if abs(z) < FLAT else z
        if math.sqrt(x * x + y * y) < FLAT:
            x, y = 0.0, 0.0
    elif kind == CAPSULE:
        s = B_SEGMENT
        dx, dy, dz = body[s + 3] - body[s], body[s + 4] - body[s + 1], body[s + 5] - body[s + 2]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        if length > 0.0:
            along = (x * dx + y * dy + z * dz) / length
            if abs(along) < FLAT:
                x -= along * dx / length
                y -= along * dy / length
                z -= along * dz / length
    elif kind == CONVEX:
        x, y, z = _hull_face(body, vertices, x, y, z)
    norm = math.sqrt(x * x + y * y + z * z)
    if not norm > 0.5:
        return nx, ny, nz
    return _turn(pose, sign * x / norm, sign * y / norm, sign * z / norm)


@helper
def _best_snap(bodies, vertices, pa, pb, a, b, nx, ny, nz):
    """The unit n, or it snapped onto a face of a, of b or both: whichever gap is largest."""
    best = -np.inf
    bx, by, bz = nx, ny, nz
    for candidate in range(4):
        cx, cy, cz = nx, ny, nz
        if candidate & 1:
            cx, cy, cz = _snapped(bodies[a], vertices, pa, cx, cy, cz, 1.0)
        if candidate & 2:
            cx, cy, cz = _snapped(bodies[b], vertices, pb, cx, cy, cz, -1.0)
        gap = _gap_along(bodies, vertices, pa, pb, a, b, cx, cy, cz)
        if gap > best:
            best = gap
            bx, by, bz = cx, cy, cz
    return bx, by, bz


@helper
def _polished(bodies, vertices, pa, pb, a, b, nx, ny, nz):
    """The unit n turned, within :data:`POLISH` evaluations, to where the gap is largest.

    Nelder and Mead's simplex over the plane tangent to n (the gap has kinks: no derivative
    is trusted), from a simplex of :data:`POLISH_STEP`; n itself where nothing gains.
    """
    # A tangent basis (t, w) of n.
    if abs(nx) < 0.9:
        tx, ty, tz = 0.0, -nz, ny
    else:
        tx, ty, tz = nz, 0.0, -nx
    norm = math.sqrt(tx * tx + ty * ty + tz * tz)
    tx, ty, tz = tx / norm, ty / norm, tz / norm
    wx, wy, wz = ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx
    points = np.zeros((3, 2))
    points[1, 0] = POLISH_STEP
    points[2, 1] = POLISH_STEP
    values = np.empty(3)
    for i in range(3):
        values[i] = _tangent_gap(bodies, vertices, pa, pb, a, b, nx, ny, nz, tx, ty, tz, wx,
                                 wy, wz, points[i, 0], points[i, 1])
    start = values[0]
    spent = 3
    while spent < POLISH:
        order = np.argsort(-values)   # best first
        best, middle, worst = order[0], order[1], order[2]
        if abs(points[best, 0] - points[worst, 0]) + abs(points[best, 1] - points[worst, 1]) \
                < 1e-12:
            break
        cu = 0.5 * (points[best, 0] + points[middle, 0])
        cv = 0.5 * (points[best, 1] + points[middle, 1])
        ru, rv = 2.0 * cu - points[worst, 0], 2.0 * cv - points[worst, 1]
        reflected = _tangent_gap(bodies, vertices, pa, pb, a, b, nx, ny, nz, tx, ty, tz, wx,
                                 wy, wz, ru, rv)
        spent += 1
        if reflected > values[best]:
            eu, ev = 3.0 * cu - 2.0 * points[worst, 0], 3.0 * cv - 2.0 * points[worst, 1]
            expanded = _tangent_gap(bodies, vertices, pa, pb, a, b, nx, ny, nz, tx, ty, tz,
                                    wx, wy, wz, eu, ev)
            spent += 1
            if expanded > reflected:
                ru, rv, reflected = eu, ev, expanded
            points[worst, 0], points[worst, 1], values[worst] = ru, rv, reflected
        elif reflected > values[middle]:
            points[worst, 0], points[worst, 1], values[worst] = ru, rv, reflected
        else:
            ku, kv = 0.5 * (cu + points[worst, 0]), 0.5 * (cv + points[worst, 1])
            contracted = _tangent_gap(bodies, vertices, pa, pb, a, b, nx, ny, nz, tx, ty, tz,
                                      wx, wy, wz, ku, kv)
            spent += 1
            if contracted > values[worst]:
                points[worst, 0], points[worst, 1], values[worst] = ku, kv, contracted
            else:   # shrink towards the best
                for i in (middle, worst):
                    points[i, 0] = 0.5 * (points[i, 0] + points[best, 0])
                    points[i, 1] = 0.5 * (points[i, 1] + points[best, 1])
                    values[i] = _tangent_gap(bodies, vertices, pa, pb, a, b, nx, ny, nz, tx,
                                             ty, tz, wx, wy, wz, points[i, 0], points[i, 1])
                spent += 2
    best = int(np.argmax(values))
    if not values[best] > start:
        return nx, ny, nz
    cx = nx + points[best, 0] * tx + points[best, 1] * wx
    cy = ny + points[best, 0] * ty + points[best, 1] * wy
    cz = nz + points[best, 0] * tz + points[best, 1] * wz
    norm = math.sqrt(cx * cx + cy * cy + cz * cz)
    return cx / norm, cy / norm, cz / norm


@helper(inline=True)
def _tangent_gap(bodies, vertices, pa, pb, a, b, nx, ny, nz, tx, ty, tz, wx, wy, wz, u, v):
    """The gap along n + u t + v w, normalised."""
    cx = nx + u * tx + v * wx
    cy = ny + u * ty + v * wy
    cz = nz + u * tz + v * wz
    norm = math.sqrt(cx * cx + cy * cy + cz * cz)
    gap = _gap_along(bodies, vertices, pa, pb, a, b, cx / norm, cy / norm, cz / norm)
    return gap


@helper(inline=True)
def _to_body(pose, point, out, column):
    """``point`` (base_frame) in the frame of the body posed at ``pose``, into ``out``."""
    x, y, z = _turn_back(pose, point[0] - pose[9], point[1] - pose[10], point[2] - pose[11])
    out[column] = x
    out[column + 1] = y
    out[column + 2] = z


@compiled('void(float64[:], int64, float64, float64[:], float64[:], float64[:], float64[::1], '
          'float64[:, ::1], float64[:, ::1], int64[:, ::1], float64[:, ::1], float64[:, :, ::1], '
          'float64[:, :, ::1])')
def remember(theta, k, distance, point_a, point_b, normal, settings, bodies, vertices, ints,
             state, frames, poses):
    """Store pair ``k``'s exact query at θ (after :func:`scan` posed the bodies at θ).

    The normal goes into the frame of the body that carries it (:func:`_flat`), each witness
    point into its body's frame. The motion budget is how far the bodies may move before the
    bound is about :data:`LOOSENESS` loose, judged by how loose it was found now (looseness
    grows with the square of the motion as a normal turns), at most :data:`BUDGET_MAX`.

    Args:
        theta: θ [rad] (n,).
        k: the pair.
        distance: its signed distance [m].
        point_a: the witness point on body a [m] (3,).
        point_b: the witness point on body b [m] (3,).
        normal: the unit normal from a to b (3,).
        settings: the settings, as :func:`scan` left them.
        bodies: the body table.
        vertices: the convex shapes' vertices.
        ints: the pairs' bodies and lists.
        state: the pairs' state (pair ``k``'s is written).
        frames: the joint frames :func:`scan` left (at θ in their first half).
        poses: the body poses, likewise.
    """
    tick = settings[G_TICK]
    a = ints[k, I_A]
    b = ints[k, I_B]
    pa = poses[0, a]
    pb = poses[0, b]
    nx, ny, nz = normal[0], normal[1], normal[2]
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if not abs(norm - 1.0) < 1e-3:   # no normal (touching): along the witness points
        nx, ny, nz = point_b[0] - point_a[0], point_b[1] - point_a[1], point_b[2] - point_a[2]
        if distance < 0.0:
            nx, ny, nz = -nx, -ny, -nz
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not norm > 1e-12:   # nor those: from centre to centre
            nx, ny, nz = pb[9] - pa[9], pb[10] - pa[10], pb[11] - pa[11]
            norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not norm > 1e-12:
            nx, ny, nz, norm = 0.0, 0.0, 1.0, 1.0
    nx, ny, nz = nx / norm, ny / norm, nz / norm
    s = state[k]
    _to_body(pa, point_a, s, S_WITNESS_A)
    _to_body(pb, point_b, s, S_WITNESS_B)
    # GJK's normal can be a little off a face it lies along (the distance is right, the gap
    # along that normal a little short, to first order): snapped onto the faces, whichever
    # gives the largest gap. It is off the optimum by some 1e-5 rad too (the gap a few 1e-9 m
    # short, to second order): where the pair is inside d_s, and "no closer" is measured from
    # this bound, it is polished (and snapped again).
    nx, ny, nz = _best_snap(bodies, vertices, pa, pb, a, b, nx, ny, nz)
    if distance < settings[G_SAFETY]:
        nx, ny, nz = _polished(bodies, vertices, pa, pb, a, b, nx, ny, nz)
        nx, ny, nz = _best_snap(bodies, vertices, pa, pb, a, b, nx, ny, nz)
    # The normal turns with the body flat along it (the larger flat, if both are): with the
    # body nearer the base where neither is.
    ax, ay, az = _turn_back(pa, nx, ny, nz)
    bx, by, bz = _turn_back(pb, nx, ny, nz)
    flat_a = _flat(bodies[a], vertices, ax, ay, az)
    flat_b = _flat(bodies[b], vertices, bx, by, bz)
    if flat_a != flat_b:
        carrier = 1.0 if flat_b > flat_a else 0.0
    else:
        carrier = 1.0 if bodies[b, B_JOINT] < bodies[a, B_JOINT] else 0.0
    s[S_CARRIER] = carrier
    s[S_NORMAL], s[S_NORMAL + 1], s[S_NORMAL + 2] = (bx, by, bz) if carrier != 0.0 else \
        (ax, ay, az)
    moved = _motion(s, theta)
    budget = BUDGET_INITIAL
    if s[S_KNOWN] != 0.0 and s[S_EVALUATED] == tick and moved > 0.0:
        loose = max(distance - s[S_BOUND], LOOSENESS / 16.0)
        budget = min(moved * math.sqrt(LOOSENESS / loose), BUDGET_MAX)
    s[S_BUDGET] = budget
    s[S_KNOWN] = 1.0
    s[S_QUERIED] = tick
    s[S_BOUND] = distance
    s[S_DEADLINE] = -np.inf
    n = theta.shape[0]
    for j in range(n):
        s[S_FIXED + n + j] = theta[j]
