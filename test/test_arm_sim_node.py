"""The arm_sim node in-process, through its topics, services and parameters.

Closed loops run in lock-step (one physics step per answer), so they are deterministic; the
tests of stale commands run paced and wait, with a deadline, for what must happen eventually,
never for a wall-clock window.
"""
import math

from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension

from arm_sim_probe import efforts
from arm_sim_probe import positions
from arm_sim_probe import SimProbe
from arm_sim_probe import velocities
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.resources import own_share_directory
from trajectory_ik.ros.conversions import seconds_to_time

ARM = [f'joint_a{i}' for i in range(1, 8)]
LEFT = [f'left_joint_a{i}' for i in range(1, 8)]
RIGHT = [f'right_joint_a{i}' for i in range(1, 8)]
HELD = ['torso_lift_joint', 'head_pan_joint', 'left_finger_joint', 'right_finger_joint']
DT = 0.001
DUAL_ARM = dict(urdf_path=f'{own_share_directory()}/urdf/dual_arm.urdf.xacro',
                controllers=['left_arm_controller', 'right_arm_controller'],
                **{'left_arm_controller.joints': LEFT, 'right_arm_controller.joints': RIGHT})


@pytest.fixture
def probe(request, ros_context):
    made = []

    def make(**parameters):
        made.append(SimProbe(ros_context, **parameters))
        return made[-1]
    yield make
    for sim in made:
        sim.close()


def test_each_command_makes_one_step_in_lockstep(probe):
    sim = probe(lockstep=True, solver='direct')    # exact in every step, from rest too
    start = positions(sim.states[-1], ARM)
    np.testing.assert_allclose(start, bundled.ready_pose('arm7', 7))
    omega = 0.1 * np.array([0.2, -0.1, 0.1, 0.15, -0.2, 0.1, 0.3])   # servos not saturated
    for k in range(1, 11):
        state = sim.exchange({'forward_velocity_controller': omega})
        assert sim.stamp(state) == pytest.approx(k * DT, abs=1e-9)   # one step per command
        # q_{n+1} = q_n + Δt·ω: the servo reaches its target in one step (footnote *1).
        np.testing.assert_allclose(positions(state, ARM), start + k * DT * omega, atol=1e-9)
        np.testing.assert_allclose(velocities(state, ARM), omega, atol=1e-7)


def test_a_stale_command_leaves_the_arm_holding_still(probe):
    sim = probe(command_timeout=0.2)
    sim.publish('forward_velocity_controller', [0.3] + [0.0] * 6)
    sim.wait(lambda: velocities(sim.states[-1], ARM)[0] > 0.29, 'the arm moving')
    # No command for command_timeout (wall time): every joint holds still, and stays there.
    sim.wait(lambda: np.abs(velocities(sim.states[-1], ARM)).max() < 1e-6, 'holding still')
    held, count = positions(sim.states[-1], ARM), len(sim.states)
    sim.wait(lambda: len(sim.states) > count + 200, '200 more states')
    np.testing.assert_allclose(positions(sim.states[-1], ARM), held, atol=1e-9)
    assert positions(sim.states[-1], ARM)[0] > bundled.ready_pose('arm7', 7)[0] + 0.03


def test_bad_commands_hold_still_and_any_wire_form_of_a_good_one_applies(probe):
    sim = probe(lockstep=True, solver='direct')
    start = positions(sim.states[-1], ARM)
    garbage = b'\x00\x01\x00\x00' + b'\x07' * 30
    for bad in ([1.0, 2.0], [math.nan] + [0.0] * 6, [math.inf] * 7, [], garbage):
        state = sim.exchange({'forward_velocity_controller': bad})    # a step, holding
        np.testing.assert_allclose(velocities(state, ARM), 0.0, atol=1e-9)
        np.testing.assert_allclose(positions(state, ARM), start, atol=1e-9)
    omega = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    with_layout = Float64MultiArray(data=omega.tolist())
    with_layout.layout.dim.append(MultiArrayDimension(label='joints', size=7, stride=7))
    for form in (with_layout, serialize_message(Float64MultiArray(data=(-omega).tolist())),
                 omega):
        state = sim.exchange({'forward_velocity_controller': form})
        expected = -omega if isinstance(form, bytes) else omega
        np.testing.assert_allclose(velocities(state, ARM), expected, atol=1e-7)


def test_joint_states_carry_every_joint_stamped_in_simulation_time(probe):
    sim = probe(real_time_factor=0.0, **DUAL_ARM)
    sim.wait(lambda: len(sim.states) > 300, '300 states')
    states = sim.states[-200:]
    assert list(states[-1].name) == LEFT + RIGHT + HELD
    assert all(len(s.position) == len(s.velocity) == len(s.effort) == 18 for s in states)
    stamps = np.array([sim.stamp(s) for s in states])
    np.testing.assert_allclose(np.diff(stamps), DT, atol=1e-9)   # one time_step per state


def test_held_joints_stay_where_they_are_set_and_read_back(probe):
    sim = probe(lockstep=True, **DUAL_ARM, **{'held_positions.torso_lift_joint': 0.25,
                                              'held_positions.head_pan_joint': -0.4})
    assert sim.get('held_positions.torso_lift_joint', 'held_positions.head_pan_joint',
                   'held_positions.left_finger_joint') == [0.25, -0.4, 0.0]
    assert sim.get('joints', 'left_arm_controller.joints', 'tip_frame') == [
        LEFT + RIGHT, LEFT, 'left_tool0']
    ready = bundled.ready_pose('dual_arm', 7)
    np.testing.assert_allclose(positions(sim.states[-1], LEFT + RIGHT),
                               np.concatenate([ready, ready]))
    zeros = np.zeros(7)
    for _ in range(200):
        state = sim.exchange({'left_arm_controller': zeros, 'right_arm_controller': zeros})
    np.testing.assert_allclose(positions(state, HELD), [0.25, -0.4, 0.0, 0.0], atol=1e-6)
    # The torso holds up the arms: its effort is their weight and its own (plus the head).
    assert efforts(state, ['torso_lift_joint'])[0] > 9.81 * 50.0


def test_in_lockstep_both_groups_answer_before_a_step(probe):
    sim = probe(lockstep=True, solver='direct', **DUAL_ARM)
    left, right = np.full(7, 0.05), np.full(7, -0.05)
    sim.exchange({'left_arm_controller': left, 'right_arm_controller': right})   # both driven
    for _ in range(20):
        before = sim.stamp()
        state = sim.exchange({'left_arm_controller': left, 'right_arm_controller': right})
        assert sim.stamp(state) == pytest.approx(before + DT, abs=1e-9)
        np.testing.assert_allclose(velocities(state, LEFT), left, atol=1e-7)
        np.testing.assert_allclose(velocities(state, RIGHT), right, atol=1e-7)


def test_a_group_whose_commands_go_stale_holds_still_while_the_other_moves(probe):
    sim = probe(command_timeout=0.2, **DUAL_ARM)
    sim.publish('right_arm_controller', np.full(7, 0.02))
    sim.wait(lambda: velocities(sim.states[-1], RIGHT)[0] > 0.019, 'the right arm moving')

    def left_moves_and_right_holds():
        sim.publish('left_arm_controller', [0.1] + [0.0] * 6)      # fresh, every few states
        state = sim.states[-1]
        return (abs(velocities(state, LEFT)[0] - 0.1) < 1e-6
                and np.abs(velocities(state, RIGHT)).max() < 1e-6)
    sim.wait(left_moves_and_right_holds, 'left moving while right holds')


def test_gravity_compensation_holds_the_arm_with_few_solver_iterations(probe):
    sim = probe(lockstep=True, solver_iterations=5)
    assert sim.get('gravity_compensation') == [True]

    def drift(steps=300):
        start = positions(sim.states[-1], ARM)
        for _ in range(steps):
            state = sim.exchange({'forward_velocity_controller': np.zeros(7)})
        return np.abs(positions(state, ARM) - start).max()
    compensated = drift()
    assert sim.set(gravity_compensation=False)[0].successful
    alone = drift()
    assert compensated < 1e-5 and alone > 100 * compensated, (compensated, alone)


def test_reset_returns_to_the_initial_positions_at_time_zero(probe):
    sim = probe(lockstep=True)
    for _ in range(50):
        sim.exchange({'forward_velocity_controller': np.full(7, 0.2)})
    assert sim.reset().success
    sim.wait(lambda: sim.stamp() == 0.0, 'the reset state')
    np.testing.assert_allclose(positions(sim.states[-1], ARM), bundled.ready_pose('arm7', 7),
                               atol=1e-12)
    state = sim.exchange({'forward_velocity_controller': np.zeros(7)})
    assert sim.stamp(state) == pytest.approx(DT)


def test_parameters_are_checked_with_a_reason_and_read_back(probe):
    sim = probe(lockstep=True, initial_positions=[0, 1, 0, 1, 0, 1, 0])   # integers taken
    assert sim.get('initial_positions', 'controllers', 'forward_velocity_controller.joints') \
        == [[0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0], ['forward_velocity_controller'], ARM]
    for name, value, reason in [('initial_positions', [0.0] * 6, 'expected 7 values'),
                                ('initial_positions', [0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                                 "outside the joint limits of ['joint_a2']"),
                                ('command_timeout', 0.0, 'expected a number > 0'),
                                ('control_mode', 'torque', 'expected one of velocity, pliant')]:
        result, = sim.set(**{name: value})
        assert not result.successful and reason in result.reason, (name, result.reason)
    for read_only, value in (('controllers', ['x']), ('time_step', 0.002),
                             ('forward_velocity_controller.joints', ['joint_a1'])):
        result, = sim.set(**{read_only: value})
        assert not result.successful and 'read-only' in result.reason, read_only
    assert sim.get('gravity_compensation', 'stiffness') == [True, 50.0]


def test_a_push_stamped_in_wall_clock_time_is_applied_at_once(probe):
    """A stamp far ahead of the simulated time (``now()`` of a wall clock) is not scheduled."""
    sim = probe(lockstep=True)
    pushes = sim.probe.create_publisher(WrenchStamped, '/arm_sim/external_wrench', 10)
    sim.wait(lambda: pushes.get_subscription_count() > 0, 'arm_sim listening for pushes')
    zeros = {'forward_velocity_controller': np.zeros(7)}
    quiet = efforts(sim.exchange(zeros), ARM)
    push = WrenchStamped()
    push.header.stamp = seconds_to_time(1.8e9)
    push.wrench.force.y = 20.0
    pushes.publish(push)
    # The servos hold the pushed arm: their torques change by the push's Jᵀ F.
    for _ in range(500):
        held = efforts(sim.exchange(zeros), ARM)
        if np.abs(held - quiet).max() > 1.0:
            break
    assert np.abs(held - quiet).max() > 1.0, 'the push was never applied'
    assert sim.stamp() < 0.5


def test_a_drive_preset_sends_late_rounded_states_at_its_own_rate_in_lockstep(probe):
    sim = probe(lockstep=True, drive_preset='ur_like')   # 500 Hz, 2 ms late, 1e-5 rad
    assert sim.get('drive_preset', 'drive_rate') == ['ur_like', 0.0]   # the figures: preset's
    omega = 0.05 * np.array([0.2, -0.1, 0.1, 0.15, -0.2, 0.1, 0.3])
    stamps = []
    for _ in range(6):
        state = sim.exchange({'forward_velocity_controller': omega})
        stamps.append(sim.stamp(state))
        measured = positions(state, ARM)
        np.testing.assert_allclose(measured, np.round(measured / 1e-5) * 1e-5, atol=1e-12)
    # One state an answer, two physics steps apart (500 Hz), each measured 2 ms before it
    # went out: the first after the start's went out at 4 ms (the drive's first state
    # measured after the start), so it was measured at 2 ms.
    np.testing.assert_allclose(np.diff(stamps), 0.002, atol=1e-9)
    assert stamps[0] == pytest.approx(0.002, abs=1e-9)
    # Late: the first commands moved nothing the states show yet; then the arm moves.
    moved = positions(sim.states[-1], ARM) - bundled.ready_pose('arm7', 7)
    assert np.all(np.abs(moved) < np.abs(omega) * 0.012)


def test_drive_figures_can_change_while_it_runs_and_zero_means_the_presets(probe):
    sim = probe(lockstep=True)
    first = sim.exchange({'forward_velocity_controller': [0.0] * 7})
    assert [result.successful for result in sim.set(drive_rate=250.0)] == [True]
    states = [sim.exchange({'forward_velocity_controller': [0.0] * 7}) for _ in range(3)]
    np.testing.assert_allclose(np.diff([sim.stamp(s) for s in [first] + states]), 0.004,
                               atol=1e-9)
    rejected = sim.set(command_delay=-0.01)
    assert not rejected[0].successful and 'command_delay' in rejected[0].reason
