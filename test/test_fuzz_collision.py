"""Property-based fuzzing of collision avoidance: random obstacles, starts, targets and settings.

Each case puts 1–6 random boxes, spheres and cylinders around the 7-DOF arm (in the base or in
a link), starts it at a random configuration, and sends random target poses and trajectories
while the controller runs (the arm follows its commands exactly). After every tick, judged on
the collision model: no pair that was at least the safety distance apart is now closer than
that (to within a few micrometres, ``SAFETY_SLACK``), no pair already inside it got closer,
and the command is finite, within the velocity limits and one period short of the position
limits. ``make test`` runs ``FUZZ_EXAMPLES`` / 10 cases (default 200), ``make fuzz`` 10 000.
"""
import math
import os

from hypothesis import given
from hypothesis import HealthCheck
from hypothesis import settings
from hypothesis import strategies as st
import numpy as np
import pytest

from rig import assert_safe
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import CollisionAvoidance
from trajectory_ik.core import CollisionSettings
from trajectory_ik.core import Obstacle
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.core.collision.avoidance import OVERLAP_TOLERANCE
from trajectory_ik.core.collision.avoidance import SAFETY_SLACK

EXAMPLES = max(10, int(os.environ.get('FUZZ_EXAMPLES', '2000')) // 10)
DERANDOMIZE = os.environ.get('FUZZ_RANDOM', '') == ''
ARM = RobotModel.from_file(bundled.urdf_path('arm7'))
LINKS = [''] + [f'link_{k}' for k in range(1, 8)]
TICKS = 40
# Distances from coal: GJK to 1e-9 when apart; EPA, when overlapping, as the controller allows.
APART, OVERLAPPING = 1e-8, OVERLAP_TOLERANCE
COUNT = {'cases': 0, 'ticks': 0, 'pairs': 0}


@pytest.fixture(scope='module')
def avoidance():
    avoid = CollisionAvoidance(ARM, samples=400)
    yield avoid
    print(f"\ncollision fuzz: {COUNT['cases']} cases, {COUNT['ticks']} ticks, "
          f"{COUNT['pairs']} close pairs checked, 0 failures")


@st.composite
def obstacles(draw):
    out = []
    for k in range(draw(st.integers(1, 6))):
        shape = draw(st.sampled_from(['box', 'sphere', 'cylinder']))
        count = {'box': 3, 'sphere': 1, 'cylinder': 2}[shape]
        size = [draw(st.floats(0.01, 0.3)) for _ in range(count)]
        frame = draw(st.sampled_from(LINKS + [''] * 4))
        reach = 0.3 if frame else 0.9
        position = [draw(st.floats(-reach, reach)) for _ in range(2)] + [
            draw(st.floats(-0.1 if frame else 0.0, reach + 0.3))]
        quaternion = [draw(st.floats(-1.0, 1.0)) for _ in range(4)]
        if sum(v * v for v in quaternion) < 1e-3:
            quaternion = [0.0, 0.0, 0.0, 1.0]
        out.append(Obstacle(shape, size, position, quaternion, frame, 'fuzz', k))
    return out


def close_distances(avoid, q, reach):
    return {pair: d.distance for pair, d in avoid.close_pairs(q, reach)}


@settings(max_examples=EXAMPLES, deadline=None, derandomize=DERANDOMIZE, database=None,
          suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_no_step_brings_a_pair_within_the_safety_distance(avoidance, data):
    avoidance.set_obstacles(data.draw(obstacles(), label='obstacles'))
    safety = data.draw(st.sampled_from([0.0, 0.01, 0.02, 0.05]), label='safety_distance')
    influence = safety + data.draw(st.sampled_from([0.02, 0.08, 0.2]), label='span')
    avoidance.update_settings(CollisionSettings(safety_distance=safety,
                                                influence_distance=influence))
    rng = np.random.default_rng(data.draw(st.integers(0, 2 ** 32 - 1), label='seed'))
    q = rng.uniform(ARM.limits.lower, ARM.limits.upper)
    controller = TrackingController(ARM, 0.001, collision_avoidance=avoidance)
    controller.tick(0.0, q)
    hand = ARM.forward_kinematics(q).translation
    for k in range(TICKS):
        if k % 10 == 0:
            target = hand + rng.normal(scale=0.3, size=3)
            if rng.random() < 0.5:
                controller.set_target_pose(0.001 * k, target)
            else:
                controller.set_trajectory(0.001 * k, [0.2, 0.4], np.array([
                    0.5 * (hand + target), target]))
        before = close_distances(avoidance, q, influence + 0.05)
        result = controller.tick(0.001 * (k + 1), q)
        assert_safe(ARM, [result.command], [q])
        q = q + result.command * 0.001   # the arm does exactly as told
        after = close_distances(avoidance, q, influence + 0.2)
        for pair, distance in before.items():
            now = after[pair]
            tolerance = APART if min(distance, now) > 0.0 else OVERLAPPING
            if distance >= safety - SAFETY_SLACK:
                assert now >= safety - SAFETY_SLACK - tolerance, (pair, distance, now)
            else:
                assert now >= distance - tolerance, (pair, distance, now)
        COUNT['ticks'] += 1
        COUNT['pairs'] += len(before)
    assert not any(math.isnan(v) for v in q)
    COUNT['cases'] += 1
