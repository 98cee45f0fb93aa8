"""Collision geometry and distances: hulls, URDF shapes, coal against PyBullet, broad phase."""
import math

from lxml import etree
import numpy as np
import pybullet as p
import pytest
from scipy.spatial import ConvexHull

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import Obstacle
from trajectory_ik.core import ObstacleError
from trajectory_ik.core import RobotModel
from trajectory_ik.core.collision.geometry import convex_hull
from trajectory_ik.core.collision.geometry import MAX_HULL_VERTICES
from trajectory_ik.core.collision.geometry import MIN_THICKNESS
from trajectory_ik.core.collision.model import CollisionModel
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import SimulatedObstacles

ARM = RobotModel.from_file(bundled.urdf_path('arm7'))
OBSTACLES = [Obstacle('box', (0.12, 0.2, 0.08), (0.45, 0.1, 0.5), (0.1, 0.2, 0.0, 0.97), id=1),
             Obstacle('sphere', (0.06,), (0.3, -0.3, 0.7), id=2),
             Obstacle('cylinder', (0.05, 0.3), (0.5, -0.1, 0.3), (0.5, 0.0, 0.0, 0.87), id=3)]
# PyBullet's convex shapes carry a collision margin (about 1 mm each): its distances come out
# up to this much shorter than the exact ones [m].
PYBULLET_MARGIN = 2.5e-3


def random_poses(model, count, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(model.limits.lower, model.limits.upper, size=(count, model.dof))


@pytest.mark.parametrize('seed', range(4))
def test_convex_hull_is_qhulls(seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(500, 3)) * [0.1, 0.05, 0.2]
    if seed == 3:   # a cube's corners with points on its faces: coplanar triangles
        points = np.vstack([rng.choice([-1.0, 1.0], size=(50, 3)),
                            np.clip(rng.normal(size=(200, 3)), -1, 1)])
    hull = convex_hull(points)
    reference = ConvexHull(points)
    vertices = np.asarray(hull.points())
    assert {tuple(v) for v in vertices} == {tuple(points[i]) for i in reference.vertices}
    assert ConvexHull(vertices).volume == pytest.approx(reference.volume, rel=1e-12)


def test_flat_cloud_becomes_a_thin_solid():
    points = np.random.default_rng(0).uniform(-0.1, 0.1, size=(40, 3))
    points[:, 2] = 0.3
    vertices = np.asarray(convex_hull(points).points())
    assert np.ptp(vertices[:, 2]) == pytest.approx(MIN_THICKNESS)
    assert ConvexHull(vertices).volume >= 0.9 * MIN_THICKNESS * ConvexHull(points[:, :2]).volume


@pytest.mark.parametrize('count', [20000, 200000])
def test_a_fine_mesh_gets_a_coarse_polytope_around_it(count):
    """A tessellated sphere (every vertex on its hull): few vertices, all points inside."""
    rng = np.random.default_rng(count)
    points = rng.normal(size=(count, 3))
    points *= 0.1 / np.linalg.norm(points, axis=1, keepdims=True)
    vertices = np.asarray(convex_hull(points).points())
    assert len(vertices) <= 2 * MAX_HULL_VERTICES
    outer = ConvexHull(vertices)
    assert np.max(outer.equations[:, :3] @ points.T + outer.equations[:, 3:]) <= 1e-12
    # Never far outside the sphere: the distances it gives are at most this much short.
    assert np.max(np.linalg.norm(vertices, axis=1)) < 0.1 * 1.05


def test_every_collision_element_is_a_body():
    collision = CollisionModel(ARM)
    root = etree.fromstring(ARM.urdf_xml.encode())
    expected = [(link.get('name'), element.find('geometry')[0].tag)
                for link in root.iter('link') for element in link.iter('collision')]
    found = [(b.link, b.shape.description.split()[0]) for b in collision.bodies]
    assert sorted(found) == sorted(expected)
    assert collision.robot_body_count == len(expected)


def test_obstacles_in_unknown_frames_are_refused():
    collision = CollisionModel(ARM)
    with pytest.raises(ObstacleError, match="frame 'map' is not a link"):
        collision.set_obstacles([Obstacle('sphere', (0.1,), frame_id='map')])
    assert len(collision.bodies) == collision.robot_body_count


@pytest.fixture(scope='module')
def simulation():
    sim = ArmSimulation(ARM)
    obstacles = SimulatedObstacles(sim)
    obstacles.set_obstacles(OBSTACLES)
    yield sim, obstacles
    sim.close()


def pybullet_distance(sim, obstacles, link, key):
    index = sim.link_names.index(link) - 1
    points = p.getClosestPoints(sim.body, obstacles.bodies[key], 5.0, linkIndexA=index,
                                physicsClientId=sim.client)
    return min(point[8] for point in points)


def test_distances_agree_with_pybullet(simulation):
    sim, obstacles = simulation
    collision = CollisionModel(ARM)
    collision.set_obstacles(OBSTACLES)
    count = collision.robot_body_count
    differences = []
    for q in random_poses(ARM, 30, seed=1):
        sim.reset(q)
        collision.update(q)
        for a in range(1, count):   # the base does not move
            for b in range(count, len(collision.bodies)):
                ours = collision.distance(a, b).distance
                theirs = pybullet_distance(sim, obstacles, collision.bodies[a].link,
                                           collision.bodies[b].obstacle.key)
                if ours > 0.0:
                    differences.append(ours - theirs)
    differences = np.array(differences)
    assert len(differences) > 100
    assert differences.min() > -1e-4 and differences.max() < PYBULLET_MARGIN


def test_witness_points_and_normal_make_the_distance():
    collision = CollisionModel(ARM)
    collision.set_obstacles(OBSTACLES)
    for q in random_poses(ARM, 10, seed=2):
        collision.update(q)
        for a in range(1, collision.robot_body_count):
            found = collision.distance(a, len(collision.bodies) - 1)
            assert np.linalg.norm(found.normal) == pytest.approx(1.0, abs=1e-9)
            assert found.normal @ (found.point_b - found.point_a) == pytest.approx(
                found.distance, abs=1e-9)
            swapped = collision.distance(len(collision.bodies) - 1, a)
            # GJK to 1e-9 apart, EPA (overlapping shapes) to 1e-6.
            tolerance = 1e-8 if found.distance > 0.0 else 1e-6
            assert swapped.distance == pytest.approx(found.distance, abs=tolerance)
            if found.distance > 1e-3:
                np.testing.assert_allclose(swapped.normal, -found.normal, atol=1e-3)


def with_every_pair():
    """The arm among OBSTACLES, and every pair of its bodies whose distance can change."""
    collision = CollisionModel(ARM)
    collision.set_obstacles(OBSTACLES)
    bodies = range(len(collision.bodies))
    return collision, [(a, b) for a in bodies for b in bodies
                       if a < b and collision.bodies[a].joint != collision.bodies[b].joint]


def test_broad_phase_never_misses_a_close_pair():
    collision, pairs = with_every_pair()
    pair_a, pair_b = collision.pair_index_arrays(pairs)
    skipped = 0
    for q in random_poses(ARM, 40, seed=4):
        collision.update(q)
        found, gaps = collision.candidates(pair_a, pair_b, 0.1)
        distances = np.array([collision.distance(*pair).distance for pair in pairs])
        assert np.all(gaps <= distances + 1e-9)
        assert set(np.flatnonzero(distances < 0.1)) <= set(found.tolist())
        skipped += len(pairs) - len(found)
    assert skipped > 0.3 * 40 * len(pairs)   # and it does leave most far pairs out


def test_an_obstacle_in_a_moving_link_rides_with_it():
    carried = Obstacle('sphere', (0.03,), (0.0, 0.1, 0.05), frame_id='link_7', id=7)
    collision = CollisionModel(ARM)
    collision.set_obstacles([carried])
    fixed = CollisionModel(ARM)
    for q in random_poses(ARM, 5, seed=5):
        where = ARM.frame_pose(q, 'link_7').act(np.array(carried.position))
        fixed.set_obstacles([Obstacle('sphere', (0.03,), tuple(where))])
        collision.update(q)
        fixed.update(q)
        ours = collision.distance(1, collision.robot_body_count).distance
        assert ours == pytest.approx(fixed.distance(1, fixed.robot_body_count).distance,
                                     abs=1e-8)
    assert not math.isnan(ours)


def test_an_arm_on_a_lift_it_does_not_command_has_the_arm_alone_s_levers():
    """The lift carries every body but is not commanded: it is no column of the levers.

    Its velocity index had no command-order column, and the column read was whatever memory
    held (once an IndexError in the build, otherwise a wrong lever or a write out of bounds).
    """
    with open(bundled.urdf_path('arm7'), encoding='utf-8') as handle:
        xml = handle.read()
    lifted = ('<robot name="arm7_on_a_lift"><link name="base"/>'
              '<joint name="torso_lift" type="prismatic"><parent link="base"/>'
              '<child link="base_link"/><axis xyz="0 0 1"/>'
              '<limit lower="0" upper="0.5" effort="1000" velocity="0.2"/></joint>'
              + xml[xml.index('<link name="base_link">'):])
    joints = [f'joint_a{i}' for i in range(1, 8)]
    alone = CollisionModel(RobotModel.from_file(bundled.urdf_path('arm7')))
    on_lift = CollisionModel(RobotModel(lifted, base_frame='base', joints=joints))
    assert on_lift.model.uncontrolled_joint_names == ['torso_lift']
    rows = {body.name: row for body, row in zip(alone.bodies, alone.levers)}
    for body, row in zip(on_lift.bodies, on_lift.levers):
        if body.name in rows:
            np.testing.assert_allclose(row, rows[body.name], rtol=1e-12)


def test_a_joint_another_controller_moves_has_no_lever_column():
    # The first joint held (uncontrolled): the others' levers are those of the whole arm.
    held = RobotModel.from_file(bundled.urdf_path('arm7'), joints=ARM.joint_names[1:])
    np.testing.assert_array_equal(CollisionModel(held).levers, CollisionModel(ARM).levers[:, 1:])
