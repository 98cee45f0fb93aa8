"""The URDF reader: every element the model and the simulator use, and one sentence per error."""
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.errors import RobotModelError
from trajectory_ik.core.urdf import parse_urdf
from trajectory_ik.core.urdf import read_urdf_file
from trajectory_ik.core.urdf import rotation_from_rpy

DESCRIPTIONS = Path(__file__).resolve().parent / 'descriptions'
FILES = [Path(bundled.urdf_path(name)) for name in ('arm7', 'planar2', 'planar3')] + sorted(
    DESCRIPTIONS.glob('*.urdf'))

RICH = """<?xml version="1.0" encoding="UTF-8"?>
<robot name="rich">
  <material name="red"><color rgba="1 0 0 1"/></material>
  <link name="base">
    <inertial><origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/><mass value="2.5"/>
      <inertia ixx="0.1" ixy="0.01" ixz="0.02" iyy="0.2" iyz="0.03" izz="0.3"/></inertial>
    <visual name="shell"><origin xyz="1 2 3"/><geometry><box size="0.1 0.2 0.3"/></geometry>
      <material name="red"/></visual>
    <visual><geometry><mesh filename="package://pkg/meshes/base.dae" scale="0.001"/></geometry>
      <material name="own"><color rgba="0 1 0 0.5"/></material></visual>
    <collision><geometry><cylinder radius="0.05" length="0.4"/></geometry></collision>
    <collision><geometry><sphere radius="0.07"/></geometry></collision>
  </link>
  <link name="arm"><collision><geometry><mesh filename="arm.stl"/></geometry></collision></link>
  <link name="finger"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.5" rpy="0.1 0.2 0.3"/><axis xyz="0 0 2"/>
    <limit lower="-1" upper="1.5" effort="30" velocity="2"/>
    <dynamics damping="0.7" friction="0.1"/></joint>
  <joint name="grip" type="prismatic"><parent link="arm"/><child link="finger"/>
    <mimic joint="shoulder" multiplier="-0.5" offset="0.01"/><limit effort="1" velocity="0.1"/>
  </joint>
  <gazebo reference="arm"><material>Gazebo/Red</material></gazebo>
  <transmission name="t"><type>simple</type></transmission>
</robot>
"""


def test_reads_every_element_the_model_and_the_simulator_use():
    urdf = parse_urdf(RICH)
    robot = urdf.robot
    assert robot.name == 'rich' and urdf.root == 'base'
    assert [link.name for link in robot.links] == ['base', 'arm', 'finger']
    base = urdf.link('base')
    assert base.inertial.mass == 2.5
    np.testing.assert_allclose(base.inertial.origin[:3, 3], [0, 0, 0.1])
    np.testing.assert_allclose(base.inertial.origin[:3, :3], pin.rpy.rpyToMatrix(0, 0, np.pi / 2),
                               atol=1e-15)
    np.testing.assert_array_equal(base.inertial.inertia, [[0.1, 0.01, 0.02], [0.01, 0.2, 0.03],
                                                          [0.02, 0.03, 0.3]])
    shell, mesh = base.visuals
    assert shell.name == 'shell' and shell.material.name == 'red'
    np.testing.assert_array_equal(shell.material.color, [1, 0, 0, 1])   # the named material
    np.testing.assert_array_equal(shell.geometry.box.size, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(shell.origin[:3, 3], [1, 2, 3])
    assert mesh.origin is None and mesh.material.name == 'own'
    assert mesh.geometry.mesh.filename == 'package://pkg/meshes/base.dae'
    np.testing.assert_array_equal(mesh.geometry.mesh.scale, [0.001] * 3)
    cylinder, sphere = base.collisions
    assert (cylinder.geometry.cylinder.radius, cylinder.geometry.cylinder.length) == (0.05, 0.4)
    assert sphere.geometry.sphere.radius == 0.07 and sphere.geometry.box is None
    arm = urdf.link('arm')
    assert arm.inertial is None and arm.visuals == ()
    assert arm.collisions[0].geometry.mesh.scale is None
    shoulder, grip = robot.joints
    assert (shoulder.type, shoulder.parent, shoulder.child) == ('revolute', 'base', 'arm')
    np.testing.assert_array_equal(shoulder.axis, [0, 0, 1])   # normalised
    np.testing.assert_allclose(shoulder.origin[:3, :3], pin.rpy.rpyToMatrix(0.1, 0.2, 0.3),
                               atol=1e-15)
    assert (shoulder.limit.lower, shoulder.limit.upper, shoulder.limit.effort,
            shoulder.limit.velocity) == (-1.0, 1.5, 30.0, 2.0)
    assert (shoulder.dynamics.damping, shoulder.dynamics.friction) == (0.7, 0.1)
    assert shoulder.mimic is None and grip.axis is None and grip.origin is None
    assert (grip.mimic.joint, grip.mimic.multiplier, grip.mimic.offset) == ('shoulder', -0.5,
                                                                            0.01)
    assert grip.limit.lower is None and grip.limit.effort == 1.0 and grip.dynamics is None
    assert [j.name for j in urdf.child_joints('arm')] == ['grip']
    assert urdf.parent_joint('finger').name == 'grip' and urdf.parent_joint('base') is None
    assert [j.name for j in urdf.path('base', 'finger')] == ['shoulder', 'grip']


def test_roll_pitch_yaw_is_urdfs():
    rng = np.random.default_rng(1)
    for _ in range(50):
        rpy = rng.uniform(-np.pi, np.pi, 3)
        np.testing.assert_allclose(rotation_from_rpy(rpy), pin.rpy.rpyToMatrix(*rpy),
                                   atol=1e-15)


@pytest.mark.parametrize('path', FILES, ids=[p.name for p in FILES])
def test_real_files_read_as_urdfdom_reads_them(path):
    """Pinocchio's reader (urdfdom): the same joints, limits, axes and total mass."""
    text = path.read_text()
    robot = parse_urdf(text).robot
    full = pin.buildModelFromXML(text)
    movable = [j for j in robot.joints if j.type in ('revolute', 'continuous', 'prismatic')]
    assert [full.names[i] for i in range(1, full.njoints)] == [j.name for j in movable]
    for joint in movable:
        index = full.getJointId(joint.name)
        if joint.type != 'continuous':
            q = full.joints[index].idx_q
            assert full.lowerPositionLimit[q] == joint.limit.lower
            assert full.upperPositionLimit[q] == joint.limit.upper
        assert full.velocityLimit[full.joints[index].idx_v] == joint.limit.velocity
    mass = sum(link.inertial.mass for link in robot.links if link.inertial is not None)
    assert sum(inertia.mass for inertia in full.inertias) == pytest.approx(mass, rel=1e-12)


def bad(replace_from, replace_to):
    return RICH.replace(replace_from, replace_to, 1)


@pytest.mark.parametrize('text, words', [
    ('', ['empty']),
    ('   \n', ['empty']),
    ('<robot name="x"><link name="a"/>', ['not valid URDF XML', 'line 1']),
    ('<sdf version="1.6"/>', ['not valid URDF XML', '<sdf>']),
    ('<robot name="x"/>', ['no links']),
    (bad('<link name="finger"/>', '<link/>'), ['<link>', 'no name']),
    (bad('type="prismatic"', 'type="sliding"'), ["joint 'grip'", "'sliding'", 'fixed']),
    (bad('<child link="finger"/>', '<child link="hand"/>'), ["joint 'grip'", "'hand'",
                                                             'does not exist']),
    (bad('<parent link="arm"/>', ''), ["joint 'grip'", '<parent']),
    (bad('xyz="0 0 0.5"', 'xyz="0 0.5"'), ["joint 'shoulder'", "'0 0.5'", '3 finite']),
    (bad('<axis xyz="0 0 2"/>', '<axis xyz="0 0 0"/>'), ["joint 'shoulder'", 'zero axis']),
    (bad('effort="30"', 'effort="lots"'), ["joint 'shoulder'", "'lots'"]),
    (bad('<mass value="2.5"/>', '<mass value="nan"/>'), ["link 'base'", 'mass']),
    (bad('<sphere radius="0.07"/>', '<capsule radius="0.07"/>'), ["link 'base'", 'capsule']),
    (bad('<box size="0.1 0.2 0.3"/>', '<box/>'), ["link 'base'", 'size']),
    (bad('<mesh filename="arm.stl"/>', '<mesh/>'), ["link 'arm'", 'filename']),
    (bad('<geometry><cylinder radius="0.05" length="0.4"/></geometry>', ''),
     ["link 'base'", 'geometry']),
    (bad('<link name="finger"/>', '<link name="arm"/>'), ["link 'arm'", 'twice']),
    (bad('<mimic joint="shoulder"', '<mimic'), ["joint 'grip'", 'mimic']),
    (bad('<child link="finger"/>', '<child link="arm"/>'), ["'arm'", 'child of two joints']),
    (bad('<child link="arm"/>', '<child link="base"/>').replace(
        '<parent link="arm"/>', '<parent link="finger"/>'), ['root link']),
])
def test_bad_descriptions_are_one_clear_sentence(text, words):
    with pytest.raises(RobotModelError) as caught:
        parse_urdf(text)
    message = str(caught.value)
    assert '\n' not in message
    for word in words:
        assert word in message, message


def test_a_loop_below_the_root_is_refused():
    text = ('<robot name="x"><link name="a"/><link name="b"/><link name="c"/>'
            '<joint name="j1" type="fixed"><parent link="b"/><child link="c"/></joint>'
            '<joint name="j2" type="fixed"><parent link="c"/><child link="b"/></joint></robot>')
    with pytest.raises(RobotModelError, match=r"\['b', 'c'\] form a loop"):
        parse_urdf(text)


def test_unreadable_file_is_one_sentence(tmp_path):
    with pytest.raises(RobotModelError, match='cannot read URDF file .*No such file'):
        read_urdf_file(str(tmp_path / 'none.urdf'))
