"""Descriptions as real robots ship them: one test per quirk, read as urdfdom reads them.

Each description here is small and written in the test, with its meshes made by trimesh into a
temporary directory: the quirk is the point, loaded by the controller's model, its collision
model and the simulator's PyBullet body, as both nodes load them.
"""
import os

from lxml import etree
import numpy as np
import pinocchio as pin
import pytest
import trimesh

from trajectory_ik.core import KinematicTree
from trajectory_ik.core import MeshError
from trajectory_ik.core import RobotModel
from trajectory_ik.core import RobotModelError
from trajectory_ik.core.collision.geometry import MAX_HULL_VERTICES
from trajectory_ik.core.collision.model import CollisionModel
from trajectory_ik.core.description import FIXUPS
from trajectory_ik.core.description import urdfdom_text
from trajectory_ik.core.description import with_resolved_meshes
from trajectory_ik.core.description import without_missing_visuals
from trajectory_ik.core.robot_model import FALLBACK_VELOCITY_LIMIT
from trajectory_ik.sim import ArmSimulation

INERTIAL = ('<inertial><mass value="1"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>')
LIMIT = '<limit lower="-2" upper="2" effort="10" velocity="1"/>'


def robot(links='', joints='', shoulder_limit=LIMIT, hand='', name='quirky'):
    """A 2-joint arm (base, upper, hand) with extra ``links`` and ``joints`` spliced in."""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<robot name="{name}">
  <link name="base">{INERTIAL}</link>
  <link name="upper">{INERTIAL}
    <collision><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.04" length="0.3"/></geometry>
    </collision></link>
  <link name="hand">{INERTIAL}{hand}</link>
  {links}
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>{shoulder_limit}</joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="hand"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>{LIMIT}</joint>
  {joints}
</robot>"""


def write_box(path, extents=(0.02, 0.04, 0.06), scale=1.0, **export):
    """A box mesh of ``extents`` [m], written ``scale`` times as large; returns ``path``."""
    box = trimesh.creation.box(extents=np.array(extents) * scale)
    box.export(str(path), **export)
    return str(path)


def hull_extents(collision, link):
    """The extents [m] of a link's convex collision hulls, in their own frames."""
    return [np.ptp(np.asarray(body.shape.geometry.points()), axis=0)
            for body in collision.bodies if body.link == link]


@pytest.fixture
def simulate():
    """Load a description into PyBullet as arm_sim does; close it after the test."""
    opened = []

    def load(model, **kwargs):
        sim = ArmSimulation(model, **kwargs)
        opened.append(sim)
        return sim
    yield load
    for sim in opened:
        sim.close()


# -- the fix-ups urdfdom needs ----------------------------------------------------------------

def test_every_fixup_is_named_and_tested_here():
    tested = {'limit_without_effort', 'limit_without_velocity', 'scalar_mesh_scale',
              'unknown_collision_shape'}
    assert set(FIXUPS) == tested


def test_a_limit_without_effort_reads_as_no_effort_limit():
    text = robot(shoulder_limit='<limit lower="-2" upper="2" velocity="1"/>')
    model = RobotModel(text)
    assert model.limits.effort[0] == np.inf and model.limits.effort[1] == 10.0
    assert model.limits.upper[0] == 2.0
    assert any(FIXUPS['limit_without_effort'] in fix and 'shoulder' in fix
               for fix in model.tree.fixes)


def test_a_limit_without_velocity_gets_the_fallback_speed(simulate):
    text = robot(shoulder_limit='<limit lower="-2" upper="2" effort="5"/>')
    model = RobotModel(text)
    assert model.limits.velocity[0] == FALLBACK_VELOCITY_LIMIT['revolute']
    assert any('shoulder' in fix for fix in model.tree.fixes)
    assert simulate(model).joint_names == ['shoulder', 'elbow']


def test_a_scalar_mesh_scale_scales_all_three_axes(tmp_path):
    mesh = write_box(tmp_path / 'shell.stl', scale=1000.0)   # written in millimetres
    text = robot(hand=f'<collision><geometry><mesh filename="{mesh}" scale="0.001"/>'
                      '</geometry></collision>')
    collision = CollisionModel(RobotModel(text))
    np.testing.assert_allclose(hull_extents(collision, 'hand'), [[0.02, 0.04, 0.06]],
                               atol=1e-9)


def test_a_collision_shape_urdf_does_not_define_is_left_out_and_said(tmp_path):
    text = robot(hand='<collision><geometry><capsule radius="0.03" length="0.1"/></geometry>'
                      '</collision>')
    model = RobotModel(text)
    assert any(FIXUPS['unknown_collision_shape'] in fix and "<capsule> of link 'hand'" in fix
               for fix in model.tree.fixes)
    assert hull_extents(CollisionModel(model), 'hand') == []


def test_urdfdom_is_given_no_visuals_and_quiet_about_them(capfd):
    text = robot(hand='<visual><geometry><box size="0.1 0.1 0.1"/></geometry>'
                      '<material><color rgba="1 0 0 1"/></material></visual>')
    assert '<visual' not in urdfdom_text(text).xml
    RobotModel(text)
    assert 'Error' not in capfd.readouterr().err   # urdfdom would say so of the material


# -- quirks urdfdom reads as they are ------------------------------------------------------------

def test_a_fixed_joint_with_a_zero_axis_loads_in_both_nodes(simulate):
    text = robot(links='<link name="flange"/>',
                 joints='<joint name="flange_joint" type="fixed"><parent link="hand"/>'
                        '<child link="flange"/><origin xyz="0 0 0.1"/><axis xyz="0 0 0"/>'
                        '</joint>')
    model = RobotModel(text)
    assert model.tip_frame == 'flange'
    np.testing.assert_allclose(model.forward_kinematics(np.zeros(2)).translation,
                               [0.0, 0.0, 0.6], atol=1e-12)
    assert simulate(model).joint_names == ['shoulder', 'elbow']


def test_a_movable_joint_with_a_zero_axis_is_one_sentence():
    text = robot().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>', 1)
    with pytest.raises(RobotModelError, match="joint 'shoulder' has a zero axis"):
        RobotModel(text)


def test_links_without_inertia_are_massless_frames_here_and_in_pybullet(simulate):
    text = robot(links='<link name="tool0"/>',
                 joints='<joint name="tool_joint" type="fixed"><parent link="hand"/>'
                        '<child link="tool0"/><origin xyz="0 0 0.05"/></joint>')
    text = text.replace(f'<link name="hand">{INERTIAL}', '<link name="hand">')
    model = RobotModel(text)
    masses = model.tree.link_masses()
    assert masses['tool0'] == 0.0 and masses['hand'] == 0.0 and masses['upper'] == 1.0
    sim = simulate(model)
    assert any('tool0' in note and 'massless' in note for note in sim.notes)
    assert any('hand' in note and 'movable' in note for note in sim.notes)


def test_continuous_joints_are_one_unlimited_angle():
    text = robot().replace('type="revolute"><parent link="upper"/>',
                           'type="continuous"><parent link="upper"/>')
    model = RobotModel(text)
    assert model.joint_types == ['revolute', 'continuous']
    assert model.limits.lower[1] == -np.inf and model.limits.upper[1] == np.inf
    full = model.tree.model   # urdfdom's own: the continuous joint as (cos, sin)
    data = full.createData()
    for angle in (0.3, 2.9, -3.1, 7.0):
        q = np.array([0.2, np.cos(angle), np.sin(angle)])
        pin.framesForwardKinematics(full, data, q)
        expected = data.oMf[full.getFrameId('hand')]
        pose = model.forward_kinematics(np.array([0.2, angle]))
        np.testing.assert_allclose(pose.homogeneous, expected.homogeneous, atol=1e-12)


def test_mimic_joints_are_joints_of_their_own_held_by_the_simulator(simulate):
    fingers = ''.join(f'<link name="finger_{side}">{INERTIAL}</link>' for side in 'lr')
    joints = ''.join(
        f'<joint name="finger_{side}_joint" type="prismatic"><parent link="hand"/>'
        f'<child link="finger_{side}"/><axis xyz="{sign} 0 0"/>'
        '<limit lower="0" upper="0.04" effort="20" velocity="0.2"/>'
        + ('<mimic joint="finger_l_joint" multiplier="1" offset="0"/>' if side == 'r' else '')
        + '</joint>' for side, sign in (('l', 1), ('r', -1)))
    text = robot(links=fingers, joints=joints)
    model = RobotModel(text, tip_frame='hand')
    assert model.joint_names == ['shoulder', 'elbow']
    assert model.tree.movable_joint_names == ['shoulder', 'elbow', 'finger_l_joint',
                                              'finger_r_joint']
    sim = simulate(model)
    assert sim.held_joint_names == ['finger_l_joint', 'finger_r_joint']


# -- meshes: where they are, what they are -----------------------------------------------------

@pytest.mark.parametrize('extension', ['stl', 'obj', 'dae'])
def test_stl_obj_and_collada_meshes_load_in_metres(tmp_path, extension, simulate):
    path = tmp_path / f'shell.{extension}'
    if extension == 'dae':   # millimetres, as CAD tools write COLLADA, with their <unit>
        write_box(path, scale=1000.0)
        document = etree.parse(str(path))
        asset = document.getroot().find('{*}asset')
        unit = etree.SubElement(asset, '{http://www.collada.org/2005/11/COLLADASchema}unit')
        unit.set('meter', '0.001')
        unit.set('name', 'millimeter')
        document.write(str(path))
    else:
        write_box(path)
    text = robot(hand=f'<collision><origin xyz="0 0 0.05"/><geometry>'
                      f'<mesh filename="{path}"/></geometry></collision>')
    model = RobotModel(text)
    np.testing.assert_allclose(hull_extents(CollisionModel(model), 'hand'),
                               [[0.02, 0.04, 0.06]], atol=1e-9)
    simulate(model)   # PyBullet loads it (converted where it must be)


def test_relative_and_package_paths_resolve_as_ros_and_pybullet_resolve_them(tmp_path):
    description = tmp_path / 'my_robot'
    (description / 'meshes').mkdir(parents=True)
    write_box(description / 'meshes' / 'hand.stl')
    write_box(description / 'meshes' / 'upper.stl')
    text = robot(hand='<collision><geometry><mesh filename="meshes/hand.stl"/></geometry>'
                      '</collision>'
                      '<collision><geometry><mesh filename="package://meshes/upper.stl"/>'
                      '</geometry></collision>')
    resolved = with_resolved_meshes(text, str(description))
    files = [m.get('filename') for m in etree.fromstring(resolved.encode()).iter('mesh')]
    assert files == [str(description / 'meshes' / 'hand.stl'),
                     str(description / 'meshes' / 'upper.stl')]
    collision = CollisionModel(RobotModel(text), urdf_directory=str(description))
    assert len(hull_extents(collision, 'hand')) == 2
    with pytest.raises(MeshError, match="package 'meshes' is not in the ament index"):
        with_resolved_meshes(text.replace('meshes/hand.stl', 'package://meshes/hand.stl'),
                             str(tmp_path))


def test_visual_meshes_used_as_collision_build_at_once(tmp_path):
    """A fine visual mesh as the collision shape: a bounded hull holding every vertex."""
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.05)   # 82 000 triangles
    sphere.export(str(tmp_path / 'hand_visual.stl'))
    text = robot(hand=f'<collision><geometry><mesh filename="{tmp_path}/hand_visual.stl"/>'
                      '</geometry></collision>')
    collision = CollisionModel(RobotModel(text))
    hull, = [b.shape.geometry for b in collision.bodies if b.link == 'hand']
    vertices = np.asarray(hull.points())
    assert len(vertices) <= 2 * MAX_HULL_VERTICES
    radii = np.linalg.norm(vertices, axis=1)
    assert radii.min() >= 0.05 * 0.999 and radii.max() < 0.05 * 1.05


# -- what cannot be used: one sentence --------------------------------------------------------

@pytest.mark.parametrize('text, words', [
    ('', 'the robot description is empty'),
    ('<robot name="x"><link name="a"/>', 'not valid URDF XML'),
    ('<sdf version="1.6"/>', 'its root element is <sdf>'),
    (robot().replace('<child link="hand"/>', '<child link="palm"/>'),
     r'child link \[palm\] of joint \[elbow\] not found'),
    (robot(shoulder_limit=''), r'Joint \[shoulder\] is of type REVOLUTE but it does not '
     'specify limits'),
    (robot(links='<link name="upper"/>'), 'link .upper. is not unique'),
])
def test_a_description_urdfdom_refuses_is_its_one_sentence(text, words, capfd):
    with pytest.raises(RobotModelError, match=words) as caught:
        KinematicTree(text)
    assert '\n' not in str(caught.value)
    assert capfd.readouterr().err == ''   # urdfdom's lines are in the sentence, not out


def test_a_visual_mesh_that_is_missing_is_left_out_as_pybullet_and_pinocchio_do(tmp_path):
    """A wrong relative path or a package not installed, in a visual only: the robot loads."""
    present = write_box(tmp_path / 'hand.stl')
    hand = (f'<visual><geometry><mesh filename="{present}"/></geometry></visual>'
            '<visual><geometry><mesh filename="meshes/hand_detail.stl"/></geometry></visual>')
    text = robot(hand=hand)
    kept, notes = without_missing_visuals(text, str(tmp_path))
    assert 'hand_detail' not in kept and present in kept
    assert len(notes) == 1 and 'on links hand' in notes[0] and 'hand_detail.stl' in notes[0]
    assert without_missing_visuals(kept, str(tmp_path)) == (kept, [])
    # The collision model never looks at visuals; the simulator leaves the missing one out.
    assert CollisionModel(RobotModel(text), urdf_directory=str(tmp_path)).robot_body_count == 1
    sim = ArmSimulation(RobotModel(text), urdf_directory=str(tmp_path))
    try:
        assert any('hand_detail.stl' in note for note in sim.notes)
    finally:
        sim.close()


def test_a_mesh_that_is_missing_or_broken_is_one_sentence(tmp_path):
    (tmp_path / 'broken.stl').write_text('not a mesh')
    for filename, words in ((tmp_path / 'none.stl', 'file missing'),
                            (tmp_path / 'broken.stl', "collision mesh of link 'hand'")):
        text = robot(hand=f'<collision><geometry><mesh filename="{filename}"/></geometry>'
                          '</collision>')
        with pytest.raises(MeshError, match=words) as caught:
            CollisionModel(RobotModel(text))
        assert '\n' not in str(caught.value)
        assert os.path.basename(str(filename)) in str(caught.value)
