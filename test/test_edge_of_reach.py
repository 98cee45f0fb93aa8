"""At the edge of what it can do, the arm rests (lock-step, exact).

Out of reach, at a joint limit, at the safety distance of collision avoidance.

Each case sends the hand along a straight line to a point it cannot reach and holds it there;
during the last held second the joints must travel less than 0.01 rad in all, with no command
changing sign. Then the reference comes back where it can be reached, and the hand follows.
"""
import os

import numpy as np
import pinocchio as pin
import pytest

from lockstep_harness import run_lockstep
from robot_corpus import ROBOTS
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import CollisionAvoidance
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import Obstacle
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import DRIVE_PRESETS
from trajectory_ik.sim import DriveSettings
from trajectory_ik.sim import SimulatedObstacles

HELD_S = 2.0
BACK_S = 3.0
IIWA = next(robot for robot in ROBOTS if robot.name == 'kuka_iiwa')
XARM6 = next(robot for robot in ROBOTS if robot.name == 'xarm6')


def arm7(limits=None):
    """The bundled arm, optionally with one joint's limits replaced: (name, lower, upper)."""
    path = bundled.urdf_path('arm7')
    if limits is None:
        return RobotModel.from_file(path)
    name, lower, upper = limits
    with open(path, encoding='utf-8') as f:
        xml = f.read()
    start = xml.index(f'<joint name="{name}"')
    end = xml.index('</joint>', start)
    joint = xml[start:end]
    old = joint[joint.index('<limit'):joint.index('/>', joint.index('<limit')) + 2]
    new = old.replace(old[old.index('lower'):old.index('velocity')],
                      f'lower="{lower}" upper="{upper}" ')
    model = RobotModel(xml[:start] + joint.replace(old, new) + xml[end:])
    model.urdf_directory = os.path.dirname(path)
    return model


def beyond_reach(model: RobotModel, q: np.ndarray, margin: float) -> np.ndarray:
    """A point ``margin`` [m] beyond the longest the arm could reach, straight out (level)."""
    pin.forwardKinematics(model.model, model.data, np.zeros(model.model.nq))
    shoulder = model.data.oMi[1].translation.copy()
    out = model.forward_kinematics(q).translation - shoulder
    out[2] = 0.0
    out /= np.linalg.norm(out)
    return shoulder + out * (model.reach + margin)


def closest_reachable(model: RobotModel, far: np.ndarray) -> float:
    """How near [m] the hand can come to ``far``.

    For an arm straight up at zero whose second joint is its shoulder's pitch: to the sphere
    about that joint through the straightened hand.
    """
    pin.forwardKinematics(model.model, model.data, np.zeros(model.model.nq))
    shoulder = model.data.oMi[2].translation
    straight = model.forward_kinematics(np.zeros(model.dof)).translation
    return float(np.linalg.norm(far - shoulder) - np.linalg.norm(straight - shoulder))


def rest_and_return(model, start, far, avoidance=None, obstacles=(), drive=None,
                    period=0.001, speed=0.3, settings=None):
    """Out to ``far`` and held, then back: (record, the held second, the end of the return).

    ``period``: the controller's [s], ticked by each of the drive's states in lock-step;
    ``speed``: the reference's on the way out [m/s]; ``settings``: the controller's.
    """
    hand = model.forward_kinematics(start).translation
    out = paths.line(hand, far, speed=speed, ramp=0.3)
    controller = TrackingController(model, period, settings, collision_avoidance=avoidance)
    returned = {}
    with ArmSimulation(model, initial_positions=start, drive=drive) as sim:
        SimulatedObstacles(sim).set_obstacles(list(obstacles))
        held_until = out[0][-1] + 0.1 + HELD_S

        def on_tick(k, t):
            if not controller.seeded:   # the drive's first state
                controller.tick(t, sim.reading.positions)
                controller.set_trajectory(t + 0.1, *out[:2], linear_velocities=out[2])
            elif 'end' not in returned and t >= held_until:
                here = model.forward_kinematics(controller.theta).translation
                back = paths.line(here, hand, speed=0.3, ramp=0.3)
                controller.set_trajectory(t, np.r_[0.0, back[0]], np.vstack([here, back[1]]),
                                          linear_velocities=np.vstack([[0, 0, 0], back[2]]))
                returned['end'] = t + back[0][-1]
        record = run_lockstep(controller, sim, held_until + BACK_S, on_tick=on_tick)
    held = (record.times > held_until - 1.0) & (record.times <= held_until)
    return record, held, returned['end']


def assert_at_rest(record, during):
    """The joints travel under 0.01 rad in all ``during``, and no command changes sign."""
    assert_still(record.positions[during], record.commands[during])


def assert_still(positions, commands):
    """Over these rows of joint positions and commands: under 0.01 rad of travel, no flip."""
    travel = np.abs(np.diff(positions, axis=0)).sum(axis=0)
    assert travel.max() < 0.01, travel
    signs = np.sign(np.where(np.abs(commands) > 1e-9, commands, 0.0))
    flips = np.sum((signs[1:] * signs[:-1]) < 0, axis=0)
    assert flips.max() == 0, flips


def assert_rests_then_follows(record, held, back_end, hand):
    assert_at_rest(record, held)
    assert record.errors[held].min() > 0.01          # it was really held back
    after = record.times > back_end + 0.2
    assert record.errors[after].max() < 1e-4          # and follows once it can
    assert np.linalg.norm(record.actual[-1] - hand) < 1e-4


@pytest.mark.parametrize('name, drive, period, speed', [
    ('arm7', None, 0.001, 0.3),
    ('kuka_iiwa', None, 0.001, 0.3),
    # The controller at 500 Hz, and on a UR's drive: the damped step near the stretched
    # singularity carried the KUKA's joints through it and back at up to 3.5 rad/s, and it
    # still travelled 0.07 rad in the held second (at 500 Hz), or came to rest 0.14 m short of
    # its closest pose (UR-like).
    ('kuka_iiwa', DriveSettings(drive_rate=500.0), 0.002, 0.3),
    ('kuka_iiwa', DRIVE_PRESETS['ur_like'], 0.001, 0.3),
    # Pushed out at 1 m/s, the damped step's gain near the singularity passed 1 a tick: the
    # joints still swung 0.09 rad in the held second.
    ('arm7', None, 0.001, 1.0),
], ids=['arm7', 'kuka_iiwa', 'kuka_iiwa-500Hz', 'kuka_iiwa-ur_like', 'arm7-1m/s'])
def test_out_of_reach_the_arm_rests_stretched_toward_the_reference(name, drive, period, speed):
    if name == 'arm7':
        model, start = arm7(), bundled.ready_pose('arm7', 7)
    else:
        model, start = RobotModel.from_file(IIWA.urdf_path), np.array(IIWA.start)
    far = beyond_reach(model, start, 0.35)
    record, held, back_end = rest_and_return(model, start, far, drive=drive, period=period,
                                             speed=speed)
    assert_rests_then_follows(record, held, back_end, model.forward_kinematics(start).translation)
    # Stretched toward it: at its closest reachable pose.
    assert record.errors[held].max() < closest_reachable(model, far) + 0.002


def test_a_six_joint_arm_held_out_of_reach_with_its_orientation_comes_back():
    """The xArm6 with a 6-D task: no null space, and its elbow held just past straight.

    Pushed at 1 m/s on a UR's drive, it rested 3 mrad past its straight elbow, on the other
    side from where it started; the way back bent the elbow further on that side, into its
    limit, and stayed 0.16 m off. The pullback now acts in the direction the damping has
    lost while the hand is held back, so the elbow leaves straight toward its rest pose.
    """
    model, start = RobotModel.from_file(XARM6.urdf_path), np.array(XARM6.start)
    far = beyond_reach(model, start, 0.35)
    record, held, back_end = rest_and_return(
        model, start, far, drive=DRIVE_PRESETS['ur_like'], speed=1.0,
        settings=ControllerSettings(track_orientation=True))
    assert_rests_then_follows(record, held, back_end, model.forward_kinematics(start).translation)


@pytest.mark.parametrize('preset', ['ur_like', 'franka_like'])
def test_out_of_reach_the_arm_rests_on_a_drive_whose_encoders_round(preset):
    """The drive's encoders step by 1e-5 or 1e-6 rad, its velocity lags, its answer is late.

    At rest, the joint feedback would chase the rounding: the command flipped sign 38 (UR-like)
    and 152 (Franka-like) times in the held second, about zero.
    """
    model, start = arm7(), bundled.ready_pose('arm7', 7)
    far = beyond_reach(model, start, 0.35)
    record, held, back_end = rest_and_return(model, start, far, drive=DRIVE_PRESETS[preset])
    assert_rests_then_follows(record, held, back_end, model.forward_kinematics(start).translation)


@pytest.mark.parametrize('name, preset, reference', [
    ('arm7', 'ur_like', 'tap'), ('arm7', 'ur_like', 'jog'), ('arm7', 'ur_like', 'pose'),
    ('xarm6', 'franka_like', 'jog')])
def test_let_go_within_reach_the_arm_rests_on_a_drive_whose_encoders_round(name, preset,
                                                                           reference):
    """A jog let go (held for 0.5 s, or one twist that lapses) or a target pose reached.

    From a second after the start the arm settles at rest, its null space too: no command
    changes sign. Before, two things kept the joint feedback chasing the encoders' rounding:
    - after the tap, arm7's last joint, never moved, had a ω of 1e-19 rad/s and no encoder step
      yet, which kept the rest deadband off for all joints: 40 sign flips a second, for good;
    - a joint that came to rest up to a step ahead of the virtual trajectory read two steps
      ahead when its encoder next rounded the other way, and the feedback turned it back:
      2–14 flips in these 2.5 s.
    """
    if name == 'arm7':
        model, start = arm7(), bundled.ready_pose('arm7', 7)
    else:
        model, start = RobotModel.from_file(XARM6.urdf_path), np.array(XARM6.start)
    hand = model.forward_kinematics(start).translation
    move = np.array([0.0, 0.05, -0.03])
    controller = TrackingController(model, 0.001)
    began = []
    with ArmSimulation(model, initial_positions=start, drive=DRIVE_PRESETS[preset]) as sim:
        def on_tick(k, t):
            if not controller.seeded:   # the drive's first state
                controller.tick(t, sim.reading.positions)
                began.append(t)
                if reference == 'pose':
                    controller.set_target_pose(t, hand + move)
                elif reference == 'tap':
                    controller.set_target_twist(t, 2.0 * move, np.zeros(3))
            if reference == 'jog' and t - began[0] < 0.5:
                controller.set_target_twist(t, 2.0 * move, np.zeros(3))
        record = run_lockstep(controller, sim, 3.5, on_tick=on_tick)
    t = record.times - began[0]
    went = np.linalg.norm(record.actual[t > 1.0][0] - hand)
    assert went > (0.005 if reference == 'tap' else 0.04)   # it went somewhere
    assert_at_rest(record, (t > 1.0) & (t <= 3.5))


@pytest.mark.parametrize('preset', [None, 'ur_like'])
def test_at_a_joint_limit_the_arm_rests(preset):
    start = bundled.ready_pose('arm7', 7)
    model = arm7(('joint_a4', 1.4, 1.6))         # the elbow may hardly open
    hand = model.forward_kinematics(start).translation
    record, held, back_end = rest_and_return(model, start, hand + [0.25, 0.0, 0.0],
                                             drive=preset and DRIVE_PRESETS[preset])
    assert_rests_then_follows(record, held, back_end, hand)
    assert record.positions[held][:, 3].min() >= 1.4 - 1e-6


@pytest.mark.parametrize('preset', [None, 'ur_like'])
def test_at_the_safety_distance_the_arm_rests(preset):
    model, start = arm7(), bundled.ready_pose('arm7', 7)
    hand = model.forward_kinematics(start).translation
    wall = Obstacle('box', (0.05, 0.6, 0.6), (hand[0] + 0.12, hand[1], hand[2]), id=1)
    avoidance = CollisionAvoidance(model, obstacles=[wall])
    record, held, back_end = rest_and_return(model, start, hand + [0.3, 0.0, 0.0],
                                             avoidance=avoidance, obstacles=[wall],
                                             drive=preset and DRIVE_PRESETS[preset])
    assert_rests_then_follows(record, held, back_end, hand)


def test_held_out_of_reach_on_a_busy_machines_timer_the_arm_rests():
    """Ticks 0.8–1.6 ms apart (seeded), as a loaded machine's 1 kHz timer fires them.

    Their median, about 1.2 ms, is no rate to plan for: planned for, each fit's new median
    changed the plan, and the resting arm moved again (0.0085 rad, 3 sign flips in the held
    second). The physics steps every 0.25 ms so that the ticks can fall between its steps.
    """
    model, start = arm7(), bundled.ready_pose('arm7', 7)
    far = beyond_reach(model, start, 0.35)
    rng = np.random.default_rng(1)
    controller = TrackingController(model, 0.001)
    commands, positions = [], []
    with ArmSimulation(model, initial_positions=start, time_step=0.00025) as sim:
        command, due = np.zeros(model.dof), 0.0
        for k in range(32000):
            t = sim.time
            if not controller.seeded:
                controller.tick(t, sim.reading.positions)
                controller.set_target_pose(t, far)
                due = t + 0.001
            elif t >= due - 1e-9:
                command = controller.tick(t, sim.reading.positions).command
                due = t + (rng.uniform(0.0008, 0.0016) if t > 3.0 else 0.001)
            sim.step(command)
            commands.append(command.copy())
            positions.append(sim.joint_state()[0])
    held = slice(28000, None)   # the last second
    assert_still(np.array(positions[held]), np.array(commands[held]))


def jog_out_and_back(model, start, speed, drive=None):
    """Jogged level outward for 5 s at ``speed`` [m/s], back inward for 1 s, then let go.

    Returns the record, the outward direction and the time of the first tick [s].
    """
    hand = model.forward_kinematics(start).translation
    outward = beyond_reach(model, start, 0.35) - hand
    outward /= np.linalg.norm(outward)
    controller = TrackingController(model, 0.001)
    began = []
    with ArmSimulation(model, initial_positions=start, drive=drive) as sim:
        def on_tick(k, t):
            if not controller.seeded:   # the drive's first state
                controller.tick(t, sim.reading.positions)
                began.append(t)
            if t - began[0] < 5.0:
                controller.set_target_twist(t, outward * speed, np.zeros(3))
            elif t - began[0] < 6.0:
                controller.set_target_twist(t, -outward * speed, np.zeros(3))
        record = run_lockstep(controller, sim, 7.7, on_tick=on_tick)
    return record, outward, began[0]


@pytest.mark.parametrize('name, drive, speed', [
    ('arm7', None, 0.3), ('arm7', DRIVE_PRESETS['ur_like'], 1.0), ('kuka_iiwa', None, 1.0),
    ('kuka_iiwa', DRIVE_PRESETS['ur_like'], 0.3)], ids=['arm7', 'arm7-ur_like-1m/s',
                                                        'kuka_iiwa-1m/s', 'kuka_iiwa-ur_like'])
def test_a_jog_pushed_out_of_reach_rests_and_comes_back(name, drive, speed):
    """The jog's reference is held 2 mm ahead of a hand that cannot follow.

    It was re-centred on the hand: a stretched arm slid along the edge of its reach after it,
    20–64 mm in the held second, its joints travelling 0.02–0.08 rad with hundreds of sign
    flips, and barely came back (3 mm in the second jogged back, arm7 on ur_like). Taken back
    but not held, the KUKA pushed at 1 m/s still crept 0.005 rad with sign flips. Held, it
    came back 19–129 mm in that second: each look ahead for the brake moved the jog on 50 ms
    and froze it there, and each restraint stopped it dead, to speed up again from rest.
    """
    if name == 'arm7':
        model, start = arm7(), bundled.ready_pose('arm7', 7)
    else:
        model, start = RobotModel.from_file(IIWA.urdf_path), np.array(IIWA.start)
    record, outward, began = jog_out_and_back(model, start, speed, drive)
    t = record.times - began
    held = (t > 4.0) & (t <= 5.0)
    assert_at_rest(record, held)
    moved = record.actual[held][-1] - record.actual[held][0]
    assert np.linalg.norm(moved) < 1e-4           # it does not slide along the edge
    hand = model.forward_kinematics(start).translation
    assert (record.actual[held][-1] - hand) @ outward > 0.1    # stretched out
    back = (t > 5.0) & (t <= 6.0)
    acceleration = ControllerSettings().max_linear_acceleration
    free = speed * 1.0 - speed * speed / (2.0 * acceleration)   # the jog's way from rest
    assert (record.actual[back][0] - record.actual[back][-1]) @ outward > 0.6 * free
    # Once the jog has braked, the hand rests (the pullback may go on).
    let_go = record.actual[t > 6.2 + speed / acceleration]
    assert np.linalg.norm(let_go - let_go[0], axis=1).max() < 1e-4


def test_a_jog_into_a_wall_stops_on_its_line_at_the_safety_distance():
    """At 45° into a wall: re-centred on the hand, the jog slid along it at 71 mm/s."""
    model, start = arm7(), bundled.ready_pose('arm7', 7)
    hand = model.forward_kinematics(start).translation
    wall = Obstacle('box', (0.05, 0.6, 0.6), (hand[0] + 0.12, hand[1], hand[2]), id=1)
    avoidance = CollisionAvoidance(model, obstacles=[wall])
    controller = TrackingController(model, 0.001, collision_avoidance=avoidance)
    line = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    began = []
    with ArmSimulation(model, initial_positions=start) as sim:
        SimulatedObstacles(sim).set_obstacles([wall])

        def on_tick(k, t):
            if not controller.seeded:
                controller.tick(t, sim.reading.positions)
                began.append(t)
            controller.set_target_twist(t, line * 0.1, np.zeros(3))
        record = run_lockstep(controller, sim, 4.0, on_tick=on_tick)
    last = record.actual[record.times - began[0] > 3.5]
    assert np.linalg.norm(last - last[0], axis=1).max() < 1e-4     # stopped
    moved = last[-1] - hand
    assert moved[0] > 0.05                                            # at the wall
    assert np.linalg.norm(moved - (moved @ line) * line) < 0.003      # on its line
