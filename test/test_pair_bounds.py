"""The tick's distance bounds (kernels/pair_bounds.py): never above coal's, rows their derivative.

Every shape the collision model has (box, cylinder, sphere, capsule, convex hull), on moving
links and in the base, at random configurations, along coal's normals and along random ones;
and the tick built on the bounds: where nothing constrains the step, a tick that queried
nothing gives the step of one that queried every pair; its compiled constrained step is the
Python form of the constrained step (:func:`safe_step`, here) with the bounds' check.
"""
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
import pytest

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import CollisionAvoidance
from trajectory_ik.core import IKSettings
from trajectory_ik.core import Obstacle
from trajectory_ik.core import RobotModel
from trajectory_ik.core import solve_step
from trajectory_ik.core import TrackingController
from trajectory_ik.core.collision.geometry import convex_hull
from trajectory_ik.core.collision.geometry import points_capsule
from trajectory_ik.core.collision.geometry import pose_matrix
from trajectory_ik.core.collision.geometry import primitive_shape
from trajectory_ik.core.collision.geometry import Shape
from trajectory_ik.core.collision.model import Body
from trajectory_ik.core.collision.model import CollisionModel
from trajectory_ik.core.kernels import least_distance
from trajectory_ik.core.kernels import pair_bounds as kernel
from trajectory_ik.core.kernels import safe_step as safe_step_kernel
from trajectory_ik.core.kernels.chain import FRAME_WIDTH
from trajectory_ik.core.kernels.safe_step import LEVEL_FACTORS
from trajectory_ik.core.kernels.safe_step import MAX_ROUNDS
from trajectory_ik.core.kernels.safe_step import SHORTENING
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.demo import example_paths as paths

ARM = RobotModel.from_file(bundled.urdf_path('arm7'))
READY = bundled.ready_pose('arm7', 7)
HAND = ARM.forward_kinematics(READY).translation
OBSTACLES = [Obstacle('box', (0.12, 0.2, 0.08), (0.45, 0.1, 0.5), (0.1, 0.2, 0.0, 0.97), id=1),
             Obstacle('sphere', (0.06,), (0.3, -0.3, 0.7), id=2),
             Obstacle('cylinder', (0.05, 0.3), (0.5, -0.1, 0.3), (0.5, 0.0, 0.0, 0.87), id=3),
             Obstacle('box', (0.05, 0.1, 0.04), (0.05, 0.0, 0.08), frame_id='link_6', id=4)]


# -- the constrained step's Python form, that the compiled one is tested against ---------------
#
# The step nearest today's that keeps every close pair's distance where the damper allows:
# given today's step Δθ* (the unconstrained minimum of the damped least-squares objective),
# its metric M = Jᵀ J + λ² W, linear rows A Δθ ≥ b (first-order distance rates) and per-joint
# bounds, :func:`safe_step` returns the step minimising ½ (Δθ − Δθ*)ᵀ M (Δθ − Δθ*) under them,
# then checks it against the distances (not their linearisation) through a callback. Each pair
# that falls short adds a row linearised at the trial step, and the QP is solved again, a few
# rounds at most; a step still failing the check is shortened until it passes. Fallbacks when
# the constraints cannot all hold, safety before smoothness: first the damper's rows are
# relaxed to the safety distance itself, then the acceleration bounds go, then the step is
# zero. The controller's tick runs the same levels, rounds and shortening compiled
# (:mod:`trajectory_ik.core.kernels.safe_step`).

# How far the acceleration bounds are widened, in turn, before they are dropped.
RELEASE_FACTORS = LEVEL_FACTORS[2:5]


@dataclass
class StepBounds:
    """Per-joint bounds on the step Δθ [rad].

    Attributes:
        low, high: the hard bounds (position limits as the tick approaches them, velocity
            limits times Δt).
        last: the last step (ω_n Δt) [rad].
        change: how much the step may differ from the last one, per joint, at the
            acceleration limit (a Δt²) [rad].
    """

    low: np.ndarray
    high: np.ndarray
    last: np.ndarray
    change: float

    def accelerating(self, factor: float = 1.0) -> tuple:
        """``(low, high)``: the hard bounds within ``factor`` times the acceleration limit."""
        return (np.maximum(self.low, self.last - factor * self.change),
                np.minimum(self.high, self.last + factor * self.change))


@dataclass
class SafeStep:
    """What :func:`safe_step` found.

    Attributes:
        delta_theta: the step [rad].
        releases_acceleration: the acceleration bounds had to be widened or dropped (the
            caller must not apply its own acceleration limit to this step either).
        rounds: QP solves used; shortened: whether the step had to be shortened.
    """

    delta_theta: np.ndarray
    releases_acceleration: bool
    rounds: int
    shortened: bool = False


def _solve(metric, x_star, rows, rhs, low, high) -> Optional[np.ndarray]:
    """The QP's solution, or None when its constraints cannot all hold."""
    out = np.empty(x_star.shape[0])
    if not np.all(low <= high):
        return None
    status = least_distance.constrained_step(
        *(np.ascontiguousarray(a, dtype=float) for a in (metric, x_star, rows, rhs, low, high)),
        out)
    return out if status == least_distance.SOLVED else None


def safe_step(metric: np.ndarray, x_star: np.ndarray, rows: np.ndarray, rhs: np.ndarray,
              floor_rhs: np.ndarray, bounds: StepBounds, missed: Callable) -> SafeStep:
    """The step nearest ``x_star`` in ``metric`` meeting the rows, checked by ``missed``.

    Args:
        metric: M, symmetric positive definite (n×n).
        x_star: Δθ*, today's step (n,).
        rows: A of the rows A Δθ ≥ b (K×n).
        rhs: their b, the damper's (K,).
        floor_rhs: the least they may be relaxed to: the safety distance itself (K,).
        bounds: the :class:`StepBounds`.
        missed: ``missed(Δθ, b) -> (rows, rhs)``: the pairs whose true distances at θ + Δθ
            fall short of what the rows' ``b`` asked, each as a row linearised there (empty
            arrays: none).

    The levels tried, in order: the damper's rows within the acceleration bounds; the rows
    relaxed to the safety distance, within them; the relaxed rows within 4, 16 and 64 times
    the acceleration bounds (the smallest jump of the command that keeps the distance), then
    within the hard bounds only.
    """
    n = x_star.shape[0]
    levels = ((rhs,) + bounds.accelerating(), (floor_rhs,) + bounds.accelerating()) + tuple(
        (floor_rhs,) + bounds.accelerating(factor) for factor in RELEASE_FACTORS) + (
        (floor_rhs, bounds.low, bounds.high),)
    level, step = 0, None
    extra_rows, extra_rhs = np.empty((0, n)), np.empty(0)
    for round_ in range(1, MAX_ROUNDS + 1):
        step = None
        while step is None and level < len(levels):
            b, low, high = levels[level]
            step = _solve(metric, x_star, np.vstack([rows, extra_rows]),
                          np.concatenate([b, extra_rhs]), low, high)
            if step is None:
                # A looser level: the rows added for the stricter one no longer apply.
                level += 1
                extra_rows, extra_rhs = np.empty((0, n)), np.empty(0)
        if step is None:
            break
        more_rows, more_rhs = missed(step, levels[level][0])
        if not len(more_rhs):
            return SafeStep(step, level >= 2, round_)
        extra_rows = np.vstack([extra_rows, more_rows])
        extra_rhs = np.concatenate([extra_rhs, more_rhs])
    if step is not None:
        b = levels[min(level, len(levels) - 1)][0]
        for factor in SHORTENING:
            if not len(missed(factor * step, b)[1]):
                return SafeStep(factor * step, True, MAX_ROUNDS, shortened=True)
    return SafeStep(np.zeros(n), True, MAX_ROUNDS, shortened=True)


def extra_body(link, shape, position, quaternion):
    """A body of ``shape`` fixed in ``link`` (as a mesh or a capsule of a URDF would be)."""
    collision = CollisionModel(ARM)
    joint, placement = collision.frame_placement(link)
    origin = pose_matrix(position, rotation_from_quaternion(quaternion))
    return Body(f'extra {shape.description}', link, joint, placement @ origin, shape)


def hull_shape(seed):
    points = np.random.default_rng(seed).normal(size=(60, 3)) * [0.04, 0.03, 0.06]
    hull = convex_hull(points)
    segment, radius = points_capsule(np.asarray(hull.points()))
    return Shape(hull, np.eye(4), segment, radius, 'mesh (convex hull)')


@pytest.fixture(scope='module')
def scene():
    """Every kind of shape, moving and fixed, and every pair of bodies on different joints."""
    collision = CollisionModel(ARM)
    collision.set_obstacles(OBSTACLES)
    extras = [extra_body('link_4', hull_shape(0), (0.0, 0.08, 0.05), (0.3, 0.0, 0.2, 0.93)),
              extra_body('link_2', primitive_shape('capsule', (0.03, 0.1), np.eye(4)),
                         (0.08, 0.0, 0.0), (0.0, 0.6, 0.0, 0.8)),
              extra_body('base_link', hull_shape(1), (0.4, 0.3, 0.4), (0.0, 0.0, 0.0, 1.0))]
    collision.bodies = collision.bodies + extras
    collision._rebuild()
    count = len(collision.bodies)
    pairs = [(a, b) for a in range(count) for b in range(a + 1, count)
             if collision.bodies[a].joint != collision.bodies[b].joint]
    kinds = {collision.body_table[k, kernel.B_KIND] for k in range(count)}
    assert kinds == {kernel.CAPSULE, kernel.BOX, kernel.CYLINDER, kernel.CONVEX}
    return collision, pairs


def tables(collision, pairs):
    """The arrays :mod:`.pair_bounds` takes, for ``pairs`` of ``collision``."""
    n = ARM.dof
    ints = np.zeros((len(pairs), 4), dtype=np.int64)
    ints[:, :2] = pairs
    state = np.zeros((len(pairs), kernel.state_width(n)))
    state[:, kernel.S_FIXED:kernel.S_FIXED + n] = collision.pair_levers(pairs)
    frames = np.zeros((2, ARM.kinematic_chain.shape[0], FRAME_WIDTH))
    poses = np.zeros((2, len(collision.bodies), kernel.POSE_WIDTH))
    return ints, state, frames, poses


def bounds(collision, tables_, q):
    """Every pair's bound, upper bound and row at ``q``."""
    ints, state, frames, poses = tables_
    out = np.zeros((len(ints), kernel.VALUES + ARM.dof))
    kernel.evaluate(q, ARM.kinematic_chain, collision.body_table, collision.vertex_table, ints,
                    state, frames, poses, np.arange(len(ints)), out)
    return out


def set_normals(state, normals, carriers, poses, pairs):
    """Store world ``normals`` (one per pair) as carried by body a (0) or b (1)."""
    for k, ((a, b), normal, carrier) in enumerate(zip(pairs, normals, carriers)):
        rotation = poses[0, b if carrier else a, :9].reshape(3, 3)
        state[k, kernel.S_NORMAL:kernel.S_NORMAL + 3] = rotation.T @ normal
        state[k, kernel.S_CARRIER] = carrier


def test_the_bound_never_exceeds_coals_distance_and_meets_it_after_a_query(scene):
    collision, pairs = scene
    tables_ = tables(collision, pairs)
    ints, state, frames, poses = tables_
    settings = np.zeros(kernel.settings_size(ARM.dof, ARM.kinematic_chain.shape[0]))
    rng = np.random.default_rng(0)
    tight = 0
    for q in rng.uniform(ARM.limits.lower, ARM.limits.upper, size=(25, ARM.dof)):
        collision.update(q)
        found = [collision.distance(*pair) for pair in pairs]
        distance = np.array([f.distance for f in found])
        # At most coal's distance (which GJK gives to 1e-9, EPA, overlapping, to 1e-5).
        slack = np.where(distance > 0.0, 1e-9, 1e-5)
        bounds(collision, tables_, q)   # poses the bodies
        normals = rng.normal(size=(len(pairs), 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        set_normals(state, normals, rng.integers(0, 2, len(pairs)), poses, pairs)
        assert np.all(bounds(collision, tables_, q)[:, kernel.V_BOUND] <= distance + slack)
        # After a query (remember: coal's normal, snapped onto the faces it lies along, and
        # polished where the pair is inside the safety distance: here, all of them, then none).
        apart = distance > 1e-4
        for safety, atol in ((1.0, 3e-9), (0.0, 1e-8)):
            settings[kernel.G_SAFETY] = safety
            for k, f in enumerate(found):
                kernel.remember(q, k, f.distance, f.point_a, f.point_b, f.normal, settings,
                                collision.body_table, collision.vertex_table, ints, state,
                                frames, poses)
            out = bounds(collision, tables_, q)
            gap = out[:, kernel.V_BOUND]
            assert np.all(gap <= distance + slack)
            np.testing.assert_allclose(gap[apart], distance[apart], atol=atol)
            np.testing.assert_allclose(gap[~apart], distance[~apart], atol=1e-4)
        # The witness points, carried by their bodies, bound it from above.
        assert np.all(out[apart, kernel.V_UPPER] >= distance[apart] - 1e-9)
        tight += int(np.sum(apart))
    assert tight > 1000


def test_the_rows_are_the_bounds_derivatives(scene):
    collision, pairs = scene
    tables_ = tables(collision, pairs)
    ints, state, frames, poses = tables_
    rng = np.random.default_rng(1)
    h = 1e-6
    compared = 0
    for q in rng.uniform(ARM.limits.lower, ARM.limits.upper, size=(8, ARM.dof)):
        bounds(collision, tables_, q)
        normals = rng.normal(size=(len(pairs), 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        set_normals(state, normals, rng.integers(0, 2, len(pairs)), poses, pairs)
        out = bounds(collision, tables_, q)
        gap, rows = out[:, kernel.V_BOUND], out[:, kernel.VALUES:]
        for j in range(ARM.dof):
            step = h * np.eye(ARM.dof)[j]
            up = bounds(collision, tables_, q + step)[:, kernel.V_BOUND]
            down = bounds(collision, tables_, q - step)[:, kernel.V_BOUND]
            # Where the bound has a kink (a support point jumping between corners) it has no
            # derivative: compare where it has one.
            smooth = np.abs((up - gap) - (gap - down)) < 1e-3 * h
            np.testing.assert_allclose(rows[smooth, j], (up - down)[smooth] / (2 * h),
                                       atol=1e-6)
            compared += int(np.sum(smooth))
    assert compared > 0.8 * 8 * ARM.dof * len(pairs)


def circle_controller(avoidance):
    controller = TrackingController(ARM, 0.001, collision_avoidance=avoidance)
    controller.tick(0.0, READY)
    times, positions, velocities = paths.circle(HAND, radius=0.1, speed=0.2)
    controller.set_trajectory(0.001, times, positions, linear_velocities=velocities)
    return controller


def scene_obstacles():
    """The bench's scene (collision_bench.scene): a box under the circle, nine more."""
    x, y, z = HAND
    return [Obstacle('box', (0.2, 0.35, 0.06), (x, y - 0.1, z - 0.11), id=0),
            Obstacle('sphere', (0.04,), (x, y + 0.14, z + 0.02), id=1),
            Obstacle('cylinder', (0.03, 0.6), (x - 0.25, y + 0.25, 0.3), id=2),
            Obstacle('sphere', (0.05,), (0.127, 0.0, 0.87), id=4),
            Obstacle('box', (1.2, 1.2, 0.02), (0.2, 0.0, -0.05), id=8),
            Obstacle('sphere', (0.03,), (x - 0.15, y - 0.22, z + 0.17), id=9)]


def test_a_tick_that_queried_nothing_steps_as_one_that_queried_every_pair():
    lazy = CollisionAvoidance(ARM, obstacles=scene_obstacles(), samples=200)
    eager = CollisionAvoidance(ARM, obstacles=scene_obstacles(), samples=200)
    controllers = [circle_controller(lazy), circle_controller(eager)]
    q = READY.copy()
    same = quiet = 0
    for k in range(1500):
        # The eager one forgets every bound: each pair within its capsules' reach is queried.
        eager._state[:, kernel.S_KNOWN] = 0.0
        eager._state[:, kernel.S_DEADLINE] = -np.inf
        queried = lazy.queries
        lazy_result = controllers[0].tick(0.001 * (k + 1), q)
        eager_result = controllers[1].tick(0.001 * (k + 1), q)
        if not lazy.constrained and not eager.constrained:
            assert np.array_equal(lazy_result.command, eager_result.command)
            same += 1
            quiet += lazy.queries == queried and lazy.active_pairs > 0
        # Both arms follow the lazy one's commands, so each tick starts from the same state.
        q = q + lazy_result.command * 0.001
        controllers[1].theta, controllers[1].omega = (controllers[0].theta.copy(),
                                                      controllers[0].omega.copy())
    assert same > 500 and quiet > 300
    assert eager.queries > 20 * lazy.queries


def test_the_compiled_constrained_step_is_the_python_one_with_the_bounds_check():
    box = Obstacle('box', (0.4, 0.4, 0.1), (HAND[0], HAND[1], HAND[2] - 0.1))
    avoidance = CollisionAvoidance(ARM, obstacles=[box], samples=0)
    rng = np.random.default_rng(2)
    jacobian = ARM.jacobian(READY)[:3]
    lower, upper, omega = ARM.limits.lower, ARM.limits.upper, np.zeros(ARM.dof)
    compared = 0
    for trial in range(30):
        delta_r = rng.normal(size=3) * 1e-3 + np.array([0.0, 0.0, -1e-3])
        ik = solve_step(jacobian, delta_r, READY, 0.001, IKSettings())
        avoidance.constrain(ik, jacobian, delta_r, READY, 0.001, IKSettings(), lower, upper,
                            omega, 50.0)
        if not avoidance.constrained:
            continue
        # The Python form, on what the last scan left.
        count = int(avoidance._counts[kernel.C_ACTIVE])
        out = avoidance._out[:count]
        metric = jacobian.T @ jacobian + 1e-6 * np.eye(ARM.dof)
        reach = ARM.limits.velocity * 0.001
        bounds_ = StepBounds(np.maximum(lower - READY, -reach), np.minimum(upper - READY, reach),
                             omega * 0.001, 50.0 * 1e-6 * (1 - 1e-9))
        step = solve_step(jacobian, delta_r, READY, 0.001, IKSettings()).delta_theta
        rows, rhs, which = np.zeros((count, ARM.dof)), np.zeros(count + ARM.dof), np.zeros(
            count, dtype=np.int64)

        def missed(trial_step, b):
            short = kernel.check(READY, trial_step, np.ascontiguousarray(b),
                                 ARM.kinematic_chain, avoidance._settings, avoidance._bodies,
                                 avoidance._vertices, avoidance._ints, avoidance._state,
                                 avoidance._frames, avoidance._poses, avoidance._out,
                                 avoidance._counts, rows, rhs, which)
            return rows[:short].copy(), rhs[:short].copy()
        python = safe_step(metric, step, np.ascontiguousarray(out[:, kernel.VALUES:]),
                           out[:, kernel.V_CHANGE].copy(), out[:, kernel.V_FLOOR].copy(),
                           bounds_, missed)
        compiled = np.zeros(ARM.dof)
        answer = safe_step_kernel.safe_step(
            READY, step, jacobian, np.ones(ARM.dof), 1e-3, lower, upper, omega,
            ARM.kinematic_chain, avoidance._settings, avoidance._bodies, avoidance._vertices,
            avoidance._ints, avoidance._state, avoidance._frames, avoidance._poses,
            avoidance._out, avoidance._counts, compiled)
        assert answer == safe_step_kernel.FOUND   # every pair was queried this tick
        np.testing.assert_allclose(compiled, python.delta_theta, atol=1e-12)
        assert bool(avoidance._counts[kernel.C_RELEASED]) == python.releases_acceleration
        compared += 1
    assert compared > 10
