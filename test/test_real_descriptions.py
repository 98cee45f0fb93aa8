"""Robot descriptions shaped like real ones: package:// meshes, tool frames, fingers, 5 joints.

The URDFs in ``test/descriptions/`` are written by hand in the shape of real description
packages (xacro output of a UR-style 6-DOF arm with ros2_control, gazebo and transmission
blocks; a Panda-style 7-DOF arm with a mimicking two-finger gripper; a CAD-exported 5-DOF arm
with a continuous waist and a prismatic lift). Their meshes are made here, at test time, with
trimesh, in the formats real packages ship (COLLADA with a unit and instance nodes, binary and
ASCII STL in millimetres with a URDF scale, OBJ, PLY, GLB), into description packages of a
fake install prefix that is put on ``AMENT_PREFIX_PATH``.

Every mesh is a box of known size (the "true" geometry, in metres, in the mesh's frame), so
what PyBullet loaded can be checked against it: each link's collision bounding box in
PyBullet must be the box placed by Pinocchio's forward kinematics.
"""
import math
import os
from pathlib import Path
import shutil
import zlib

from lxml import etree
import numpy as np
import pinocchio as pin
import pybullet as p
import pytest
import trimesh
import yaml

from lockstep_harness import run_lockstep
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import MeshError
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.core.declarations import declarations
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.ros.arm_sim.parameters import ArmSimOptions
from trajectory_ik.ros.ik_controller.parameters import ControllerNodeOptions
from trajectory_ik.ros.robot_description import RobotDescription
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import prepare_for_pybullet
from trajectory_ik.sim.meshes import needs_conversion

HERE = Path(__file__).resolve().parent
DESCRIPTIONS = HERE / 'descriptions'
ROOT = HERE.parent

# name: (URDF file, package, expected base, expected tip, joints, a non-singular start pose)
ARMS = {
    'six': ('my_arm.urdf', 'my_arm_description', 'world', 'tool0',
            ['shoulder_pan_joint', 'shoulder_lift_joint', 'elbow_joint', 'wrist_1_joint',
             'wrist_2_joint', 'wrist_3_joint'],
            (0.0, -1.9, 1.9, -1.57, -1.57, 0.0)),
    'seven': ('my_panda.urdf', 'my_panda_description', 'panda_link0', 'panda_hand',
              [f'panda_joint{i}' for i in range(1, 8)],
              (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)),
    'five': ('my_lift_arm.urdf', 'my_lift_arm_description', 'base_link', 'tool_link',
             ['waist_joint', 'lift_joint', 'shoulder_joint', 'elbow_joint',
              'wrist_roll_joint'],
             (3.05, 0.15, 1.0, -1.6, 0.2)),   # the waist near π: the circle crosses it
}
# Meshes written the way CAD exporters write COLLADA: millimetres, geometry under an
# <instance_node> with a node matrix (PyBullet alone loads no geometry from these).
CAD_COLLADA = {'upperarm.dae', 'hand.dae', 'upper_arm_link.dae', 'forearm_link.dae'}
ASCII_STL = {'wrist3.stl', 'turret_link_ascii.stl'}
# PyBullet's collision shapes carry a margin (about 4 mm): link bounding boxes are up to this
# much wider than the meshes' [m].
MARGIN_GROWTH = 0.015
POSE_TOLERANCE = 1e-5


# -- the fake description packages --------------------------------------------------------------

def true_box(name):
    """The true geometry of mesh file ``name``: a box [m], size and offset from the name."""
    h = zlib.crc32(name.encode())
    extents = np.array([0.04 + 0.01 * (h % 5), 0.05 + 0.01 * (h // 5 % 4),
                        0.06 + 0.01 * (h // 20 % 3)])
    box = trimesh.creation.box(extents=extents)
    box.apply_translation([0.01 * (h // 60 % 3), -0.005 * (h // 180 % 3), 0.0])
    return box


def cad_collada(box_mm):
    """COLLADA text of a box given in millimetres, as CAD exporters write it."""
    text = trimesh.exchange.dae.export_collada(box_mm).decode()
    text = text.replace('<up_axis>Y_UP</up_axis>',
                        '<unit meter="0.001" name="millimeter"/><up_axis>Z_UP</up_axis>')
    # Move the geometry node into <library_nodes>, rotated a quarter turn about z and shifted
    # 10 mm: the file's vertices are placed by the inverse, so the node yields the true box.
    start = text.index('<node id="node0"')
    end = text.index('</node>', start) + len('</node>')
    node = text[start:end].replace(
        '<node id="node0" name="node0">',
        '<node id="part" name="part"><matrix sid="transform">'
        '0 -1 0 10  1 0 0 0  0 0 1 0  0 0 0 1</matrix>')
    scene = '<node id="assembly" name="assembly"><instance_node url="#part"/></node>'
    text = text[:start] + scene + text[end:]
    return text.replace('<library_visual_scenes>',
                        f'<library_nodes>{node}</library_nodes><library_visual_scenes>')


def write_mesh(path, scale):
    """Write the mesh file ``path`` so that, times the URDF ``scale``, it is its true box."""
    box = true_box(path.name)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.name in CAD_COLLADA:
        placed = box.copy()
        node = np.array([[0.0, -1.0, 0.0, 0.01], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                         [0.0, 0.0, 0.0, 1.0]])
        placed.apply_transform(np.linalg.inv(node))
        placed.apply_scale(1000.0)
        path.write_text(cad_collada(placed))
        return
    stored = box.copy()
    stored.apply_transform(np.diag(list(1.0 / np.asarray(scale)) + [1.0]))
    if path.name in ASCII_STL:
        path.write_text(trimesh.exchange.stl.export_stl_ascii(stored))
    else:
        stored.export(str(path), file_type=path.suffix.lstrip('.').lower())


def mesh_elements(xml):
    """(filename, scale (3,)) of every <mesh> of a URDF text."""
    root = etree.fromstring(xml.encode())
    return [(mesh.get('filename'), np.array([float(v) for v in
                                             (mesh.get('scale') or '1 1 1').split()]))
            for mesh in root.iter('mesh')]


def make_package(prefix, urdf_file, package, installed_name=None):
    """Install a description package into ``prefix``: marker, URDF, generated meshes."""
    marker = prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text('')
    share = prefix / 'share' / package
    (share / 'urdf').mkdir(parents=True, exist_ok=True)
    shutil.copy(DESCRIPTIONS / urdf_file, share / 'urdf' / (installed_name or urdf_file))
    for filename, scale in mesh_elements((DESCRIPTIONS / urdf_file).read_text()):
        if filename.startswith('package://'):
            path = prefix / 'share' / filename[len('package://'):]
        else:
            path = share / 'urdf' / filename
        if not path.exists():
            write_mesh(path.resolve(), scale)
    return share


@pytest.fixture(scope='module')
def prefix(tmp_path_factory):
    """A fake install prefix with the three description packages, on AMENT_PREFIX_PATH."""
    root = tmp_path_factory.mktemp('install')
    for urdf_file, package, *_ in ARMS.values():
        make_package(root, urdf_file, package)
    # The package config/my_robot.example.yaml names, holding the 6-DOF arm (whose meshes are
    # in my_arm_description, as descriptions often use meshes of another package).
    make_package(root, ARMS['six'][0], 'my_robot_description', 'my_robot.urdf')
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(
            [str(root)] + [entry for entry in [os.environ.get('AMENT_PREFIX_PATH')] if entry]))
        yield root


@pytest.fixture(scope='module')
def cache(tmp_path_factory):
    """The mesh cache of this module's simulations."""
    return tmp_path_factory.mktemp('mesh_cache')


def urdf_of(prefix, arm):
    """(URDF text, its directory in the installed package) of an arm."""
    urdf_file, package = ARMS[arm][:2]
    path = prefix / 'share' / package / 'urdf' / urdf_file
    return path.read_text(), str(path.parent)


def model_of(prefix, arm, **kwargs):
    """The RobotModel of an arm, with the default frames and joints unless told otherwise."""
    return RobotModel(urdf_of(prefix, arm)[0], **kwargs)


def simulation_of(prefix, cache, arm, model=None, **kwargs):
    """The arm in PyBullet, its meshes prepared by prepare_for_pybullet, at its start pose."""
    model = model or model_of(prefix, arm)
    xml, directory = urdf_of(prefix, arm)
    prepared = RobotModel(prepare_for_pybullet(xml, directory, cache), base_frame=model.base_frame,
                          tip_frame=model.tip_frame, joints=model.joint_names)
    kwargs.setdefault('initial_positions', ARMS[arm][5])
    return ArmSimulation(prepared, time_step=0.001, **kwargs)


def link_indices(sim):
    """The PyBullet link index of every link of the arm (the root is -1)."""
    client, body = sim.client, sim.body
    indices = {p.getBodyInfo(body, physicsClientId=client)[0].decode(): -1}
    for i in range(p.getNumJoints(body, physicsClientId=client)):
        indices[p.getJointInfo(body, i, physicsClientId=client)[12].decode()] = i
    return indices


def base_in_world(sim, model):
    """The pose (4×4) of the model's base_frame in PyBullet's world (the URDF root's frame)."""
    index = link_indices(sim)[model.base_frame]
    if index < 0:
        return np.eye(4)
    state = p.getLinkState(sim.body, index, computeForwardKinematics=True,
                           physicsClientId=sim.client)
    pose = np.eye(4)
    pose[:3, :3] = np.reshape(p.getMatrixFromQuaternion(state[5]), (3, 3))
    pose[:3, 3] = state[4]
    return pose


def origin_matrix(element):
    """The 4×4 pose of a URDF element's <origin> (identity where it has none)."""
    origin = element.find('origin')
    pose = np.eye(4)
    if origin is not None:
        pose[:3, 3] = [float(v) for v in origin.get('xyz', '0 0 0').split()]
        pose[:3, :3] = pin.rpy.rpyToMatrix(*[float(v) for v in origin.get('rpy', '0 0 0').split()])
    return pose


def expected_collision_boxes(model, q, world=np.eye(4)):
    """{link: (lower, upper)}: the world bounding box of each link's mesh collisions at ``q``.

    ``world`` is the pose of the model's base_frame in the world.
    """
    boxes = {}
    for link in etree.fromstring(model.urdf_xml.encode()).iter('link'):
        collisions = link.findall('collision')
        meshes = [c for c in collisions if c.find('geometry/mesh') is not None]
        if not meshes or len(meshes) != len(collisions):
            continue
        pose = world @ model.frame_pose(q, link.get('name')).homogeneous
        points = []
        for collision in meshes:
            filename = collision.find('geometry/mesh').get('filename')
            vertices = true_box(os.path.basename(filename)).vertices
            points.append(trimesh.transform_points(vertices, pose @ origin_matrix(collision)))
        points = np.concatenate(points)
        boxes[link.get('name')] = (points.min(axis=0), points.max(axis=0))
    return boxes


def assert_collision_meshes_in_place(model, sim):
    """Every collision mesh is in PyBullet, in metres, where Pinocchio puts its link.

    PyBullet's bounding box of each link is the true box's, grown by the collision margin on
    every side: same centre, a little larger.
    """
    q = sim.joint_positions()
    indices = link_indices(sim)
    boxes = expected_collision_boxes(model, q, base_in_world(sim, model))
    assert boxes
    for link, (lower, upper) in boxes.items():
        aabb = p.getAABB(sim.body, indices[link], physicsClientId=sim.client)
        low, high = np.array(aabb[0]), np.array(aabb[1])
        np.testing.assert_allclose((low + high) / 2, (lower + upper) / 2, atol=1e-5,
                                   err_msg=link)
        grown = (high - low) - (upper - lower)
        assert np.all(grown >= 0.0) and np.all(grown < MARGIN_GROWTH), (link, grown)


def chain_links(model):
    """The links from base_frame to tip_frame, fixed-joint links included."""
    parent = {joint.child: joint.parent for joint in model.tree.joints.values()}
    links = [model.tip_frame]
    while links[-1] != model.base_frame:
        links.append(parent[links[-1]])
    return links[::-1]


def rotation_error(quaternion_xyzw, rotation):
    """Angle [rad] between a quaternion (x, y, z, w) and a rotation matrix."""
    x, y, z, w = quaternion_xyzw
    measured = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
    return float(np.linalg.norm(pin.log3(measured.T @ rotation)))


def random_poses(model, count, seed):
    """``count`` joint positions inside the limits (±π where unlimited)."""
    rng = np.random.default_rng(seed)
    lower = np.where(np.isfinite(model.limits.lower), model.limits.lower, -math.pi)
    upper = np.where(np.isfinite(model.limits.upper), model.limits.upper, math.pi)
    return [rng.uniform(lower, upper) for _ in range(count)]


def track(model, sim, times, positions, velocities, **settings):
    """Run a hand trajectory in lock-step from the sim's pose.

    Returns ``(record, orientation_errors)``: the :class:`TrackingRecord` and, per tick, the
    angle [rad] between the reference orientation and the measured hand's.
    """
    controller = TrackingController(model, sim.time_step, ControllerSettings(**settings))
    orientation_errors = []

    def send(k, t):
        if k == 1:
            controller.set_trajectory(t, times, positions, linear_velocities=velocities)
        if k > 1:
            reference = controller.hand_state_now(t).rotation()
            measured = model.forward_kinematics(sim.joint_positions()).rotation
            orientation_errors.append(np.linalg.norm(pin.log3(reference @ measured.T)))
    record = run_lockstep(controller, sim, times[-1] + 0.3, on_tick=send)
    return record, np.array(orientation_errors)


def assert_within_limits(model, record):
    """Commands finite and within the velocity limits, joints within their position limits."""
    assert np.all(np.isfinite(record.commands))
    assert np.all(np.abs(record.commands) <= model.limits.velocity * (1 + 1e-9))
    assert np.all(record.positions >= model.limits.lower - 1e-6)
    assert np.all(record.positions <= model.limits.upper + 1e-6)


# -- which chain, which joints ----------------------------------------------------------------

@pytest.mark.parametrize('arm', ARMS)
def test_default_chain_is_the_arm_up_to_its_tool_frame(prefix, arm):
    _, _, base, tip, joints, _ = ARMS[arm]
    model = model_of(prefix, arm)
    assert (model.base_frame, model.tip_frame, model.joint_names) == (base, tip, joints)
    if arm == 'six':      # the flange's tool0, not the force-torque frame beside it
        np.testing.assert_allclose(model.limits.lower[[0, 1, 3, 4, 5]], -2 * math.pi)
        np.testing.assert_allclose(model.limits.upper[[0, 1, 3, 4, 5]], 2 * math.pi)
    if arm == 'seven':    # the hand, not a finger; the fingers are not controlled
        assert not any('finger' in name for name in model.joint_names)
        tcp = model_of(prefix, arm, tip_frame='panda_hand_tcp')
        assert tcp.joint_names == joints
        start = np.array(ARMS[arm][5])
        offset = model.forward_kinematics(start).inverse() * tcp.forward_kinematics(start)
        np.testing.assert_allclose(offset.translation, [0.0, 0.0, 0.1034], atol=1e-12)
    if arm == 'five':
        assert model.joint_types == ['continuous', 'prismatic', 'revolute', 'revolute',
                                     'revolute']
        assert model.limits.lower[0] == -math.inf and model.limits.upper[0] == math.inf
        assert (model.limits.lower[1], model.limits.upper[1]) == (0.0, 0.35)


# -- meshes -------------------------------------------------------------------------------------

def test_meshes_are_resolved_converted_once_and_kept_in_metres(prefix, tmp_path):
    cache = tmp_path / 'cache'
    for arm in ARMS:
        xml, directory = urdf_of(prefix, arm)
        prepared = prepare_for_pybullet(xml, directory, str(cache))
        root = etree.fromstring(prepared.encode())
        assert not [e.tag for e in root if e.tag in ('gazebo', 'transmission', 'ros2_control')]
        original = mesh_elements(xml)
        for (uri, scale), (path, kept_scale) in zip(original, mesh_elements(prepared)):
            assert os.path.isabs(path) and os.path.isfile(path), (uri, path)
            assert not needs_conversion(path), path
            name = os.path.basename(uri)
            if not name.lower().endswith('.dae'):   # COLLADA: its unit is folded into it
                np.testing.assert_array_equal(kept_scale, scale)   # PyBullet applies it
            converted = os.path.dirname(path) == str(cache)
            assert converted == (name.lower().endswith(('.dae', '.ply', '.glb'))
                                 or name in ASCII_STL), uri
            # Times the URDF scale, the file PyBullet reads is the true box, in metres.
            loaded = trimesh.load(path, force='mesh')
            np.testing.assert_allclose(loaded.bounds * kept_scale, true_box(name).bounds,
                                       atol=1e-6, err_msg=uri)
        # The kinematics are untouched.
        assert RobotModel(prepared).joint_names == RobotModel(xml).joint_names
        # Converted once: the second time nothing is written, and the result is the same.
        files = {f: f.stat().st_mtime_ns for f in cache.iterdir()}
        assert prepare_for_pybullet(xml, directory, str(cache)) == prepared
        assert prepare_for_pybullet(prepared, None, str(cache)) == prepared
        assert {f: f.stat().st_mtime_ns for f in cache.iterdir()} == files


def test_file_uris_paths_and_textures(prefix, tmp_path):
    xml, directory = urdf_of(prefix, 'six')
    share = prefix / 'share' / 'my_arm_description'
    mesh = share / 'meshes' / 'collision' / 'base.stl'
    original = 'package://my_arm_description/meshes/collision/base.stl'
    texture = ('<material name="checker"><texture filename="package://my_arm_description/'
               'textures/missing.png"/></material>')
    for uri, urdf_directory in [(f'file://{mesh}', None), (str(mesh), None),
                                ('../meshes/collision/base.stl', directory),
                                ('meshes/collision/base.stl', str(share))]:
        text = xml.replace(original, uri).replace('<link name="world"/>',
                                                  texture + '<link name="world"/>')
        prepared = prepare_for_pybullet(text, urdf_directory, str(tmp_path))
        assert str(mesh) in [path for path, _ in mesh_elements(prepared)], uri
        assert 'missing.png' not in prepared   # a texture that is not there only colours less


def test_pybullet_alone_misses_or_refuses_these_meshes(prefix):
    """Why meshes are converted: what PyBullet does with the originals, as they are."""
    share = prefix / 'share'
    cases = {  # mesh file: whether PyBullet loads the URDF at all
        share / 'my_arm_description/meshes/visual/upperarm.dae': True,      # CAD COLLADA
        share / 'my_arm_description/meshes/collision/wrist3.stl': True,     # ASCII STL
        share / 'my_lift_arm_description/meshes/turret_link.ply': False,
        share / 'my_lift_arm_description/meshes/carriage_link.glb': False,
    }
    for mesh, loads in cases.items():
        xml = f"""<robot name="probe"><link name="a"/>
            <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
              <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
            <link name="b"><inertial><mass value="1"/>
                <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>
              <collision><geometry><mesh filename="{mesh}"/></geometry></collision></link>
            </robot>"""
        for text, native in ((xml, True),
                             (prepare_for_pybullet(xml, cache_dir=str(prefix / 'c')), False)):
            client = p.connect(p.DIRECT)
            try:
                path = prefix / 'probe.urdf'
                path.write_text(text)
                try:
                    body = p.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
                except p.error:
                    assert native and not loads, mesh
                    continue
                assert loads or not native, mesh
                shapes = p.getCollisionShapeData(body, 0, physicsClientId=client)
                assert (len(shapes) == 0) == native, (mesh, native)
            finally:
                p.disconnect(client)


@pytest.mark.parametrize('arm', ARMS)
def test_pybullet_and_pinocchio_agree_on_every_link_and_mesh(prefix, cache, arm):
    model = model_of(prefix, arm)
    with simulation_of(prefix, cache, arm, model) as sim:
        links = chain_links(model)
        for q in [np.array(ARMS[arm][5])] + random_poses(model, 4, seed=len(arm)):
            sim.reset(q)
            q = sim.joint_positions()
            for link in links:
                expected = model.frame_pose(q, link)
                position, quaternion = sim.link_pose(link)
                assert np.linalg.norm(position - expected.translation) < POSE_TOLERANCE, link
                assert rotation_error(quaternion, expected.rotation) < POSE_TOLERANCE, link
            assert_collision_meshes_in_place(model, sim)


def test_mesh_errors_name_the_mesh_link_and_package(prefix, tmp_path):
    xml, directory = urdf_of(prefix, 'six')
    cases = {
        'package://no_such_description/meshes/base.stl':
            ['cannot resolve package://no_such_description/meshes/base.stl',
             "link 'base_link_inertia'", "package 'no_such_description'", 'ament index'],
        'package://my_arm_description/meshes/visual/no_such.dae':
            ["link 'base_link_inertia'", "package 'my_arm_description'", 'missing',
             str(prefix / 'share/my_arm_description/meshes/visual/no_such.dae')],
        'meshes/relative.stl':
            ["link 'base_link_inertia'", 'missing', os.path.join(directory, 'meshes')],
        '$(find my_arm_description)/meshes/base.stl': ['xacro'],
        'http://example.com/base.stl': ['only package://'],
    }
    original = 'package://my_arm_description/meshes/visual/base.dae'
    for uri, words in cases.items():
        with pytest.raises(MeshError) as error:
            prepare_for_pybullet(xml.replace(original, uri), directory, str(tmp_path))
        message = str(error.value)
        assert all(word in message for word in words), message
        assert '\n' not in message and message.count('. ') == 0, message
    broken = tmp_path / 'broken.dae'
    broken.write_text('<COLLADA><library_geometries><geometry>')
    pattern = r"cannot convert the visual mesh of link 'base_link_inertia'.*trimesh cannot"
    with pytest.raises(MeshError, match=pattern):
        prepare_for_pybullet(xml.replace(original, str(broken)), directory, str(tmp_path))


# -- closed loops -------------------------------------------------------------------------------

def held_joint_positions(sim, model):
    """Positions of the movable joints PyBullet has that the model does not control."""
    client, body = sim.client, sim.body
    held = {}
    for i in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, i, physicsClientId=client)
        name = info[1].decode()
        if info[2] != p.JOINT_FIXED and name not in model.joint_names:
            held[name] = p.getJointState(body, i, physicsClientId=client)[0]
    return held


@pytest.mark.parametrize('arm', ARMS)
def test_hand_follows_a_circle(prefix, cache, arm):
    model = model_of(prefix, arm)
    with simulation_of(prefix, cache, arm, model) as sim:
        start = model.forward_kinematics(sim.joint_positions()).translation
        times, positions, velocities = paths.circle(start, radius=0.08, speed=0.2)
        record, _ = track(model, sim, times, positions, velocities)
        held = held_joint_positions(sim, model)
    assert record.rms_error() < 1e-3 and record.max_error() < 2e-3, record.rms_error()
    assert np.ptp(record.actual[:, 1]) > 0.15 and np.ptp(record.actual[:, 2]) > 0.15
    assert_within_limits(model, record)
    if arm == 'seven':   # the fingers (one of them a mimic joint) stay where they were: shut
        assert sorted(held) == ['panda_finger_joint1', 'panda_finger_joint2']
        assert max(abs(v) for v in held.values()) < 1e-6, held
    else:
        assert held == {}
    if arm == 'five':    # the continuous waist turned past π, where a revolute joint would stop
        assert record.positions[:, 0].max() > math.pi + 0.1


def test_six_dof_arm_tracks_pose(prefix, cache):
    model = model_of(prefix, 'six')
    with simulation_of(prefix, cache, 'six', model) as sim:
        start = model.forward_kinematics(sim.joint_positions()).translation
        times, positions, velocities = paths.circle(start, radius=0.08, speed=0.2)
        record, orientation_errors = track(model, sim, times, positions, velocities,
                                           track_orientation=True)
    assert record.rms_error() < 1e-3 and record.max_error() < 2e-3, record.rms_error()
    assert orientation_errors.max() < 2e-3, orientation_errors.max()
    assert_within_limits(model, record)


def test_five_dof_arm_where_a_6d_task_is_impossible(prefix, cache):
    model = model_of(prefix, 'five')
    with simulation_of(prefix, cache, 'five', model) as sim:
        q0 = sim.joint_positions()
        start = model.forward_kinematics(q0).translation
        # In the arm's own vertical plane, position and orientation together are within the
        # reach of five joints (waist held, lift and shoulder move, elbow keeps the pitch)...
        radial = (math.cos(q0[0]), math.sin(q0[0]), 0.0)
        times, positions, velocities = paths.circle(start, radius=0.08, speed=0.2,
                                                    axes=(radial, (0.0, 0.0, 1.0)))
        in_plane, in_plane_orientation = track(model, sim, times, positions, velocities,
                                               track_orientation=True)
        # ... sideways they are not: only the waist moves the hand sideways, that turns it
        # about the vertical, and no joint turns it back.
        sim.reset()
        times, positions, velocities = paths.circle(start, radius=0.08, speed=0.2)
        sideways, sideways_orientation = track(model, sim, times, positions, velocities,
                                               track_orientation=True)
        # With orientation weighed less than position, the trade goes the other way.
        sim.reset()
        favoured, favoured_orientation = track(model, sim, times, positions, velocities,
                                               track_orientation=True,
                                               orientation_weight=0.01)
    assert favoured.rms_error() < 2e-3 < sideways.rms_error()
    assert favoured_orientation.max() > 10 * sideways_orientation.max()
    assert_within_limits(model, favoured)
    assert in_plane.rms_error() < 1e-3 and in_plane_orientation.max() < 2e-3
    # The impossible task: no crash, every command finite and within the limits, the hand
    # never further from the reference than the circle is wide, the errors measured.
    for record in (in_plane, sideways):
        assert_within_limits(model, record)
    assert np.all(np.isfinite(sideways.actual)) and np.all(np.isfinite(sideways_orientation))
    assert sideways.max_error() < 0.16 + 0.01
    error = sideways.reference - sideways.actual
    # Damped least squares weighs a metre like a radian; on this arm that keeps the orientation
    # and gives up the sideways part of the circle, while the vertical part is still followed.
    assert sideways_orientation.max() < 0.01
    assert np.sqrt(np.mean(error[:, 2] ** 2)) < 1e-3
    assert sideways.rms_error() > 0.02


def test_a_pose_path_through_the_wrist_singularity_is_followed_to_its_end(prefix, cache):
    """A UR's wrist singularity (wrist_2 = 0: wrist_1 and wrist_3 line up) crossed on a path.

    The pose path is one the arm can follow; damping may cost millimetres near the
    singularity, never the path.
    """
    model = model_of(prefix, 'six')
    start = np.array(ARMS['six'][5])
    start[4] = -0.4
    end = start + np.array([0.2, 0.0, 0.0, 0.0, 0.8, 0.3])
    times = np.linspace(0.0, 3.0, 151)
    share = 0.5 - 0.5 * np.cos(math.pi * times / times[-1])
    poses = [model.forward_kinematics(start + a * (end - start)) for a in share]
    positions = np.array([pose.translation for pose in poses])
    orientations = np.array([pin.Quaternion(pose.rotation).coeffs() for pose in poses])
    with simulation_of(prefix, cache, 'six', model, initial_positions=start) as sim:
        controller = TrackingController(model, sim.time_step,
                                        ControllerSettings(track_orientation=True))
        turned = []

        def send(k, t):
            if k == 1:
                controller.set_trajectory(t, times, positions, orientations)
            if k > 1:
                reference = controller.hand_state_now(t).rotation()
                measured = model.forward_kinematics(sim.joint_positions()).rotation
                turned.append(np.linalg.norm(pin.log3(reference @ measured.T)))
        record = run_lockstep(controller, sim, times[-1] + 0.5, on_tick=send)
        final = model.forward_kinematics(sim.joint_positions())
    wrist_2 = record.positions[:, 4]
    assert wrist_2.min() < -0.3 and wrist_2.max() > 0.3   # through the singularity
    assert record.max_error() < 1e-3, record.max_error()   # 0.04 mm here, in lock-step
    assert max(turned) < 0.01, max(turned)
    assert np.linalg.norm(final.translation - poses[-1].translation) < 1e-3
    assert np.linalg.norm(pin.log3(final.rotation @ poses[-1].rotation.T)) < 0.01
    assert_within_limits(model, record)


# -- pointing the nodes at a description package ------------------------------------------------

EXAMPLE = ROOT / 'config' / 'my_robot.example.yaml'


def test_example_config_names_only_parameters_the_nodes_declare():
    document = yaml.safe_load(EXAMPLE.read_text())
    assert set(document) == {'/**', 'ik_controller', 'arm_sim'}
    shared = document['/**']['ros__parameters']
    robot = set(declarations(RobotDescription))
    assert set(shared) <= robot
    assert shared['urdf_path'] == 'package://my_robot_description/urdf/my_robot.urdf'
    assert shared['joints'] and shared['base_frame'] and shared['tip_frame']
    dof = len(shared['joints'])
    declared = {'ik_controller': robot | set(declarations(ControllerNodeOptions))
                | set(declarations(ControllerSettings)),
                'arm_sim': robot | set(declarations(ArmSimOptions))}
    for node, names in declared.items():
        parameters = document[node]['ros__parameters']
        assert set(parameters) <= names, set(parameters) - names
        for name, value in parameters.items():   # one value per joint where a list is
            assert not isinstance(value, list) or len(value) in (dof, 3), name


@pytest.mark.parametrize('arm', ['six', 'five'])
def test_both_nodes_start_on_a_description_package(prefix, ros_context, tmp_path,
                                                   monkeypatch, arm):
    from rclpy.parameter import Parameter
    from rclpy.parameter import parameter_dict_from_yaml_file

    from trajectory_ik.ros.arm_sim import ArmSimNode
    from trajectory_ik.ros.ik_controller import IKControllerNode

    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))   # where arm_sim converts meshes
    if arm == 'six':    # the example configuration as it is
        config = EXAMPLE
        base, tip, joints = 'base_link', 'tool0', ARMS['six'][4]
    else:               # the example, pointed at another package with the defaults
        urdf_file, package, base, tip, joints, start = ARMS[arm]
        document = yaml.safe_load(EXAMPLE.read_text())
        document['/**']['ros__parameters'] = {
            'urdf_path': f'package://{package}/urdf/{urdf_file}'}
        document['ik_controller']['ros__parameters']['joint_weights'] = [1.0] * len(joints)
        document['arm_sim']['ros__parameters']['initial_positions'] = list(start)
        config = tmp_path / 'config.yaml'
        config.write_text(yaml.safe_dump(document))
    for node_class in (IKControllerNode, ArmSimNode):
        name = 'ik_controller' if node_class is IKControllerNode else 'arm_sim'
        messages = parameter_dict_from_yaml_file(str(config), use_wildcard=True,
                                                 target_nodes=[name])
        node = node_class(context=ros_context, parameter_overrides=[
            Parameter.from_parameter_msg(message) for message in messages.values()])
        try:
            model = node.model
            assert (model.base_frame, model.tip_frame, model.joint_names) == (base, tip, joints)
            if node_class is ArmSimNode:   # its meshes loaded, where Pinocchio puts them
                assert_collision_meshes_in_place(model, node.sim)
                assert any(tmp_path.rglob('*.obj')), 'no mesh was converted'
        finally:
            node.shutdown()
            node.destroy_node()
