"""The drive model of arm_sim's velocity mode: late, soft, quantised, at its own rate.

Each figure is checked against what it must do to a command or a state, step by step, in the
simulator itself (lock-step exact), and the presets against the makers' figures.
"""
import math

import numpy as np
import pytest

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import RobotModel
from trajectory_ik.core import SimulationError
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import DRIVE_PRESETS
from trajectory_ik.sim import DriveSettings
from trajectory_ik.sim import with_preset

ARM = RobotModel.from_file(bundled.urdf_path('planar2'))
READY = bundled.ready_pose('planar2', 2)
DT = 0.001
COMMAND = np.array([0.02, -0.01])


def simulation(**figures):
    return ArmSimulation(ARM, initial_positions=READY, time_step=DT,
                         drive=DriveSettings(**figures) if figures else None)


def velocities_under(sim, command, steps):
    """The true joint velocities after each of ``steps`` steps of ``command``."""
    out = []
    for _ in range(steps):
        sim.step(command)
        out.append(sim.joint_velocities())
    return np.array(out)


def test_without_figures_the_drive_is_ideal_and_the_reading_is_the_truth():
    assert DriveSettings().ideal and DRIVE_PRESETS['ideal'].ideal
    with simulation() as sim:
        assert sim.drive is None
        velocity = velocities_under(sim, COMMAND, 3)
        np.testing.assert_allclose(velocity[0], COMMAND, atol=1e-9)   # at once
        assert sim.sends_state()
        reading = sim.reading
        assert reading.stamp == pytest.approx(sim.time)
        np.testing.assert_array_equal(reading.positions, sim.joint_positions())


def test_a_command_delay_is_a_whole_number_of_steps_per_joint():
    with simulation(command_delay=[0.003, 0.001]) as sim:
        velocity = velocities_under(sim, COMMAND, 6)
    # Joint 0 answers in the 4th step, joint 1 in the 2nd: never before, exactly then.
    np.testing.assert_allclose(velocity[:3, 0], 0.0, atol=1e-9)
    np.testing.assert_allclose(velocity[3:, 0], COMMAND[0], atol=1e-9)
    np.testing.assert_allclose(velocity[:1, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(velocity[1:, 1], COMMAND[1], atol=1e-9)


def test_the_velocity_follows_its_command_with_a_first_order_lag():
    tau = 0.01
    with simulation(velocity_time_constant=tau) as sim:
        start = sim.joint_positions()
        for _ in range(10):
            sim.step(COMMAND)
        moved = sim.joint_positions() - start
    # Exactly as far as the continuous lag goes in one τ: u·(t − τ(1 − e^{−t/τ})).
    t = 10 * DT
    expected = COMMAND * (t - tau * (1.0 - math.exp(-t / tau)))
    np.testing.assert_allclose(moved, expected, rtol=1e-6)
    assert np.all(np.abs(moved) < np.abs(COMMAND) * t * 0.6)   # well short of the ideal arm


def test_states_come_at_the_drive_rate_late_and_rounded_to_the_encoders():
    resolution = 1e-4
    with simulation(drive_rate=250.0, state_delay=0.002, encoder_resolution=resolution) as sim:
        truth = {}
        sent = []
        for _ in range(16):
            sim.step(COMMAND)
            truth[round(sim.time, 9)] = sim.joint_positions()
            if sim.sends_state():
                sent.append((sim.time, sim.reading))
    # Every 4th step (250 Hz), stamped 2 ms before it was sent, positions of that time rounded.
    assert [round(t, 9) for t, _ in sent] == [0.004, 0.008, 0.012, 0.016]
    for t, reading in sent:
        assert reading.stamp == pytest.approx(t - 0.002)
        measured = truth[round(reading.stamp, 9)]
        np.testing.assert_allclose(reading.positions, np.round(measured / resolution) * resolution)
        assert np.all(np.abs(reading.positions - measured) <= resolution / 2 + 1e-12)
    # Velocities differenced from the rounded positions over the drive period.
    (_, first), (_, second) = sent[-2:]
    np.testing.assert_allclose(second.velocities, (second.positions - first.positions) / 0.004)


def test_commands_are_sampled_at_the_drive_rate():
    with simulation(drive_rate=500.0) as sim:
        sim.step(COMMAND)           # step 0: sampled
        sim.step(2 * COMMAND)       # step 1: not sampled, the drive still holds COMMAND
        held = sim.joint_velocities()
        sim.step(2 * COMMAND)       # step 2: sampled
        np.testing.assert_allclose(held, COMMAND, atol=1e-9)
        np.testing.assert_allclose(sim.joint_velocities(), 2 * COMMAND, atol=1e-9)


def test_the_presets_are_the_makers_figures_and_a_figure_given_replaces_the_presets():
    ur, franka = DRIVE_PRESETS['ur_like'], DRIVE_PRESETS['franka_like']
    assert ur.drive_rate == 500.0 and franka.drive_rate == 1000.0    # RTDE, FCI
    assert ur.command_delay == 0.002 and franka.command_delay == 0.001
    mine = with_preset('ur_like', velocity_time_constant=0.03, state_delay=0.0)
    assert mine.velocity_time_constant == 0.03                        # given: replaces
    assert mine.state_delay == ur.state_delay                         # 0: the preset's
    assert with_preset('ideal').ideal
    with pytest.raises(SimulationError, match='drive_preset'):
        with_preset('kuka_like')


@pytest.mark.parametrize('figures, words', [
    ({'command_delay': -0.001}, 'command_delay'),
    ({'velocity_time_constant': [0.01, 0.01, 0.01]}, 'velocity_time_constant'),
    ({'drive_rate': math.nan}, 'drive_rate'),
])
def test_a_bad_figure_is_refused_with_its_name(figures, words):
    with pytest.raises(SimulationError, match=words):
        simulation(**figures)


def test_a_new_drive_takes_over_at_rest_at_the_present_state():
    with simulation() as sim:
        velocities_under(sim, COMMAND, 5)
        sim.set_drive(DRIVE_PRESETS['ur_like'])
        assert sim.drive is not None
        np.testing.assert_allclose(sim.reading.positions, np.round(
            sim.joint_positions() / 1e-5) * 1e-5)
        velocity = velocities_under(sim, COMMAND, 2)
        assert np.all(np.abs(velocity[-1]) < np.abs(COMMAND))   # late and soft from now on
        sim.set_drive(None)
        assert sim.drive is None
