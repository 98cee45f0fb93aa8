"""Collision avoidance in closed loop: controller and PyBullet in lock-step on the 7-DOF arm.

Clearance and contact are judged by PyBullet (its closest points and contacts between the
simulated arm and the obstacle bodies, or between two of its links), never by the
controller's own collision model.
"""
import numpy as np
import pybullet as p
import pytest

from lockstep_harness import run_lockstep
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import CollisionAvoidance
from trajectory_ik.core import CollisionSettings
from trajectory_ik.core import Obstacle
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import SimulatedObstacles

ARM = RobotModel.from_file(bundled.urdf_path('arm7'))
READY = bundled.ready_pose('arm7', 7)
HAND = ARM.forward_kinematics(READY).translation
SAFETY = CollisionSettings().safety_distance
# PyBullet's convex shapes carry a collision margin (about 1 mm each), so its distances come out
# shorter than the exact ones by up to this [m].
PYBULLET_MARGIN = 2.5e-3


def run(trajectory, obstacles=(), avoidance=True, duration=None, judge=None):
    """The arm along ``trajectory`` (times, positions, velocities) among ``obstacles``.

    Returns ``(record, avoidance, per-tick dicts of what ``judge(sim, scene)`` said)``.
    """
    times, positions, velocities = trajectory
    avoid = CollisionAvoidance(ARM, obstacles=obstacles) if avoidance else None
    controller = TrackingController(ARM, 0.001, collision_avoidance=avoid)
    notes = []
    with ArmSimulation(ARM, initial_positions=READY) as sim:
        scene = SimulatedObstacles(sim)
        scene.set_obstacles(obstacles)

        def on_tick(k, t):
            if k == 0:
                controller.tick(t, sim.joint_positions())
                controller.set_trajectory(t + 0.001, times, positions,
                                          linear_velocities=velocities)
            notes.append({'constrained': bool(avoid and avoid.constrained),
                          **(judge(sim, scene) if judge else {})})
        record = run_lockstep(controller, sim, duration or times[-1] + 0.5, on_tick=on_tick)
    return record, avoid, notes


def clearance(sim, scene):
    """The arm's closest distance to an obstacle, and whether it touches, says PyBullet."""
    closest = scene.closest(SAFETY + 0.05)
    return {'clearance': closest[0] if closest else np.inf, 'contacts': len(scene.contacts())}


def test_a_circle_through_a_box_slides_over_it_and_keeps_to_the_circle_elsewhere():
    # The circle dips 4 cm into the top of a wide box under its lowest quarter.
    trajectory = paths.circle(HAND, radius=0.1, speed=0.2)
    box = Obstacle('box', (0.2, 0.35, 0.06), (HAND[0], HAND[1] - 0.1, HAND[2] - 0.11), id=1)
    record, avoid, notes = run(trajectory, [box], judge=clearance)
    clear = np.array([n['clearance'] for n in notes])
    assert clear.min() >= SAFETY - PYBULLET_MARGIN
    assert sum(n['contacts'] for n in notes) == 0
    # It was in the way: the reference went through the box and the hand went over it.
    errors = record.errors
    assert errors.max() > 0.02
    assert record.reference[:, 2].min() < box.position[2] + 0.03 < record.actual[:, 2].min()
    # Elsewhere (the avoidance idle for the last 0.3 s) the hand is on the circle.
    constrained = np.array([n['constrained'] for n in notes])
    recent = np.convolve(constrained, np.ones(300), mode='full')[:len(constrained)] > 0
    free = ~recent
    assert free.mean() > 0.5
    assert np.sqrt(np.mean(errors[free] ** 2)) < 1e-4
    # And it ends where the trajectory ends.
    assert np.linalg.norm(record.actual[-1] - trajectory[1][-1]) < 1e-4
    # Without avoidance the same arm hits the box.
    _, _, blind = run(trajectory, [box], avoidance=False, judge=clearance)
    assert sum(n['contacts'] for n in blind) > 0


def link_distance(a, b):
    def judge(sim, scene):
        index = {name: k - 1 for k, name in enumerate(sim.link_names)}
        points = p.getClosestPoints(sim.body, sim.body, 0.2, index[a], index[b],
                                    physicsClientId=sim.client)
        return {'gap': min((point[8] for point in points), default=0.2)}
    return judge


def test_a_trajectory_that_folds_the_arm_into_itself_stops_short():
    target = np.array([0.1, 0.0, 0.3])   # beside the base: the wrist folds onto the forearm
    trajectory = ([1.0, 2.0], np.array([0.5 * (HAND + target), target]), None)
    judge = link_distance('link_5', 'link_7')
    record, avoid, notes = run(trajectory, duration=5.0, judge=judge)
    gaps = np.array([n['gap'] for n in notes])
    assert gaps.min() >= SAFETY - PYBULLET_MARGIN
    assert gaps[-1] < SAFETY + 0.002                      # stopped at the safety distance
    assert np.abs(record.commands[-100:]).max() < 2e-3   # and coming to rest there
    assert np.linalg.norm(record.actual[-1] - target) > 0.1
    # PyBullet does not stop a link at another: without avoidance they come well within the
    # safety distance (the arm rests only where folding further brings the hand no closer).
    _, _, blind = run(trajectory, avoidance=False, duration=3.0, judge=judge)
    assert min(n['gap'] for n in blind) < 0.5 * SAFETY


def test_a_redundant_arm_keeps_its_elbow_off_an_obstacle_while_the_hand_tracks():
    # A horizontal circle moves the elbow up and back (link_4's frame from (0.24, 0, 0.71)
    # to (0.13, 0, 0.76)); a ball hangs where it would pass. The hand's task is 3-D, the arm
    # has 7 joints: the elbow can give way.
    trajectory = paths.circle(HAND, radius=0.1, speed=0.2, axes=((1, 0, 0), (0, 1, 0)))
    ball = Obstacle('sphere', (0.05,), (0.127, 0.0, 0.84), id=1)
    record, avoid, notes = run(trajectory, [ball], judge=clearance)
    clear = np.array([n['clearance'] for n in notes])
    assert clear.min() >= SAFETY - PYBULLET_MARGIN
    assert any(n['constrained'] for n in notes)
    assert record.max_error() < 1e-3
    _, _, blind = run(trajectory, [ball], avoidance=False, judge=clearance)
    assert min(n['clearance'] for n in blind) < SAFETY - 0.005


@pytest.mark.parametrize('frame', ['link_6'])
def test_a_held_obstacle_is_kept_off_the_other_links(frame):
    # A ball fixed in the wrist rides along; folding the wrist must not press it into link_4.
    ball = Obstacle('sphere', (0.03,), (0.0, 0.0, 0.0), frame_id=frame, id=1)
    avoid = CollisionAvoidance(ARM, obstacles=[ball])
    assert ('link_6', '1') not in avoid.checked_pairs and ('link_4', '1') in avoid.checked_pairs
