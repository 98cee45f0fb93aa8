"""The robot model: URDF validation, chain extraction, Pinocchio kinematics."""
import numpy as np
import pinocchio as pin
import pytest

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import RobotModel
from trajectory_ik.core import RobotModelError

ARMS = ['arm7', 'planar2', 'planar3']
RNG = np.random.default_rng(3)


def load(arm, **kwargs):
    return RobotModel.from_file(bundled.urdf_path(arm), **kwargs)


def test_bundled_arms_defaults():
    arm7 = load('arm7')
    assert arm7.base_frame == 'base_link' and arm7.tip_frame == 'tool0'
    assert arm7.joint_names == [f'joint_a{i}' for i in range(1, 8)]
    assert arm7.limits.velocity[0] == pytest.approx(1.71)
    assert arm7.limits.upper[1] == pytest.approx(np.radians(120), abs=1e-4)
    assert load('planar2').dof == 2 and load('planar3').dof == 3
    planar2 = load('planar2')
    assert sum(inertia.mass for inertia in planar2.model.inertias[1:]) == pytest.approx(2.0)


@pytest.mark.parametrize('arm', ARMS)
def test_reach_bounds_the_tip_from_the_first_joint(arm):
    model = load(arm)
    pin.forwardKinematics(model.model, model.data, np.zeros(model.model.nq))
    first = model.data.oMi[1].translation
    farthest = max(
        np.linalg.norm(model.forward_kinematics(model.limits.clip(q)).translation - first)
        for q in RNG.uniform(-np.pi, np.pi, (200, model.dof)))
    assert farthest <= model.reach
    straight = np.linalg.norm(model.forward_kinematics(np.zeros(model.dof)).translation - first)
    assert model.reach == pytest.approx(straight)   # these arms stand straight at zero
    if arm == 'planar2':
        assert model.reach == pytest.approx(1.0)    # two links of 0.5 m


@pytest.mark.parametrize('arm', ARMS)
def test_jacobian_matches_finite_differences(arm):
    model = load(arm)
    for _ in range(5):
        q = RNG.uniform(-1.5, 1.5, model.dof)
        pose, jacobian = model.tip_pose_and_jacobian(q)
        h = 1e-6
        numeric = np.zeros((6, model.dof))
        for i in range(model.dof):
            dq = np.zeros(model.dof)
            dq[i] = h
            plus, minus = model.forward_kinematics(q + dq), model.forward_kinematics(q - dq)
            numeric[:3, i] = (plus.translation - minus.translation) / (2 * h)
            numeric[3:, i] = pin.log3(plus.rotation @ minus.rotation.T) / (2 * h)
        np.testing.assert_allclose(jacobian, numeric, atol=1e-7)
        np.testing.assert_allclose(pose.translation, model.forward_kinematics(q).translation)


def test_joint_subset_and_order():
    """`joints` sets the command order; unlisted chain joints stay at zero."""
    full = load('arm7')
    names = ['joint_a7', 'joint_a1', 'joint_a2', 'joint_a4']
    partial = load('arm7', joints=names)
    q = np.array([0.3, -0.2, 0.5, -1.2])
    q_full = np.zeros(7)
    q_full[[6, 0, 1, 3]] = q
    np.testing.assert_allclose(partial.forward_kinematics(q).translation,
                               full.forward_kinematics(q_full).translation)
    np.testing.assert_allclose(partial.jacobian(q), full.jacobian(q_full)[:, [6, 0, 1, 3]],
                               atol=1e-12)
    np.testing.assert_allclose(partial.limits.velocity, full.limits.velocity[[6, 0, 1, 3]])


def test_other_base_and_tip():
    model = load('arm7', base_frame='link_2', tip_frame='link_6')
    assert model.joint_names == ['joint_a3', 'joint_a4', 'joint_a5', 'joint_a6']
    full = load('arm7')
    q = np.array([0.0, 0.4, 0.2, -1.0, 0.3, 0.7, 0.0])
    expected = full.frame_pose(q, 'link_2').inverse() * full.frame_pose(q, 'link_6')
    got = model.forward_kinematics(q[2:6])
    np.testing.assert_allclose(got.homogeneous, expected.homogeneous, atol=1e-12)


def test_gravity_torque_of_the_two_link_arm():
    """RNEA: 1 kg links of 0.5 m, held horizontal: τ1 = g(0.25 + 0.75), τ2 = g·0.25."""
    model = load('planar2')
    tau = model.inverse_dynamics(np.zeros(2), np.zeros(2), np.zeros(2))
    # Positive rotation about y turns x toward -z, so gravity pulls the joints positive.
    np.testing.assert_allclose(np.abs(tau), [9.81 * 1.0, 9.81 * 0.25], rtol=1e-9)


@pytest.mark.parametrize('xml, message', [
    ('', 'empty'),
    ('<robot name="x"><link name="a"/>', 'not valid URDF'),
    ('<robot name="x"><link name="a"/><joint name="j" type="revolute"><parent link="a"/>'
     '<child link="b"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>',
     r'child link \[b\] of joint \[j\] not found'),   # urdfdom's own words
])
def test_bad_xml_is_one_clear_error(xml, message):
    with pytest.raises(RobotModelError, match=message):
        RobotModel(xml)


def test_the_text_ends_at_a_nul_as_urdfdom_reads_it():
    """Files written by C programs may end in a NUL byte (PyBullet's humanoid does)."""
    xml = open(bundled.urdf_path('planar2')).read()
    model = RobotModel(xml + '\x00')
    assert model.urdf_xml == xml and model.joint_names == ['joint_1', 'joint_2']


def test_bad_frames_and_joints():
    xml = open(bundled.urdf_path('arm7')).read()
    with pytest.raises(RobotModelError, match="tip_frame 'hand' is not a link"):
        RobotModel(xml, tip_frame='hand')
    with pytest.raises(RobotModelError, match='no chain from base_frame'):
        RobotModel(xml, base_frame='link_5', tip_frame='link_2')
    with pytest.raises(RobotModelError, match='not movable joints of the chain'):
        RobotModel(xml, tip_frame='link_3', joints=['joint_a1', 'joint_a5'])
    with pytest.raises(RobotModelError, match='cannot read URDF file'):
        RobotModel.from_file('/nonexistent/robot.urdf')


def test_default_tip_skips_fingers_and_sensor_mounts():
    """The longest serial chain stops where the hand branches into fingers."""
    xml = open(bundled.urdf_path('planar2')).read().replace('</robot>', """
      <joint name="camera_mount" type="fixed"><parent link="base_link"/>
        <child link="camera"/></joint><link name="camera"/>
      <joint name="finger_l" type="prismatic"><parent link="tool"/><child link="fl"/>
        <axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="10" velocity="0.1"/></joint>
      <link name="fl"/>
      <joint name="finger_r" type="prismatic"><parent link="tool"/><child link="fr"/>
        <axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="10" velocity="0.1"/></joint>
      <link name="fr"/>
    </robot>""")
    model = RobotModel(xml)
    assert model.tip_frame == 'tool'
    assert model.joint_names == ['joint_1', 'joint_2']


def two_legs() -> str:
    """A body whose root branches at once into two legs of one joint each (a tiny quadruped)."""
    legs = ''.join(
        f'<joint name="{side}_hip" type="revolute"><parent link="body"/>'
        f'<child link="{side}_leg"/><axis xyz="0 1 0"/>'
        '<limit lower="-1" upper="1" effort="10" velocity="1"/></joint>'
        f'<link name="{side}_leg"/><joint name="{side}_foot_joint" type="fixed">'
        f'<parent link="{side}_leg"/><child link="{side}_foot"/></joint>'
        f'<link name="{side}_foot"/>' for side in ('left', 'right'))
    return f'<robot name="legs"><link name="body"/>{legs}</robot>'


def test_a_robot_that_branches_at_its_root_names_the_tips_to_choose_from():
    with pytest.raises(RobotModelError, match=(
            r"from 'body' to 'body' has no movable joints: the robot branches there into 2 "
            r"chains that move \(ending at 'left_foot', 'right_foot'\); set tip_frame")):
        RobotModel(two_legs())
    model = RobotModel(two_legs(), tip_frame='right_foot')
    assert model.joint_names == ['right_hip']


# -- uncontrolled joints of the chain: a torso another controller lifts -----------------------

def arm_on_a_lift():
    """arm7 on a prismatic torso lift (world → lift → base_link), as URDF text."""
    xml = open(bundled.urdf_path('arm7')).read()
    lift = ('<link name="world"/><joint name="torso_lift" type="prismatic">'
            '<parent link="world"/><child link="base_link"/>'
            '<origin xyz="0.1 0 0.3" rpy="0 0 0.4"/><axis xyz="0 0 1"/>'
            '<limit lower="0" upper="0.5" effort="500" velocity="0.2"/></joint>')
    return xml.replace('</robot>', lift + '</robot>')


def test_uncontrolled_joints_of_the_chain_move_the_hand():
    """FK, frames, Jacobian and torques use the set position of the lift, as if controlled."""
    xml = arm_on_a_lift()
    arm = [f'joint_a{i}' for i in range(1, 8)]
    model = RobotModel(xml, joints=arm)
    full = RobotModel(xml, joints=['torso_lift'] + arm)
    assert model.base_frame == 'world' and model.uncontrolled_joint_names == ['torso_lift']
    np.testing.assert_array_equal(model.uncontrolled_positions, [0.0])
    q = np.array(bundled.READY_POSES['arm7'])
    for lift in (0.0, 0.25, {'torso_lift': 0.4}, [0.1]):
        model.set_uncontrolled_positions(lift)
        value = lift['torso_lift'] if isinstance(lift, dict) else np.ravel(lift)[0]
        assert model.uncontrolled_positions.tolist() == [value]
        q_full = np.r_[value, q]
        np.testing.assert_allclose(model.forward_kinematics(q).homogeneous,
                                   full.forward_kinematics(q_full).homogeneous, atol=1e-14)
        np.testing.assert_allclose(model.jacobian(q), full.jacobian(q_full)[:, 1:], atol=1e-14)
        np.testing.assert_allclose(model.frame_pose(q, 'link_3').homogeneous,
                                   full.frame_pose(q_full, 'link_3').homogeneous, atol=1e-14)
        v, a = RNG.normal(size=7), RNG.normal(size=7)
        np.testing.assert_allclose(model.inverse_dynamics(q, v, a),
                                   full.inverse_dynamics(q_full, np.r_[0.0, v], np.r_[0.0, a])[1:],
                                   rtol=1e-12, atol=1e-9)
    assert model.forward_kinematics(q).translation[2] == pytest.approx(
        full.forward_kinematics(np.r_[0.0, q]).translation[2] + 0.1)


def test_bad_uncontrolled_positions_change_nothing():
    model = RobotModel(arm_on_a_lift(), joints=[f'joint_a{i}' for i in range(1, 8)])
    model.set_uncontrolled_positions([0.2])
    for bad, message in (({'joint_a1': 0.1}, 'not uncontrolled joints'),
                         ([0.1, 0.2], '2 uncontrolled joint positions'),
                         ([np.nan], 'finite'), (['up'], 'numbers')):
        with pytest.raises(RobotModelError, match=message):
            model.set_uncontrolled_positions(bad)
        assert model.uncontrolled_positions.tolist() == [0.2]


def test_a_chain_without_uncontrolled_joints_has_none():
    model = load('arm7', joints=['joint_a1', 'joint_a2'], tip_frame='link_2')
    assert model.uncontrolled_joint_names == []
    model.set_uncontrolled_positions({})
    model.set_uncontrolled_positions([])
    partial = load('arm7', joints=['joint_a1', 'joint_a3'], tip_frame='link_3')
    assert partial.uncontrolled_joint_names == ['joint_a2']
