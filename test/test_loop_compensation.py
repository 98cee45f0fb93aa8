"""A controller that compensates for an arm that answers late and softly (lock-step, exact).

The arm is arm_sim's drive model (:mod:`trajectory_ik.sim.drive_model`) with the makers'
presets; the hand draws two laps of a 4 cm circle at 0.1 m/s, and is judged on the second (the
first is where the loop's delay and lag are measured), against the ideal arm on the same lap.
"""
import dataclasses
import functools
import math
import os

import numpy as np
import pybullet_data
import pytest

from lockstep_harness import run_lockstep
from robot_corpus import ROBOTS
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import LoopCompensation
from trajectory_ik.core import LoopResponse
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.core.tracking_controller import correction_share
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import DRIVE_PRESETS

ARM = RobotModel.from_file(bundled.urdf_path('arm7'))
READY = bundled.ready_pose('arm7', 7)
TIMES, POSITIONS, VELOCITIES = paths.circle(ARM.forward_kinematics(READY).translation,
                                            radius=0.04, speed=0.1, turns=2)
START = 0.5
SECOND_LAP = (START + TIMES[-1] / 2, START + TIMES[-1])
#: The control period on each drive: its own rate.
PERIODS = {'ideal': 0.001, 'ur_like': 0.002, 'franka_like': 0.001}


def scaled(preset: str, factor: float, lag: float = 1.0):
    """The preset with its delays times ``factor``, its lag times ``factor`` and ``lag``."""
    drive = DRIVE_PRESETS[preset]
    return dataclasses.replace(drive, command_delay=drive.command_delay * factor,
                               state_delay=drive.state_delay * factor,
                               velocity_time_constant=drive.velocity_time_constant * factor * lag)


@dataclasses.dataclass
class Run:
    rms: float           # over the second lap [m]
    largest: float       # over the whole run [m]
    roughness: float     # RMS of the commands' second differences, second lap [rad/s]
    estimate: object     # the controller's ResponseEstimate at the end
    controller: TrackingController


@functools.lru_cache(maxsize=None)
def circle(preset: str, mode: str, factor: float = 1.0, lag: float = 1.0, period=None,
           **settings) -> Run:
    dt = period or PERIODS[preset]
    settings = ControllerSettings(latency_compensation=mode, **settings)
    controller = TrackingController(ARM, dt, settings)
    with ArmSimulation(ARM, initial_positions=READY, drive=scaled(preset, factor, lag)) as sim:
        def on_tick(k, t):
            if not controller.seeded:   # the drive's first state
                controller.tick(t, sim.reading.positions)
                controller.set_trajectory(t + START, TIMES, POSITIONS,
                                          linear_velocities=VELOCITIES)
        record = run_lockstep(controller, sim, START + TIMES[-1] + 0.5, on_tick=on_tick)
    lap = (record.times > SECOND_LAP[0]) & (record.times < SECOND_LAP[1])
    state_period = PERIODS[preset] if preset != 'ideal' else dt
    commands = record.commands[lap][::int(round(state_period / 0.001))]   # one per state
    return Run(rms=float(np.sqrt(np.mean(record.errors[lap] ** 2))),
               largest=float(record.errors.max()),
               roughness=float(np.sqrt(np.mean(np.diff(commands, 2, axis=0) ** 2))),
               estimate=controller.compensation.response.estimate, controller=controller)


@pytest.mark.parametrize('preset, factor', [('ur_like', 1.0), ('franka_like', 1.0),
                                            ('ur_like', 3.0), ('franka_like', 3.0)])
def test_the_delay_and_the_lag_are_measured_from_the_commands_and_the_states(preset, factor):
    """Uncompensated, so the commands are the plain controller's: what the drive really does."""
    drive = scaled(preset, factor)
    estimate = circle(preset, 'none', factor).estimate
    assert estimate is not None
    # The state's delay is in the stamp, not in the loop: only the command's is measured.
    assert estimate.delay == pytest.approx(drive.command_delay, abs=0.1e-3)
    assert estimate.time_constant == pytest.approx(drive.velocity_time_constant, rel=0.05)


def held_commands_through_a_drive(delay: float, lag: float, period: float) -> LoopResponse:
    """A LoopResponse fed 12 s of held commands and the exact answer of a known drive.

    Three joints follow u(t − L) through τ·v̇ + v = u, integrated exactly over tenths of a period
    (L a whole number of them); each command is a sinusoid with a third harmonic, held for a
    period, and each state is read just before the next command goes out.
    """
    step = period / 10
    pending = [np.zeros(3)] * round(delay / step)     # what the drive has not applied yet
    decay = math.exp(-step / lag)
    rng = np.random.default_rng(1)
    phases = rng.uniform(0.0, 2.0 * math.pi, (2, 3))
    amplitudes = np.array([0.3, 0.25, 0.2])           # [rad/s]
    response = LoopResponse(3)
    velocity, position = np.zeros(3), np.zeros(3)
    for k in range(int(12.0 / period)):
        t = k * period
        response.observe(t, position)
        command = amplitudes * (np.sin(math.pi * t + phases[0])
                                + 0.3 * np.sin(3.0 * math.pi * t + phases[1]))
        response.sent(t, command)
        for _ in range(10):
            pending.append(command)
            applied = pending.pop(0)
            position = position + applied * step + (velocity - applied) * lag * (1.0 - decay)
            velocity = applied + (velocity - applied) * decay
    return response


@pytest.mark.parametrize('delay, lag, period', [(2.4e-3, 10e-3, 1e-3), (2e-3, 10e-3, 2e-3),
                                                (6e-3, 30e-3, 2e-3), (3e-3, 6e-3, 1e-3)])
def test_held_commands_through_a_known_drive_give_its_delay_and_lag(delay, lag, period):
    """L + τ to 0.1 % (the hand pays v times its error) and τ to 1 %.

    Left out, the third- and fourth-order terms shorten L + τ by 21 µs on a UR's 2 / 10 ms and
    by 0.5 ms at three times those; the command's hold adds h²/12 to the second-order term.
    """
    estimate = held_commands_through_a_drive(delay, lag, period).estimate
    assert estimate is not None
    alpha = estimate.delay + estimate.time_constant
    assert alpha == pytest.approx(delay + lag, rel=1e-3)
    assert estimate.time_constant == pytest.approx(lag, rel=0.01)


def test_on_the_ideal_arm_nothing_is_measured_and_nothing_changes():
    measured, off = circle('ideal', 'measured'), circle('ideal', 'none')
    estimate = measured.estimate
    assert estimate is None or estimate.delay + estimate.time_constant < 0.25e-3
    assert measured.controller.compensation.lead == 0.0
    assert measured.rms == pytest.approx(off.rms, rel=1e-6)


@pytest.mark.parametrize('preset, within', [('ur_like', 1.5), ('franka_like', 1.2)])
def test_compensated_the_circle_is_within_the_target_of_the_ideal_arm(preset, within):
    ideal = circle('ideal', 'none').rms
    compensated, plain = circle(preset, 'measured'), circle(preset, 'none')
    assert compensated.rms <= within * ideal, (compensated.rms, ideal)
    assert plain.rms > 50 * compensated.rms        # what compensation buys


def test_a_controller_ticked_at_half_its_rate_plans_for_the_time_its_commands_are_held():
    """A 1 kHz controller ticked by the 500 Hz drive's states, as in lock-step at the default rate.

    Each command is held 2 ms, not the 1 ms Δt, and the tick measures that.
    """
    matched, fast = circle('ur_like', 'measured'), circle('ur_like', 'measured', period=0.001)
    assert fast.controller.period == pytest.approx(0.002, rel=1e-6)
    assert fast.controller.compensation.response.tick_period == pytest.approx(0.002, rel=1e-6)
    # Closing 2g of the distance per 2 ms tick, as its own periods would, it tracks better than a
    # controller set to 500 Hz, which closes g.
    assert fast.rms < 0.97 * matched.rms, (fast.rms, matched.rms)
    assert fast.rms <= 1.5 * circle('ideal', 'none').rms


def test_a_tick_planned_for_k_periods_closes_k_times_a_periods_share():
    assert correction_share(0.5, 1.0) == 0.5
    assert correction_share(0.3, 2.0) == pytest.approx(0.6)
    assert correction_share(0.5, 2.0) == 1.0
    assert correction_share(0.5, 3.0) == 1.0          # never past dead-beat
    assert correction_share(1.0, 0.5) == 0.5


def test_a_controller_ticked_at_half_its_rate_trails_as_closely_as_at_its_own():
    """1 kHz, on an ideal drive that takes a command and sends a state every 2 ms.

    PyBullet's KUKA iiwa, whose ideal arm is within 0.2 µm: closing 1 − (1 − g)² a tick, what
    two of its periods close of a distance that stands still, the hand trailed the circle 1.29×
    as far as ticked every 1 ms.
    """
    kuka = next(robot for robot in ROBOTS if robot.name == 'kuka_iiwa')
    ideal = DRIVE_PRESETS['ideal']
    every_ms = arm_circle(kuka.urdf_path, kuka.start, ideal, 'none', kuka.axes)
    every_2ms = arm_circle(kuka.urdf_path, kuka.start,
                           dataclasses.replace(ideal, drive_rate=500.0), 'none', kuka.axes)
    assert every_2ms <= 1.1 * every_ms, (every_2ms, every_ms)


def arm_circle(urdf: str, start, drive, mode: str, axes=None, radius=0.04, **settings) -> float:
    """The second lap's RMS [m] of the arm at ``urdf`` from ``start``, the controller at 1 kHz.

    ``settings``: the controller's besides ``latency_compensation=mode``.
    """
    reference, actual = arm_circle_lap(urdf, start, drive, mode, axes, radius, **settings)
    return float(np.sqrt(np.mean(np.sum((actual - reference) ** 2, axis=1))))


def arm_circle_lap(urdf: str, start, drive, mode: str, axes=None, radius=0.04, period=0.001,
                   **settings):
    """The second lap of the arm at ``urdf`` on a circle: its reference and hand positions [m].

    From ``start``, at 0.1 m/s, the controller ticked every ``period`` [s].
    """
    model = RobotModel.from_file(urdf)
    start = np.asarray(start, dtype=float)
    times, positions, velocities = paths.circle(
        model.forward_kinematics(start).translation, radius=radius, speed=0.1, turns=2,
        **({} if axes is None else {'axes': axes}))
    controller = TrackingController(model, period,
                                    ControllerSettings(latency_compensation=mode, **settings))

    def on_tick(k, t):
        if not controller.seeded:
            controller.tick(t, sim.reading.positions)
            controller.set_trajectory(t + START, times, positions, linear_velocities=velocities)
    with ArmSimulation(model, initial_positions=start, drive=drive,
                       urdf_directory=os.path.dirname(urdf)) as sim:
        record = run_lockstep(controller, sim, START + times[-1] + 0.1, on_tick=on_tick)
    lap = (record.times > START + times[-1] / 2) & (record.times < START + times[-1])
    return record.reference[lap], record.actual[lap]


def panda_circle(preset: str, mode: str) -> float:
    """The Franka Panda PyBullet ships, from mid-range (arm_sim's start): :func:`arm_circle`."""
    urdf = os.path.join(pybullet_data.getDataPath(), 'franka_panda', 'panda.urdf')
    limits = RobotModel.from_file(urdf).limits
    return arm_circle(urdf, 0.5 * (limits.lower + limits.upper), DRIVE_PRESETS[preset], mode)


def test_a_franka_panda_as_pybullet_ships_it_is_compensated_within_the_target():
    """A held-out arm: the targets were set on arm7.

    On it the estimate's split of L + τ moves as the circle goes round.
    """
    assert panda_circle('franka_like', 'measured') <= 1.2 * panda_circle('ideal', 'none')


def test_a_kuka_iiwa_as_pybullet_ships_it_is_compensated_through_its_encoders_rounding():
    """A held-out arm whose ideal arm is within 0.2 µm: UR-like encoders' 1e-5 rad steps.

    Taken at their word, the rounding passed through the joint feedback into the commands: 1.8–
    2.2× the ideal arm on these circles (1.09× on exact encoders). Each joint's offset from the
    virtual trajectory is now carried within what its encoder allows. The ratio still moves with
    the circle's size by the pattern of the rounding: 0.99–1.42× over five from 36 to 44 mm;
    without the aim beyond the lag's sag (:mod:`trajectory_ik.core.loop_compensation`), 1.28–
    1.67×.
    """
    kuka = next(robot for robot in ROBOTS if robot.name == 'kuka_iiwa')
    ratios = [arm_circle(kuka.urdf_path, kuka.start, DRIVE_PRESETS['ur_like'], 'measured',
                         kuka.axes, radius)
              / arm_circle(kuka.urdf_path, kuka.start, DRIVE_PRESETS['ideal'], 'none', kuka.axes,
                           radius)
              for radius in (0.036, 0.04, 0.044)]
    assert max(ratios) <= 1.5, ratios


def test_undone_the_lag_no_longer_cuts_the_circle_short_by_its_sag():
    """A 200 Hz drive with a 20 ms lag, exact encoders, PyBullet's KUKA iiwa.

    The lag undone over held commands, the joint velocity ramps from each period's end value to
    the next, and the joints move by the trapezoid rule of their velocity: a curve is cut short
    by q̈·T²/12, here (v²/r)·T²/12 = 0.52 µm for the hand. Not aimed beyond, the hand ran
    0.68 µm inside the circle on average; aimed beyond, 0.22 µm.
    """
    kuka = next(robot for robot in ROBOTS if robot.name == 'kuka_iiwa')
    period, speed, radius = 0.005, 0.1, 0.04
    drive = dataclasses.replace(DRIVE_PRESETS['ideal'], drive_rate=1.0 / period,
                                velocity_time_constant=0.02)
    reference, actual = arm_circle_lap(kuka.urdf_path, kuka.start, drive, 'measured', kuka.axes,
                                       radius, period)
    outward = reference - np.mean(reference, axis=0)   # the lap is a whole turn
    outward /= np.linalg.norm(outward, axis=1)[:, None]
    inside = -np.mean(np.sum((actual - reference) * outward, axis=1))
    sag = speed ** 2 / radius * period ** 2 / 12.0
    assert inside < 0.5 * sag, (inside, sag)


def test_fixed_values_compensate_as_well_as_measured_ones():
    drive = DRIVE_PRESETS['ur_like']
    fixed = circle('ur_like', 'fixed', loop_delay=drive.command_delay,
                   drive_time_constant=drive.velocity_time_constant)
    assert fixed.controller.compensation.response.estimate is not None   # measured meanwhile
    assert fixed.rms <= 1.5 * circle('ideal', 'none').rms


@pytest.mark.parametrize('preset, factor, period', [
    ('ur_like', 0.5, None), ('ur_like', 3.0, None), ('franka_like', 0.5, None),
    ('franka_like', 3.0, None),
    # A 1 kHz controller ticked by the 500 Hz states closes 2g (all) a tick.
    ('ur_like', 0.5, 0.001), ('ur_like', 3.0, 0.001)])
def test_stable_without_oscillation_from_half_to_three_times_the_presets(preset, factor, period):
    compensated = circle(preset, 'measured', factor, period=period)
    plain = circle(preset, 'none', factor, period=period)
    assert compensated.rms < 0.1 * plain.rms
    # Never worse than uncompensated, not even while it measures (the first lap) ...
    assert compensated.largest <= 1.01 * plain.largest
    # ... and the commands no rougher than the plain controller's: nothing rings.
    assert compensated.roughness <= 1.2 * plain.roughness


def test_a_125_hz_drive_is_measured_within_the_circles_first_lap():
    """A UR CB3's 125 Hz, with ur_like's delays, lag and encoders, the controller at 125 Hz.

    A batch of the fit was 160 commands, 1.28 s at 125 Hz, and an estimate takes two that
    agree: the first came 2.4 s into the circle. A batch is now also full when its commands
    span 0.4 s (what 160 span at 500 Hz): 1.1 s.
    """
    drive = dataclasses.replace(DRIVE_PRESETS['ur_like'], drive_rate=125.0)
    controller = TrackingController(ARM, 1.0 / 125.0, ControllerSettings())
    first = []

    def on_tick(k, t):
        if not controller.seeded:
            controller.tick(t, sim.reading.positions)
            controller.set_trajectory(t + START, TIMES, POSITIONS, linear_velocities=VELOCITIES)
        elif not first and controller.compensation.response.estimate is not None:
            first.append(t - START)
    with ArmSimulation(ARM, initial_positions=READY, drive=drive) as sim:
        run_lockstep(controller, sim, START + 2.0, on_tick=on_tick)
    assert first and first[0] < 1.5, first
    estimate = controller.compensation.response.estimate
    assert estimate.delay + estimate.time_constant == pytest.approx(
        drive.command_delay + drive.velocity_time_constant, rel=0.01)


def test_a_drive_whose_joints_lag_each_by_its_own_time_constant_is_compensated():
    """ur_like with the base's joints slower than the wrist's, on arm7 and PyBullet's KUKA iiwa.

    The fit pooled one τ for the joints whose α is within 2 % of their median, and fed it
    forward on every joint: arm7 with 20 ms at the base and 8 ms at the wrist came out 34× the
    ideal arm. On the KUKA, with lags graded from 15 to 5 ms, the four joints that move on this
    circle lead their commands by 17.0, 15.3, 13.7 and 12.0 ms, none within 2 % of their
    median: no estimate, and the hand trailed by 0.37 mm as uncompensated. Now a joint whose α
    is 10 % or more from the pooled joints' lags by its own τ_j = α_j − L (the delay is the
    loop's, the lag each joint's), measured even where it moves too little to tell L from τ.
    """
    arm7, kuka = (next(robot for robot in ROBOTS if robot.name == name)
                  for name in ('arm7', 'kuka_iiwa'))
    stepped = dataclasses.replace(DRIVE_PRESETS['ur_like'],
                                  velocity_time_constant=(0.02,) * 3 + (0.008,) * 4)
    assert arm_circle(arm7.urdf_path, arm7.start, stepped, 'measured', arm7.axes) <= (
        1.5 * ideal_arm7_circle())
    graded = dataclasses.replace(DRIVE_PRESETS['ur_like'],
                                 velocity_time_constant=tuple(np.linspace(0.015, 0.005, 7)))
    measured, plain = (arm_circle(kuka.urdf_path, kuka.start, graded, mode, kuka.axes)
                       for mode in ('measured', 'none'))
    assert measured < plain / 10.0, (measured, plain)


@functools.lru_cache(maxsize=None)
def ideal_arm7_circle() -> float:
    """:func:`arm_circle` of arm7 on the ideal drive, uncompensated [m]."""
    arm7 = next(robot for robot in ROBOTS if robot.name == 'arm7')
    return arm_circle(arm7.urdf_path, arm7.start, DRIVE_PRESETS['ideal'], 'none', arm7.axes)


def test_fixed_lags_one_per_joint_compensate_as_the_measured_ones():
    """arm7 with 20 ms at the base and 8 ms at the wrist, ``drive_time_constant`` per joint."""
    lags = (0.02,) * 3 + (0.008,) * 4
    drive = dataclasses.replace(DRIVE_PRESETS['ur_like'], velocity_time_constant=lags)
    arm7 = next(robot for robot in ROBOTS if robot.name == 'arm7')
    ideal = ideal_arm7_circle()
    fixed = arm_circle(arm7.urdf_path, arm7.start, drive, 'fixed', arm7.axes,
                       loop_delay=drive.command_delay, drive_time_constant=list(lags))
    one = arm_circle(arm7.urdf_path, arm7.start, drive, 'fixed', arm7.axes,
                     loop_delay=drive.command_delay, drive_time_constant=0.02)
    assert fixed <= 1.5 * ideal < one / 10.0, (fixed, ideal, one)


def test_a_drive_with_delays_and_no_lag_is_compensated():
    compensated, plain = circle('ur_like', 'measured', lag=0.0), circle('ur_like', 'none', lag=0.0)
    assert compensated.estimate.time_constant < 0.5e-3
    assert compensated.rms < 0.05 * plain.rms


def test_a_lag_far_shorter_than_the_period_feeds_nothing_forward():
    """A lag easing out of use passes through τ ≪ Δt: e^{Δt/τ} would overflow there."""
    compensation = LoopCompensation(7, 0.002)
    compensation.lag = 1e-6
    assert compensation.lag_gain() == 0.0
    compensation.lag = 0.002
    assert compensation.lag_gain() == pytest.approx(1.0 / (math.e - 1.0))


@pytest.mark.parametrize('intervals_ms, planned_ms', [
    ((1.0,), 1.0),            # its own rate
    ((2.0,), 2.0),            # ticked by a 500 Hz drive's states
    ((1.0, 2.0, 2.0, 2.0), 2.0),   # on a /clock, most ticks a period late
    ((3.3,), 3.3),            # a 300 Hz drive
    ((0.5,), 0.5),            # ticked faster than its rate
    (None, 1.0),              # a busy machine's timer: 0.9–1.35 ms, a median of about 1.12
])
def test_a_command_is_planned_for_the_time_between_ticks_and_jitter_is_not_a_rate(
        intervals_ms, planned_ms):
    compensation = LoopCompensation(7, 0.001)
    rng = np.random.default_rng(3)
    t = 0.0
    for k in range(400):   # two batches of the response's fit
        compensation.response.sent(t, np.zeros(7))
        t += (rng.uniform(0.9e-3, 1.35e-3) if intervals_ms is None
              else intervals_ms[k % len(intervals_ms)] * 1e-3)
    assert compensation.response.tick_period is not None
    if intervals_ms is None:
        assert compensation.response.tick_period > 1.1e-3   # what was planned for before
    assert compensation.held_for() == pytest.approx(planned_ms * 1e-3, rel=1e-9)
