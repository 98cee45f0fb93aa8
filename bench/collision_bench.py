"""``make bench`` section ``collision``: the controller tick with collision avoidance on and off.

The 7-DOF arm follows a circle whose lowest quarter dips into a box (so the hand slides over
it), among nine more obstacles, some within the influence distance of the arm as it moves,
with self-collision on: the scene of the issue. Two controllers, one with avoidance and one
without, run the same circle in alternating blocks of ticks (the arm following each exactly),
so both are timed on the same machine load. The target: the tick with avoidance at most
:data:`TARGET_RATIO` times the tick without, median (``budget_us``). Beside the tick: how many
exact distance queries (coal) the ticks made, how many pairs were within the influence
distance, how often the step had to change, and, for comparison, what querying every pair
within reach exactly would cost at the same joint angles (``distance_queries_us``: forward
kinematics, broad phase and coal for the candidates; the tick does not do that any more, it
bounds them, :mod:`trajectory_ik.core.kernels.pair_bounds`).
"""
from __future__ import annotations

import time

import numpy as np

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import CollisionAvoidance
from trajectory_ik.core import Obstacle
from trajectory_ik.core import TrackingController
from trajectory_ik.demo import example_paths as paths

PERIOD = 0.001
BLOCK = 500   # ticks per controller per round
TARGET_RATIO = 2.0   # the tick with avoidance at most this times the tick without, median


def scene(hand: np.ndarray) -> list:
    """The ten obstacles, around the arm at its ready pose with the hand at ``hand``."""
    x, y, z = hand
    return [
        Obstacle('box', (0.2, 0.35, 0.06), (x, y - 0.1, z - 0.11), id=0),   # under the circle
        Obstacle('sphere', (0.04,), (x, y + 0.14, z + 0.02), id=1),          # beside the start
        Obstacle('cylinder', (0.03, 0.6), (x - 0.25, y + 0.25, 0.3), id=2),  # a post
        Obstacle('box', (0.05, 0.05, 0.3), (x - 0.4, y - 0.35, z + 0.1), id=3),
        Obstacle('sphere', (0.05,), (0.127, 0.0, 0.87), id=4),               # over the elbow
        Obstacle('sphere', (0.05,), (-0.3, 0.3, 0.6), id=5),
        Obstacle('box', (0.1, 0.1, 0.1), (-0.4, -0.3, 0.3), id=6),
        Obstacle('cylinder', (0.05, 0.2), (0.0, 0.45, 0.8), (0.7071, 0.0, 0.0, 0.7071), id=7),
        Obstacle('box', (1.2, 1.2, 0.02), (0.2, 0.0, -0.05), id=8),         # the table
        Obstacle('sphere', (0.03,), (x - 0.15, y - 0.22, z + 0.17), id=9)]


def _controller(model, ready, avoidance, trajectory):
    controller = TrackingController(model, PERIOD, collision_avoidance=avoidance)
    controller.tick(0.0, ready)
    times, positions, velocities = trajectory
    controller.set_trajectory(PERIOD, times, positions, linear_velocities=velocities)
    return controller


def bench_collision(model, quick: bool) -> dict:
    """Tick times [µs] with avoidance on and off, and the distance queries' share."""
    ready = bundled.ready_pose(model.robot_name, model.dof)
    hand = model.forward_kinematics(ready).translation
    ticks = 600 if quick else 12000
    avoidance = CollisionAvoidance(model, obstacles=scene(hand))
    trajectory = paths.circle(hand, radius=0.1, speed=0.2, turns=max(1.0, ticks / 3600.0))
    controllers = {'on': _controller(model, ready, avoidance, trajectory),
                   'off': _controller(model, ready, None, trajectory)}
    state = {name: [ready.copy(), PERIOD] for name in controllers}
    durations = {name: [] for name in controllers}
    queries, active, constrained = [], [], []
    queried = avoidance.queries
    clock = time.perf_counter
    influence = avoidance.settings.influence_distance
    for block in range(ticks // BLOCK):
        order = ('on', 'off') if block % 2 == 0 else ('off', 'on')
        for name in order:
            controller = controllers[name]
            q, t = state[name]
            for _ in range(BLOCK):
                started = clock()
                result = controller.tick(t, q)
                durations[name].append(clock() - started)
                q = q + result.command * PERIOD
                t += PERIOD
                if name == 'on':
                    active.append(avoidance.active_pairs)
                    constrained.append(avoidance.constrained)
                    started = clock()
                    avoidance.close_pairs(result.theta, influence)
                    queries.append(clock() - started)
            state[name] = [q, t]
    on, off = (np.array(durations[n]) * 1e6 for n in ('on', 'off'))
    return {
        'coal_queries_per_tick': (avoidance.queries - queried) / max(len(on), 1),
        'ticks': len(on), 'obstacles': len(scene(hand)),
        'checked_pairs': len(avoidance.checked_pairs),
        'tick_on_us': _summary(on), 'tick_off_us': _summary(off),
        'distance_queries_us': _summary(np.array(queries) * 1e6),
        'median_ratio_on_over_off': float(np.median(on) / np.median(off)),
        'pairs_within_influence_mean': float(np.mean(active)),
        'constrained_share': float(np.mean(constrained)),
        'target_ratio': TARGET_RATIO,
        'budget_us': round(TARGET_RATIO * float(np.median(off)), 1)}


def _summary(values: np.ndarray) -> dict:
    return {'n': int(values.size), 'median': float(np.median(values)),
            'p90': float(np.percentile(values, 90)), 'p99': float(np.percentile(values, 99)),
            'mean': float(np.mean(values)), 'max': float(np.max(values))}
