"""ik_controller's collision avoidance over ROS: obstacle parameters, ~/obstacles, /diagnostics.

The real node in lock-step on an in-process PyBullet arm (``rig.Rig``); obstacles go in as a
parameter file would give them and as MarkerArrays on the node's topic, the same obstacles are
put into PyBullet, and clearance is judged there.
"""
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

from rig import obstacle_markers
from rig import Rig
from rig import wait
from trajectory_ik.core import Obstacle
from trajectory_ik.ros import names
from trajectory_ik.sim import SimulatedObstacles

SAFETY = 0.02
PYBULLET_MARGIN = 2.5e-3


@pytest.fixture
def rig(ros_context):
    r = Rig(ros_context, **{'obstacles.names': ['post'], 'obstacles.post.type': 'cylinder',
                            'obstacles.post.size': [0.03, 0.6],
                            'obstacles.post.position': [-0.4, 0.4, 0.3]})
    yield r
    r.close()


def diagnostics_of(rig):
    """The next /diagnostics values of ik_controller, as a dict."""
    got = []
    sub = rig.client.create_subscription(
        DiagnosticArray, names.DIAGNOSTICS_TOPIC,
        lambda m: got.extend(s for s in m.status if s.name.startswith('ik_controller')), 10)
    try:
        wait(rig.executor, lambda: got, '/diagnostics')
    finally:
        rig.client.destroy_subscription(sub)
    return {kv.key: kv.value for kv in got[-1].values}


def test_obstacles_from_parameters_and_the_topic_keep_the_hand_off(rig):
    assert [o.key for o in rig.node.obstacles.fixed] == [('post', 0)]
    rig.run(5)
    hand = rig.hand()
    box = Obstacle('box', (0.3, 0.3, 0.05), (hand[0], hand[1], hand[2] - 0.12), namespace='box',
                   id=1)
    publisher = rig.client.create_publisher(MarkerArray, '/ik_controller/obstacles',
                                            names.RELIABLE)
    wait(rig.executor, lambda: publisher.get_subscription_count(), 'obstacles topic matched')
    bad = Marker(ns='box', id=2, type=Marker.ARROW)
    message = obstacle_markers([box], rig.model.base_frame)
    message.markers.append(bad)
    publisher.publish(message)
    wait(rig.executor, lambda: len(rig.node.obstacles.topic) == 1, 'obstacle taken')
    assert "marker 'box'/2 is of type ARROW" in rig.node.warnings.latest   # and said why
    scene = SimulatedObstacles(rig.sim)
    scene.set_obstacles(list(rig.node.obstacles.fixed) + [box])
    target = PoseStamped()
    target.header.frame_id = rig.model.base_frame
    target.pose.position.x, target.pose.position.y, target.pose.position.z = (
        float(hand[0]), float(hand[1]), float(hand[2] - 0.2))   # down, through the box
    target.pose.orientation.w = 1.0
    rig.targets.publish(target)
    clearance = []
    rig.run(1500, on_tick=lambda k: clearance.append(scene.closest(0.1)))
    gaps = [c[0] for c in clearance if c is not None]
    assert gaps and min(gaps) >= SAFETY - PYBULLET_MARGIN
    assert not scene.contacts()
    assert rig.hand()[2] > box.position[2] + 0.025 + SAFETY - 0.005   # stopped above it
    assert any('held back by collision avoidance (link_7 – box/1' in warning
               for warning in rig.node.warnings.recent), rig.node.warnings.recent   # and why
    values = diagnostics_of(rig)
    assert values['collision_avoidance'] == 'on'
    assert values['closest_collision_pair'] == 'link_7 – box/1'
    assert float(values['closest_collision_distance_m']) == pytest.approx(SAFETY, abs=1e-3)
    # Deleting it on the topic frees the way: the hand goes on down to the target.
    publisher.publish(MarkerArray(markers=[Marker(ns='box', action=Marker.DELETEALL)]))
    scene.set_obstacles(rig.node.obstacles.fixed)
    wait(rig.executor, lambda: len(rig.node.obstacles.topic) == 0, 'obstacle deleted')
    rig.run(1500)
    assert np.linalg.norm(rig.hand() - np.array([hand[0], hand[1], hand[2] - 0.2])) < 1e-3


def test_collision_parameters_change_at_run_time_and_are_checked(rig):
    rig.run(3)
    node = rig.node
    result, = node.set_parameters([Parameter('safety_distance', value=0.05)])
    assert result.successful
    rig.run(2)
    assert node.collision.settings.safety_distance == 0.05
    result, = node.set_parameters([Parameter('influence_distance', value=0.04)])
    assert not result.successful and 'larger than safety_distance' in result.reason
    result, = node.set_parameters([Parameter('disabled_collision_pairs', value=['link_1 foo'])])
    assert not result.successful and "'foo' is not a link" in result.reason
    result, = node.set_parameters([Parameter('collision_avoidance', value=False)])
    assert result.successful
    rig.run(2)
    assert diagnostics_of(rig)['collision_avoidance'] == 'off'


def test_arm_sim_loads_the_same_obstacles_and_the_arm_hits_them(ros_context, executor):
    import rclpy

    from conftest import spin_until
    from trajectory_ik.ros.arm_sim import ArmSimNode
    sim = ArmSimNode(context=ros_context, parameter_overrides=[
        Parameter('obstacles.names', value=['ball']),
        Parameter('obstacles.ball.type', value='sphere'),
        Parameter('obstacles.ball.size', value=[0.03]),
        Parameter('obstacles.ball.frame_id', value='link_7'),
        Parameter('command_timeout', value=10.0)])
    probe = rclpy.create_node('obstacle_probe', context=ros_context)
    executor.add_node(sim)
    executor.add_node(probe)
    assert set(sim.scene.bodies) == {('ball', 0)}     # from the parameters, in link_7
    hand = sim.sim.tip_pose()[0]
    wall = Obstacle('box', (0.3, 0.02, 0.2), (hand[0], hand[1] + 0.1, hand[2]), namespace='w')
    markers = probe.create_publisher(MarkerArray, '/ik_controller/obstacles', names.RELIABLE)
    commands = probe.create_publisher(Float64MultiArray, '/forward_velocity_controller/commands',
                                      10)
    spin_until(executor, lambda: markers.get_subscription_count() > 0
               and commands.get_subscription_count() > 0)
    markers.publish(obstacle_markers([wall], 'base_link'))
    spin_until(executor, lambda: ('w', 0) in sim.scene.bodies)
    hits, calls = [], []

    def pushing():   # swing the arm about its first joint, into the wall
        calls.append(1)
        if len(calls) % 10 == 1:   # leave the simulator's timer its turns
            commands.publish(Float64MultiArray(data=[0.5, 0, 0, 0, 0, 0, 0]))
        hits.extend(c for c in sim.scene.contacts() if c[0] == ('w', 0))
        return bool(hits)
    spin_until(executor, pushing, timeout_s=30.0)
    assert sim.sim.tip_pose()[0][1] < wall.position[1]   # the wall stopped it
    markers.publish(MarkerArray(markers=[Marker(ns='w', action=Marker.DELETEALL)]))
    spin_until(executor, lambda: ('w', 0) not in sim.scene.bodies)
    assert ('ball', 0) in sim.scene.bodies            # the file's obstacles stay
