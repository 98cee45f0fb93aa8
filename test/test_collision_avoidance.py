"""The constrained step: today's step where nothing is near, the damper where something is."""
import math

import numpy as np
import pytest
from scipy.optimize import minimize

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import CollisionAvoidance
from trajectory_ik.core import CollisionSettings
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import IKSettings
from trajectory_ik.core import Obstacle
from trajectory_ik.core import ParameterError
from trajectory_ik.core import RobotModel
from trajectory_ik.core import solve_step
from trajectory_ik.core import TrackingController
from trajectory_ik.core.collision.avoidance import OVERLAP_TOLERANCE
from trajectory_ik.core.collision.avoidance import SAFETY_SLACK
from trajectory_ik.core.kernels import least_distance
from trajectory_ik.demo import example_paths as paths

ARM = RobotModel.from_file(bundled.urdf_path('arm7'))
READY = bundled.ready_pose('arm7', 7)
HAND = ARM.forward_kinematics(READY).translation
DT = 0.001
SETTINGS = CollisionSettings()


@pytest.fixture(scope='module')
def avoidance():
    return CollisionAvoidance(ARM, samples=300)


def today(q, delta_r, settings=None):
    """Today's step at ``q`` and what it was made from."""
    jacobian = ARM.jacobian(q)[:3]
    ik_settings = settings or IKSettings(rest_pose=READY, pullback_gain=1.0)
    lower, upper = ARM.limits.lower, ARM.limits.upper
    return solve_step(jacobian, delta_r, q, DT, ik_settings, lower=lower, upper=upper), (
        jacobian, delta_r, q, DT, ik_settings, lower, upper, np.zeros(ARM.dof), 1e6)


def test_with_nothing_near_the_step_is_todays_object(avoidance):
    avoidance.set_obstacles([Obstacle('sphere', (0.05,), (-0.6, 0.6, 1.2))])
    avoidance.update_settings(CollisionSettings(influence_distance=0.035))
    try:
        ik, args = today(READY, np.array([0.0, 2e-4, -1e-4]))
        before = ik.delta_theta.copy()
        assert avoidance.constrain(ik, *args) is ik
        assert avoidance.active_pairs == 0 and avoidance.closest is None
        assert np.array_equal(ik.delta_theta, before)
    finally:
        avoidance.update_settings(SETTINGS)
        avoidance.set_obstacles([])


def test_a_larger_influence_distance_at_run_time_finds_the_pairs_it_now_reaches(avoidance):
    # Far pairs are skipped until their bodies could have closed the gap to d_i: a new d_i
    # must not inherit that. The wrist pair is 4 cm apart at the ready pose.
    avoidance.set_obstacles([])
    avoidance.update_settings(CollisionSettings(influence_distance=0.035))
    try:
        for k in range(3):
            ik, args = today(READY + 1e-6 * k, np.zeros(3))
            avoidance.constrain(ik, *args)
            assert avoidance.active_pairs == 0
        avoidance.update_settings(CollisionSettings(influence_distance=0.1))
        ik, args = today(READY + 3e-6, np.zeros(3))
        avoidance.constrain(ik, *args)
        assert avoidance.active_pairs >= 1
        assert {avoidance.closest.body_a, avoidance.closest.body_b} == {'link_5', 'link_7'}
    finally:
        avoidance.update_settings(SETTINGS)


def run_circle(avoidance, settings, ticks=1500):
    """Commands of a controller (with ``avoidance``, or None) along the standard circle."""
    controller = TrackingController(ARM, DT, settings, collision_avoidance=avoidance)
    q = READY.copy()
    controller.tick(0.0, q)
    times, positions, velocities = paths.circle(HAND, radius=0.1, speed=0.2)
    controller.set_trajectory(DT, times, positions, linear_velocities=velocities)
    commands, active = [], []
    for k in range(ticks):
        result = controller.tick(DT * (k + 1), q)
        commands.append(result.command)
        active.append(avoidance.active_pairs if avoidance else 0)
        q = q + result.command * DT
    return np.array(commands), np.array(active)


@pytest.mark.parametrize('influence', [0.035, 0.1])
def test_a_controller_far_from_everything_commands_what_it_did_without(avoidance, influence):
    # At 3.5 cm no pair of the ready arm is within reach; at 10 cm the wrist pair (4 cm) is,
    # but never binds: both ways the commands are today's, to the bit.
    avoidance.update_settings(CollisionSettings(influence_distance=influence))
    try:
        settings = ControllerSettings(settings_blend_time=0.0)
        without, _ = run_circle(None, settings)
        with_it, active = run_circle(avoidance, settings)
    finally:
        avoidance.update_settings(SETTINGS)
    assert np.abs(with_it - without).max() <= 1e-12
    assert np.array_equal(with_it, without)
    assert (active.max() == 0) == (influence < 0.04)
    assert not avoidance.constrained


def hand_above_box(gap):
    """An obstacle whose top is ``gap`` [m] below link_7 at the ready pose, and that distance."""
    probe = CollisionAvoidance(ARM, obstacles=[Obstacle('box', (0.4, 0.4, 0.1),
                                                        (HAND[0], HAND[1], 0.0))], samples=0)
    link_7 = [k for k, b in enumerate(probe.collision.bodies) if b.name == 'link_7'][0]
    probe.collision.update(READY)
    drop = probe.collision.distance(link_7, len(probe.collision.bodies) - 1).distance - gap
    box = Obstacle('box', (0.4, 0.4, 0.1), (HAND[0], HAND[1], drop))
    return box, link_7


@pytest.mark.parametrize('sideways', [0.0, 3e-4])
def test_a_step_into_an_obstacle_stops_at_the_damper_and_slides(avoidance, sideways):
    box, link_7 = hand_above_box(0.03)
    avoidance.set_obstacles([box])
    try:
        # One tick with the box in place first: on the first tick after new obstacles the step
        # stands still (a test run alone, or on its own xdist worker, saw that tick).
        still, still_args = today(READY - 1e-9, np.zeros(3))
        avoidance.constrain(still, *still_args)
        ik, args = today(READY, np.array([0.0, sideways, -1e-3]))   # 1 m/s down (and aside)
        free = ik.delta_theta.copy()
        avoidance.constrain(ik, *args)
        assert avoidance.constrained
        collision = avoidance.collision
        obstacle = len(collision.bodies) - 1
        collision.update(READY)
        before = collision.distance(link_7, obstacle).distance
        collision.update(READY + ik.delta_theta)
        after = collision.distance(link_7, obstacle).distance
        s = avoidance.settings
        allowed = -s.approach_speed * DT * (before - s.safety_distance) / (
            s.influence_distance - s.safety_distance)
        assert after - before >= allowed - 1e-8
        assert after - before == pytest.approx(allowed, abs=2e-6)   # at the bound, not short
        moved = ARM.jacobian(READY)[:3] @ ik.delta_theta
        if sideways:   # the sideways part of the wish is kept
            assert moved[1] == pytest.approx(sideways, rel=0.05)
        assert np.linalg.norm(ARM.jacobian(READY)[:3] @ free - args[1]) < 1e-5   # would go
    finally:
        avoidance.set_obstacles([])


def test_the_closest_pair_is_reported(avoidance):
    box, _ = hand_above_box(0.03)
    avoidance.set_obstacles([box])
    try:
        ik, args = today(READY, np.zeros(3))
        avoidance.constrain(ik, *args)
        assert (avoidance.closest.body_a, avoidance.closest.body_b) == ('link_7', '0')
        assert avoidance.closest.distance == pytest.approx(0.03, abs=1e-6)
        avoidance.update_settings(CollisionSettings(collision_avoidance=False))
        avoidance.constrain(ik, *args)
        assert avoidance.closest is None
    finally:
        avoidance.update_settings(SETTINGS)
        avoidance.set_obstacles([])


def test_an_obstacle_through_a_link_never_gets_closer_and_nothing_breaks(avoidance):
    # A post through link_1: that pair cannot separate; the arm must still never bring any
    # pair closer, nor stall in NaN.
    avoidance.set_obstacles([Obstacle('cylinder', (0.03, 0.3), (0.06, 0.0, 0.25))])
    try:
        controller = TrackingController(ARM, DT, collision_avoidance=avoidance)
        q = READY.copy()
        controller.tick(0.0, q)
        controller.set_target_pose(DT, HAND + np.array([0.0, 0.1, 0.05]))
        for k in range(400):
            before = {pair: d.distance for pair, d in avoidance.close_pairs(q, 0.1)}
            result = controller.tick(DT * (k + 1), q)
            assert np.all(np.isfinite(result.command))
            q = result.theta
            after = {pair: d.distance for pair, d in avoidance.close_pairs(q, 0.2)}
            for pair, distance in before.items():
                if distance < SETTINGS.safety_distance - SAFETY_SLACK:   # EPA if overlapping
                    assert after[pair] >= distance - (1e-8 if distance > 0 else OVERLAP_TOLERANCE)
                else:
                    assert after[pair] >= SETTINGS.safety_distance - SAFETY_SLACK - 1e-8
    finally:
        avoidance.set_obstacles([])


def test_a_new_obstacle_in_front_of_a_fast_hand_wins_over_the_acceleration_limit(avoidance):
    controller = TrackingController(ARM, DT, collision_avoidance=avoidance)
    q = READY.copy()
    controller.tick(0.0, q)
    controller.set_target_pose(DT, HAND + np.array([0.0, 0.0, -0.3]))
    for k in range(300):   # under way, downwards
        q = controller.tick(DT * (k + 1), q).theta
    hand = ARM.forward_kinematics(q).translation
    box = Obstacle('box', (0.4, 0.4, 0.1), (hand[0], hand[1], hand[2] - 0.05 - 0.07))
    avoidance.set_obstacles([box])
    try:
        released = False
        for k in range(300, 600):
            before = {p: d.distance for p, d in avoidance.close_pairs(q, 0.1)
                      if p[1] == len(avoidance.collision.bodies) - 1}
            result = controller.tick(DT * (k + 1), q)
            released = released or avoidance.releases_acceleration
            q = result.theta
            for pair, distance in before.items():
                after = avoidance.collision
                after.update(q)
                assert after.distance(*pair).distance >= min(
                    distance, SETTINGS.safety_distance - SAFETY_SLACK) - 1e-8
        assert released
    finally:
        avoidance.set_obstacles([])


def test_settings_are_checked():
    for bad, match in (({'safety_distance': -0.01}, 'safety_distance: expected a number ≥ 0'),
                       ({'influence_distance': math.nan}, 'influence_distance: expected a fin'),
                       ({'approach_speed': 0.0}, 'approach_speed: expected a number > 0'),
                       ({'disabled_collision_pairs': ['link_1']}, 'two link names'),
                       ({'influence_distance': 0.02, 'safety_distance': 0.02}, 'larger than')):
        with pytest.raises(ParameterError, match=match):
            CollisionSettings(**bad)


def test_a_larger_safety_distance_at_run_time_checks_fewer_pairs(avoidance):
    before = set(avoidance.checked_pairs)
    avoidance.update_settings(CollisionSettings(safety_distance=0.09))
    try:
        assert set(avoidance.checked_pairs) < before
        assert ('link_5', 'link_7') not in avoidance.checked_pairs   # within 9 cm nearly always
    finally:
        avoidance.update_settings(SETTINGS)
    assert set(avoidance.checked_pairs) == before
    with pytest.raises(ParameterError):
        avoidance.update_settings(CollisionSettings(disabled_collision_pairs=['link_1 nope']))
    assert set(avoidance.checked_pairs) == before


@pytest.mark.parametrize('form', ['compiled', 'python'])
def test_the_qp_finds_the_optimum(form):
    solve = least_distance.constrained_step
    solve = solve if form == 'compiled' else getattr(solve, 'py_func', solve)
    rng = np.random.default_rng(0)
    n = 7
    for trial in range(40 if form == 'compiled' else 8):
        jacobian = rng.normal(size=(3, n))
        metric = jacobian.T @ jacobian + 4e-4 * np.diag(rng.uniform(0.5, 2.0, n))
        x_star = rng.normal(size=n) * 1e-3
        rows = rng.normal(size=(rng.integers(0, 8), n))
        b = rng.normal(size=rows.shape[0]) * 1e-4
        low, high = np.full(n, -2e-3), np.full(n, 2e-3)
        low[0] = -np.inf if trial % 3 == 0 else low[0]
        out = np.empty(n)
        assert solve(metric, x_star, rows, b, low, high, out) == least_distance.SOLVED
        assert np.all(rows @ out >= b - 1e-9)
        assert np.all((out >= low - 1e-12) & (out <= high + 1e-12))
        reference = minimize(lambda x: 0.5 * (x - x_star) @ metric @ (x - x_star),
                             np.clip(x_star, low, high), jac=lambda x: metric @ (x - x_star),
                             bounds=list(zip(low, high)), method='SLSQP',
                             constraints=[{'type': 'ineq', 'fun': lambda x, r=r, c=c: r @ x - c}
                                          for r, c in zip(rows, b)],
                             options={'ftol': 1e-16, 'maxiter': 1000})
        cost = 0.5 * (out - x_star) @ metric @ (out - x_star)
        assert cost <= reference.fun * (1 + 1e-9) + 1e-18
    out = np.empty(n)
    assert solve(np.eye(n), np.zeros(n), np.vstack([np.eye(n)[0], -np.eye(n)[0]]),
                 np.array([1.0, -1.5]), np.full(n, -2.0), np.full(n, 2.0),
                 out) == least_distance.SOLVED
    assert out[0] == pytest.approx(1.0) and np.allclose(out[1:], 0.0)
    assert solve(np.eye(n), np.zeros(n), np.vstack([np.eye(n)[0], -np.eye(n)[0]]),
                 np.array([1.0, -0.5]), np.full(n, -2.0), np.full(n, 2.0),
                 out) == least_distance.INFEASIBLE
