"""The CDR shortcuts (cdr.py, cdr.py) against rclpy's own serializer.

And the nodes' use of them: the same message either way, or ``None`` and rclpy's path.
"""
import math

from builtin_interfaces.msg import Time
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
from trajectory_ik.ros.conversions import time_to_seconds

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


@pytest.mark.parametrize('frame_id', ['', 'b', 'base', 'base_link', 'wörld'])
@pytest.mark.parametrize('count', [1, 3, 7])
def test_joint_state_reader_reads_rclpy_bytes(frame_id, count):
    joint_names = names(count)
    reader = cdr.JointStateReader(joint_names, frame_id)
    for counts in [(count, count, count), (count, 0, 0), (count, 0, count), (count, count, 0),
                   (0, 0, 0), (count + 1, 2, count)]:
        msg = joint_state(joint_names, frame_id, counts)
        sec, nanosec, position, velocity_count, effort_count = reader.read(
            serialize_message(msg))
        assert (sec, nanosec) == (msg.header.stamp.sec, msg.header.stamp.nanosec)
        assert same(position, msg.position)
        assert (velocity_count, effort_count) == (len(msg.velocity), len(msg.effort))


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


def test_clock_message_is_read_back_by_rclpy():
    from rosgraph_msgs.msg import Clock
    for sec, nanosec in [(0, 0), (1, 999_999_999), (2**31 - 1, 5), (1797200000, 123456789)]:
        back = deserialize_message(cdr.clock_message(sec, nanosec), Clock)
        assert (back.clock.sec, back.clock.nanosec) == (sec, nanosec)


def test_serialized_io_accepts_the_forms_rclpy_agrees_with():
    assert cdr.clock_writing_agrees()
    assert cdr.float64_array_reading_agrees(7)
    assert cdr.float64_array_writer(7) is not None
    assert cdr.joint_state_writer(names(7)) is not None
    msg = joint_state(names(7), 'base_link', (7, 0, 7))
    assert cdr.joint_state_reader(msg, serialize_message(msg)) is not None
    # A reader that would misread the bytes (here: built for a message they do not carry).
    other = joint_state(list(msg.name), 'base_link', (7, 7, 7))
    assert cdr.joint_state_reader(other, serialize_message(msg)) is None


# -- ik_controller on its serialized path ---------------------------------------------------------

@pytest.fixture
def rig(ros_context):
    r = Rig(ros_context)
    yield r
    r.close()


def test_serialized_joint_states_give_what_messages_give(rig):
    """The fast path and rclpy's conversion agree, shuffled names and extra joints included."""
    node = rig.node
    rig.run(5)
    assert node._state_reader is not None          # the rig's states take the fast path
    q = rig.sim.joint_positions() + 1e-4
    order = [3, 0, 6, 1, 5, 2, 4]
    for joint_names, positions in [(rig.model.joint_names, q),
                                   ([rig.model.joint_names[i] for i in order] + ['finger'],
                                    list(q[order]) + [0.01])]:
        for path in ('message', 'serialized', 'serialized'):   # build the reader, then use it
            rig.t += 0.001
            msg = rig.joint_state(positions, names=joint_names)
            if path == 'message':
                node._on_joint_state(msg)
            else:
                node._on_serialized_joint_state(serialize_message(msg))
            np.testing.assert_array_equal(node._q, q)
            assert node._q_stamp == time_to_seconds(msg.header.stamp)
        assert node._state_reader.names == tuple(joint_names)


def test_serialized_joint_state_problems_are_still_reported(rig):
    rig.run(5)
    node = rig.node
    count = len(rig.commands)
    q = rig.sim.joint_positions()
    rig.t += 0.001
    bad = rig.joint_state(q)
    bad.velocity = [1.0, 2.0]                           # positions used, complaint made
    node._on_serialized_joint_state(serialize_message(bad))
    assert len(rig.commands) == count + 1 and 'velocity/effort' in node.warnings[-1]
    rig.t += 0.001
    nan = q.copy()
    nan[4] = math.nan
    node._on_serialized_joint_state(serialize_message(rig.joint_state(nan)))
    assert len(rig.commands) == count + 1 and 'non-finite' in node.warnings[-1]
    short = rig.joint_state(q)
    short.position = short.position[:5]
    node._on_serialized_joint_state(serialize_message(short))
    assert len(rig.commands) == count + 1 and '5 positions' in node.warnings[-1]


def test_commands_are_the_same_without_the_serialized_writer(ros_context):
    """Without the writer (an RMW that disagreed) the node publishes the same commands.

    It then publishes rclpy messages; closed loop, the commands are identical.
    """
    runs = []
    for fast in (True, False):
        rig = Rig(ros_context, rest_pose=[0.0, 0.4, 0.0, -1.2, 0.0, 0.9, 0.0])
        try:
            assert rig.node._command_writer is not None
            if not fast:
                rig.node._command_writer = None
            rig.node.set_parameters([Parameter('epsilon', value=0.03)])
            rig.run(200)
            runs.append(np.array(rig.commands))
        finally:
            rig.close()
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
        sec, nanosec, position, velocity_count, effort_count = ours
        assert (sec, nanosec) == (theirs.header.stamp.sec, theirs.header.stamp.nanosec)
        assert same(position, theirs.position)
        assert (velocity_count, effort_count) == (len(theirs.velocity), len(theirs.effort))
    assert read_any > 500      # plenty of damaged-but-readable messages were compared


def test_undecodable_joint_state_bytes_are_dropped_with_a_warning(rig):
    rig.run(3)
    count = len(rig.commands)
    guarded = rig.node._guarded(rig.node._on_serialized_joint_state, 'JointState')
    guarded(b'\x00\x01\x00\x00' + b'\xff' * 40)       # counts far beyond the bytes
    assert len(rig.commands) == count
    assert rig.node.warnings[-1].startswith('JointState ignored')
    rig.run(3)
    assert len(rig.commands) == count + 3              # and the loop goes on


def test_a_reader_is_built_once_per_kind_of_joint_state(rig, monkeypatch):
    """Where no reader fits (another RMW's bytes), the full path is used without retrying."""
    built = []
    monkeypatch.setattr(serialized_io, 'joint_state_reader',
                        lambda msg, data: built.append(tuple(msg.name)))   # "does not fit"
    rig.node._state_reader = rig.node._state_reader_key = None
    rig.run(20)
    assert built == [tuple(rig.model.joint_names)] and rig.node._state_reader is None
    assert len(rig.commands) == 20                       # the full path kept the loop going
    order = [3, 0, 6, 1, 5, 2, 4]
    rig.t += 0.001
    q = rig.sim.joint_positions()
    rig.node._on_serialized_joint_state(serialize_message(
        rig.joint_state(q[order], names=[rig.model.joint_names[i] for i in order])))
    assert len(built) == 2                               # other names: tried once more
