"""``make bench``: every benchmark of the performance issue, side by side with its baseline.

    python bench/run_all.py [--quick] [--output DIR] [--only SECTION ...]

Sections (each measured in this one run, next to the baseline it is compared with):

1. ``ik_step``: one IK step on the 7-DOF arm, position-only (3D) and 6D: ours vs. the plain
   NumPy SVD implementation of the note's formulas (``differential_ik.reference_step``, the
   baseline) vs. pink (frame task + posture task, ``solve_ik``) vs. PyBullet's own
   ``calculateInverseKinematics`` (one iteration, a peer); and ours from θ and the target pose
   (``StepToward``: forward kinematics, the Jacobian and the step, what PyBullet's call
   includes) beside PyBullet. The same against the baseline with the arm straight (a
   singularity, where an arm held out of reach stays and the fast path refuses: ours is then
   the SVD form compiled). Plus a check that ours gives the baseline's results.
2. ``controller_tick``: the controller tick (``TrackingController.tick``) and the node tick
   (everything the timer callback does, messages included), and the sustained rate at
   ``control_rate: 1000`` — in-process on the node's own timer, and as real processes
   (``ik_controller`` and ``arm_sim``): achieved rate, tick time median/p99, missed periods;
   next to a bare rclpy 1 kHz timer on the same executor.
3. ``latency``: a ``/joint_states`` message in to the command that uses it out, across
   processes (``ik_controller`` in lock-step, so it answers each state), against the bare rclpy
   ping-pong floor (``echo_node.py``) in the same run.
4. ``closed_loop``: controller and PyBullet in-process, lock-step, velocity mode, at 1 kHz:
   simulated seconds per wall second.
5. ``accuracy``: RMS and max hand error for a circle, a figure-eight and a square at three
   speeds: default settings vs. the note's literal form vs. no pullback.
6. ``startup``: from process start to the first command (``footprint.py``).
7. ``view``: section 2's 1 kHz processes alone, with ``arm_view`` serving a client beside
   them, and with the recorder beside them, in interleaved rounds (``view_load.py``).
8. ``collision``: the controller tick with collision avoidance on (self-collision and ten
   obstacles, some within the influence distance, the hand sliding over one) against the same
   tick with it off, in alternating blocks; the distance queries' cost per tick beside it
   (``collision_bench.py``).
9. ``memory``: the controller's resident memory after import and in a soak-like run, beside
   rclpy's and Pinocchio's own (``footprint.py``).
10. ``big_robot``: the 7-DOF arm alone vs. inside a generated 100-joint robot: model loading
    and the controller tick (``big_robot.py``).
11. ``pliant_real_time``: pliant tracking against the stiff servos, both nodes as processes at
    1 kHz on their own clocks, a 4 cm circle in 4 s, in turn (``pliant_real_time.py``).
12. ``rate_ratio``: ``ik_controller`` as a process at 1 kHz with collision avoidance on
    (self-collision and ten obstacles from a parameter file) and off, against a bare rclpy 1 kHz
    timer process (``bare_timer_node.py``) in interleaved rounds, ``arm_sim`` running
    throughout: the received command rate and p99 command interval over the bare timer's
    (``rate_ratio.py``).
13. ``corpus``: every robot of ``bench/robot_corpus.py`` (the arms of ``pybullet_data`` as
    shipped, and the bundled ones), one row each: model load and collision-model build
    in-process; ``arm_sim``'s and ``ik_controller``'s start-up as processes (to the first
    joint state, the first command and the collision model ready); the controller tick with
    self-collision avoidance on and off; the rate and p99 ratios to the bare timer with it on
    and off (section 12's rounds, short); the lock-step hand RMS and max error on a 4 cm
    circle (``corpus_bench.py``). Its per-robot table follows the main one.

Sections run in :data:`RUN_ORDER` (the long runs of 1 kHz processes last). Timings are medians
over interleaved rounds (the machine is shared and noisy), and every ratio
is the median of per-round ratios. ``--quick`` runs everything on tiny sizes (the smoke test
uses it); its numbers mean nothing. Output: ``DIR/results.json``, ``DIR/results.md`` (the table
printed at the end) and ``DIR/*.png``.

Every ROS process started here gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a domain of
its own (from ``ROS_DOMAIN_ID``, else the process id).
"""
from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from typing import Dict

import domain_coordinator
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
if ROOT not in sys.path:
    sys.path.insert(1, ROOT)

import big_robot  # noqa: E402  (bench/, on the path above)
from collision_bench import bench_collision  # noqa: E402
import corpus_bench  # noqa: E402
import drive_bench  # noqa: E402
import footprint  # noqa: E402
import pliant_real_time  # noqa: E402
import rate_ratio  # noqa: E402
import view_load  # noqa: E402

from trajectory_ik.core import bundled_robots as bundled  # noqa: E402
from trajectory_ik.core import differential_ik  # noqa: E402
from trajectory_ik.core import IKSettings  # noqa: E402
from trajectory_ik.core import solve_step  # noqa: E402
from trajectory_ik.core import StepToward  # noqa: E402
from trajectory_ik.core import RobotModel  # noqa: E402
from trajectory_ik.demo import example_paths as paths  # noqa: E402
from trajectory_ik.demo.controller_client import trajectory_message  # noqa: E402
from trajectory_ik.demo.run import stop_nodes  # noqa: E402

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
BASE_DOMAIN = int(os.environ.get('ROS_DOMAIN_ID', str(100 + os.getpid() % 90)))
SECTIONS = ('ik_step', 'controller_tick', 'latency', 'closed_loop', 'accuracy', 'startup',
            'view', 'collision', 'memory', 'big_robot', 'pliant_real_time', 'drives',
            'rate_ratio', 'corpus')
# The order they run in: the short, timing-sensitive ones first, the 60 s sustained rate last.
# On this shared VM, a minute or more of both cores busy slowed what ran after it by up to 1.5×
# (the closed loop: 7.5× real time after it, 10–11× before it, in the same session).
# rate_ratio (three and a half minutes of 1 kHz processes) comes after them all: its figures
# are ratios to a floor measured in its own rounds, so what ran before it matters less to it.
# corpus (about seven minutes, mostly 1 kHz processes, its ratios from its own rounds too) last.
RUN_ORDER = ('ik_step', 'big_robot', 'collision', 'closed_loop', 'latency', 'accuracy',
             'startup', 'memory', 'pliant_real_time', 'drives',
             'controller_tick', 'view', 'rate_ratio', 'corpus')
COMMAND_TOPIC = '/forward_velocity_controller/commands'
ARM = 'arm7'
# This module, as the section modules (footprint.py, big_robot.py) take it for its helpers.
HARNESS = sys.modules[__name__]


#: The domains this run holds, by section, reserved until the run ends.
_DOMAINS: Dict[int, int] = {}
_HELD_DOMAINS = contextlib.ExitStack()


def domain_id(section: int) -> int:
    """A ROS domain for one section of this run, away from the others.

    One of 101–200 (the tests reserve 1–100 for themselves), reserved machine-wide as the tests'
    are (domain_coordinator binds a port per id) while the run lasts: a test, or another run
    beside it (``make test`` runs two halves of the smoke run at once), never shares it.
    """
    if section not in _DOMAINS:
        candidates = itertools.count(BASE_DOMAIN + 7 * section)
        _DOMAINS[section] = _HELD_DOMAINS.enter_context(
            domain_coordinator.domain_id(lambda: 101 + next(candidates) % 100))
    return _DOMAINS[section]


# -- statistics -----------------------------------------------------------------------------------

def summary(values, scale: float = 1.0) -> dict:
    """Median, p99 and friends of ``values`` times ``scale``."""
    a = np.asarray(values, dtype=float) * scale
    if a.size == 0:
        return {'n': 0, 'median': math.nan, 'p99': math.nan, 'mean': math.nan,
                'min': math.nan, 'max': math.nan}
    return {'n': int(a.size), 'median': float(np.median(a)),
            'p90': float(np.percentile(a, 90)), 'p99': float(np.percentile(a, 99)),
            'mean': float(np.mean(a)), 'min': float(np.min(a)), 'max': float(np.max(a))}


def interleaved(candidates: dict, rounds: int, calls: int) -> dict:
    """Per-call times [µs] of each candidate, per round, the candidates taking turns.

    Each candidate is ``f(i)`` for call number ``i``; a round times ``calls`` calls of each, in
    an order that rotates from round to round.
    """
    names = list(candidates)
    times = {name: [] for name in names}
    for name in names:   # warm up (caches, lazy imports, first-call costs)
        for i in range(min(calls, 20)):
            candidates[name](i)
    clock = time.perf_counter
    for k in range(rounds):
        for name in names[k % len(names):] + names[:k % len(names)]:
            f = candidates[name]
            started = clock()
            for i in range(calls):
                f(i)
            times[name].append((clock() - started) / calls * 1e6)
    return times


def paired_ratio(numerator, denominator) -> float:
    """Median over rounds of numerator/denominator (both measured in the same round)."""
    return float(np.median(np.asarray(numerator) / np.asarray(denominator)))


# -- processes ------------------------------------------------------------------------------------

def ros_env(domain: int) -> dict:
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


def start_process(command: list, domain: int, log_dir: str, name: str) -> subprocess.Popen:
    """Start one process of ours in ``domain``, its output to ``log_dir/name.log``."""
    log = open(os.path.join(log_dir, name + '.log'), 'w')
    process = subprocess.Popen(command, env=ros_env(domain), stdout=log,
                               stderr=subprocess.STDOUT, cwd=ROOT)
    process.log = log
    return process


def node_command(module: str, *params: str) -> list:
    """``python -m trajectory_ik.<module> --ros-args -p ...``."""
    command = [sys.executable, '-m', f'trajectory_ik.ros.{module}']
    if params:
        command += ['--ros-args'] + [arg for p in params for arg in ('-p', p)]
    return command


def stop_processes(processes) -> list:
    """SIGINT our processes (the nodes exit cleanly on it), then wait; kill what hangs."""
    codes = stop_nodes(processes)
    for process in processes:
        process.log.close()
    return codes


@contextlib.contextmanager
def ros_context(domain: int, kind: str = 'single'):
    """An rclpy context of this process in ``domain``, a node on it and an executor."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('bench', context=context)
    executor = make_executor(kind, context)
    executor.add_node(node)
    try:
        yield context, node, executor
    finally:
        for other in list(executor.get_nodes()):
            executor.remove_node(other)
            other.destroy_node()
        executor.shutdown()
        context.try_shutdown()


def spin_until(executor, condition, timeout: float, step: float = 0.005) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=step)
    return True


def reliable():
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def ready_hand(model) -> np.ndarray:
    return model.forward_kinematics(bundled.ready_pose(model.robot_name, model.dof)).translation


# -- 1. the IK step -------------------------------------------------------------------------------

def bench_ik_step(model, quick: bool) -> dict:
    import pinocchio as pin
    import pybullet as pb
    rng = np.random.default_rng(1)
    ready = bundled.ready_pose(model.robot_name, model.dof)
    pool_size = 16
    poses = [ready + rng.uniform(-0.3, 0.3, model.dof) for _ in range(pool_size)]
    jacobians = [model.jacobian(q) for q in poses]
    hands = [model.forward_kinematics(q) for q in poses]
    weights = np.array([1.0, 1.0, 1.2, 1.0, 1.5, 1.5, 2.0])[:model.dof]
    settings = IKSettings(epsilon=0.02, joint_weights=weights, rest_pose=ready,
                          pullback_gain=1.0)
    lower, upper = model.limits.lower, model.limits.upper
    dt = 0.001
    steps6 = [np.r_[rng.normal(size=3) * 2e-4, rng.normal(size=3) * 1e-3]
              for _ in range(pool_size)]

    # pink: a frame task and a posture task, on its own Configuration (Jacobians precomputed).
    try:
        import pink
        from pink.tasks import FrameTask
        from pink.tasks import PostureTask
        import qpsolvers
        pink_solver = 'quadprog' if 'quadprog' in qpsolvers.available_solvers else (
            qpsolvers.available_solvers[0])
    except (ImportError, IndexError):   # bench-only dependencies: bench/requirements.txt
        pink = None
        pink_solver = None
    configurations = [] if pink is None else [
        pink.Configuration(model.model, model.model.createData(), q) for q in poses]
    if pink is not None:
        posture = PostureTask(cost=1e-3)
        posture.set_target(ready)
    frame_tasks = {}
    for rows, orientation_cost in ((3, 0.0), (6, 1.0)):
        if pink is None:
            break
        tasks = []
        for i in range(pool_size):
            task = FrameTask(model.tip_frame, position_cost=1.0,
                             orientation_cost=orientation_cost)
            target = hands[i].copy()
            target.translation = target.translation + steps6[i][:3]
            if rows == 6:
                target.rotation = pin.exp3(steps6[i][3:]) @ target.rotation
            task.set_target(target)
            tasks.append(task)
        frame_tasks[rows] = tasks

    # PyBullet: its C++ IK, one iteration, from the pose it is at.
    client = pb.connect(pb.DIRECT)
    body = pb.loadURDF(bundled.urdf_path(model.robot_name), useFixedBase=True,
                       physicsClientId=client)
    link = next(i for i in range(pb.getNumJoints(body, physicsClientId=client))
                if pb.getJointInfo(body, i, physicsClientId=client)[12].decode()
                == model.tip_frame)
    movable = [i for i in range(pb.getNumJoints(body, physicsClientId=client))
               if pb.getJointInfo(body, i, physicsClientId=client)[2] != pb.JOINT_FIXED]
    for index, value in zip(movable, ready):
        pb.resetJointState(body, index, float(value), physicsClientId=client)
    bullet_targets = [(tuple(hands[i].translation + steps6[i][:3]),
                       tuple(pin.Quaternion(pin.exp3(steps6[i][3:]) @ hands[i].rotation)
                             .coeffs())) for i in range(pool_size)]
    # The same targets for ours from θ: position and rotation matrix.
    targets = [(hands[i].translation + steps6[i][:3], pin.exp3(steps6[i][3:]) @ hands[i].rotation)
               for i in range(pool_size)]

    def ours(rows):
        def f(i):
            return solve_step(jacobians[i % pool_size][:rows], steps6[i % pool_size][:rows],
                              poses[i % pool_size], dt, settings, lower=lower, upper=upper)
        return f

    def baseline(rows):
        def f(i):
            return differential_ik.reference_step(
                jacobians[i % pool_size][:rows], steps6[i % pool_size][:rows],
                poses[i % pool_size], dt, settings, lower=lower, upper=upper)
        return f

    toward = StepToward(model, dt, settings, lower=lower, upper=upper)

    def ours_from_q(rows):
        def f(i):
            position, rotation = targets[i % pool_size]
            return toward(poses[i % pool_size], position, rotation if rows == 6 else None)
        return f

    def pink_step(rows):
        tasks = frame_tasks[rows]

        def f(i):
            return pink.solve_ik(configurations[i % pool_size], [tasks[i % pool_size], posture],
                                 dt, solver=pink_solver)
        return f

    def bullet(rows):
        def f(i):
            position, orientation = bullet_targets[i % pool_size]
            if rows == 3:
                return pb.calculateInverseKinematics(body, link, position, maxNumIterations=1,
                                                     physicsClientId=client)
            return pb.calculateInverseKinematics(body, link, position, orientation,
                                                 maxNumIterations=1, physicsClientId=client)
        return f

    rounds, calls = (3, 16) if quick else (60, 160)
    result = {'arm': model.robot_name, 'dof': model.dof,
              'pink_solver': pink_solver or 'pink not installed (bench/requirements.txt)',
              'settings': 'epsilon 0.02 (constant), joint weights ' + str(weights.tolist())
              + ', pullback gain 1/s, joint limits; PyBullet and pink from the same poses',
              'units': 'µs per call'}
    for rows in (3, 6):
        candidates = {'ours': ours(rows), 'baseline_numpy_svd': baseline(rows),
                      'pybullet_cpp': bullet(rows), 'ours_with_jacobian': ours_from_q(rows)}
        if pink is not None:
            candidates['pink'] = pink_step(rows)
        times = interleaved(candidates, rounds, calls)
        entry = {name: summary(t) for name, t in times.items()}
        entry['ratios'] = {
            'baseline_over_ours': paired_ratio(times['baseline_numpy_svd'], times['ours']),
            'pybullet_over_ours': paired_ratio(times['pybullet_cpp'], times['ours']),
            'pybullet_over_ours_with_jacobian': paired_ratio(times['pybullet_cpp'],
                                                             times['ours_with_jacobian']),
            'ours_with_jacobian_over_pybullet': paired_ratio(times['ours_with_jacobian'],
                                                             times['pybullet_cpp'])}
        if pink is not None:
            entry['ratios']['pink_over_ours'] = paired_ratio(times['pink'], times['ours'])
        result[f'{rows}d'] = entry
    pb.disconnect(client)
    result['stretched'] = stretched_step(model, weights, ready, rounds, calls)
    result['identity'] = identity_check(model, 100 if quick else 3000)
    return result


def stretched_step(model, weights, ready, rounds: int, calls: int) -> dict:
    """The step at a singularity (the arm straight, as held out of reach), where the fast path
    refuses: ours (the SVD form, compiled) against the same in NumPy [µs per call]."""
    stretched = np.full(model.dof, 1e-4)   # arm7 at zero stands straight up
    jacobian = model.jacobian(stretched)
    # ε as a reference out of reach raises it (TrackingController._far_damping).
    settings = IKSettings(epsilon=0.1, joint_weights=weights, rest_pose=ready,
                          pullback_gain=1.0)
    lower, upper = model.limits.lower, model.limits.upper
    step = np.r_[1.5e-3, 0.0, 0.0, 0.0, 1e-3, 0.0]
    out = {'settings': 'epsilon 0.1, joint weights, pullback, limits; joints all at 1e-4 rad'}
    for rows in (3, 6):
        args = (jacobian[:rows], step[:rows], stretched, 0.001, settings)
        times = interleaved({
            'ours': lambda i: solve_step(*args, lower=lower, upper=upper),
            'baseline_numpy_svd': lambda i: differential_ik.reference_step(
                *args, lower=lower, upper=upper)}, rounds, calls)
        ours = solve_step(*args, lower=lower, upper=upper).delta_theta
        baseline = differential_ik.reference_step(*args, lower=lower, upper=upper).delta_theta
        out[f'{rows}d'] = {name: summary(t) for name, t in times.items()}
        out[f'{rows}d']['baseline_over_ours'] = paired_ratio(times['baseline_numpy_svd'],
                                                             times['ours'])
        out[f'{rows}d']['max_relative_difference'] = float(
            np.max(np.abs(ours - baseline)) / np.max(np.abs(baseline)))
    return out


def identity_check(model, count: int) -> dict:
    """Ours against the plain SVD implementation on random poses and settings."""
    rng = np.random.default_rng(7)
    low = np.maximum(model.limits.lower, -2.8)
    high = np.minimum(model.limits.upper, 2.8)
    modes = list(differential_ik.DampingMode)
    out = {}
    fallback = []
    reference = differential_ik.reference_step

    def counting(*args, **kwargs):   # solve_step falls back to the reference form through this
        fallback.append(1)
        return reference(*args, **kwargs)
    differential_ik.reference_step = counting
    try:
        for rows in (3, 6):
            errors, others = [], []
            fallback.clear()
            for trial in range(count):
                q = rng.uniform(low, high)
                jacobian = model.jacobian(q)[:rows]
                delta_r = rng.normal(size=rows) * 1e-3
                settings = IKSettings(
                    epsilon=float(rng.choice([0.0, 0.02, 0.3])), damping=modes[trial % 3],
                    damping_threshold=float(rng.choice([0.01, 0.1])),
                    joint_weights=rng.uniform(0.5, 2.0, model.dof) if trial % 2 else None,
                    rest_pose=rng.uniform(low, high), pullback_gain=float(
                        rng.choice([0.0, 1.0, 10.0])))
                step = solve_step(jacobian, delta_r, q, 0.001, settings,
                                  lower=model.limits.lower, upper=model.limits.upper)
                expected = reference(jacobian, delta_r, q, 0.001, settings,
                                     lower=model.limits.lower, upper=model.limits.upper)
                delta, sigma, w = (expected.delta_theta, expected.smallest_singular_value,
                                   expected.manipulability)
                errors.append(float(np.max(np.abs(step.delta_theta - delta))
                                    / max(np.max(np.abs(delta)), 1e-300)))
                others.append(max(abs(step.damping - expected.damping),
                                  abs(step.smallest_singular_value - sigma) / max(sigma, 1e-300),
                                  abs(step.manipulability - w) / max(w, 1e-300),
                                  0.0 if step.locked_joints == expected.locked_joints
                                  else math.inf))
            out[f'{rows}d'] = {
                'poses': count, 'max_relative_difference': float(np.max(errors)),
                'median_relative_difference': float(np.median(errors)),
                'p99_relative_difference': float(np.percentile(errors, 99)),
                'max_other_difference': float(np.max(others)),
                'fast_path_fraction': 1.0 - len(fallback) / count}
    finally:
        differential_ik.reference_step = reference
    return out


# -- 2. the controller tick and the sustained rate ------------------------------------------------

def bench_controller_tick(model, quick: bool, log_dir: str) -> dict:
    result = {'controller_tick_us': controller_tick(model, 300 if quick else 20000)}
    duration = 0.5 if quick else 60.0
    short = 0.3 if quick else 10.0
    result['control_rate_hz'] = 1000.0
    result['duration_s'] = duration
    result['bare_timer'] = {name: bare_timer(domain_id(20), short, name)
                            for name in ('single', 'events')}
    # One simulator (paced to the wall clock at 1 kHz) for the whole section.
    domain = domain_id(21)
    sim = start_process(node_command('arm_sim'), domain, log_dir, 'arm_sim_tick')
    try:
        result['node_in_process'] = node_in_process(model, domain, duration, 'single')
        result['node_in_process_events_executor'] = node_in_process(model, domain, short,
                                                                    'events')
        # The same without collision avoidance (on by default), as the node was before it.
        result['node_in_process_events_executor_no_avoidance'] = node_in_process(
            model, domain, short, 'events', collision_avoidance=False)
        result['processes'] = node_processes(model, domain, duration, log_dir)
    finally:
        result['arm_sim_exit_code'] = stop_processes([sim])[0]
    return result


def controller_tick(model, ticks: int) -> dict:
    """TrackingController.tick on a circle, no ROS: what the IK side of a tick costs [µs]."""
    from trajectory_ik.core import ControllerSettings
    from trajectory_ik.core import TrackingController
    q = bundled.ready_pose(model.robot_name, model.dof)
    controller = TrackingController(model, 0.001, ControllerSettings())
    controller.tick(0.0, q)
    times, positions, velocities = paths.circle(ready_hand(model), radius=0.1, speed=0.2,
                                                turns=max(1.0, ticks / 3000.0))
    controller.set_trajectory(0.001, times, positions, linear_velocities=velocities)
    durations = np.empty(ticks)
    clock = time.perf_counter
    t = 0.001
    for k in range(ticks):
        started = clock()
        result = controller.tick(t, q)
        durations[k] = clock() - started
        q = q + result.command * 0.001
        t += 0.001
    return summary(durations, 1e6)


def make_executor(kind: str, context):
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def timer_statistics(starts, durations, period: float, elapsed: float) -> dict:
    starts = np.asarray(starts)
    intervals = np.diff(starts) if starts.size > 1 else np.zeros(0)
    late = intervals / period
    missed = int(np.sum(np.maximum(np.round(late[late > 1.5]) - 1, 0)))
    expected = elapsed / period
    return {'achieved_rate_hz': float(starts.size / elapsed) if elapsed > 0 else math.nan,
            'callbacks': int(starts.size), 'expected_callbacks': float(expected),
            'missed_periods': missed,
            'missed_fraction': float(missed / expected) if expected else math.nan,
            'interval_ms': summary(intervals, 1e3),
            'tick_ms': summary(durations, 1e3)}


def spin_timed(executor, duration: float) -> float:
    """Spin for ``duration`` [s] as the nodes' ``main()`` does (node_main.py); the time taken."""
    from rclpy.task import Future
    never = Future()
    started = time.monotonic()
    while (left := duration - (time.monotonic() - started)) > 0.0:
        executor.spin_until_future_complete(never, timeout_sec=min(left, 0.1))
    return time.monotonic() - started


def bare_timer(domain: int, duration: float, kind: str) -> dict:
    """A 1 kHz timer with an empty callback: what the executor itself reaches."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('bare_timer', context=context)
    starts, durations = [], []
    clock = time.perf_counter

    def callback():
        started = clock()
        starts.append(started)
        durations.append(clock() - started)
    node.create_timer(0.001, callback)
    executor = make_executor(kind, context)
    executor.add_node(node)
    try:
        elapsed = spin_timed(executor, duration)
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        context.try_shutdown()
    return timer_statistics(starts, durations, 0.001, elapsed)


def circle_for(model, seconds: float):
    """A circle through the ready hand position, turning for about ``seconds``."""
    turns = max(1.0, round(seconds * 0.2 / (2 * math.pi * 0.1)))
    return paths.circle(ready_hand(model), radius=0.1, speed=0.2, turns=turns, ramp=0.3)


def node_in_process(model, domain: int, duration: float, kind: str,
                    collision_avoidance: bool = True) -> dict:
    """ik_controller in this process on its own 1 kHz timer (arm_sim a process), tracking."""
    from rclpy.parameter import Parameter
    from trajectory_ik.ros.ik_controller import IKControllerNode
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = IKControllerNode(context=context, parameter_overrides=[
        Parameter('collision_avoidance', value=collision_avoidance)])
    helper = rclpy.create_node('bench_feed', context=context)
    publisher = helper.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory',
                                        reliable())
    starts, durations = [], []
    clock = time.perf_counter
    timer, = node.timers     # off lock-step, the control timer is the node's only one
    inner = timer.callback

    def timed():
        started = clock()
        inner()
        durations.append(clock() - started)
        starts.append(started)
    timer.callback = timed
    executor = make_executor(kind, context)
    executor.add_node(node)
    executor.add_node(helper)
    try:
        if not spin_until(executor, lambda: node.controller.seeded, 30.0):
            raise RuntimeError('ik_controller got no joint states from arm_sim')
        spin_until(executor, lambda: publisher.get_subscription_count() > 0, 10.0)
        times, positions, velocities = circle_for(model, duration + 2.0)
        publisher.publish(trajectory_message(times, positions, velocities))
        spin_until(executor, lambda: node.state == 'tracking', 5.0)
        starts.clear()
        durations.clear()
        missed_before = node.periods.missed_periods
        elapsed = spin_timed(executor, duration)
        stats = timer_statistics(starts, durations, 0.001, elapsed)
        stats['node_missed_periods'] = node.periods.missed_periods - missed_before
        stats['state_at_end'] = node.state
        stats['executor'] = kind
        return stats
    finally:
        for other in (node, helper):
            executor.remove_node(other)
            other.destroy_node()
        executor.shutdown()
        context.try_shutdown()


def node_processes(model, domain: int, duration: float, log_dir: str) -> dict:
    """ik_controller as a process (arm_sim one too), tracking a circle: what the node reports."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    processes = [start_process(node_command('ik_controller'), domain, log_dir,
                               'ik_controller_rate')]
    try:
        # The receiver on the events executor too: it costs a third of the CPU time per message,
        # which the two nodes need on a 2-core machine.
        with ros_context(domain, 'events') as (_, node, executor):
            arrivals, diagnostics = [], []
            node.create_subscription(Float64MultiArray, COMMAND_TOPIC,
                                     lambda _: arrivals.append(time.perf_counter()),
                                     reliable())

            def on_diagnostics(msg):
                for status in msg.status:
                    if status.name.startswith('ik_controller'):
                        values = {kv.key: kv.value for kv in status.values}
                        diagnostics.append((time.monotonic(), values))
            node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
            publisher = node.create_publisher(MultiDOFJointTrajectory,
                                              '/ik_controller/trajectory', reliable())
            if not spin_until(executor, lambda: len(arrivals) > 100, 40.0):
                raise RuntimeError('no commands from ik_controller')
            spin_until(executor, lambda: publisher.get_subscription_count() > 0, 10.0)
            times, positions, velocities = circle_for(model, duration + 3.0)
            publisher.publish(trajectory_message(times, positions, velocities))
            spin_until(executor, lambda: len(diagnostics) > 0, 3.0)
            spin_timed(executor, 0.5)
            first = diagnostics[-1] if diagnostics else None
            arrivals.clear()
            elapsed = spin_timed(executor, duration)
            publishers = node.count_publishers(COMMAND_TOPIC)
            spin_timed(executor, 1.1)   # one more diagnostics message
            last = diagnostics[-1] if diagnostics else None
    finally:
        codes = stop_processes(processes)
    out = {'exit_codes': codes, 'command_publishers': publishers,
           'commands_received': len(arrivals),
           'receiver_rate_hz': len(arrivals) / elapsed,
           'receiver_interval_ms': summary(np.diff(arrivals), 1e3)}
    if first is not None and last is not None and 'timer_ticks' in last[1]:
        ticks = int(last[1]['timer_ticks']) - int(first[1]['timer_ticks'])
        missed = int(last[1]['missed_periods']) - int(first[1]['missed_periods'])
        span = last[0] - first[0]
        out.update({'node_timer_rate_hz': ticks / span, 'node_missed_periods': missed,
                    'node_missed_fraction': missed / (span * 1000.0),
                    'node_tick_max_ms_per_second': summary(
                        [float(v['tick_time_max_ms']) for _, v in diagnostics[-int(span):]]),
                    'node_tick_mean_ms': summary(
                        [float(v['tick_time_mean_ms']) for _, v in diagnostics[-int(span):]])})
    return out


# -- 3. latency across processes ------------------------------------------------------------------

def bench_latency(model, quick: bool, log_dir: str) -> dict:
    pings = 60 if quick else 3000
    domain_floor, domain_node = domain_id(30), domain_id(31)
    # The floor on the executor the nodes spin (node_main.py): the same rclpy costs as ours.
    floor = start_process([sys.executable, os.path.join(HERE, 'echo_node.py'),
                           '--executor', 'events'], domain_floor, log_dir, 'echo')
    controller = start_process(node_command('ik_controller', 'lockstep:=true'),
                               domain_node, log_dir, 'ik_controller_latency')
    result = {'pings': pings, 'note': 'round trip measured in the bench process: JointState '
              'published -> Float64MultiArray received; ik_controller in lock-step (one tick '
              'per received state)'}
    try:
        rounds = 3
        runs = {'floor': [], 'controller': []}
        for k in range(rounds):   # floor, controller, floor, ... in turn
            runs['floor'] += ping_pong(model, domain_floor, pings // rounds, 'floor')
            runs['controller'] += ping_pong(model, domain_node, pings // rounds, 'controller')
        result['samples_ms'] = {name: [1e3 * v for v in values] for name, values in runs.items()}
        result['floor_ms'] = summary(runs['floor'], 1e3)
        result['controller_ms'] = summary(runs['controller'], 1e3)
        result['median_ratio'] = result['controller_ms']['median'] / result['floor_ms'][
            'median']
        result['p99_ratio'] = result['controller_ms']['p99'] / result['floor_ms']['p99']
    finally:
        result['exit_codes'] = stop_processes([floor, controller])
    return result


_STAMPS = {}


def ping_pong(model, domain: int, count: int, key: str) -> list:
    """Round trips [s]: publish a joint state, wait for the command it causes."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_ik.ros.conversions import seconds_to_time
    with ros_context(domain) as (_, node, executor):
        replies = []
        node.create_subscription(Float64MultiArray, COMMAND_TOPIC,
                                 lambda _: replies.append(time.perf_counter()), reliable())
        publisher = node.create_publisher(JointState, '/joint_states', reliable())
        state = JointState(name=list(model.joint_names))
        q = bundled.ready_pose(model.robot_name, model.dof).tolist()
        state.position = q
        state.velocity = [0.0] * model.dof
        state.effort = [0.0] * model.dof
        stamp = _STAMPS.get(key, 0.0)
        round_trips = []
        if not spin_until(executor, lambda: publisher.get_subscription_count() > 0, 40.0):
            raise RuntimeError(f'nobody subscribes /joint_states ({key})')
        spin_until(executor, lambda: False, 0.3)   # let discovery settle both ways
        warmup = 30
        for i in range(count + warmup):
            stamp += 0.001
            state.header.stamp = seconds_to_time(stamp)
            replies.clear()
            sent = time.perf_counter()
            publisher.publish(state)
            deadline = sent + 1.0
            while not replies and time.perf_counter() < deadline:
                executor.spin_once(timeout_sec=0.05)
            if replies and i >= warmup:
                round_trips.append(replies[0] - sent)
            spin_until(executor, lambda: False, 0.0003)   # drain anything else
        _STAMPS[key] = stamp
    return round_trips


# -- 4. closed loop in-process --------------------------------------------------------------------

def bench_closed_loop(model, quick: bool) -> dict:
    from lockstep_harness import run_lockstep
    from trajectory_ik.sim import ArmSimulation
    from trajectory_ik.core import ControllerSettings
    from trajectory_ik.core import TrackingController
    duration = 0.3 if quick else 10.0
    sim = ArmSimulation(model, time_step=0.001)
    controller = TrackingController(model, 0.001, ControllerSettings())
    times, positions, velocities = circle_for(model, duration)
    split = {'controller': 0.0, 'simulator': 0.0}
    clock = time.perf_counter
    tick, step = controller.tick, sim.step

    def timed_tick(*args, **kwargs):
        started = clock()
        out = tick(*args, **kwargs)
        split['controller'] += clock() - started
        return out

    def timed_step(*args, **kwargs):
        started = clock()
        out = step(*args, **kwargs)
        split['simulator'] += clock() - started
        return out
    controller.tick, sim.step = timed_tick, timed_step

    def send(k, t):
        if k == 1:
            controller.set_trajectory(t, times, positions, linear_velocities=velocities)
    try:
        started = clock()
        record = run_lockstep(controller, sim, duration, on_tick=send)
        wall = clock() - started
    finally:
        sim.close()
    steps = len(record.times)
    return {'simulated_s': duration, 'wall_s': wall, 'real_time_factor': duration / wall,
            'controller_tick_us_mean': 1e6 * split['controller'] / steps,
            'simulator_step_us_mean': 1e6 * split['simulator'] / steps,
            'rms_error_mm': 1e3 * record.rms_error()}


# -- 5. tracking accuracy -------------------------------------------------------------------------

def bench_accuracy(model, quick: bool) -> dict:
    from lockstep_harness import run_lockstep
    from trajectory_ik.sim import ArmSimulation
    from trajectory_ik.core import ControllerSettings
    from trajectory_ik.core import TrackingController
    speeds = (0.4,) if quick else (0.1, 0.2, 0.4)
    size = 0.02 if quick else 0.1
    variants = {'default': {}, 'literal_note_form': {'model_correction': False},
                'no_pullback': {'pullback_gain': 0.0}}
    start = ready_hand(model)
    shapes = {
        'circle': lambda v: paths.circle(start, radius=size, speed=v, ramp=0.05 if quick
                                         else 0.5),
        'figure_eight': lambda v: paths.figure_eight(start, size=size, speed=v,
                                                     ramp=0.05 if quick else 0.5),
        'square': lambda v: paths.square(start, side=size, speed=v)}
    out = {'units': 'mm', 'size_m': size, 'speeds_m_per_s': list(speeds), 'runs': {}}
    for shape, make in shapes.items():
        for speed in speeds:
            times, positions, velocities = make(speed)
            for variant, overrides in variants.items():
                sim = ArmSimulation(model, time_step=0.001)
                controller = TrackingController(model, 0.001, ControllerSettings(**overrides))

                def send(k, t, controller=controller, times=times, positions=positions,
                         velocities=velocities):
                    if k == 1:
                        controller.set_trajectory(t, times, positions,
                                                  linear_velocities=velocities)
                try:
                    record = run_lockstep(controller, sim, times[-1] + 0.2, on_tick=send)
                finally:
                    sim.close()
                out['runs'][f'{shape}@{speed:g}/{variant}'] = {
                    'shape': shape, 'speed_m_per_s': speed, 'variant': variant,
                    'rms_mm': 1e3 * record.rms_error(), 'max_mm': 1e3 * record.max_error()}
    return out


# -- output ---------------------------------------------------------------------------------------

def fmt(value, digits=3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return 'n/a'
    if isinstance(value, float):
        return f'{value:.{digits}g}'
    return str(value)


def table(results: dict) -> str:
    """The markdown table of the headline figures, with the issue's targets."""
    rows = []

    def add(item, figure, value, baseline='', target=''):
        rows.append(f'| {item} | {figure} | {value} | {baseline} | {target} |')
    ik = results.get('ik_step')
    if ik:
        for d, target in (('3d', '≤ PyBullet (≈ 7 µs)'), ('6d', '≤ 12 µs')):
            e = ik[d]
            r = e['ratios']
            add(f'1. IK step {d.upper()}', 'median µs (ours)', fmt(e['ours']['median']),
                f"NumPy SVD {fmt(e['baseline_numpy_svd']['median'])} µs "
                f"({fmt(r['baseline_over_ours'])}×), pink "
                f"{fmt(e.get('pink', {}).get('median'))} µs "
                f"({fmt(r.get('pink_over_ours'))}×), PyBullet C++ "
                f"{fmt(e['pybullet_cpp']['median'])} µs ({fmt(r['pybullet_over_ours'])}×)",
                target + '; ≥ 3× NumPy, ≥ 10× pink')
            add(f'1. IK step {d.upper()} from θ (+ FK + Jacobian)', 'median µs (ours / PyBullet)',
                f"{fmt(e['ours_with_jacobian']['median'])} / {fmt(e['pybullet_cpp']['median'])}",
                f"ours/PyBullet {fmt(r['ours_with_jacobian_over_pybullet'])}× (PyBullet C++: "
                "FK + J + solve, one iteration)", '≤ 0.8× PyBullet')
            st = ik['stretched'][d]
            add(f'1. IK step {d.upper()} at a singularity (held out of reach)', 'median µs (ours)',
                fmt(st['ours']['median']),
                f"NumPy SVD {fmt(st['baseline_numpy_svd']['median'])} µs "
                f"({fmt(st['baseline_over_ours'])}×), rel. diff of Δθ "
                f"{st['max_relative_difference']:.1e}", '≥ 3× NumPy')
            i = ik['identity'][d]
            add(f'1. identical to baseline {d.upper()}', 'max / median rel. diff of Δθ',
                f"{i['max_relative_difference']:.1e} / {i['median_relative_difference']:.1e}",
                f"fast path {100 * i['fast_path_fraction']:.0f}% of {i['poses']} random poses",
                '≈ 1e-12')
    tick = results.get('controller_tick')
    if tick:
        add('2. controller tick (no ROS)', 'median / p99 µs',
            f"{fmt(tick['controller_tick_us']['median'])} / "
            f"{fmt(tick['controller_tick_us']['p99'])}")
        for key, label in (('node_in_process', 'node tick, in-process timer'),
                           ('node_in_process_events_executor', 'node tick, EventsExecutor'),
                           ('node_in_process_events_executor_no_avoidance',
                            'node tick, EventsExecutor, collision avoidance off')):
            n = tick.get(key)
            if n:
                bare = tick['bare_timer'][n['executor']]
                add(f'2. {label}', 'rate Hz; tick median/p99 ms; missed',
                    f"{fmt(n['achieved_rate_hz'], 5)}; {fmt(n['tick_ms']['median'])}/"
                    f"{fmt(n['tick_ms']['p99'])}; {n['missed_periods']} "
                    f"({100 * n['missed_fraction']:.2f}%)",
                    f"bare timer {fmt(bare['achieved_rate_hz'], 5)} Hz, missed "
                    f"{100 * bare['missed_fraction']:.2f}%",
                    '1 kHz, < 0.1% missed, p99 ≤ 0.3 ms')
        p = tick.get('processes')
        if p:
            add('2. node as a process', 'rate Hz (node / receiver); missed',
                f"{fmt(p.get('node_timer_rate_hz'), 5)} / {fmt(p['receiver_rate_hz'], 5)}; "
                f"{p.get('node_missed_periods', 'n/a')} "
                f"({fmt(100 * p.get('node_missed_fraction', math.nan))}%)",
                f"{tick['duration_s']:g} s at control_rate 1000", '< 0.1% missed')
    latency = results.get('latency')
    if latency:
        add('3. latency across processes', 'median / p99 ms',
            f"{fmt(latency['controller_ms']['median'])} / {fmt(latency['controller_ms']['p99'])}",
            f"ping-pong floor {fmt(latency['floor_ms']['median'])} / "
            f"{fmt(latency['floor_ms']['p99'])} ms; ratio {fmt(latency['median_ratio'])}×",
            '≤ 1.5× floor')
    loop = results.get('closed_loop')
    if loop:
        add('4. closed loop in-process, 1 kHz', 'simulated s per wall s',
            fmt(loop['real_time_factor']),
            f"controller {fmt(loop['controller_tick_us_mean'])} µs + PyBullet "
            f"{fmt(loop['simulator_step_us_mean'])} µs per step", '≥ 10×')
    accuracy = results.get('accuracy')
    if accuracy:
        for name, run in accuracy['runs'].items():
            if run['variant'] == 'default':
                literal = accuracy['runs'][name.replace('default', 'literal_note_form')]
                bare = accuracy['runs'][name.replace('default', 'no_pullback')]
                target = '≤ 0.1 mm' if run['shape'] == 'circle' and run[
                    'speed_m_per_s'] == 0.2 else ''
                add(f"5. {run['shape']} at {run['speed_m_per_s']:g} m/s", 'RMS / max mm',
                    f"{fmt(run['rms_mm'])} / {fmt(run['max_mm'])}",
                    f"literal {fmt(literal['rms_mm'])} / {fmt(literal['max_mm'])}; "
                    f"no pullback {fmt(bare['rms_mm'])} / {fmt(bare['max_mm'])}", target)
    footprint.startup_rows(HARNESS, results, add)
    if results.get('view'):
        view_load.table_rows(results['view'], add, fmt)
    collision = results.get('collision')
    if collision:
        on, off = collision['tick_on_us'], collision['tick_off_us']
        add('8. tick with collision avoidance', 'median / p99 µs', f"{fmt(on['median'])} / "
            f"{fmt(on['p99'])}", f"off {fmt(off['median'])} / {fmt(off['p99'])} µs; distance "
            f"queries {fmt(collision['distance_queries_us']['median'])} µs; "
            f"{fmt(collision['pairs_within_influence_mean'])} pairs within d_i, constrained "
            f"{100 * collision['constrained_share']:.0f}% of ticks",
            f"median ≤ {collision['budget_us']:g} µs")
    footprint.memory_rows(HARNESS, results, add)
    big_robot.table_rows(HARNESS, results, add)
    pliant_real_time.table_rows(HARNESS, results, add)
    rate_ratio.table_rows(HARNESS, results, add)
    corpus_bench.table_rows(HARNESS, results, add)
    drive_bench.table_rows(HARNESS, results.get('drives', {}), add)
    head = ['| item | figure | ours | baseline / peers (same run) | target |',
            '| --- | --- | --- | --- | --- |']
    per_robot = corpus_bench.robot_table(results, fmt)
    return '\n'.join(head + rows) + (f'\n\n{per_robot}' if per_robot else '')


def plots(results: dict, output: str) -> list:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    written = []
    ik = results.get('ik_step')
    if ik:
        fig, ax = plt.subplots(figsize=(8, 4))
        names = [n for n in ('ours', 'ours_with_jacobian', 'pybullet_cpp', 'baseline_numpy_svd',
                             'pink') if n in ik['3d']]
        x = np.arange(len(names))
        for k, d in enumerate(('3d', '6d')):
            ax.bar(x + 0.4 * k - 0.2, [ik[d][n]['median'] for n in names], 0.4,
                   label=d.upper())
        ax.set_xticks(x, [n.replace('_', '\n') for n in names])
        ax.set_yscale('log')
        ax.set_ylabel('median µs per call')
        ax.set_title('IK step, 7-DOF arm (same run)')
        ax.legend()
        fig.tight_layout()
        written.append(save(fig, output, 'ik_step.png'))
    latency = results.get('latency', {}).get('samples_ms')
    if latency:
        fig, ax = plt.subplots(figsize=(6, 4))
        for name, values in latency.items():
            v = np.sort(np.asarray(values))
            ax.plot(v, np.linspace(0, 1, v.size), label=name)
        ax.set_xlabel('round trip ms')
        ax.set_ylabel('fraction')
        ax.set_title('/joint_states in → command out')
        ax.legend()
        fig.tight_layout()
        written.append(save(fig, output, 'latency.png'))
    accuracy = results.get('accuracy')
    if accuracy:
        fig, ax = plt.subplots(figsize=(10, 4))
        runs = list(accuracy['runs'].values())
        labels = sorted({(r['shape'], r['speed_m_per_s']) for r in runs},
                        key=lambda s: (s[0], s[1]))
        x = np.arange(len(labels))
        for k, variant in enumerate(('default', 'literal_note_form', 'no_pullback')):
            values = [next(r['rms_mm'] for r in runs if (r['shape'], r['speed_m_per_s'])
                           == label and r['variant'] == variant) for label in labels]
            ax.bar(x + 0.27 * (k - 1), values, 0.27, label=variant.replace('_', ' '))
        ax.set_xticks(x, [f'{s}\n{v:g} m/s' for s, v in labels])
        ax.set_yscale('log')
        ax.set_ylabel('RMS hand error mm')
        ax.legend()
        fig.tight_layout()
        written.append(save(fig, output, 'accuracy.png'))
    return written


def save(fig, output: str, name: str) -> str:
    import matplotlib.pyplot as plt
    path = os.path.join(output, name)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='tiny sizes (smoke test)')
    parser.add_argument('--output', default=os.path.join(ROOT, 'bench_output'))
    parser.add_argument('--only', nargs='+', choices=SECTIONS, help='run only these sections')
    args = parser.parse_args(argv)
    os.makedirs(args.output, exist_ok=True)
    log_dir = tempfile.mkdtemp(prefix='logs_', dir=args.output)
    model = RobotModel.from_file(bundled.urdf_path(ARM))
    results = {'quick': args.quick, 'machine': {
        'python': platform.python_version(), 'cpus': os.cpu_count(),
        'load_average_at_start': list(os.getloadavg()), 'platform': platform.platform()},
        'started': time.strftime('%Y-%m-%dT%H:%M:%S')}
    chosen = args.only or SECTIONS
    runners = {
        'ik_step': lambda: bench_ik_step(model, args.quick),
        'controller_tick': lambda: bench_controller_tick(model, args.quick, log_dir),
        'latency': lambda: bench_latency(model, args.quick, log_dir),
        'closed_loop': lambda: bench_closed_loop(model, args.quick),
        'accuracy': lambda: bench_accuracy(model, args.quick),
        'startup': lambda: footprint.bench_startup(HARNESS, model, args.quick, log_dir),
        'view': lambda: view_load.bench_view(model, args.quick, log_dir, HARNESS),
        'collision': lambda: bench_collision(model, args.quick),
        'memory': lambda: footprint.bench_memory(HARNESS, model, args.quick, log_dir),
        'big_robot': lambda: big_robot.bench_big_robot(HARNESS, args.quick),
        'pliant_real_time': lambda: pliant_real_time.bench_pliant_real_time(
            HARNESS, args.quick, log_dir),
        'rate_ratio': lambda: rate_ratio.bench_rate_ratio(HARNESS, model, args.quick, log_dir),
        'corpus': lambda: corpus_bench.bench_corpus(HARNESS, args.quick, log_dir),
        'drives': lambda: drive_bench.bench_drives(HARNESS, args.quick, log_dir)}
    failures = {}
    for name in RUN_ORDER:
        if name not in chosen:
            continue
        print(f'[bench] {name} ...', flush=True)
        started = time.monotonic()
        try:
            results[name] = runners[name]()
        except Exception as exc:  # one broken section must not hide the others
            failures[name] = repr(exc)
            print(f'[bench] {name} failed: {exc!r}', flush=True)
        print(f'[bench] {name} took {time.monotonic() - started:.1f} s', flush=True)
    results['failures'] = failures
    results['machine']['load_average_at_end'] = list(os.getloadavg())
    results['logs'] = log_dir
    markdown = table(results)
    results['plots'] = plots(results, args.output)
    with open(os.path.join(args.output, 'results.json'), 'w') as handle:
        json.dump(results, handle, indent=2, allow_nan=True)
    with open(os.path.join(args.output, 'results.md'), 'w') as handle:
        handle.write(markdown + '\n')
    print(markdown)
    return 1 if failures else 0


if __name__ == '__main__':
    sys.exit(main())
