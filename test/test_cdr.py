"""The CDR shortcuts (cdr.py) against rclpy's own serializer, and the decoder built on them.

And the nodes' use of them: the same message either way, or ``None`` and rclpy's path.
"""
import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension

from rig import Rig
from trajectory_ik.ros import cdr
from trajectory_ik.ros import conversions
from trajectory_ik.ros import joint_state_decoding
from trajectory_ik.ros.conversions import fill_pose
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.conversions import time_to_seconds
from trajectory_ik.ros.ik_controller import outputs as controller_outputs
from trajectory_ik.ros.joint_state_decoding import JointStateDecoder
from trajectory_ik.ros.joint_state_decoding import JointStateError

RNG = np.random.default_rng(7)
SPECIAL = [0.0, -0.0, math.inf, -math.inf, 5e-324, 1.7976931348623157e308]


def values(count):
    out = RNG.normal(scale=3.0, size=count)
    if count:
        out[RNG.integers(count)] = SPECIAL[RNG.integers(len(SPECIAL))]
    return out


def names(count):
    # Lengths 1..12 so that every string padding (0–3 bytes) occurs.
    return [f'j{k}' + 'x' * int(RNG.integers(0, 11)) for k in range(count)]


def same(a, b):
    return np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float),
                          equal_nan=True)


@pytest.mark.parametrize('count', [0, 1, 2, 6, 7, 12])
def test_float64_array_writer_is_read_back_by_rclpy(count):
    writer = cdr.Float64ArrayWriter(count)
    for _ in range(20):
        sent = values(count)
        back = deserialize_message(writer.serialize(sent), Float64MultiArray)
        assert same(back.data, sent) and not back.layout.dim and back.layout.data_offset == 0
    with pytest.raises(ValueError, match=f'need {count} values'):
        writer.serialize(np.zeros(count + 1))


@pytest.mark.parametrize('count', [0, 1, 3, 7, 12])
def test_float64_array_values_reads_rclpy_bytes(count):
    for _ in range(20):
        sent = values(count)
        data = serialize_message(Float64MultiArray(data=sent.tolist()))
        assert same(cdr.float64_array_values(data), sent)
    assert cdr.float64_array_values(data[:12]) is None                     # truncated
    assert cdr.float64_array_values(b'\x00\x00' + data[2:]) is None        # big-endian CDR


def test_float64_array_with_a_layout_is_left_to_rclpy():
    msg = Float64MultiArray(data=[1.0, 2.0])
    msg.layout.dim.append(MultiArrayDimension(label='joints', size=2, stride=2))
    assert cdr.float64_array_values(serialize_message(msg)) is None


def joint_state(joint_names, frame_id='', counts=None):
    n = len(joint_names)
    position, velocity, effort = counts or (n, n, n)
    msg = JointState(name=joint_names, position=values(position).tolist(),
                     velocity=values(velocity).tolist(), effort=values(effort).tolist())
    msg.header.frame_id = frame_id
    msg.header.stamp = Time(sec=int(RNG.integers(0, 2**31 - 1)),
                            nanosec=int(RNG.integers(0, 10**9)))
    return msg


@pytest.mark.parametrize('count', [1, 2, 6, 7, 9])
def test_joint_state_writer_is_read_back_by_rclpy(count):
    joint_names = names(count)
    writer = cdr.JointStateWriter(joint_names)
    for _ in range(20):
        arrays = [values(count) for _ in range(3)]
        sec, nanosec = int(RNG.integers(0, 2**31 - 1)), int(RNG.integers(0, 10**9))
        back = deserialize_message(writer.serialize(sec, nanosec, *arrays), JointState)
        assert list(back.name) == joint_names and back.header.frame_id == ''
        assert (back.header.stamp.sec, back.header.stamp.nanosec) == (sec, nanosec)
        assert all(same(got, want) for got, want in
                   zip((back.position, back.velocity, back.effort), arrays))


@pytest.mark.parametrize('count', [1, 7])
def test_joint_state_writer_without_effort_is_read_back_by_rclpy(count):
    joint_names = names(count)
    message = cdr.joint_state_messages(joint_names, effort=False)
    position, velocity = values(count), values(count)
    data = message(3, 4, position, velocity)
    assert isinstance(data, bytes)   # rclpy agrees: the shortcut is used
    back = deserialize_message(data, JointState)
    assert list(back.name) == joint_names and len(back.effort) == 0
    assert same(back.position, position) and same(back.velocity, velocity)


@pytest.mark.parametrize('frame_id', ['', 'b', 'base', 'base_link', 'wörld'])
@pytest.mark.parametrize('count', [1, 3, 7])
def test_joint_state_reader_reads_rclpy_bytes(frame_id, count):
    joint_names = names(count)
    reader = cdr.JointStateReader(joint_names, frame_id)
    for counts in [(count, count, count), (count, 0, 0), (count, 0, count), (count, count, 0),
                   (0, 0, 0), (count + 1, 2, count)]:
        msg = joint_state(joint_names, frame_id, counts)
        sec, nanosec, position, velocity, effort_count = reader.read(
            serialize_message(msg))
        assert (sec, nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
        assert same(position, msg.position)
        assert same(velocity, msg.velocity)
        assert effort_count == len(msg.effort)


def test_joint_state_reader_reads_only_its_names_and_frame():
    joint_names = ['a1', 'a22', 'a333']
    reader = cdr.JointStateReader(joint_names, 'base')
    data = serialize_message(joint_state(joint_names, 'base'))
    assert reader.read(data) is not None
    for other_names, frame in [(['a1', 'a333', 'a22'], 'base'), (['a1', 'a23', 'a333'], 'base'),
                               (['a1', 'a22'], 'base'), (['a1', 'a22', 'a333', 'x'], 'base'),
                               (joint_names, 'bass'), (joint_names, '')]:
        assert reader.read(serialize_message(joint_state(other_names, frame))) is None
    for cut in (3, 20, len(data) - 9, len(data) - 30):
        assert reader.read(data[:cut]) is None                # truncated: never an exception


def test_serialized_io_accepts_the_forms_rclpy_agrees_with():
    assert cdr.float64_array_reading_agrees(7)
    assert isinstance(cdr.float64_array_messages(7)(np.zeros(7)), bytes)
    assert isinstance(cdr.joint_state_messages(names(7))(1, 2, *np.zeros((3, 7))), bytes)
    msg = joint_state(names(7), 'base_link', (7, 0, 7))
    assert cdr.joint_state_reader(msg, serialize_message(msg)) is not None
    # A reader that would misread the bytes (here: built for a message they do not carry).
    other = joint_state(list(msg.name), 'base_link', (7, 7, 7))
    assert cdr.joint_state_reader(other, serialize_message(msg)) is None


def test_a_shortcut_rclpy_disagrees_with_gives_way_to_rclpy_messages():
    def build(value):
        return Float64MultiArray(data=[value])
    right = cdr.float64_array_messages(1)
    assert cdr.checked(lambda value: right([value]), build, [(0.5,), (2.0,)]) is not build
    assert cdr.checked(lambda value: right([value + 1.0]), build, [(0.5,)]) is build
    assert cdr.checked(lambda value: b'\x00\x01', build, [(0.5,)]) is build   # unreadable


# -- the joint-state decoder: the serialized fast path and rclpy's ----------------------------

class ReaderSpy:
    """Stands in for ``cdr.joint_state_reader`` in the decoder: counts what is built and read.

    With ``fits`` False it builds nothing (as for an RMW whose bytes the reader does not take).
    """

    def __init__(self, fits=True):
        self.fits = fits
        self.built, self.reads = [], 0

    def __call__(self, msg, data):
        self.built.append(tuple(msg.name))
        reader = cdr.joint_state_reader(msg, data) if self.fits else None
        return None if reader is None else CountingReader(reader, self)


class CountingReader:
    """A JointStateReader that counts the messages it read."""

    def __init__(self, reader, spy):
        self.reader, self.spy, self.count = reader, spy, reader.count

    def read(self, data):
        read = self.reader.read(data)
        self.spy.reads += read is not None
        return read


@pytest.fixture
def spy(monkeypatch):
    found = ReaderSpy()
    monkeypatch.setattr(joint_state_decoding, 'joint_state_reader', found)
    return found


ARM = [f'joint_a{i}' for i in range(1, 8)]


def arm_state(positions, joint_names=ARM, stamp=1.25):
    msg = JointState(name=list(joint_names), position=[float(v) for v in positions])
    msg.header.stamp = seconds_to_time(stamp)
    return msg


def test_serialized_joint_states_give_what_messages_give(spy):
    """The fast path and rclpy's conversion agree, shuffled names and extra joints included."""
    decoder = JointStateDecoder(ARM, optional_names=['finger'])
    q = RNG.normal(size=7)
    order = [3, 0, 6, 1, 5, 2, 4]
    kinds = [(ARM, q), ([ARM[i] for i in order] + ['finger'], list(q[order]) + [0.01])]
    for kind, (joint_names, positions) in enumerate(kinds):
        for k in range(3):        # the first builds the reader, the next two use it
            msg = arm_state(positions, joint_names, stamp=2.0 + 0.001 * k)
            fast = decoder.decode_bytes(serialize_message(msg))
            slow = JointStateDecoder(ARM, optional_names=['finger']).decode(msg)
            np.testing.assert_array_equal(fast.positions, q)
            np.testing.assert_array_equal(slow.positions, q)
            assert fast.stamp == slow.stamp == time_to_seconds(msg.header.stamp)
            assert fast.optional == slow.optional == ({'finger': 0.01} if kind else None)
            assert fast.note == slow.note == ''
        assert spy.built == [tuple(names) for names, _ in kinds[:kind + 1]]
        assert spy.reads == 2 * (kind + 1)


def test_serialized_joint_state_problems_are_still_reported(spy):
    decoder = JointStateDecoder(ARM)
    q = RNG.normal(size=7)
    decoder.decode_bytes(serialize_message(arm_state(q)))    # the reader is built
    bad = arm_state(q)
    bad.velocity = [1.0, 2.0]                                 # positions used, complaint made
    reading = decoder.decode_bytes(serialize_message(bad))
    np.testing.assert_array_equal(reading.positions, q)
    assert 'velocity/effort' in reading.note
    nan = q.copy()
    nan[4] = math.nan                                         # passed on, for the caller
    reads = spy.reads
    reading = decoder.decode_bytes(serialize_message(arm_state(nan)))
    assert spy.reads == reads + 1 and np.isnan(reading.positions[4])   # on the fast path
    short = arm_state(q)
    short.position = short.position[:5]
    with pytest.raises(JointStateError, match='7 names but 5 positions'):
        decoder.decode_bytes(serialize_message(short))
    twice = arm_state(list(q) + [0.5], ARM + ['joint_a3'])
    with pytest.raises(JointStateError, match=r"appear twice: \['joint_a3'\]"):
        decoder.decode_bytes(serialize_message(twice))
    with pytest.raises(JointStateError, match=r"lacks joints \['joint_a7'\]"):
        decoder.decode_bytes(serialize_message(arm_state(q[:6], ARM[:6])))
    with pytest.raises(JointStateError, match='cannot be deserialized'):
        decoder.decode_bytes(b'\x00\x01\x00\x00' + b'\xff' * 40)
    np.testing.assert_array_equal(decoder.decode_bytes(serialize_message(arm_state(q))).positions,
                                  q)                          # and the good ones still read


def test_a_reader_is_built_once_per_kind_of_joint_state(monkeypatch):
    """Where no reader fits (another RMW's bytes), the full path is used without retrying."""
    spy = ReaderSpy(fits=False)
    monkeypatch.setattr(joint_state_decoding, 'joint_state_reader', spy)
    decoder = JointStateDecoder(ARM)
    for k in range(20):
        q = RNG.normal(size=7)
        reading = decoder.decode_bytes(serialize_message(arm_state(q, stamp=1.0 + k)))
        np.testing.assert_array_equal(reading.positions, q)   # the full path kept going
    assert spy.built == [tuple(ARM)]
    order = [3, 0, 6, 1, 5, 2, 4]
    decoder.decode_bytes(serialize_message(arm_state(q[order], [ARM[i] for i in order])))
    assert len(spy.built) == 2                                # other names: tried once more


def test_velocities_are_read_on_every_path_when_asked_for():
    decoder = JointStateDecoder(ARM, with_velocities=True)
    for k in range(3):
        msg = arm_state(RNG.normal(size=7), stamp=1.0 + k)
        msg.velocity = [0.1 * i for i in range(7)]
        reading = decoder.decode_bytes(serialize_message(msg))
        np.testing.assert_allclose(reading.velocities, msg.velocity)


# -- ik_controller on its serialized path --------------------------------------------------------

@pytest.fixture
def rig(ros_context):
    r = Rig(ros_context)
    yield r
    r.close()


def test_node_rejects_bad_serialized_joint_states_and_goes_on(rig):
    rig.run(5)                     # the node's reader for the rig's states is built
    q = rig.sim.joint_positions()
    rig.t += rig.dt
    bad = rig.joint_state(q)
    bad.velocity = [1.0, 2.0]                           # positions used, complaint made
    assert 'velocity/effort' in ' '.join(rig.state_warnings(bad))
    rig.take_answer(bad)
    rig.t += rig.dt
    nan = q.copy()
    nan[4] = math.nan
    assert 'non-finite' in ' '.join(rig.publish_ignored(rig.joint_state(nan)))
    short = rig.joint_state(q)
    short.position = short.position[:5]
    assert '5 positions' in ' '.join(rig.publish_ignored(short))
    rig.run(3)                                          # and the loop goes on


def test_undecodable_joint_state_bytes_are_dropped_with_a_warning(rig):
    rig.run(3)
    warnings = rig.publish_ignored(b'\x00\x01\x00\x00' + b'\xff' * 40)   # counts too big
    assert warnings == ['joint state ignored: its bytes are not a sensor_msgs/JointState '
                        '(they cannot be deserialized)']
    rig.run(3)                                          # and the loop goes on


def test_commands_are_the_same_without_the_serialized_writer(ros_context, monkeypatch):
    """Without the writer (an RMW that disagreed) the node publishes the same commands.

    It then publishes rclpy messages; closed loop, the commands are identical.
    """
    runs, asked = [], []
    for fast in (True, False):
        def messages(count, fast=fast):
            asked.append((count, fast))
            made = cdr.float64_array_messages(count)
            return made if fast else (lambda values: Float64MultiArray(data=values.tolist()))
        monkeypatch.setattr(controller_outputs, 'float64_array_messages', messages)
        rig = Rig(ros_context, rest_pose=[0.0, 0.4, 0.0, -1.2, 0.0, 0.9, 0.0])
        try:
            assert all(r.successful for r in rig.set_parameters(
                [Parameter('epsilon', value=0.03)]))
            rig.run(200)
            runs.append(np.array(rig.commands))
        finally:
            rig.close()
    assert asked == [(7, True), (7, False)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.abs(runs[0]).max() > 1e-3               # the arm moved: a real comparison


def test_readers_never_raise_and_agree_with_rclpy_on_damaged_bytes():
    """Truncated, extended or corrupted bytes: ``None``, or exactly what rclpy reads."""
    joint_names = names(7)
    reader = cdr.JointStateReader(joint_names, 'base')
    read_any = 0
    for case in range(3000):
        msg = joint_state(joint_names, 'base', [(7, 7, 7), (7, 0, 0), (7, 0, 7)][case % 3])
        data = bytearray(serialize_message(msg))
        kind = case % 4
        if kind == 0:
            data = data[:int(RNG.integers(0, len(data)))]
        elif kind == 1:
            data += bytes(RNG.integers(0, 256, size=int(RNG.integers(1, 40)), dtype=np.uint8))
        else:
            for _ in range(int(RNG.integers(1, 4))):
                data[int(RNG.integers(0, len(data)))] = int(RNG.integers(0, 256))
        data = bytes(data)
        ours = reader.read(data)
        values = cdr.float64_array_values(data)    # another type's reader: must not raise
        assert values is None or values.ndim == 1
        if ours is None:
            continue
        read_any += 1
        theirs = deserialize_message(data, JointState)
        sec, nanosec, position, velocity, effort_count = ours
        assert (sec, nanosec) == (theirs.header.stamp.sec, theirs.header.stamp.nanosec)
        assert same(position, theirs.position)
        assert same(velocity, theirs.velocity)
        assert effort_count == len(theirs.effort)
    assert read_any > 500      # plenty of damaged-but-readable messages were compared


def path_message(count: int, frame: str, pose_frames) -> Path:
    """A nav_msgs/Path of ``count`` poses with varied frame ids and values."""
    msg = Path()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    for k in range(count):
        pose = PoseStamped()
        pose.header.frame_id = pose_frames[k % len(pose_frames)]
        pose.header.stamp.sec = k
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (
            0.1 * k, -0.2 * k - 1e-3, 1.0 / (k + 1))
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


@pytest.mark.parametrize('frame', ['', 'b', 'ab', 'abc', 'base_link', 'panda_link0'])
@pytest.mark.parametrize('count', [1, 2, 3, 500])
def test_path_writer_writes_what_rclpy_writes(frame, count):
    # Every frame id length modulo 8 (each moves the poses' padding); one pose and many.
    writer = cdr.path_messages(frame)
    stamps = np.linspace(0.0, 12.345678901, count) + 3e-10
    positions, orientations = RNG.normal(size=(count, 3)), RNG.normal(size=(count, 4))
    msg = Path()
    for stamp, position, orientation in zip(stamps, positions, orientations):
        pose = PoseStamped()
        pose.header.frame_id = frame
        pose.header.stamp = seconds_to_time(stamp)
        fill_pose(pose.pose, position, orientation)
        msg.poses.append(pose)
    msg.header = msg.poses[-1].header
    ours = writer(stamps, positions, orientations)
    assert isinstance(ours, bytes)   # rclpy agrees: the shortcut is used
    assert deserialize_message(ours, Path) == msg   # field by field (rclpy's padding varies)
    assert len(ours) == len(serialize_message(msg))


class Hand:
    def __init__(self, k):
        self.position = np.array([k, -k, 0.5 * k])
        self.orientation = np.array([0.0, 0.0, np.sin(0.01 * k), np.cos(0.01 * k)])
        self.translation = self.position + 1.0
        self.rotation = np.eye(3)


@pytest.mark.parametrize('serialized', [True, False], ids=['serialized', 'rclpy'])
def test_recorded_paths_hold_the_newest_poses_oldest_first(serialized, monkeypatch):
    from trajectory_ik.ros.ik_controller import outputs as controller_messages
    if not serialized:   # as where the shortcut disagrees with the RMW
        monkeypatch.setattr(controller_messages, 'path_messages',
                            lambda frame: lambda *poses: conversions.path_message(frame, *poses))
    recorder = controller_messages.PathRecorder('base', length=4)
    assert recorder.message('executed') is None
    for k in range(6):   # wraps around the ring
        recorder.add(0.1 * k, Hand(k), Hand(k))
    for kind, offset in (('reference', 0.0), ('executed', 1.0)):
        message = recorder.message(kind)
        assert isinstance(message, bytes) == serialized
        path = deserialize_message(message, Path) if serialized else message
        assert [p.header.stamp.nanosec for p in path.poses] == [2e8, 3e8, 4e8, 5e8]
        assert [p.pose.position.x for p in path.poses] == [2 + offset, 3 + offset,
                                                           4 + offset, 5 + offset]
        assert {p.header.frame_id for p in path.poses} == {'base'}
        assert path.header.stamp.nanosec == 5e8
    assert path.poses[-1].pose.orientation.w == 1.0   # the measured hand's identity rotation
