"""Self pairs that touch where the arm is (by default, at its start) are left out; tools are not.

A robot made here: a 3-joint arm whose forearm carries a cover that reaches over the wrist
(overlapping it when the wrist is straight: the default pose), a flange with a tool and a
gripper on the last link, and a camera fixed on the upper arm. Every pair is judged by coal
through :class:`SelfCollisionPairs` and :class:`CollisionAvoidance`, as the controller does.
"""
import numpy as np
import pytest

from lockstep_harness import run_lockstep
from trajectory_ik.core import CollisionAvoidance
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.core.collision.model import CollisionModel
from trajectory_ik.core.collision.pairs import SelfCollisionPairs
from trajectory_ik.sim import ArmSimulation

MARGIN = 0.02
LIMIT = '<limit lower="-2.5" upper="2.5" effort="10" velocity="1"/>'
ARM = f"""<robot name="tooled">
  <link name="base"><collision><origin xyz="0 0 0.05"/>
    <geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>{LIMIT}</joint>
  <link name="upper"><collision><origin xyz="0 0 0.2"/>
    <geometry><cylinder radius="0.04" length="0.3"/></geometry></collision></link>
  <joint name="camera_mount" type="fixed"><parent link="upper"/><child link="camera"/>
    <origin xyz="0.07 0 0.2"/></joint>
  <link name="camera"><collision><geometry><box size="0.04 0.06 0.04"/></geometry>
    </collision></link>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="forearm"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>{LIMIT}</joint>
  <link name="forearm"><collision><origin xyz="0 0 0.15"/>
    <geometry><cylinder radius="0.035" length="0.25"/></geometry></collision></link>
  <joint name="cover_mount" type="fixed"><parent link="forearm"/><child link="cover"/>
    <origin xyz="0.035 0 0.38"/></joint>
  <link name="cover"><collision><geometry><box size="0.03 0.04 0.03"/></geometry>
    </collision></link>
  <joint name="wrist" type="revolute"><parent link="forearm"/><child link="hand"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>{LIMIT}</joint>
  <link name="hand"><collision><origin xyz="0 0 0.05"/>
    <geometry><box size="0.05 0.05 0.1"/></geometry></collision></link>
  <joint name="flange_joint" type="fixed"><parent link="hand"/><child link="flange"/>
    <origin xyz="0 0 0.1"/></joint>
  <link name="flange"><collision><origin xyz="0 0 0.01"/>
    <geometry><cylinder radius="0.03" length="0.02"/></geometry></collision></link>
  <joint name="tool_joint" type="fixed"><parent link="flange"/><child link="tool"/>
    <origin xyz="0 0 0.04"/></joint>
  <link name="tool"><collision><geometry><cylinder radius="0.015" length="0.08"/></geometry>
    </collision></link>
  <joint name="gripper_joint" type="fixed"><parent link="tool"/><child link="gripper"/>
    <origin xyz="0 0 0.07"/></joint>
  <link name="gripper"><collision><geometry><box size="0.08 0.03 0.05"/></geometry>
    </collision></link>
</robot>"""


@pytest.fixture(scope='module')
def model():
    return RobotModel(ARM, tip_frame='gripper')


@pytest.fixture(scope='module')
def pairs(model):
    return SelfCollisionPairs(CollisionModel(model), samples=300)


def pair_of(pairs, a, b):
    """The key of the link pair {a, b} in ``pairs.samples``."""
    return next(pair for pair in pairs.samples if set(pair) == {a, b})


def distance(model, q, a, b):
    """The coal distance [m] between links ``a`` and ``b`` at ``q``."""
    collision = CollisionModel(model)
    collision.update(np.asarray(q, dtype=float))
    index = {body.link: k for k, body in enumerate(collision.bodies)}
    return collision.distance(index[a], index[b]).distance


def test_a_pair_overlapping_in_the_default_pose_is_left_out(model, pairs):
    assert distance(model, np.zeros(3), 'cover', 'hand') < 0.0   # overlapping, straight
    assert distance(model, [0.0, 0.0, -1.0], 'cover', 'hand') > 0.03   # apart, bent
    link_pair = pair_of(pairs, 'cover', 'hand')
    assert pairs.samples[link_pair].reason is None
    assert pairs.samples[link_pair].always_within > MARGIN   # not in almost every pose
    assert pairs.disabled(MARGIN)[link_pair] == 'default'


def test_a_pair_within_the_margin_in_the_start_pose_is_left_out_from_then_on(model):
    pairs = SelfCollisionPairs(CollisionModel(model), samples=300)
    start = np.array([0.0, 2.45, -1.0])   # the elbow folded: the forearm over the camera
    assert 0.0 < distance(model, start, 'camera', 'forearm') < MARGIN
    link_pair = pair_of(pairs, 'camera', 'forearm')
    assert link_pair in pairs.pairs(MARGIN)
    pairs.set_start_pose(start)
    assert pairs.disabled(MARGIN)[link_pair] == 'start'
    assert link_pair not in pairs.pairs(MARGIN)
    # The distance is kept: a smaller margin re-derives the list without the pose again.
    assert link_pair in pairs.pairs(0.5 * pairs.samples[link_pair].start_distance)


@pytest.mark.parametrize('link, other', [('camera', 'forearm'), ('flange', 'upper'),
                                         ('tool', 'upper'), ('gripper', 'forearm')])
def test_links_fixed_to_a_moving_link_stay_checked(model, pairs, link, other):
    """A camera on the upper arm, a flange, a tool, a gripper: each is checked.

    Each is checked against the links it can meet; only what rides on its own joint is not.
    """
    assert pairs.disabled(MARGIN).get(pair_of(pairs, link, other)) is None
    assert pair_of(pairs, link, other) in pairs.pairs(MARGIN)
    carrier = {'camera': 'upper', 'flange': 'hand', 'tool': 'hand', 'gripper': 'hand'}[link]
    assert pairs.disabled(MARGIN)[pair_of(pairs, link, carrier)] == 'rigid'


def fold(model, avoidance):
    """The hand sent beside the upper arm, the shoulder nearly held (heavy): the wrist folds.

    Returns the joint positions every 20 ticks.
    """
    start = np.zeros(3)
    target = np.array([0.12, 0.0, 0.3])
    hand = model.forward_kinematics(start).translation
    settings = ControllerSettings(joint_weights=np.array([1e4, 1.0, 1.0]))
    controller = TrackingController(model, 0.001, settings, collision_avoidance=avoidance)
    with ArmSimulation(model, initial_positions=start, gravity=(0.0, 0.0, 0.0)) as sim:
        def on_tick(k, t):
            if k == 0:
                controller.tick(t, sim.joint_positions())
                controller.set_trajectory(t + 0.001, [1.5, 3.0],
                                          np.array([0.5 * (hand + target), target]))
        record = run_lockstep(controller, sim, 4.0, on_tick=on_tick)
    return record.positions[::20]


def test_folding_the_wrist_onto_the_forearm_stops_the_flange_at_the_safety_distance(model):
    """The flange, fixed past the last joint, meets the forearm first: it stops d_s short."""
    avoidance = CollisionAvoidance(model, samples=300)
    positions = fold(model, avoidance)
    gaps = np.array([distance(model, q, 'flange', 'forearm') for q in positions])
    assert gaps.min() >= MARGIN - 2e-4   # the measured arm: within its tracking error
    assert gaps[-1] < MARGIN + 1e-3      # stopped there
    assert {avoidance.closest.body_a, avoidance.closest.body_b} == {'flange', 'forearm'}
    blind = np.array([distance(model, q, 'flange', 'forearm') for q in fold(model, None)])
    assert blind.min() < MARGIN - 5e-3   # without avoidance it folds on
