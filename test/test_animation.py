"""The animation: frames of the posed arm from a recording, with its paths drawn in."""
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
import numpy as np
from PIL import Image
import pytest
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.errors import RecordingError
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.demo.animation import animate
from trajectory_ik.demo.animation import CAMERAS
from trajectory_ik.demo.animation import frame_times
from trajectory_ik.demo.animation import Segment
from trajectory_ik.demo.recording import RecordedRun
from trajectory_ik.ros.bag_writer import BagWriter
from trajectory_ik.sim.rendering import ArmRenderer
from trajectory_ik.sim.rendering import CameraView

QOS = [QoSProfile(depth=10)]
READY = bundled.ready_pose('arm7', 7)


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


def write_recording(path: str, model, *, with_robot: bool = True, seconds: float = 2.0):
    """A small recording like the demo's: robot, joint states at 200 Hz, the two paths."""
    writer = BagWriter(path)
    if with_robot:
        robot = writer.add_topic('/robot_description', 'std_msgs/msg/String', QOS)
        writer.write(robot, 1, serialize_message(String(data=model.urdf_xml)))
    states = writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', QOS)
    topics = {kind: writer.add_topic(f'/ik_controller/{kind}_path', 'nav_msgs/msg/Path', QOS)
              for kind in ('reference', 'executed')}
    poses = []
    for k in range(int(seconds * 200) + 1):
        t = k / 200
        q = swing(t)
        msg = JointState(name=list(model.joint_names), position=q.tolist())
        msg.header.stamp = stamp(t)
        writer.write(states, 10 + k, serialize_message(msg))
        if k % 4 == 0:
            pose = PoseStamped()
            pose.header.stamp = stamp(t)
            p = model.forward_kinematics(q).translation
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p
            poses.append(pose)
        if k % 100 == 99:   # twice a second, the whole path so far, as the controller sends it
            for connection in topics.values():
                writer.write(connection, 10 + k, serialize_message(Path(poses=poses)))
    writer.close()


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
