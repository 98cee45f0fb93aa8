"""make bench section ``drives``: the circle on arms that answer late and softly.

Each of arm_sim's drive presets (``ideal``, ``ur_like``, ``franka_like``:
:mod:`trajectory_ik.sim.drive_model`), with the controller's latency compensation measured and
off, the controller at the drive's rate, the hand drawing two laps of a 4 cm circle at 0.1 m/s
and judged on the second (the first is where the loop is measured):

* in lock-step (the simulator and the controller in one process, exact): the hand's RMS from
  the reference, and its ratio to the ideal arm's (the targets: ur_like within 1.5×,
  franka_like within 1.2×, compensated);
* in real time (both nodes as processes, arm_sim paced by the wall clock, the controller on
  its /clock): the same figures, judged from arm_sim's true hand pose
  (``~/end_effector_pose``, stamped in simulated time) against the controller's
  ``~/reference_pose`` at the same instants; the ideal arm in the same run is the floor, since
  a busy 2-core machine is late itself;
* on the corpus arms the targets were not set on (:data:`HELD_OUT`), in lock-step, each
  preset compensated: the ratio to the ideal arm at 1 kHz, and to the ideal arm at the
  preset's own rate (a UR's drive takes a command every 2 ms, and a velocity held for 2 ms
  strays from a curve by itself).

The measured delay and lag are reported beside them. Alone:
``.venv/bin/python bench/run_all.py --only drives``.
"""
from __future__ import annotations

from dataclasses import replace
import time

import numpy as np

from lockstep_harness import run_lockstep
from robot_corpus import ROBOTS
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import DRIVE_PRESETS

ARM = 'arm7'
#: The corpus arms the drives are also measured on (arm7 is where the targets were set).
HELD_OUT = ('kuka_iiwa', 'franka_panda', 'xarm6', 'planar3')
MODES = ('measured', 'none')
TARGETS = {'ur_like': 1.5, 'franka_like': 1.2}
START_S = 0.5


#: ik_controller's default control_rate [Hz].
DEFAULT_RATE = 1000.0


def control_rate(preset: str) -> float:
    """The controller's rate on a drive: the drive's own (1 kHz for the ideal arm)."""
    return DRIVE_PRESETS[preset].drive_rate or DEFAULT_RATE


def circle(model: RobotModel, turns: int, start=None, axes=None):
    """The 4 cm circle at 0.1 m/s from the hand at ``start`` (arm7's ready pose)."""
    start = bundled.ready_pose(ARM, model.dof) if start is None else np.asarray(start)
    hand = model.forward_kinematics(start).translation
    return paths.circle(hand, radius=0.04, speed=0.1, turns=turns,
                        **({} if axes is None else {'axes': axes}))


def lockstep_run(model, preset: str, mode: str, turns: int, *, start=None, axes=None,
                 drive=None, rate=None) -> dict:
    """One lock-step run: the last lap's RMS [m], and what the controller measured.

    ``drive`` (a DriveSettings) and ``rate`` [Hz] replace the preset's, ``start`` and ``axes``
    arm7's ready pose and the circle's plane.
    """
    times, positions, velocities = circle(model, turns, start, axes)
    controller = TrackingController(model, 1.0 / (rate or control_rate(preset)),
                                    ControllerSettings(latency_compensation=mode))
    ready = bundled.ready_pose(ARM, model.dof) if start is None else start
    with ArmSimulation(model, initial_positions=ready,
                       drive=drive or DRIVE_PRESETS[preset]) as sim:
        def on_tick(k, t):
            if not controller.seeded:
                controller.tick(t, sim.reading.positions)
                controller.set_trajectory(t + START_S, times, positions,
                                          linear_velocities=velocities)
        record = run_lockstep(controller, sim, START_S + times[-1] + 0.5, on_tick=on_tick)
    last = (record.times > START_S + times[-1] * (1 - 1 / turns)) & (
        record.times < START_S + times[-1])
    estimate = controller.compensation.response.estimate
    return {'rms_m': float(np.sqrt(np.mean(record.errors[last] ** 2))),
            'measured_delay_ms': None if estimate is None else 1e3 * estimate.delay,
            'measured_lag_ms': None if estimate is None else 1e3 * estimate.time_constant}


def held_out_runs(turns: int) -> dict:
    """Each preset, compensated, on the corpus arms arm7 was not tuned on, in lock-step.

    Per robot: the RMS [m] on the ideal arm (1 kHz), on the ideal arm at each preset's own
    rate, and on each preset compensated, with the ratios to both ideal arms.
    """
    out = {}
    for robot in ROBOTS:
        if robot.name not in HELD_OUT:
            continue
        model = RobotModel.from_file(robot.urdf_path)
        shape = {'start': robot.start, 'axes': robot.axes}
        ideal = lockstep_run(model, 'ideal', 'none', turns, **shape)['rms_m']
        runs = {'ideal_rms_m': ideal}
        for preset in ('ur_like', 'franka_like'):
            rate = control_rate(preset)
            same_rate = lockstep_run(model, 'ideal', 'none', turns, rate=rate, drive=replace(
                DRIVE_PRESETS['ideal'], drive_rate=DRIVE_PRESETS[preset].drive_rate),
                **shape)['rms_m']
            run = lockstep_run(model, preset, 'measured', turns, **shape)
            run.update(vs_ideal=run['rms_m'] / ideal, vs_same_rate=run['rms_m'] / same_rate,
                       same_rate_rms_m=same_rate)
            if rate != DEFAULT_RATE:   # also the controller at its default, ticked by the states
                fast = lockstep_run(model, preset, 'measured', turns, rate=DEFAULT_RATE, **shape)
                run.update(default_rate_rms_m=fast['rms_m'],
                           default_rate_vs_ideal=fast['rms_m'] / ideal)
            runs[preset] = run
        out[robot.name] = runs
    return out


def real_time_run(bench, model, preset: str, mode: str, turns: int, domain: int,
                  log_dir: str) -> dict:
    """One real-time run of both nodes as processes.

    Returns the last lap's RMS [m] and the figures the controller reports on /diagnostics.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from trajectory_ik.ros.conversions import time_to_seconds
    rate = control_rate(preset)
    processes = [
        bench.start_process(bench.node_command('arm_sim', f'drive_preset:={preset}'), domain,
                            log_dir, f'arm_sim_{preset}_{mode}'),
        bench.start_process(bench.node_command(
            'ik_controller', 'use_sim_time:=true', f'control_rate:={rate}',
            f'reference_rate:={rate}', f'latency_compensation:={mode}'), domain, log_dir,
            f'ik_controller_{preset}_{mode}')]
    reference, actual, health = [], [], []
    try:
        with bench.ros_context(domain, 'events') as (_, node, executor):
            def keep(into):
                def on_pose(msg):
                    p = msg.pose.position
                    into.append((time_to_seconds(msg.header.stamp), p.x, p.y, p.z))
                return on_pose

            def on_diagnostics(msg):
                health.extend({kv.key: kv.value for kv in status.values}
                              for status in msg.status if status.name.startswith('ik_'))
            node.create_subscription(PoseStamped, '/ik_controller/reference_pose',
                                     keep(reference), 1000)
            node.create_subscription(PoseStamped, '/arm_sim/end_effector_pose', keep(actual),
                                     1000)
            node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
            publisher = node.create_publisher(MultiDOFJointTrajectory,
                                              '/ik_controller/trajectory', bench.reliable())
            if not bench.spin_until(executor, lambda: len(reference) > 50 and actual
                                    and publisher.get_subscription_count() > 0, 60.0):
                raise RuntimeError(f'{preset}/{mode}: the loop did not start')
            times, positions, velocities = circle(model, turns)
            sent_at = actual[-1][0]
            publisher.publish(bench.trajectory_message(times, positions, velocities))
            deadline = time.monotonic() + 10.0 * times[-1] + 30.0
            bench.spin_until(executor, lambda: actual[-1][0] > sent_at + times[-1] + 0.3,
                             deadline - time.monotonic())
            count = len(health)
            bench.spin_until(executor, lambda: len(health) > count, 3.0)
    finally:
        bench.stop_processes(processes)
    reference, actual = np.array(reference), np.array(actual)
    begin = reference[np.argmax(np.linalg.norm(np.diff(reference[:, 1:], axis=0), axis=1)
                                > 1e-9), 0]   # the reference starts to move
    last = (actual[:, 0] > begin + times[-1] * (1 - 1 / turns)) & (
        actual[:, 0] < begin + times[-1])
    order = np.argsort(reference[:, 0])
    wanted = np.stack([np.interp(actual[last, 0], reference[order, 0], reference[order, k])
                       for k in (1, 2, 3)], axis=1)
    errors = np.linalg.norm(actual[last, 1:] - wanted, axis=1)
    figures = health[-1] if health else {}

    def number(key):
        value = figures.get(key, '')
        return float(value) if value else None
    return {'rms_m': float(np.sqrt(np.mean(errors ** 2))), 'samples': int(last.sum()),
            'measured_delay_ms': number('measured_delay_ms'),
            'measured_lag_ms': number('measured_lag_ms'),
            'command_period_p99_ms': number('command_period_p99_ms'),
            'missed_periods_last_s': number('missed_periods_last_s')}


def bench_drives(bench, quick: bool, log_dir: str) -> dict:
    model = RobotModel.from_file(bundled.urdf_path(ARM))
    turns = 1 if quick else 2
    out = {'lockstep': {}, 'real_time': {}}
    for preset in DRIVE_PRESETS:
        for mode in MODES:
            out['lockstep'][f'{preset}/{mode}'] = lockstep_run(model, preset, mode, turns)
    real_time = [('ur_like', 'measured')] if quick else [
        (preset, mode) for preset in DRIVE_PRESETS for mode in MODES]
    for k, (preset, mode) in enumerate(real_time):
        out['real_time'][f'{preset}/{mode}'] = real_time_run(
            bench, model, preset, mode, turns, bench.domain_id(60 + k), log_dir)
    for kind in ('lockstep', 'real_time'):
        floor = out[kind].get('ideal/none', {}).get('rms_m')
        for run in out[kind].values():
            run['vs_ideal'] = run['rms_m'] / floor if floor else None
    if not quick:
        out['held_out'] = held_out_runs(turns)
    return out


def table_rows(bench, results: dict, add) -> None:
    """The section's rows in make bench's table (``add(item, figure, value, ...)``)."""
    for kind in ('lockstep', 'real_time'):
        for name, run in results.get(kind, {}).items():
            preset = name.split('/')[0]
            target = TARGETS.get(preset) if name.endswith('/measured') else None
            delay, lag = run.get('measured_delay_ms'), run.get('measured_lag_ms')
            measured = (f'; measured L {delay:.2f} ms, τ {lag:.2f} ms' if delay is not None
                        else '')
            add(f'14. drives, {kind.replace("_", " ")}: {name}',
                'RMS mm, 2nd lap of a 4 cm circle', f"{1e3 * run['rms_m']:.4f}",
                f"{bench.fmt(run.get('vs_ideal'))}× the ideal arm{measured}",
                f'≤ {target}× ideal' if target and kind == 'lockstep' else '')
    for robot, runs in results.get('held_out', {}).items():
        for preset in ('ur_like', 'franka_like'):
            run = runs[preset]
            add(f'14. drives, lock-step, held-out arm {robot}: {preset}/measured',
                'RMS mm, 2nd lap of a 4 cm circle', bench.fmt(1e3 * run['rms_m']),
                f"{bench.fmt(run['vs_ideal'])}× the ideal arm at 1 kHz "
                f"({bench.fmt(1e3 * runs['ideal_rms_m'])} mm), {bench.fmt(run['vs_same_rate'])}× "
                f"at the preset's rate ({bench.fmt(1e3 * run['same_rate_rms_m'])} mm)",
                f'≤ {TARGETS[preset]}× ideal')
            if 'default_rate_rms_m' in run:
                add(f'14. drives, lock-step, held-out arm {robot}: {preset}/measured, '
                    f'controller at {DEFAULT_RATE:.0f} Hz', 'RMS mm, 2nd lap of a 4 cm circle',
                    bench.fmt(1e3 * run['default_rate_rms_m']),
                    f"{bench.fmt(run['default_rate_vs_ideal'])}× the ideal arm at 1 kHz",
                    f'≤ {TARGETS[preset]}× ideal')
