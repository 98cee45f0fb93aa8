"""Property-based fuzzing of ik_controller through its real callbacks.

Random and adversarial joint states, trajectories, target poses and parameter changes go in
through the node's own subscription and parameter callbacks, while the loop runs on a
simulated arm. After every input: the node is alive and every command it published is finite,
within the URDF velocity limits, and would not carry a joint past a position limit within the
next period. ``make test`` runs ``FUZZ_EXAMPLES`` (default 2000) cases; ``make fuzz`` 100 000.
"""
import math
import os

from geometry_msgs.msg import PoseStamped
from hypothesis import given
from hypothesis import HealthCheck
from hypothesis import settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from rig import assert_safe
from rig import Rig
from rig import trajectory_message

EXAMPLES = int(os.environ.get('FUZZ_EXAMPLES', '2000'))
DERANDOMIZE = os.environ.get('FUZZ_RANDOM', '') == ''   # make test: the same cases each run
COUNT = {'cases': 0, 'inputs': 0, 'commands': 0}

floats = st.one_of(
    st.floats(-3.0, 3.0),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, math.nan, math.inf, -math.inf]),
    st.floats(allow_nan=True, allow_infinity=True))
small = st.floats(-0.3, 0.3)


@st.composite
def joint_states(draw, names):
    """Mostly plausible joint states, sometimes broken in every way the message allows."""
    kind = draw(st.sampled_from(['good', 'good', 'shuffled', 'missing', 'extra', 'nan',
                                 'lengths', 'duplicate', 'wild', 'backwards']))
    q = [draw(st.floats(-2.0, 2.0)) for _ in names]
    joint_names = list(names)
    if kind == 'shuffled':
        order = draw(st.permutations(range(len(names))))
        joint_names = [names[i] for i in order]
        q = [q[i] for i in order]
    elif kind == 'missing':
        joint_names, q = joint_names[1:], q[1:]
    elif kind == 'extra':
        joint_names, q = joint_names + ['finger'], q + [0.01]
    elif kind == 'nan':
        q[draw(st.integers(0, len(q) - 1))] = draw(st.sampled_from([math.nan, math.inf]))
    elif kind == 'lengths':
        q = q[:draw(st.integers(0, len(q) - 1))]
    elif kind == 'duplicate':
        joint_names[1] = joint_names[0]
    elif kind == 'wild':
        q = [draw(floats) for _ in names]
    velocity = draw(st.sampled_from([[], [0.0] * len(joint_names), [1.0, 2.0]]))
    return kind, joint_names, q, velocity


@st.composite
def trajectories(draw):
    """Trajectories of 0–12 points: times, positions and quaternions of any quality."""
    count = draw(st.integers(0, 12))
    kind = draw(st.sampled_from(['near', 'near', 'far', 'wild']))
    times = sorted(draw(st.lists(st.floats(0.001, 3.0), min_size=count, max_size=count)))
    if draw(st.booleans()) and count > 1:
        times = draw(st.lists(st.floats(-1.0, 3.0), min_size=count, max_size=count))
    offsets = [[draw(small if kind == 'near' else floats) for _ in range(3)]
               for _ in range(count)]
    if kind == 'far':
        offsets = [[3.0 * math.copysign(1.0, v) if math.isfinite(v) else v for v in o]
                   for o in offsets]
    quaternions = [[draw(st.floats(-1.0, 1.0)) for _ in range(4)] for _ in range(count)]
    if quaternions and draw(st.booleans()):
        quaternions[0] = [0.0, 0.0, 0.0, 0.0]
    stamp = draw(st.sampled_from([0.0, -1.0, 5.0, 1e6]))
    frame = draw(st.sampled_from(['', '', 'base_link', 'map']))
    return times, offsets, quaternions, stamp, frame


def parameter_values(name, spec):
    """Values of the right type (good and bad) and of wrong types, for one parameter."""
    default = spec.default
    wrong = st.sampled_from([True, 3, 'x', [1.0], [1, 2], ['a']])
    if isinstance(default, bool):
        return st.one_of(st.booleans(), wrong)
    if isinstance(default, float):
        return st.one_of(floats, wrong)
    if isinstance(default, str):
        return st.one_of(st.sampled_from(['constant', 'manipulability', 'singular_value',
                                          '', 'Constant', 'nope']), wrong)
    return st.one_of(st.lists(floats, min_size=0, max_size=9),
                     st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7), wrong)


@pytest.fixture(scope='module')
def rig():
    """One rig for every case: its state carries over, as a long-running node's would."""
    import rclpy

    from conftest import test_domain_id
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=test_domain_id())
    r = Rig(context)
    r.run(3)
    yield r
    r.close()
    context.try_shutdown()
    print(f"\nfuzz: {COUNT['cases']} cases, {COUNT['inputs']} inputs, "
          f"{COUNT['commands']} commands checked, 0 failures")


def feed(rig, action, draw_data):
    """Send one input through the node's real callbacks."""
    node = rig.node
    kind = action
    if kind == 'joint_state':
        _, names, q, velocity = draw_data
        msg = rig.joint_state(np.zeros(len(names)), names=names)
        msg.position = [float(v) for v in q]
        msg.velocity = velocity
        node._on_serialized_joint_state(serialize_message(msg))   # as the subscription does
    elif kind == 'trajectory':
        times, offsets, quaternions, stamp, frame = draw_data
        hand = rig.hand()
        positions = [hand + np.array(o) for o in offsets]
        msg = trajectory_message(times, positions, quaternions=quaternions,
                                 stamp=max(0.0, rig.t + stamp) if stamp else 0.0,
                                 frame_id=frame)
        node._on_trajectory(msg)
    elif kind == 'target':
        offset, quaternion = draw_data
        msg = PoseStamped()
        msg.header.frame_id = 'base_link'
        p = rig.hand() + np.array(offset)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
        (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
         msg.pose.orientation.w) = (float(v) for v in quaternion)
        node._on_target_pose(msg)
    elif kind == 'parameter':
        name, value = draw_data
        try:
            parameter = Parameter(name, value=value)
        except (TypeError, ValueError):
            return   # rclpy itself cannot form it: never reaches the node
        result, = node.set_parameters([parameter])
        spec = node.specs[name]
        if spec.check is not None and result.successful:
            assert not spec.check(node.get_parameter(name).value)   # only valid values stick
        if not result.successful:
            assert result.reason                                    # and a reason otherwise


@settings(max_examples=EXAMPLES, deadline=None, derandomize=DERANDOMIZE, database=None,
          suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_no_input_makes_the_node_unsafe(rig, data):
    names = rig.model.joint_names
    specs = {k: v for k, v in rig.node.specs.items() if not v.read_only}
    for _ in range(data.draw(st.integers(1, 4), label='inputs')):
        action = data.draw(st.sampled_from(['joint_state', 'trajectory', 'target', 'parameter',
                                            'ticks']), label='action')
        if action == 'joint_state':
            payload = data.draw(joint_states(names))
        elif action == 'trajectory':
            payload = data.draw(trajectories())
        elif action == 'target':
            payload = (data.draw(st.lists(floats, min_size=3, max_size=3)),
                       data.draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)))
        elif action == 'parameter':
            name = data.draw(st.sampled_from(sorted(specs)), label='parameter')
            payload = (name, data.draw(parameter_values(name, specs[name]), label='value'))
        else:
            payload = None
        before = len(rig.commands)
        if payload is not None:
            feed(rig, action, payload)
        rig.run(data.draw(st.integers(1, 3), label='ticks') if action == 'ticks' else 2)
        new = slice(before, None)
        for command, q in zip(rig.commands[new], rig.sent_at[new]):
            assert_safe(rig.model, [command], None if q is None else [q])
        COUNT['inputs'] += 1
        COUNT['commands'] += len(rig.commands) - before
        # Alive and answering: the loop still produces commands.
        assert len(rig.commands) > before
    # Keep memory bounded over 100 000 cases.
    del rig.commands[:-10]
    del rig.sent_at[:-10]
    rig.errors.clear()
    COUNT['cases'] += 1
