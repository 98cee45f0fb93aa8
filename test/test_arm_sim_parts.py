"""arm_sim's ROS-free parts: command groups and intake, lock-step, references, pacing, pushes.

Every time is given explicitly (monotonic ``now``), so nothing here depends on the machine's
load.
"""
import math

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import RobotModelError
from trajectory_ik.core import SimulationError
from trajectory_ik.core.resources import own_share_directory
from trajectory_ik.core.xacro_description import expand_xacro
from trajectory_ik.ros.arm_sim.messages import CommandReader
from trajectory_ik.ros.arm_sim.messages import ReferenceReader
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.sim import command_groups
from trajectory_ik.sim import group_chains
from trajectory_ik.sim import PliantFollower
from trajectory_ik.sim.command_groups import CommandIntake
from trajectory_ik.sim.external_wrenches import ExternalWrenches
from trajectory_ik.sim.lockstep_handshake import LockstepHandshake
from trajectory_ik.sim.pacing import MAX_CATCH_UP
from trajectory_ik.sim.pacing import Pacing
from trajectory_ik.sim.pliant.reference import ReferenceTrack
from trajectory_ik.sim.pliant.reference import RejoinFilter
from trajectory_ik.sim.pliant.reference import Sample

LEFT = [f'left_joint_a{i}' for i in range(1, 8)]
RIGHT = [f'right_joint_a{i}' for i in range(1, 8)]
GROUPS = command_groups([('left', LEFT), ('right', RIGHT)])


@pytest.fixture(scope='module')
def dual_arm():
    return expand_xacro(f'{own_share_directory()}/urdf/dual_arm.urdf.xacro')


# -- command groups -------------------------------------------------------------------------------


def test_each_group_is_a_chain_from_the_root_to_its_tool_frame(dual_arm):
    left, torso = group_chains(dual_arm, [('left', LEFT), ('torso', ['torso_lift_joint'])])
    assert left.joint_names == LEFT and left.tip_frame == 'left_tool0'
    assert left.base_frame == 'base_link'      # the torso lift is upstream of the arm
    assert torso.joint_names == ['torso_lift_joint']
    assert [(g.name, g.start, g.stop) for g in GROUPS] == [('left', 0, 7), ('right', 7, 14)]


@pytest.mark.parametrize('groups, message', [
    ([('left', [])], "command group 'left' has no joints"),
    ([('left', ['left_joint_a1', 'nose_joint'])], "names 'nose_joint', which is not a movable"),
    ([('left', ['left_joint_a1', 'camera_joint'])], "names 'camera_joint'"),
    ([('a', LEFT), ('b', ['left_joint_a3'])], "'left_joint_a3' is in command groups 'a' and 'b'"),
    ([('both', ['left_joint_a1', 'right_joint_a1'])], "'both': its joints must lie on one chain"),
])
def test_groups_that_cannot_be_used_are_refused_in_one_sentence(dual_arm, groups, message):
    with pytest.raises(RobotModelError, match=message):
        group_chains(dual_arm, groups)


# -- commands -------------------------------------------------------------------------------------


def test_a_stale_group_holds_still_while_the_other_moves():
    intake = CommandIntake(GROUPS)
    np.testing.assert_array_equal(intake.command(0.1, now=0.0), np.zeros(14))   # none yet
    assert intake.take(0, np.full(7, 0.1), now=1.0) is None
    assert intake.take(1, np.full(7, -0.2), now=1.05) is None
    both = intake.command(0.1, now=1.09)
    np.testing.assert_array_equal(both, [0.1] * 7 + [-0.2] * 7)
    left_only = intake.command(0.1, now=1.12)           # left's is 0.12 s old: stale
    np.testing.assert_array_equal(left_only, [0.0] * 7 + [-0.2] * 7)
    np.testing.assert_array_equal(intake.command(None, now=100.0), both)   # lock-step: never
    assert intake.silence(1, now=1.15) == pytest.approx(0.1)


def test_a_bad_command_is_refused_and_holds_its_group():
    intake = CommandIntake(GROUPS)
    intake.take(0, np.full(7, 0.1), now=0.0)
    for bad in ([0.1] * 6, [math.nan] * 7, [0.1] * 6 + [math.inf], []):
        error = intake.take(0, bad, now=0.01)
        assert 'need 7 finite values' in error and 'left_joint_a1' in error
        np.testing.assert_array_equal(intake.command(0.1, now=0.02)[:7], 0.0)
        intake.take(0, np.full(7, 0.1), now=0.0)
    intake.clear()
    assert not intake.ever_commanded(0)


def test_command_bytes_in_any_form_are_read_and_garbage_is_refused():
    reader = CommandReader(7)
    values, error = reader.read(serialize_message(Float64MultiArray(data=[0.25] * 7)))
    assert error is None and np.array_equal(values, [0.25] * 7)
    values, error = reader.read(b'\x00\x01\x00\x00' + b'\x07' * 30)
    assert tuple(values) == () and error.startswith('command ignored: cannot read it')


# -- lock-step ------------------------------------------------------------------------------------


def test_lockstep_steps_once_every_driven_group_has_answered():
    handshake = LockstepHandshake(2, silence_s=1.0)
    assert handshake.command(0, 'velocity', now=0.0)         # only left driven so far
    handshake.stepped('velocity')
    assert not handshake.command(1, 'velocity', now=0.001)   # now both: left has not answered
    assert handshake.command(0, 'velocity', now=0.002)
    handshake.stepped('velocity')
    assert not handshake.command(0, 'velocity', now=0.003)   # a step needs both answers
    assert handshake.command(1, 'velocity', now=0.004)
    handshake.stepped('velocity')
    # Right goes silent: after silence_s left is no longer kept waiting.
    assert not handshake.command(0, 'velocity', now=0.5)
    assert not handshake.ready('velocity', now=0.9)
    assert handshake.ready('velocity', now=1.01)
    assert handshake.offer_due(1.01) and not handshake.offer_due(0.5)


def test_in_pliant_lockstep_the_reference_steps_and_its_command_is_owed():
    handshake = LockstepHandshake(1)
    assert handshake.command(0, 'pliant', now=0.0)    # never referenced: the command steps
    handshake.stepped('pliant')
    assert handshake.reference(0, 'pliant', now=0.001)
    handshake.stepped('pliant')
    assert not handshake.command(0, 'pliant', now=0.0011)   # the same tick's, owed: no step
    assert not handshake.command(0, 'pliant', now=0.002)    # the next tick's command first...
    assert handshake.reference(0, 'pliant', now=0.0021)     # ...then its reference: one step
    handshake.stepped('pliant')
    assert handshake.offer_due(0.2) is False                # answers came: nothing to offer


# -- references -----------------------------------------------------------------------------------


def test_the_reference_is_evaluated_exactly_at_the_steps_time():
    """Between two stamped samples the Hermite cubic is exact for a cubic trajectory."""
    def theta(t):
        return np.array([0.3 * t ** 3 - 0.2 * t ** 2 + 0.1 * t, -0.05 * t ** 3 + t])

    def omega(t):
        return np.array([0.9 * t ** 2 - 0.4 * t + 0.1, -0.15 * t ** 2 + 1.0])
    track = ReferenceTrack(np.full(2, 1e6))
    for stamp in (0.100, 0.1013):                       # 1.3 ms apart, as in real time
        track.add(Sample(stamp, theta(stamp), omega(stamp)))
    for tau in (0.1001, 0.1007, 0.1012):
        got_theta, got_omega, _ = track.at(tau)
        np.testing.assert_allclose(got_theta, theta(tau), atol=1e-14)
        np.testing.assert_allclose(got_omega, omega(tau), atol=1e-11)
    # Past the latest: extrapolated with its velocity and the acceleration between the two.
    ahead, speed, acceleration = track.at(0.1023)
    np.testing.assert_allclose(acceleration, (omega(0.1013) - omega(0.1)) / 0.0013)
    np.testing.assert_allclose(ahead, theta(0.1023), atol=1e-9)
    np.testing.assert_allclose(speed, omega(0.1023), atol=1e-5)


def test_a_group_follows_holds_when_stale_and_ignores_a_far_reference():
    follower = PliantFollower(GROUPS, np.full(14, 2.0), np.zeros(14))
    arm = np.zeros(14)
    target = np.full(7, 0.1)
    follower.take(0, 10.001, target, np.zeros(7), sim_time=10.0, wall_time=1.7e9, now=5.0)
    theta, omega, _, notes = follower.targets(sim_time=10.001, wall_time=1.7e9, positions=arm,
                                              now=5.0005, timeout=0.1)
    np.testing.assert_allclose(theta, [0.1] * 7 + [0.0] * 7)   # left follows, right holds
    assert follower.following == [True, False] and notes[0][0] == 'following'
    theta, _, _, notes = follower.targets(sim_time=10.2, wall_time=1.7e9, positions=arm,
                                          now=5.2, timeout=0.1)
    assert follower.following == [False, False] and notes[0][0] == 'stale'
    np.testing.assert_allclose(theta, [0.1] * 7 + [0.0] * 7)   # holding where it was going
    follower.take(0, 10.3, np.full(7, 1.0), np.zeros(7), sim_time=10.3, wall_time=1.7e9,
                  now=5.3)
    theta, _, _, notes = follower.targets(sim_time=10.301, wall_time=1.7e9, positions=arm,
                                          now=5.3, timeout=0.1)
    assert notes[0][0] == 'far' and not follower.following[0]
    np.testing.assert_allclose(theta[:7], 0.1)


def test_wall_clock_stamps_are_evaluated_at_the_wall_time_of_the_step():
    follower = PliantFollower(GROUPS[:1], np.full(7, 2.0), np.zeros(7))
    wall = 1.7e9
    follower.take(0, wall + 0.001, np.zeros(7), np.full(7, 0.5), sim_time=3.0, wall_time=wall,
                  now=1.0)
    # A step starting 2 ms after it, taken when the controller will read the state it makes:
    # one period later until the follower has measured when that is.
    assert follower.read_delays[0].lead == 0.001
    theta, _, _, _ = follower.targets(sim_time=3.001, wall_time=wall + 0.002,
                                      positions=np.zeros(7), now=1.001, timeout=0.1)
    # 2 ms past the stamp, at 0.5 rad/s (wall times of 1.7e9 s resolve 0.2 µs in doubles)
    np.testing.assert_allclose(theta, 0.5 * 0.002, atol=1e-7)


def test_references_are_matched_to_groups_by_name():
    reader = ReferenceReader(GROUPS)
    msg = JointState(name=list(reversed(RIGHT)), position=[float(i) for i in range(7)],
                     velocity=[0.5] * 7)
    msg.header.stamp = seconds_to_time(2.5)
    found, problem = reader.read_bytes(serialize_message(msg))
    assert [r.group for r in found] == [1] and found[0].stamp == 2.5
    np.testing.assert_array_equal(found[0].theta, np.arange(7.0)[::-1])
    assert problem is None            # (a reference for one of the groups is no problem)
    msg.position[0] = math.nan
    found, problem = reader.read_bytes(serialize_message(msg))
    assert found == [] and problem == 'joint reference ignored: non-finite values'
    found, problem = reader.read_bytes(serialize_message(
        JointState(name=['head_pan_joint'], position=[0.0])))
    assert found == [] and 'lacks joints' in problem


def test_serialized_references_read_as_the_messages_say():
    """The 1 kHz path: bytes read by the CDR shortcut, velocities included."""
    reader = ReferenceReader(GROUPS)
    for k in range(3):          # the first read sets the shortcut up; the others use it
        msg = JointState(name=list(LEFT) + list(reversed(RIGHT)),
                         position=[0.1 * i + k for i in range(14)],
                         velocity=[0.01 * i - k for i in range(14)])
        msg.header.stamp = seconds_to_time(2.5 + k)
        found, problem = reader.read_bytes(serialize_message(msg))
        assert problem is None and [r.group for r in found] == [0, 1]
        assert found[0].stamp == found[1].stamp == 2.5 + k
        np.testing.assert_array_equal(found[0].theta, msg.position[:7])
        np.testing.assert_array_equal(found[0].omega, msg.velocity[:7])
        np.testing.assert_array_equal(found[1].theta, msg.position[:6:-1])
        np.testing.assert_array_equal(found[1].omega, [0.01 * i - k for i in range(13, 6, -1)])
    found, problem = reader.read_bytes(b'not a joint state')
    assert found == [] and 'cannot be deserialized' in problem


def test_the_rejoin_target_is_the_reference_when_smooth_and_takes_up_a_jump_smoothly():
    dt = 0.001
    rejoin = RejoinFilter(dt)
    t = np.arange(0.0, 0.3, dt)
    omega = np.cos(t)
    alpha = np.r_[0.0, np.diff(omega) / dt]       # the change of ω per step, as fed
    # On a smooth reference (θ_{n+1} = θ_n + Δt ω_{n+1}, as the controller's) it is the reference.
    exact = np.cumsum(np.r_[0.0, dt * omega[1:]])
    out = [rejoin.step(np.array([exact[k]]), np.array([omega[k]]), np.array([alpha[k]]))
           for k in range(len(t))]
    np.testing.assert_allclose([o[0][0] for o in out], exact, atol=1e-12)
    # A jump of 1 mrad (a reference resuming after a stall): taken up without overshoot,
    # 95 % in 6/ω_n, and the acceleration fed forward is what moves the target.
    rejoin.reset()
    rejoin.step(np.zeros(1), np.zeros(1), np.zeros(1))
    path, fed = [], []
    for _ in range(100):
        x, v, a = rejoin.step(np.array([1e-3]), np.zeros(1), np.zeros(1))
        path.append(x[0])
        fed.append(a[0])
    path = np.array(path)
    assert np.all(np.diff(path) >= -1e-15) and path.max() <= 1e-3 + 1e-12   # no overshoot
    assert abs(path[int(0.06 / dt)] - 1e-3) < 0.05e-3                      # 95 % in 60 ms
    np.testing.assert_allclose(np.cumsum(np.cumsum(fed) * dt) * dt, path, atol=1e-15)


# -- pacing ---------------------------------------------------------------------------------------


def test_pacing_catches_up_a_little_and_never_spirals():
    pacing = Pacing(0.001, 1.0, steps=0)
    pacing.restart(0, now=100.0)
    assert pacing.due(0, now=100.0005) == 0
    assert pacing.due(0, now=100.0031) == 3
    assert pacing.due(3, now=100.0031) == 0
    assert pacing.due(3, now=101.0) == MAX_CATCH_UP      # far behind: the schedule restarts
    assert pacing.due(3 + MAX_CATCH_UP, now=101.0) == 0
    assert pacing.due(3 + MAX_CATCH_UP, now=101.0021) == 2
    assert Pacing(0.001, 0.0).due(5) == 1 and Pacing(0.001, 0.5).timer_period == 0.002


def test_pacing_takes_one_step_per_call_of_a_jittery_timer_whenever_it_restarts():
    # A timer on a 1 ms grid, each call up to 0.45 ms late (a ROS timer is never early); the
    # schedule restarts (a reset) at any moment between two calls, and is anchored at the next.
    for seed in (3, 4, 5):
        rng = np.random.default_rng(seed)
        pacing = Pacing(0.001, 1.0, steps=0)
        pacing.restart(0)
        steps, taken = 0, []
        for k in range(1, 500):
            due = pacing.due(steps, now=100.0 + k * 0.001 + rng.uniform(0.0, 0.00045))
            steps += due
            taken.append(due)
        assert taken[0] == 0 and set(taken[1:]) == {1}, (seed, taken[:20])


def test_the_bundled_dual_arm_has_a_ready_pose_per_arm():
    assert np.array_equal(bundled.ready_pose('dual_arm', 7), bundled.ready_pose('arm7', 7))


# -- pushes scheduled in simulated time -----------------------------------------------------------


def test_a_scheduled_push_starts_and_ends_at_its_times_in_order():
    wrenches = ExternalWrenches({'tool0': 6, 'link_1': 0})
    wrenches.schedule(1.6, 'tool0', [0.0, 0.0, 0.0])          # the end, sent with the start
    wrenches.schedule(0.9, 'tool0', [0.0, 8.0, 0.0])
    wrenches.schedule(0.0, 'link_1', [1.0, 0.0, 0.0])         # zero stamp: at the next step
    wrenches.start_due(0.0005)
    assert list(wrenches.active) == ['link_1']
    wrenches.start_due(0.8995)
    assert 'tool0' not in wrenches.active
    wrenches.start_due(0.9005)
    assert wrenches.active['tool0'] == ([0.0, 8.0, 0.0], [0.0, 0.0, 0.0])
    wrenches.start_due(1.6005)
    assert 'tool0' not in wrenches.active and 'link_1' in wrenches.active
    # Refused on receipt, not when due; clear() drops what is scheduled too.
    with pytest.raises(SimulationError, match='no such link'):
        wrenches.schedule(2.0, 'nose', [1.0, 0.0, 0.0])
    with pytest.raises(SimulationError, match='three finite numbers'):
        wrenches.schedule(2.0, 'tool0', [math.nan, 0.0, 0.0])
    wrenches.schedule(3.0, 'tool0', [0.0, 0.0, 5.0])
    wrenches.clear()
    wrenches.start_due(10.0)
    assert wrenches.active == {}
