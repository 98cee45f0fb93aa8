"""The animation: frames of the posed arm from a recording, with its paths drawn in."""
import dataclasses

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Path
import numpy as np
from PIL import Image
from PIL import ImageFont
import pytest
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import RecordingError
from trajectory_ik.core import RobotModel
from trajectory_ik.core.resources import own_share_directory
from trajectory_ik.core.xacro_description import expand_xacro
from trajectory_ik.demo.animation import animate
from trajectory_ik.demo.animation import CAMERAS
from trajectory_ik.demo.animation import frame_times
from trajectory_ik.demo.animation import in_world
from trajectory_ik.demo.animation import render_frame
from trajectory_ik.demo.animation import Segment
from trajectory_ik.demo.recording import RecordedRun
from trajectory_ik.ros.recorder.bag_writer import BagWriter
from trajectory_ik.sim import ArmRenderer
from trajectory_ik.sim import CameraView

QOS = [QoSProfile(depth=10)]
READY = bundled.ready_pose('arm7', 7)
ARMS = {side: [f'{side}_joint_a{i}' for i in range(1, 8)] for side in ('left', 'right')}
PUSH = (0.0, 8.0, 0.0)   # [N], from 0.5 s to 1.0 s


@pytest.fixture(scope='module')
def model():
    return RobotModel.from_file(bundled.urdf_path())


def stamp(t: float) -> Time:
    return Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)))


def swing(t: float) -> np.ndarray:
    """The ready pose with the first joint swinging by 0.6 rad."""
    q = np.array(READY, dtype=float)
    q[0] = 0.6 * np.sin(2.0 * t)
    return q


def write_recording(path: str, model, *, with_robot: bool = True, seconds: float = 2.0,
                    chains=None, held=None, push: bool = False):
    """A small recording like the demo's: robot, joint states at 200 Hz, each hand's paths.

    ``chains``: per controller name, its chain's model (whose base frame the paths are in);
    default: ``ik_controller`` on ``model``. ``held``: more joints in the states, held still.
    ``push``: a push on the hand (stamped) from 0.5 s to 1.0 s.
    """
    chains = chains or {'ik_controller': model}
    held = held or {}
    writer = BagWriter(path)
    if with_robot:
        robot = writer.add_topic('/robot_description', 'std_msgs/msg/String', QOS)
        writer.write(robot, 1, serialize_message(String(data=model.urdf_xml)))
    if push:
        wrenches = writer.add_topic('/arm_sim/external_wrench',
                                    'geometry_msgs/msg/WrenchStamped', QOS)
        for at, force in ((0.5, PUSH), (1.0, (0.0, 0.0, 0.0))):
            msg = WrenchStamped()
            msg.header.stamp = stamp(at)
            msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = force
            writer.write(wrenches, 2, serialize_message(msg))
    states = writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', QOS)
    topics = {(name, kind): writer.add_topic(f'/{name}/{kind}_path', 'nav_msgs/msg/Path', QOS)
              for name in chains for kind in ('reference', 'executed')}
    poses = {name: [] for name in chains}
    for k in range(int(seconds * 200) + 1):
        t = k / 200
        q = swing(t)
        names = [n for chain in chains.values() for n in chain.joint_names] + list(held)
        msg = JointState(name=names, position=np.concatenate(
            [q] * len(chains) + [list(held.values())]).tolist())
        msg.header.stamp = stamp(t)
        writer.write(states, 10 + k, serialize_message(msg))
        for name, chain in chains.items():
            if k % 4 == 0:
                pose = PoseStamped()
                pose.header.stamp = stamp(t)
                p = chain.forward_kinematics(q).translation
                pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p
                poses[name].append(pose)
            if k % 100 == 99:   # twice a second, the whole path so far, as the controller does
                path = Path(poses=poses[name])
                path.header.frame_id = chain.base_frame
                for kind in ('reference', 'executed'):
                    writer.write(topics[name, kind], 10 + k, serialize_message(path))
    writer.close()


@pytest.fixture(scope='module')
def dual_arm():
    """The bundled two-arm robot and each arm's chain from the torso, as left_ik, right_ik."""
    xml = expand_xacro(f'{own_share_directory()}/urdf/dual_arm.urdf.xacro')
    return RobotModel(xml), {f'{side}_ik': RobotModel(xml, base_frame='torso_link',
                                                      tip_frame=f'{side}_tool0', joints=joints)
                             for side, joints in ARMS.items()}


def robot_pixels(rgb: np.ndarray) -> np.ndarray:
    """The bundled arm's orange links."""
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    return (r > 150) & (r - b > 100) & (g < 170)


def test_frames_cover_each_segment_at_the_frame_rate():
    frames = frame_times([Segment('a', 1.0, 2.0), Segment('b', 5.0, 5.5)], fps=10.0)
    assert [s.label for s, _ in frames] == ['a'] * 11 + ['b'] * 6
    assert np.allclose([t for _, t in frames][:3], [1.0, 1.1, 1.2])
    assert frames[-1][1] == pytest.approx(5.5)


def test_renderer_draws_the_arm_where_the_model_puts_its_hand(model):
    camera = CAMERAS['arm7']
    with ArmRenderer(model, camera) as renderer:
        renderer.pose(dict(zip(model.joint_names, READY)))
        rgb, depth = renderer.render()
        hand = model.forward_kinematics(np.array(READY)).translation
        pixels, distance = renderer.project([hand])
        renderer.pose({'joint_a1': 0.8, 'not_a_joint': 1.0})   # unknown names are ignored
        moved, _ = renderer.render()
    assert rgb.shape == (camera.height, camera.width, 3) and rgb.dtype == np.uint8
    assert robot_pixels(rgb).sum() > 2000
    # The hand's point lands on the drawn arm, at the depth the depth buffer has there.
    u, v = (int(c) for c in pixels[0])
    assert 0 <= u < camera.width and 0 <= v < camera.height
    assert depth[v, u] == pytest.approx(distance[0], abs=0.08)
    assert np.abs(moved.astype(int) - rgb.astype(int)).max(axis=2).astype(bool).sum() > 500


def test_floor_is_painted_below_the_horizon_only(model):
    camera = CameraView(pitch=-10.0)
    with ArmRenderer(model, camera) as renderer:
        renderer.pose({})
        rgb, _ = renderer.render()
    assert tuple(rgb[0, 0]) == (255, 255, 255)              # sky in the top corner
    assert tuple(rgb[-1, 0]) != (255, 255, 255)             # floor in the bottom one


def test_recorded_run_reads_joint_states_and_paths(tmp_path, model):
    path = str(tmp_path / 'r.mcap')
    write_recording(path, model)
    run = RecordedRun.read(path)
    assert run.urdf_xml == model.urdf_xml
    assert run.joint_names == list(model.joint_names)
    assert len(run.joint_times) == 401
    assert run.joints_at(1.2)['joint_a1'] == pytest.approx(swing(1.2)[0])
    assert run.joints_at(-1.0)['joint_a1'] == pytest.approx(0.0)   # before: the first
    reference = run.path_between('/ik_controller/reference_path', 0.5, 1.0)
    assert len(reference) == 26   # a pose every 20 ms from 0.50 to 1.00 s


def test_animation_of_a_recording(tmp_path, model):
    path = str(tmp_path / 'r.mcap')
    write_recording(path, model)
    gif = str(tmp_path / 'a.gif')
    frames = animate(path, gif, segments=[Segment('swing', 0.0, 1.9)], fps=10.0)
    assert frames == 20
    with Image.open(gif) as image:
        assert image.n_frames == 20 and image.info['loop'] == 0
        image.seek(2)
        early = np.asarray(image.convert('RGB'))
        image.seek(15)
        late = np.asarray(image.convert('RGB'))
    assert robot_pixels(early).sum() > 1000
    assert (np.abs(early.astype(int) - late.astype(int)).max(axis=2) > 30).sum() > 500
    # The hand's trace (blue) grows: more of it late than early.
    blue = [((f[..., 2].astype(int) - f[..., 0]) > 120).sum() for f in (early, late)]
    assert blue[1] > blue[0]


def test_a_recording_without_the_robot_is_refused(tmp_path, model):
    path = str(tmp_path / 'r.mcap')
    write_recording(path, model, with_robot=False, seconds=0.2)
    with pytest.raises(RecordingError, match='no robot_description'):
        RecordedRun.read(path)
    with pytest.raises(RecordingError, match='cannot read'):
        RecordedRun.read(str(tmp_path / 'missing.mcap'))


def frames_of(gif: str, *indices) -> list:
    with Image.open(gif) as image:
        frames = []
        for index in indices:
            image.seek(index)
            frames.append(np.asarray(image.convert('RGB')).astype(int))
    return frames


def blue(frame: np.ndarray) -> np.ndarray:
    return (frame[..., 2] - frame[..., 0]) > 120


def test_dual_arm_animation_shows_both_arms_moving_with_their_paths(tmp_path, dual_arm):
    """Both controllers (renamed) are drawn, each hand's trace on its own side of the robot."""
    robot, chains = dual_arm
    path = str(tmp_path / 'dual.mcap')
    write_recording(path, robot, chains=chains, held={'torso_lift_joint': 0.1})
    run = RecordedRun.read(path)
    assert run.path_frames == {f'/{name}/{kind}_path': 'torso_link'
                               for name in chains for kind in ('reference', 'executed')}
    gif = str(tmp_path / 'dual.gif')
    assert animate(path, gif, segments=[Segment('both', 0.0, 1.9)], fps=10.0,
                   camera=CAMERAS['dual_arm']) == 20
    early, late = frames_of(gif, 2, 15)
    half = early.shape[1] // 2
    moved = np.abs(early - late).max(axis=2) > 30
    for side in (slice(0, half), slice(half, None)):   # the right arm left, the left arm right
        assert robot_pixels(early[:, side].astype(np.uint8)).sum() > 500
        assert moved[:, side].sum() > 300
        assert blue(late[:, side]).sum() > blue(early[:, side]).sum() + 20


def test_paths_are_drawn_in_their_frame_as_the_robot_is_posed(dual_arm):
    robot, _ = dual_arm
    points = np.array([[0.0, 0.0, 0.0], [0.5, 0.2, 0.1]])
    with ArmRenderer(robot, CAMERAS['dual_arm']) as renderer:
        lifted = {}
        for lift in (0.1, 0.3):
            renderer.pose({'torso_lift_joint': lift})
            lifted[lift] = in_world(renderer, 'torso_link', points)
        np.testing.assert_array_equal(in_world(renderer, '', points), points)
    # The torso link sits 0.3 m above the base plus the lift; its frame is not rotated.
    np.testing.assert_allclose(lifted[0.1], points + [0.0, 0.0, 0.4], atol=1e-6)
    np.testing.assert_allclose(lifted[0.3] - lifted[0.1], [[0.0, 0.0, 0.2]] * 2, atol=1e-6)


def test_a_push_is_drawn_as_a_red_arrow_while_it_lasts(tmp_path, model):
    path = str(tmp_path / 'pushed.mcap')
    write_recording(path, model, push=True)
    run = RecordedRun.read(path)
    link, force = run.push_at(0.7)
    assert link == '' and np.array_equal(force, PUSH)
    assert run.push_at(0.4) is None and run.push_at(1.2) is None
    unpushed = dataclasses.replace(run, pushes=[])
    font = ImageFont.load_default(size=15)
    segment = Segment('push', 0.0, 2.0)
    with ArmRenderer(RobotModel(run.urdf_xml), CAMERAS['arm7']) as renderer:
        drawn = {(t, r is run): np.asarray(render_frame(renderer, r, segment, t, font)).astype(int)
                 for t in (0.7, 1.5) for r in (run, unpushed)}
    # Above the legend (whose 'push' entry is the only other difference):
    added = {t: np.abs(drawn[t, True] - drawn[t, False])[:-25].max(axis=2) > 40
             for t in (0.7, 1.5)}
    assert added[0.7].sum() > 150 and added[1.5].sum() == 0
    red = drawn[0.7, True][:-25][added[0.7]]   # the arrow and its label
    assert np.median(red[:, 0] - red[:, 1]) > 100
