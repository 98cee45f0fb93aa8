"""Commands a Franka accepts: a scripted run checked command by command against Franka's limits.

Franka's FCI rejects (and stops on) any joint velocity command whose velocity, acceleration or
jerk, as finite differences from one 1 kHz period to the next, exceeds the arm's limits. The
limits below are Franka's published ones:
https://frankaemika.github.io/docs/control_parameters.html (Franka Emika Panda / FR3, "Limits
for Panda": q̇max, q̈max, q⃛max per joint). PyBullet's own ``franka_panda/panda.urdf`` carries
the same velocity limits; the acceleration limit is set to the smallest joint's.
"""
import numpy as np
import pytest

from robot_corpus import ROBOTS
from trajectory_ik.core import CommandRate
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import DRIVE_PRESETS

VELOCITY = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])           # rad/s
ACCELERATION = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])             # rad/s²
JERK = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])   # rad/s³
DT = 0.001
PANDA = next(robot for robot in ROBOTS if robot.name == 'franka_panda')
ARM = RobotModel.from_file(PANDA.urdf_path, **PANDA.parameters)
START = np.array(PANDA.start)


def settings(**changes):
    return ControllerSettings(max_joint_jerk=JERK.tolist(),
                              max_joint_acceleration=float(ACCELERATION.min()), **changes)


def scripted_run():
    """Every command of a run that starts, switches, halts, resyncs, retunes and shuts down.

    Returns (commands (N, 7), what was going on at each, the shutdown ramp's length [s] and
    the stop time the limiter promised for it).
    """
    controller = TrackingController(ARM, DT, settings())
    commands, phases = [], []
    with ArmSimulation(ARM, initial_positions=START, drive=DRIVE_PRESETS['franka_like']) as sim:
        hand = ARM.forward_kinematics(START).translation

        def run(seconds, phase, act=None):
            for _ in range(int(round(seconds / DT))):
                t, reading = sim.time, sim.reading
                if act is not None:
                    command = act(t, reading)
                else:
                    command = controller.tick(t, reading.positions, stamp=reading.stamp).command
                commands.append(np.array(command))
                phases.append(phase)
                sim.step(command)

        run(0.01, 'holding')
        line = paths.line(hand, hand + [0.0, 0.25, 0.0], speed=0.5, ramp=0.1)
        controller.set_trajectory(sim.time, *line[:2], linear_velocities=line[2])
        run(0.3, 'trajectory: start')
        controller.set_target_pose(sim.time, hand + [0.0, -0.1, 0.1])        # mid-motion
        run(0.3, 'switch to a target')
        controller.set_target_twist(sim.time, [0.4, 0.0, -0.3], [0.0, 0.0, 1.0])
        run(0.2, 'switch to a twist')
        circle = paths.circle(ARM.forward_kinematics(controller.theta).translation,
                              radius=0.05, speed=0.4, ramp=0.05)
        controller.set_trajectory(sim.time, *circle[:2], linear_velocities=circle[2])
        run(0.2, 'switch to a trajectory')
        controller.update_settings(settings(epsilon=0.2, joint_feedback_gain=50.0,
                                            pullback_gain=5.0))
        run(0.1, 'settings change')
        run(0.05, 'stale-state halt', lambda t, reading: controller.halt())
        controller.seed(sim.reading.positions, sim.time)                     # the resync
        controller.set_trajectory(sim.time, *circle[:2], linear_velocities=circle[2])
        run(0.15, 'resync')
        promised = controller.command_rate.stop_time()
        ramp_start = len(commands)
        run(1.0, 'shutdown ramp', lambda t, reading: controller.halt())
    commands = np.array(commands)
    moving = np.nonzero(np.any(commands[ramp_start:] != 0.0, axis=1))[0]
    ramp = (moving[-1] + 1 if len(moving) else 0) * DT
    return commands, phases, ramp, promised


@pytest.fixture(scope='module')
def run():
    return scripted_run()


def test_the_limits_are_frankas():
    np.testing.assert_allclose(ARM.limits.velocity, VELOCITY)


def test_no_command_of_the_scripted_run_exceeds_a_limit(run):
    commands, phases, _, _ = run
    # From rest, as the arm was before the first command.
    padded = np.vstack([np.zeros((2, 7)), commands])
    acceleration = np.diff(padded, axis=0) / DT
    jerk = np.diff(acceleration, axis=0) / DT
    acceleration = acceleration[1:]
    for name, values, limits in (('velocity', commands, VELOCITY),
                                 ('acceleration', acceleration, ACCELERATION),
                                 ('jerk', jerk, JERK)):
        over = np.abs(values) > limits * (1.0 + 1e-9) + 1e-9
        where = sorted({phases[k] for k in np.nonzero(over.any(axis=1))[0]})
        assert not over.any(), f'{name} over its limit during {where}'
    # The run did move (so the limits were in play), in every phase that should move.
    for phase in ('trajectory: start', 'switch to a target', 'switch to a twist',
                  'switch to a trajectory', 'settings change', 'resync'):
        rows = [k for k, name in enumerate(phases) if name == phase]
        assert np.abs(commands[rows]).max() > 0.05, phase
    assert np.abs(jerk).max() > 0.5 * JERK.min()   # and the jerk limit did bite


def test_the_shutdown_ramp_ends_at_zero_within_the_stop_time_it_promised(run):
    commands, _, ramp, promised = run
    np.testing.assert_array_equal(commands[-1], 0.0)
    assert 0.0 < ramp <= promised
    assert promised < 1.0


def test_without_a_jerk_limit_a_stop_is_a_zero_at_once():
    rate = CommandRate(7, DT, VELOCITY)
    rate.configure(float(ACCELERATION.min()), 0.0)
    moving = np.full(7, 0.5)
    np.testing.assert_array_equal(rate.limit(moving.copy()), moving)
    np.testing.assert_array_equal(rate.halt(), 0.0)
    assert rate.at_rest and not rate.active
