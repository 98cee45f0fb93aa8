"""Property-based fuzzing of ik_controller through its topics and its parameter service.

Random and adversarial joint states, trajectories, target poses and parameter changes go in
on the node's own topics and parameter service, while the loop runs in lock-step on a
simulated arm. After every input: the node is alive, answers each joint state it takes with
exactly one command, rejects what it must with the reason, and every command it published is
finite, within the URDF velocity limits, and would not carry a joint past a position limit
within the next period. ``make test`` runs ``FUZZ_EXAMPLES`` (default 2000) cases; ``make fuzz``
100 000.
"""
import math
import os

from hypothesis import given
from hypothesis import HealthCheck
from hypothesis import settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rclpy.parameter import Parameter

from rig import assert_safe
from rig import Rig
from rig import target_pose
from rig import trajectory_message

EXAMPLES = int(os.environ.get('FUZZ_EXAMPLES', '2000'))
DERANDOMIZE = os.environ.get('FUZZ_RANDOM', '') == ''   # make test: the same cases each run
COUNT = {'cases': 0, 'inputs': 0, 'commands': 0}
#: Joint states the node must reject, and a word of the reason it gives.
REJECTED = {'missing': 'lacks joints', 'nan': 'non-finite', 'lengths': 'positions',
            'duplicate': 'appear twice', 'wild_nonfinite': 'non-finite'}

floats = st.one_of(
    st.floats(-3.0, 3.0),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1e300, math.nan, math.inf, -math.inf]),
    st.floats(allow_nan=True, allow_infinity=True))
small = st.floats(-0.3, 0.3)


@st.composite
def joint_states(draw, names):
    """Mostly plausible joint states, sometimes broken in every way the message allows.

    Returns (kind, names, positions, q, velocity, stamp offset [s]): ``q`` is what the state
    says in command order where the node may take it (finite), for the probe after it.
    """
    kind = draw(st.sampled_from(['good', 'good', 'shuffled', 'missing', 'extra', 'nan',
                                 'lengths', 'duplicate', 'wild', 'backwards']))
    q = [draw(st.floats(-2.0, 2.0)) for _ in names]
    joint_names, positions, offset = list(names), list(q), 0.0
    if kind == 'shuffled':
        order = draw(st.permutations(range(len(names))))
        joint_names = [names[i] for i in order]
        positions = [q[i] for i in order]
    elif kind == 'missing':
        joint_names, positions = joint_names[1:], positions[1:]
    elif kind == 'extra':
        joint_names, positions = joint_names + ['finger'], positions + [0.01]
    elif kind == 'nan':
        positions[draw(st.integers(0, len(q) - 1))] = draw(st.sampled_from([math.nan,
                                                                            math.inf]))
    elif kind == 'lengths':
        positions = positions[:draw(st.integers(0, len(q) - 1))]
    elif kind == 'duplicate':   # every joint there, one of them twice
        twice = draw(st.integers(0, len(q) - 1))
        joint_names, positions = joint_names + [names[twice]], positions + [draw(small)]
    elif kind == 'wild':
        positions = [draw(floats) for _ in names]
        if all(map(math.isfinite, positions)):
            q = list(positions)
        else:
            kind = 'wild_nonfinite'
    elif kind == 'backwards':   # simulation time went back (a reset, in lock-step)
        # Not by exactly one period: that is the last state answered, offered again (the
        # simulator's handshake), which the node rightly leaves unanswered.
        offset = -draw(st.floats(0.0015, 0.5))
    velocity = draw(st.sampled_from([[], [0.0] * len(joint_names), [1.0, 2.0]]))
    return kind, joint_names, positions, q, velocity, offset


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


def parameter_values(declaration):
    """Values of the right type (good and bad) and of wrong types, for one parameter."""
    wrong = st.sampled_from([True, 3, 'x', [1.0], [1, 2], ['a']])
    if declaration.kind == 'bool':
        return st.one_of(st.booleans(), wrong)
    if declaration.kind in ('double', 'int'):
        return st.one_of(floats, st.integers(-5, 5), wrong)
    if declaration.kind == 'string':
        return st.one_of(st.sampled_from(['constant', 'manipulability', 'singular_value',
                                          '', 'Constant', 'nope']), wrong)
    return st.one_of(st.lists(floats, min_size=0, max_size=9),
                     st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7),
                     st.lists(st.integers(-3, 3), min_size=7, max_size=7), wrong)


@pytest.fixture(scope='module')
def rig():
    """One rig for every case: its state carries over, as a long-running node's would."""
    import rclpy

    from conftest import held_domain_id
    with held_domain_id() as domain:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        r = Rig(context)
        r.run(3)
        yield r
        r.close()
        context.try_shutdown()
    print(f"\nfuzz: {COUNT['cases']} cases, {COUNT['inputs']} inputs, "
          f"{COUNT['commands']} commands checked, 0 failures")


def feed_joint_state(rig, draw_data):
    kind, names, positions, q, velocity, offset = draw_data
    msg = rig.joint_state(np.zeros(len(names)), names=names, stamp=rig.t + offset)
    msg.position = [float(v) for v in positions]
    msg.velocity = velocity
    _, warnings = rig.offer(msg, q)
    rig.t += rig.dt
    rejections = [w for w in warnings if 'joint state ignored' in w]
    if kind in REJECTED:
        assert len(rejections) == 1 and REJECTED[kind] in rejections[0], (kind, warnings)
    else:
        assert rejections == [], (kind, warnings)


def feed(rig, action, draw_data):
    """Send one input through the node's topics or parameter service."""
    node = rig.node
    if action == 'joint_state':
        feed_joint_state(rig, draw_data)
    elif action == 'trajectory':
        times, offsets, quaternions, stamp, frame = draw_data
        hand = rig.hand()
        positions = [hand + np.array(o) for o in offsets]
        status = rig.send(trajectory_message(times, positions, quaternions=quaternions,
                                             stamp=max(0.0, rig.t + stamp) if stamp else 0.0,
                                             frame_id=frame))
        assert status['status'] == 'accepted' or status['reason'], status
    elif action == 'target':
        offset, quaternion, frame = draw_data
        rig.target_warnings(target_pose(rig.hand() + np.array(offset), quaternion, frame))
    elif action == 'parameter':
        name, value = draw_data
        try:
            parameter = Parameter(name, value=value)
        except (TypeError, ValueError):
            return   # rclpy itself cannot form it: never reaches the node
        result, = rig.set_parameters([parameter])
        if result.successful:                      # only valid values stick
            assert node.parameters.error(name, node.parameters.values[name]) is None
        else:
            assert result.reason                   # and a reason otherwise


@settings(max_examples=EXAMPLES, deadline=None, derandomize=DERANDOMIZE, database=None,
          suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_no_input_makes_the_node_unsafe(rig, data):
    names = rig.model.joint_names
    # All that change at run time but joint_state_timeout: in lock-step it only sets when a
    # silence (wall time) means the simulator is gone, which a loaded machine's pause could
    # then reach.
    table = {k: v for k, v in rig.node.parameters.table.items()
             if not v.read_only and k != 'joint_state_timeout'}
    for _ in range(data.draw(st.integers(1, 4), label='inputs')):
        action = data.draw(st.sampled_from(['joint_state', 'trajectory', 'target', 'parameter',
                                            'ticks']), label='action')
        if action == 'joint_state':
            payload = data.draw(joint_states(names))
        elif action == 'trajectory':
            payload = data.draw(trajectories())
        elif action == 'target':
            payload = (data.draw(st.lists(floats, min_size=3, max_size=3)),
                       data.draw(st.lists(st.floats(-1, 1), min_size=4, max_size=4)),
                       data.draw(st.sampled_from(['', 'base_link', 'map', 'tool0'])))
        elif action == 'parameter':
            name = data.draw(st.sampled_from(sorted(table)), label='parameter')
            payload = (name, data.draw(parameter_values(table[name]), label='value'))
        else:
            payload = None
        before = len(rig.commands)
        if payload is not None:
            feed(rig, action, payload)
        rig.run(data.draw(st.integers(1, 3), label='ticks') if action == 'ticks' else 2)
        new = slice(before, None)
        assert len(rig.commands[new]) == len(rig.sent_at[new])   # one answer per state
        assert_safe(rig.model, rig.commands[new], rig.sent_at[new])
        COUNT['inputs'] += 1
        COUNT['commands'] += len(rig.commands) - before
    # Keep memory bounded over 100 000 cases.
    del rig.commands[:-10]
    del rig.sent_at[:-10]
    rig.expected_commands = len(rig.commands)
    rig.errors.clear()
    rig.omegas.clear()
    rig.statuses.clear()
    COUNT['cases'] += 1
