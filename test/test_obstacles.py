"""Obstacles: the set's RViz semantics, MarkerArray and parameter decoding, PyBullet bodies."""
import logging
import math

from geometry_msgs.msg import Quaternion
import numpy as np
import pybullet as p
import pytest
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray
import yaml

from rig import obstacle_markers
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import Obstacle
from trajectory_ik.core import ObstacleError
from trajectory_ik.core import ObstacleSet
from trajectory_ik.core import RobotModel
from trajectory_ik.ros.obstacle_messages import apply_marker_array
from trajectory_ik.ros.obstacle_messages import ObstacleInputs
from trajectory_ik.ros.obstacle_messages import obstacles_from_parameters
from trajectory_ik.ros.throttled_log import ThrottledWarnings
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import SimulatedObstacles

ARM = RobotModel.from_file(bundled.urdf_path('arm7'))
LINKS = ['base_link'] + [f'link_{k}' for k in range(1, 8)] + ['tool0']


def test_obstacles_are_checked_and_normalised():
    box = Obstacle('box', [0.1, 0.2, 0.3], orientation=(0.0, 0.0, 2.0, 0.0))
    assert box.size == (0.1, 0.2, 0.3) and box.orientation == (0.0, 0.0, 1.0, 0.0)
    for bad, match in ((('cone', (0.1,)), 'shape must be one of box, sphere, cylinder'),
                       (('sphere', (0.1, 0.2)), r'size of a sphere \(radius\) must be 1'),
                       (('cylinder', (0.1, 0.0)), 'must be > 0 m'),
                       (('box', (0.1, math.nan, 0.1)), 'must be finite')):
        with pytest.raises(ObstacleError, match=match):
            Obstacle(*bad)
    with pytest.raises(ObstacleError, match='zero quaternion'):
        Obstacle('sphere', (0.1,), orientation=(0, 0, 0, 0))
    with pytest.raises(ObstacleError, match='position'):
        Obstacle('sphere', (0.1,), position=(0.0, math.inf, 0.0))


def test_the_set_has_rviz_semantics():
    obstacles = ObstacleSet()
    a1 = Obstacle('sphere', (0.1,), namespace='a', id=1)
    obstacles.add(a1)
    obstacles.add(Obstacle('box', (0.1, 0.1, 0.1), namespace='a', id=2))
    obstacles.add(Obstacle('box', (0.1, 0.1, 0.1), namespace='b', id=1))
    revision = obstacles.revision
    obstacles.add(a1)                                   # the same again: no change
    assert obstacles.revision == revision
    obstacles.add(Obstacle('sphere', (0.2,), namespace='a', id=1))   # replaces
    assert len(obstacles) == 3 and obstacles.get('a', 1).size == (0.2,)
    assert obstacles.revision == revision + 1
    assert obstacles.delete('a', 2) and not obstacles.delete('a', 2)
    assert obstacles.delete_all('b') == 1 and ('a', 1) in obstacles
    obstacles.add(Obstacle('box', (0.1, 0.1, 0.1), namespace='c', id=5))
    assert obstacles.delete_all('') == 2 and len(obstacles) == 0
    obstacles.replace_all([a1])
    assert list(obstacles) == [a1]


def marker(ns='scene', id=0, type=Marker.CUBE, scale=(0.1, 0.2, 0.3), position=(0.5, 0, 0.4),
           action=Marker.ADD, frame_id='base_link', orientation=(0.0, 0.0, 0.0, 1.0)):
    m = Marker(ns=ns, id=id, type=type, action=action)
    m.header.frame_id = frame_id
    m.scale.x, m.scale.y, m.scale.z = scale
    m.pose.position.x, m.pose.position.y, m.pose.position.z = position
    m.pose.orientation = Quaternion(x=orientation[0], y=orientation[1], z=orientation[2],
                                    w=orientation[3])
    return m


def array(*markers):
    return MarkerArray(markers=list(markers))


def test_marker_arrays_add_replace_and_delete():
    obstacles = ObstacleSet()
    rejected = apply_marker_array(obstacles, array(
        marker(id=1), marker(id=2, type=Marker.SPHERE, scale=(0.1, 0.1, 0.1)),
        marker(id=3, type=Marker.CYLINDER, scale=(0.08, 0.08, 0.5), frame_id='/link_3'),
        marker(ns='other', id=1)), base_frame='base_link', frames=LINKS)
    assert rejected == []
    assert obstacles.get('scene', 1).shape == 'box' and obstacles.get('scene', 1).size == (
        0.1, 0.2, 0.3)
    assert obstacles.get('scene', 1).frame_id == ''          # base_frame
    assert obstacles.get('scene', 2).size == pytest.approx((0.05,))
    cylinder = obstacles.get('scene', 3)
    assert cylinder.size == pytest.approx((0.04, 0.5)) and cylinder.frame_id == 'link_3'
    apply_marker_array(obstacles, array(marker(id=1, scale=(0.3, 0.3, 0.3)),
                                        marker(id=2, action=Marker.DELETE)))
    assert obstacles.get('scene', 1).size == (0.3, 0.3, 0.3) and ('scene', 2) not in obstacles
    apply_marker_array(obstacles, array(marker(action=Marker.DELETEALL)))
    assert [o.key for o in obstacles] == [('other', 1)]
    apply_marker_array(obstacles, array(marker(ns='', action=Marker.DELETEALL)))
    assert len(obstacles) == 0


def test_markers_that_are_no_obstacles_are_rejected_with_a_reason():
    obstacles = ObstacleSet([Obstacle('sphere', (0.1,), namespace='scene', id=9)])
    cases = [
        (marker(id=1, type=Marker.ARROW), 'is of type ARROW: only CUBE, SPHERE and CYLINDER'),
        (marker(id=2, type=Marker.MESH_RESOURCE), 'MESH_RESOURCE'),
        (marker(id=3, scale=(0.1, 0.0, 0.1)), 'every size must be > 0 m'),
        (marker(id=4, scale=(0.1, -1.0, 0.1)), 'every size must be > 0 m'),
        (marker(id=5, position=(math.nan, 0, 0)), 'not finite'),
        (marker(id=6, scale=(math.inf, 1, 1)), 'not finite'),
        (marker(id=7, type=Marker.SPHERE, scale=(0.1, 0.2, 0.1)), 'ellipsoid'),
        (marker(id=8, type=Marker.CYLINDER, scale=(0.1, 0.2, 0.4)), 'elliptic cylinder'),
        (marker(id=9, frame_id='map'), "frame 'map', which is not a link"),
        (marker(id=10, orientation=(0.0, 0.0, 0.0, 0.0)), 'zero quaternion'),
        (marker(id=11, action=1), 'action 1'),
        (marker(id=9, action=Marker.DELETE, position=(math.nan, 0, 0)), 'not finite')]
    rejected = apply_marker_array(obstacles, array(*[c[0] for c in cases]),
                                  base_frame='base_link', frames=LINKS)
    assert len(rejected) == len(cases)
    for reason, (m, expected) in zip(rejected, cases):
        assert f"'scene'/{m.id}" in reason and expected in reason, reason
    assert [o.key for o in obstacles] == [('scene', 9)]   # nothing applied


def test_obstacle_inputs_keep_the_parameter_files_apart_from_the_topics():
    """DELETEALL on the topic clears the topic's obstacles only; each message places them all."""
    table = Obstacle('box', (1.0, 0.6, 0.05), (0.6, 0.0, -0.03), namespace='table')
    placed = []
    warnings = ThrottledWarnings(logging.getLogger('test_obstacles'))
    inputs = ObstacleInputs([table], 'base_link', LINKS, place=placed.append, warnings=warnings)
    inputs.take(array(marker(id=1), marker(id=2, type=Marker.ARROW)))
    assert [o.key for o in placed[-1]] == [('table', 0), ('scene', 1)]   # the file's first
    assert "marker 'scene'/2 is of type ARROW" in warnings.latest
    inputs.take(array(marker(ns='', action=Marker.DELETEALL)))   # every namespace of the topic
    assert placed[-1] == [table] and len(inputs.topic) == 0
    inputs.take(array(marker(ns='table', id=0)))   # the topic's own ('table', 0): apart
    assert [o.key for o in placed[-1]] == [('table', 0), ('table', 0)]
    assert placed[-1][0] is table and placed[-1][1].size == (0.1, 0.2, 0.3)
    assert len(placed) == 3


def test_markers_round_trip():
    obstacles = [Obstacle('box', (0.1, 0.2, 0.3), (1, 2, 3), (0, 0, 0.6, 0.8), '', 'a', 1),
                 Obstacle('sphere', (0.05,), (0, 0, 1), frame_id='link_2', namespace='a', id=2),
                 Obstacle('cylinder', (0.02, 0.4), (0, 1, 0), namespace='b', id=1)]
    again = ObstacleSet()
    assert apply_marker_array(again, obstacle_markers(obstacles, 'base_link'),
                              base_frame='base_link', frames=LINKS) == []
    assert list(again) == obstacles


PARAMETER_FILE = """
ik_controller:
  ros__parameters:
    obstacles:
      names: [table, post, ball]
      table: {type: box, size: [1.0, 0.6, 0.05], position: [0.6, 0.0, -0.03]}
      post:
        type: cylinder
        size: [0.04, 0.8]
        position: [0.4, 0.4, 0.4]
        orientation: [0.0, 0.0, 0.0, 1.0]
        frame_id: base_link
      ball: {type: sphere, size: [0.05], position: [0.0, 0.0, 0.1], frame_id: link_7}
"""


def flat(tree, prefix=''):
    """A YAML tree as the flat parameter names ROS gives a node."""
    out = {}
    for key, value in tree.items():
        name = f'{prefix}.{key}' if prefix else key
        out.update(flat(value, name) if isinstance(value, dict) else {name: value})
    return out


def test_obstacles_from_a_parameter_file():
    values = flat(yaml.safe_load(PARAMETER_FILE)['ik_controller']['ros__parameters'])
    table, post, ball = obstacles_from_parameters(values, base_frame='base_link')
    assert (table.shape, table.size) == ('box', (1.0, 0.6, 0.05))
    assert table.position == (0.6, 0.0, -0.03)
    assert table.key == ('table', 0) and table.frame_id == ''
    assert (post.shape, post.size, post.frame_id) == ('cylinder', (0.04, 0.8), '')
    assert (ball.shape, ball.size, ball.frame_id) == ('sphere', (0.05,), 'link_7')
    assert obstacles_from_parameters({}) == []
    broken = [({'obstacles.names': 'table'}, 'must be a list of obstacle names'),
              ({'obstacles.names': ['a', 'a']}, 'lists a name twice'),
              ({'obstacles.names': ['a']}, 'obstacles.a.type must be one of'),
              ({'obstacles.names': ['a'], 'obstacles.a.type': 'box'}, 'obstacles.a.size is'),
              ({'obstacles.names': ['a'], 'obstacles.a.type': 'box',
                'obstacles.a.size': [1.0, 2.0]}, 'obstacle obstacles.a: the size of a box')]
    for values, match in broken:
        with pytest.raises(ObstacleError, match=match):
            obstacles_from_parameters(values)


@pytest.fixture
def sim():
    simulation = ArmSimulation(ARM)
    yield simulation
    simulation.close()


def world_position(sim, key, obstacles):
    return obstacles.positions()[key]


def test_simulated_obstacles_are_added_moved_reshaped_and_removed(sim):
    obstacles = SimulatedObstacles(sim)
    box = Obstacle('box', (0.1, 0.1, 0.1), (0.5, 0.2, 0.3), id=1)
    held = Obstacle('sphere', (0.03,), (0.0, 0.0, 0.1), frame_id='link_7', id=2)
    assert obstacles.set_obstacles([box, held, Obstacle('sphere', (0.1,), frame_id='map')])[0][
        0].frame_id == 'map'
    assert set(obstacles.bodies) == {('', 1), ('', 2)}
    np.testing.assert_allclose(obstacles.positions()[('', 1)], box.position, atol=1e-6)
    hand = sim.link_pose('link_7')
    first = obstacles.bodies[('', 1)]
    moved = Obstacle('box', (0.1, 0.1, 0.1), (0.5, -0.2, 0.3), id=1)
    obstacles.set_obstacles([moved, held])
    assert obstacles.bodies[('', 1)] == first                 # same body, moved
    np.testing.assert_allclose(obstacles.positions()[('', 1)], moved.position, atol=1e-6)
    obstacles.set_obstacles([Obstacle('box', (0.2, 0.1, 0.1), (0.5, -0.2, 0.3), id=1), held])
    shape = p.getCollisionShapeData(obstacles.bodies[('', 1)], -1, physicsClientId=sim.client)
    np.testing.assert_allclose(shape[0][3], (0.2, 0.1, 0.1), atol=1e-6)   # reshaped
    # The held sphere rides with link_7.
    expected = np.array(p.multiplyTransforms(hand[0], hand[1], held.position,
                                             (0, 0, 0, 1))[0])
    np.testing.assert_allclose(obstacles.positions()[('', 2)], expected, atol=1e-5)
    for _ in range(200):
        sim.step(np.full(ARM.dof, 0.5))
    obstacles.follow()
    hand = sim.link_pose('link_7')
    expected = np.array(p.multiplyTransforms(hand[0], hand[1], held.position,
                                             (0, 0, 0, 1))[0])
    np.testing.assert_allclose(obstacles.positions()[('', 2)], expected, atol=1e-5)
    obstacles.clear()
    assert obstacles.bodies == {} and p.getNumBodies(physicsClientId=sim.client) == 1


def test_a_carried_obstacle_never_touches_its_link_or_the_links_next_to_it(sim):
    obstacles = SimulatedObstacles(sim)
    # A sphere about link_6's origin, through link_6 and its parent link_5.
    obstacles.set_obstacles([Obstacle('sphere', (0.06,), frame_id='link_6', id=1)])
    body = obstacles.bodies[('', 1)]
    overlapped = {sim.link_names[point[3] + 1] for point in p.getClosestPoints(
        sim.body, body, 0.0, physicsClientId=sim.client)}
    assert {'link_5', 'link_6'} <= overlapped
    sim.step(np.zeros(ARM.dof))
    obstacles.follow()
    assert obstacles.contacts() == []


def test_the_simulated_arm_really_hits_an_obstacle(sim):
    hand = sim.tip_pose()[0]
    obstacles = SimulatedObstacles(sim)
    # A wall just beside the hand, and the arm swung into it about its first joint.
    wall = Obstacle('box', (0.4, 0.02, 0.6), (hand[0], hand[1] + 0.08, hand[2]), id=1)
    obstacles.set_obstacles([wall])
    touched = False
    for _ in range(500):
        sim.step([0.5, 0, 0, 0, 0, 0, 0])
        touched = touched or bool(obstacles.contacts())
    assert touched
    assert obstacles.closest(0.1)[0] > -0.01     # stopped at the wall, not through it
    assert sim.tip_pose()[0][1] < hand[1] + 0.08
