"""Recordings: rosbag2 MCAP written by rosbags, read back here by another library.

mcap-ros2-support decodes them, so what ``ros2 bag`` and Foxglove read is checked, not what
the writer believes it wrote.
"""
import os
import subprocess
import sys

from builtin_interfaces.msg import Time
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
import rclpy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
import yaml

from conftest import spin_until
from conftest import test_domain_id
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import ParameterError
from trajectory_ik.core import RecordingError
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.ros.names import LATCHED
from trajectory_ik.ros.names import RELIABLE
from trajectory_ik.ros.recorder import RecorderNode
from trajectory_ik.ros.recorder.bag_writer import BagWriter
from trajectory_ik.ros.recorder.node import known_topic
from trajectory_ik.ros.recorder.node import TOPICS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def read_mcap(path):
    """Everything in an MCAP file, as mcap-ros2-support decodes it.

    Returns:
        (channels by topic: (schema name, channel metadata), decoded messages by topic,
        log times by topic [ns], the file's metadata records by name).
    """
    channels, messages, log_times = {}, {}, {}
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for channel in summary.channels.values():
            channels[channel.topic] = (summary.schemas[channel.schema_id].name,
                                       channel.metadata, channel.message_encoding)
        for _, channel, message, decoded in reader.iter_decoded_messages():
            messages.setdefault(channel.topic, []).append(decoded)
            log_times.setdefault(channel.topic, []).append(message.log_time)
        metadata = {record.name: record.metadata for record in reader.iter_metadata()}
    return channels, messages, log_times, metadata


def joint_state(k: int) -> JointState:
    msg = JointState(name=['a', 'b'], position=[0.001 * k, -0.5], velocity=[1.0, 2.0])
    msg.header.stamp = Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
    return msg


def test_writer_keeps_bytes_types_and_qos(tmp_path):
    path = str(tmp_path / 'run.mcap')
    writer = BagWriter(path)
    states = writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [RELIABLE])
    latched = writer.add_topic('/robot_description', 'std_msgs/msg/String', [LATCHED])
    for k in range(250):
        writer.write(states, 1_000_000 * k + 5, serialize_message(joint_state(k)))
    writer.write(latched, 7, b'\x00\x01\x00\x00\x04\x00\x00\x00abc\x00')
    writer.close()
    assert sorted(os.listdir(tmp_path)) == ['run.mcap'], 'one file, no staging left over'
    channels, messages, log_times, metadata = read_mcap(path)
    assert channels['/joint_states'][0] == 'sensor_msgs/msg/JointState'
    assert channels['/joint_states'][2] == 'cdr'
    qos = yaml.safe_load(channels['/robot_description'][1]['offered_qos_profiles'])
    assert qos[0]['durability'] == 'transient_local' and qos[0]['reliability'] == 'reliable'
    assert [m.position[0] for m in messages['/joint_states']] == pytest.approx(
        [0.001 * k for k in range(250)])
    assert log_times['/joint_states'][:2] == [5, 1_000_005]
    assert messages['/robot_description'][0].data == 'abc'
    # rosbag2's own metadata, which `ros2 bag info file.mcap` shows, is inside the file.
    info = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts == {'/joint_states': 250, '/robot_description': 1}


def test_a_folder_path_makes_a_bag_directory(tmp_path):
    writer = BagWriter(str(tmp_path / 'bag'))
    connection = writer.add_topic('/e', 'std_msgs/msg/Float64', [RELIABLE])
    writer.write(connection, 1, serialize_message(Float64(data=2.5)))
    writer.close()
    assert sorted(os.listdir(tmp_path / 'bag')) == ['bag.mcap', 'metadata.yaml']
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    assert info['rosbag2_bagfile_information']['storage_identifier'] == 'mcap'
    assert read_mcap(str(tmp_path / 'bag' / 'bag.mcap'))[1]['/e'][0].data == 2.5


def test_writer_refuses_an_existing_path_and_unknown_types(tmp_path):
    (tmp_path / 'old.mcap').write_bytes(b'')
    with pytest.raises(RecordingError, match='exists already'):
        BagWriter(str(tmp_path / 'old.mcap'))
    writer = BagWriter(str(tmp_path / 'new.mcap'))
    with pytest.raises(RecordingError, match='not a ROS 2 Jazzy type'):
        writer.add_topic('/x', 'my_msgs/msg/Thing')
    writer.close()


def test_recorder_node_writes_every_message_it_is_sent(ros_context, executor, tmp_path):
    path = str(tmp_path / 'node.mcap')
    overrides = [rclpy.parameter.Parameter('path', value=path),
                 rclpy.parameter.Parameter('topics', value=['robot_description',
                                                            'joint_states'])]
    recorder = RecorderNode(context=ros_context, parameter_overrides=overrides)
    executor.add_node(recorder)
    source = rclpy.create_node('source', context=ros_context)
    executor.add_node(source)
    publisher = source.create_publisher(JointState, 'joint_states', RELIABLE)
    spin_until(executor, lambda: publisher.get_subscription_count() == 1)
    for k in range(300):
        publisher.publish(joint_state(k))
        executor.spin_once(timeout_sec=0.0)
    spin_until(executor, lambda: recorder.writer.counts.get('/joint_states') == 300)
    recorder.shutdown()
    channels, messages, _, _ = read_mcap(path)
    assert set(channels) == {'/robot_description', '/joint_states'}
    assert messages['/robot_description'][0].data == recorder_urdf()
    assert [m.header.stamp.nanosec for m in messages['/joint_states']] == [
        (k % 1000) * 1_000_000 for k in range(300)]
    # The QoS its publisher offered, as the graph reports it, is what the bag says.
    qos = yaml.safe_load(channels['/joint_states'][1]['offered_qos_profiles'])
    assert len(qos) == 1 and qos[0]['reliability'] == 'reliable'


def recorder_urdf() -> str:
    with open(bundled.urdf_path(), encoding='utf-8') as handle:
        return handle.read()


def test_recorder_rejects_unknown_topics_and_no_path(ros_context, tmp_path):
    with pytest.raises(ParameterError, match='path is empty'):
        RecorderNode(context=ros_context)
    overrides = [rclpy.parameter.Parameter('path', value=str(tmp_path / 'x.mcap')),
                 rclpy.parameter.Parameter('topics', value=['joint_states', 'tf'])]
    with pytest.raises(ParameterError, match='cannot record tf'):
        RecorderNode(context=ros_context, parameter_overrides=overrides)


def test_a_renamed_nodes_topics_are_known_by_the_rest_of_their_name():
    assert known_topic('left_ik/executed_path').msgtype == 'nav_msgs/msg/Path'
    assert known_topic('left_ik/executed_path').name == 'left_ik/executed_path'
    assert known_topic('left_arm_controller/commands').msgtype == (
        'std_msgs/msg/Float64MultiArray')
    assert known_topic('left_ik/waypoint_markers').latched
    assert known_topic('arm_sim/external_wrench').msgtype == 'geometry_msgs/msg/WrenchStamped'
    for unknown in ('tf', 'left_ik/tf', '/executed_path', 'executed_path'):
        assert known_topic(unknown) is None, unknown


@pytest.fixture(scope='module')
def demo_recording(tmp_path_factory):
    """``python -m trajectory_ik.demo --record run.mcap``, as a user runs it."""
    output = tmp_path_factory.mktemp('demo')
    recording = str(output / 'run.mcap')
    env = dict(os.environ, ROS_DOMAIN_ID=str(test_domain_id()))
    result = subprocess.run([sys.executable, '-m', 'trajectory_ik.demo', '--output', str(output),
                             '--record', recording], env=env, cwd=ROOT, capture_output=True,
                            text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stdout + result.stderr
    return output, recording, result.stdout


def test_demo_recording_holds_the_run(demo_recording):
    output, recording, printed = demo_recording
    channels, messages, log_times, _ = read_mcap(recording)
    # Every topic of the loop that had a publisher, with its real type.
    expected = {name if name.startswith('/') else '/' + name: topic.msgtype
                for name, topic in TOPICS.items()
                if name not in ('ik_controller/obstacles', 'arm_sim/external_wrench')}
    assert {topic: kind for topic, (kind, _, _) in channels.items()} == expected
    for topic, times in log_times.items():
        assert times == sorted(times), f'{topic}: receipt times out of order'
    # Lock-step: one joint state per physics step, 1 ms apart, none lost; a command for each,
    # counted from the first trajectory (before it, the recorder was still being met) to the
    # last joint state (after it, the stopping controller sends zeros on its own).
    stamps = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
                       for m in messages['/joint_states']])
    stepped = stamps[stamps > 0.0]   # arm_sim repeats its first state until a command comes
    assert np.allclose(np.diff(stepped), 0.001, atol=1e-6), 'joint states were lost'
    since, until = log_times['/ik_controller/trajectory'][0], log_times['/joint_states'][-1]
    states, commands = (sum(since <= t <= until for t in log_times[topic]) for topic in (
        '/joint_states', '/forward_velocity_controller/commands'))
    first = {topic: min(t for t in log_times[topic] if t >= since) - since for topic in (
        '/joint_states', '/forward_velocity_controller/commands')}
    assert states > 7000 and abs(commands - states) <= 3, (states, commands, 'first after the '
                                                           'trajectory [ns]', first)
    # Published together every tenth tick (reference_rate, 100 Hz), once the recorder has met
    # both (each topic is matched on its own): over the same span, a pair may straddle an end.
    errors, poses = (sum(since <= t <= until for t in log_times[topic]) for topic in (
        '/ik_controller/tracking_error', '/ik_controller/current_pose'))
    assert abs(poses - states / 10) <= 2 and abs(errors - poses) <= 2, (errors, poses, states)
    # The two trajectories the demo sent: a circle and a figure-eight, point for point.
    sent = messages['/ik_controller/trajectory']
    start = np.zeros(3)
    assert [len(m.points) for m in sent] == [len(paths.circle(start, radius=0.1)[0]),
                                             len(paths.figure_eight(start, size=0.12)[0])]
    assert messages['/robot_description'][0].data == recorder_urdf()
    assert len(messages['/diagnostics']) >= 5
    assert os.path.getsize(output / 'demo.gif') > 0 and 'animation written' in printed


def test_demo_recording_gives_the_printed_errors(demo_recording):
    """The table's RMS errors, recomputed from the recorded paths (what the demo heard)."""
    _, recording, printed = demo_recording
    _, messages, _, _ = read_mcap(recording)
    poses = {}
    for kind in ('reference', 'executed'):
        poses[kind] = {}
        for msg in messages[f'/ik_controller/{kind}_path']:
            for pose in msg.poses:
                stamp = round(pose.header.stamp.sec + 1e-9 * pose.header.stamp.nanosec, 6)
                p = pose.pose.position
                poses[kind][stamp] = np.array([p.x, p.y, p.z])
    rows = [line.split() for line in printed.splitlines()
            if line.startswith(('circle ', 'figure-eight '))]
    assert len(rows) == 2, printed
    common = sorted(poses['reference'].keys() & poses['executed'].keys())
    errors = np.array([np.linalg.norm(poses['reference'][t] - poses['executed'][t])
                       for t in common])
    # Outside the two trajectories the arm holds still on its reference: the largest error
    # of the whole recording is the larger of the two printed maxima (4 decimals, in mm).
    assert 1e3 * errors.max() == pytest.approx(max(float(row[4]) for row in rows), abs=6e-5)
