"""``make bench`` section ``corpus``: every robot of the corpus, one row each.

The issue: "make bench reports a table per robot: start-up time, tick time, rate ratio with
avoidance on and off, and tracking RMS." For each robot of ``bench/robot_corpus.py``
(every arm of ``pybullet_data`` as shipped, and the bundled ones), with its ``urdf_path``, its
``parameters`` and its ``start`` pose, and collision avoidance meaning self-collision alone
(no obstacles: the corpus has no scene of its own):

- In this process: the model's load (``RobotModel.from_file``; a xacro file expanded first),
  and the collision model's build (``AvoidanceBuild`` in the caller's thread, as the node
  builds it: ``CollisionAvoidance(model, urdf_directory=...)``, its ``build_time``), a few
  times each, the median.
- The tick: ``TrackingController.tick`` [µs] with avoidance on and off, both following the
  corpus circle (``paths.circle(hand, radius=0.04, speed=0.1, axes=robot.axes)`` through the
  hand at ``start``), open loop (the joints follow each command exactly), in alternating
  blocks of ticks as ``collision_bench.py`` does, after a warm-up.
- Tracking: controller and PyBullet in lock-step (``run_lockstep``), avoidance on, one turn of
  that circle: hand RMS and max error [mm].
- As processes, with ``arm_sim`` (paced to the wall clock at 1 kHz, on the robot from its
  ``start`` pose) running throughout: ``arm_sim``'s start-up to its first ``joint_states``,
  then interleaved rounds of ``rate_ratio.py``'s three streams (the bare rclpy timer,
  ``ik_controller`` with avoidance on, and off), each a process of its own started fresh, the
  controller tracking the corpus circle. Each controller's start-up is timed in its round:
  from process start to its first command (zeros, while its collision model is built) and to
  its collision model being ready (the time stamp of its log line ``collision model built in X
  s`` against the process start; where no such line is found, its first ``/diagnostics``
  state past ``waiting`` and ``preparing``, which comes once a second). The rate and p99
  interval ratios are per round, over the same round's bare timer, their median reported.

``--quick``: two robots, tiny sizes, and as processes only the first robot's ``arm_sim``
start-up and one controller's start-up with avoidance on (no rate rounds).

The functions take ``bench``, the ``run_all`` module, for its process and ROS helpers.
"""
from __future__ import annotations

import json
import math
import os
import re
import time

import numpy as np
import rate_ratio

from robot_corpus import ROBOTS
from trajectory_ik.core import AvoidanceBuild
from trajectory_ik.core import CollisionSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.core.xacro_description import expand_xacro
from trajectory_ik.core.xacro_description import is_xacro
from trajectory_ik.demo import example_paths as paths

#: The streams of each robot's rounds: the bare timer, avoidance on and off.
VARIANTS = rate_ratio.VARIANTS[:3]

PERIOD = 0.001          # the control period [s]
RADIUS = 0.04           # the corpus circle's radius [m]
SPEED = 0.1             # its hand speed [m/s]
QUICK_ROBOTS = ('planar2', 'kuka_iiwa')
#: The circle is sent again this often until the controller reports ``tracking`` [s]: one sent
#: while its collision model is still being built is not followed (the arm holds).
RESEND_S = 1.5
#: The log line ``ik_controller`` prints when its collision model is handed over, with the
#: time stamp rcutils' default format puts before it (seconds since the epoch).
BUILT_LINE = re.compile(r'\[(\d+\.\d+)\] \[[^\]]*\]: collision model built in ([0-9.]+) s')
#: Sizes, full and quick: model loads and collision builds timed, tick blocks per controller,
#: ticks per block, warm-up ticks, rounds of the three streams and each window [s].
FULL = {'loads': 5, 'builds': 3, 'blocks': 6, 'block': 500, 'warmup': 200, 'rounds': 2,
        'window_s': 2.5}
QUICK = {'loads': 2, 'builds': 1, 'blocks': 2, 'block': 100, 'warmup': 20, 'rounds': 0,
         'window_s': 0.0, 'lockstep_s': 0.5}


# -- in this process ------------------------------------------------------------------------------

def load_model(robot) -> RobotModel:
    """The robot's model from its description as shipped (a xacro file expanded)."""
    if is_xacro(robot.urdf_path):
        return RobotModel(expand_xacro(robot.urdf_path), **robot.parameters)
    return RobotModel.from_file(robot.urdf_path, **robot.parameters)


def build_avoidance(model, robot) -> AvoidanceBuild:
    """The robot's self-collision avoidance, built at once as the node builds it.

    Its self pairs within the safety distance at the ``start`` pose are left out, as the node
    leaves them out at the first measured pose.
    """
    build = AvoidanceBuild(model, CollisionSettings(),
                           urdf_directory=os.path.dirname(robot.urdf_path), background=False)
    if build.error is not None:
        raise RuntimeError(f'{robot.name}: cannot build the collision model: {build.error}')
    build.poll()
    build.leave_out_pairs_at(np.asarray(robot.start, dtype=float))
    return build


def circle(model, robot, seconds: float = 0.0):
    """The corpus circle through the hand at ``start``, turning for at least ``seconds``."""
    hand = model.forward_kinematics(np.asarray(robot.start, dtype=float)).translation
    turns = max(1.0, math.ceil(seconds * SPEED / (2 * math.pi * RADIUS)))
    return paths.circle(hand, radius=RADIUS, speed=SPEED, turns=turns, axes=robot.axes)


def tick_times(model, robot, avoidance, sizes: dict) -> dict:
    """``TrackingController.tick`` [µs] with avoidance on and off, in alternating blocks."""
    start = np.asarray(robot.start, dtype=float)
    ticks = sizes['warmup'] + sizes['blocks'] * sizes['block']
    times, positions, velocities = circle(model, robot, ticks * PERIOD + 1.0)
    controllers = {'on': TrackingController(model, PERIOD, collision_avoidance=avoidance),
                   'off': TrackingController(model, PERIOD)}
    state = {}
    for name, controller in controllers.items():
        controller.tick(0.0, start)
        controller.set_trajectory(PERIOD, times, positions, linear_velocities=velocities)
        state[name] = [start.copy(), PERIOD]
    durations = {name: [] for name in controllers}
    clock = time.perf_counter

    def run(name, count, keep):
        controller = controllers[name]
        q, t = state[name]
        for _ in range(count):
            started = clock()
            result = controller.tick(t, q)
            if keep:
                durations[name].append(clock() - started)
            q = q + result.command * PERIOD
            t += PERIOD
        state[name] = [q, t]
    for name in controllers:
        run(name, sizes['warmup'], False)
    for block in range(sizes['blocks']):
        for name in (('on', 'off') if block % 2 == 0 else ('off', 'on')):
            run(name, sizes['block'], True)
    on, off = (np.array(durations[name]) * 1e6 for name in ('on', 'off'))
    return {'ticks': int(on.size), 'on': _percentiles(on), 'off': _percentiles(off),
            'median_ratio_on_over_off': float(np.median(on) / np.median(off)),
            'pairs_within_influence_at_end': int(avoidance.active_pairs)}


def tracking(model, robot, avoidance, duration) -> dict:
    """Hand error [mm] in lock-step with PyBullet, avoidance on, on the corpus circle.

    Args:
        model: the robot's model.
        robot: its corpus entry.
        avoidance: its collision avoidance (the controller's).
        duration: how long to run [s, simulated]; None: the whole circle and 0.2 s after.
    """
    from trajectory_ik.sim import ArmSimulation
    from lockstep_harness import run_lockstep
    times, positions, velocities = circle(model, robot)
    sim = ArmSimulation(model, time_step=PERIOD, initial_positions=robot.start,
                        urdf_directory=os.path.dirname(robot.urdf_path))
    controller = TrackingController(model, PERIOD, collision_avoidance=avoidance)

    def send(k, t):
        if k == 1:
            controller.set_trajectory(t, times, positions, linear_velocities=velocities)
    simulated = times[-1] + 0.2 if duration is None else duration
    try:
        started = time.perf_counter()
        record = run_lockstep(controller, sim, simulated, on_tick=send)
        wall = time.perf_counter() - started
    finally:
        sim.close()
    return {'simulated_s': simulated, 'wall_s': wall, 'rms_mm': 1e3 * record.rms_error(),
            'max_mm': 1e3 * record.max_error(), 'circle_s': float(times[-1])}


def in_process(robot, sizes: dict) -> tuple:
    """Load, build, tick and track one robot in this process: (its figures, its model)."""
    loads = []
    for _ in range(sizes['loads']):
        started = time.perf_counter()
        model = load_model(robot)
        loads.append(time.perf_counter() - started)
    builds = [build_avoidance(model, robot) for _ in range(sizes['builds'])]
    build = builds[-1]
    avoidance = build.avoidance
    out = {'dof': model.dof, 'robot_name': model.robot_name, 'tip_frame': model.tip_frame,
           'model_load_s': _percentiles(np.array(loads)),
           'collision_build_s': _percentiles(np.array([b.build_time for b in builds])),
           'collision_bodies': len(avoidance.collision.bodies),
           'checked_pairs': len(avoidance.checked_pairs),
           'tick_us': tick_times(model, robot, avoidance, sizes)}
    # A fresh avoidance for the closed loop (the tick runs left theirs at another pose).
    out['tracking'] = tracking(model, robot, build_avoidance(model, robot).avoidance,
                               sizes.get('lockstep_s'))
    return out, model


# -- as processes ---------------------------------------------------------------------------------

def ros_parameters(robot, **more) -> list:
    """``name:=value`` of the robot's description for both nodes, and ``more``."""
    values = {'urdf_path': robot.urdf_path, **robot.parameters, **more}
    return [f'{name}:={value if isinstance(value, str) else json.dumps(value)}'
            for name, value in values.items()]


def collision_ready_from_log(path: str, started_epoch: float):
    """From process start to the log line ``collision model built in X s`` [s], or None.

    Args:
        path: the process's log.
        started_epoch: when it was started [s since the epoch].

    Returns:
        (seconds from start to the line, the X it says [s]), or None when no such line is in
        the log (a log format without time stamps, or no build).
    """
    try:
        with open(path, errors='replace') as handle:
            found = BUILT_LINE.search(handle.read())
    except OSError:
        return None
    if found is None:
        return None
    return float(found.group(1)) - started_epoch, float(found.group(2))


def start_up(figures: dict) -> dict:
    """A controller round's start-up figures [s], the collision model's from its log."""
    out = {'first_command_s': figures['seconds_to_first_command'],
           'ready_diagnostics_s': figures['seconds_to_ready']}
    if 'seconds_to_tracking' in figures:
        out['tracking_s'] = figures['seconds_to_tracking']
    if figures['collision_avoidance']:
        logged = collision_ready_from_log(figures['log_file'], figures['started_epoch_s'])
        if logged is not None:
            out['collision_ready_s'], out['collision_build_logged_s'] = logged
            out['collision_ready_from'] = 'log'
        else:
            out['collision_ready_s'] = figures['seconds_to_ready']
            out['collision_ready_from'] = 'diagnostics'
    return out


def measure_start_up(bench, receiver, robot, log_dir: str, name: str) -> dict:
    """One ``ik_controller`` with avoidance on, started and stopped once it is ready.

    Ready: its log says its collision model is built, or its ``/diagnostics`` state has left
    ``waiting`` and ``preparing``. Its figures are those :func:`start_up` reads.
    """
    first = receiver.drain()
    first_diagnostics = len(receiver.diagnostics)
    command = bench.node_command('ik_controller', 'collision_avoidance:=true',
                                 *ros_parameters(robot))
    started_epoch, started_clock, started = time.time(), time.perf_counter(), time.monotonic()
    process = bench.start_process(command, receiver.domain, log_dir, name)
    what = f'ik_controller ({name})'

    def ready():
        process.log.flush()
        return (collision_ready_from_log(process.log.name, started_epoch) is not None
                or any(values.get('state') not in rate_ratio.NOT_READY_STATES
                       for _, values in receiver.diagnostics[first_diagnostics:]))
    try:
        if not receiver.spin_while_running(process, lambda: len(receiver.arrivals) > first,
                                           rate_ratio.START_TIMEOUT_S, what):
            raise RuntimeError(f'no command from {what}')
        first_command = receiver.arrivals[first] - started_clock
        if not receiver.spin_while_running(process, ready, rate_ratio.START_TIMEOUT_S, what):
            raise RuntimeError(f'{what} did not build its collision model')
        at_ready = time.monotonic()
    finally:
        code = bench.stop_processes([process])[0]
    diagnosed = next((arrival for arrival, values in receiver.diagnostics[first_diagnostics:]
                      if values.get('state') not in rate_ratio.NOT_READY_STATES), at_ready)
    return {'collision_avoidance': True, 'seconds_to_first_command': first_command,
            'seconds_to_ready': diagnosed - started,
            'started_epoch_s': started_epoch, 'log_file': process.log.name,
            'exit_code': code}


def as_processes(bench, robot, model, domain: int, sizes: dict, log_dir: str,
                 quick: bool) -> dict:
    """``arm_sim``'s start-up, then the rounds (full) or one controller's start-up (quick)."""
    from sensor_msgs.msg import JointState
    prefix = f'corpus_{robot.name}'
    out = {}
    with bench.ros_context(domain, 'events') as (_, node, executor):
        receiver = rate_ratio.Receiver(bench, node, executor, domain)
        states = []
        subscription = node.create_subscription(
            JointState, '/joint_states', lambda _: states.append(time.perf_counter()),
            bench.reliable())
        started = time.perf_counter()
        sim = bench.start_process(bench.node_command('arm_sim', *ros_parameters(
            robot, initial_positions=[float(v) for v in robot.start])), domain, log_dir,
            f'{prefix}_arm_sim')
        try:
            if not receiver.spin_while_running(sim, lambda: states, rate_ratio.START_TIMEOUT_S,
                                               f'arm_sim ({robot.name})'):
                raise RuntimeError(f'no joint states from arm_sim ({robot.name})')
            out['arm_sim_first_joint_state_s'] = states[0] - started
            node.destroy_subscription(subscription)   # 1 kHz of states: not in the rounds
            receiver.reset_arm()
            if quick:
                figures = measure_start_up(bench, receiver, robot, log_dir, f'{prefix}_start')
                out['start_up_rounds'] = {'avoidance_on': [start_up(figures)]}
            else:
                runs = rate_ratio.interleaved_rounds(
                    bench, receiver, model, sizes['rounds'], sizes['window_s'], log_dir, sim,
                    prefix, variants=VARIANTS, parameters=ros_parameters(robot),
                    resend_s=RESEND_S, circle=lambda seconds: circle(model, robot, seconds))
                out['runs'] = runs
                out['variants'] = {v: rate_ratio.variant_summary(runs[v]) for v in VARIANTS}
                out['ratios'] = rate_ratio.ratios_to_bare(runs)
                out['start_up_rounds'] = {v: [start_up(r) for r in runs[v]]
                                          for v in VARIANTS[1:]}
        finally:
            out['arm_sim_exit_code'] = bench.stop_processes([sim])[0]
    out['start_up'] = {variant: _medians(rounds)
                       for variant, rounds in out['start_up_rounds'].items()}
    return out


# -- the section ----------------------------------------------------------------------------------

def bench_corpus(bench, quick: bool, log_dir: str) -> dict:
    """The section: every robot (two with ``quick``) in turn; ``bench`` is ``run_all``."""
    sizes = QUICK if quick else FULL
    robots = [r for r in ROBOTS if r.name in QUICK_ROBOTS] if quick else list(ROBOTS)
    result = {'sizes': dict(sizes), 'control_rate_hz': 1000.0, 'circle': {
        'radius_m': RADIUS, 'speed_m_per_s': SPEED}, 'collision_avoidance':
        'self-collision, no obstacles', 'robots': {}}
    for index, robot in enumerate(robots):
        started = time.monotonic()
        entry, model = in_process(robot, sizes)
        entry['urdf_path'] = robot.urdf_path
        if not quick or index == 0:
            entry.update(as_processes(bench, robot, model, bench.domain_id(130 + index), sizes,
                                      log_dir, quick))
        entry['seconds'] = time.monotonic() - started
        result['robots'][robot.name] = entry
    return result


def _percentiles(values: np.ndarray) -> dict:
    return {'n': int(values.size), 'median': float(np.median(values)),
            'p99': float(np.percentile(values, 99)), 'max': float(np.max(values))}


def _medians(rounds: list) -> dict:
    """Per key, the median over rounds of its finite numbers (strings: the first round's)."""
    out = {}
    for key in rounds[0]:
        values = [r[key] for r in rounds if key in r]
        if isinstance(values[0], str):
            out[key] = values[0]
            continue
        finite = [v for v in values if math.isfinite(v)]
        if finite:
            out[key] = float(np.median(finite))
    return out


# -- output ---------------------------------------------------------------------------------------

def table_rows(bench, results: dict, add) -> None:
    """Section 13's rows in ``run_all``'s table: one per robot."""
    section = results.get('corpus')
    if not section:
        return
    fmt = bench.fmt
    for name, robot in section['robots'].items():
        tick, track = robot['tick_us'], robot['tracking']
        ratios = robot.get('ratios', {})
        on, off = ratios.get('avoidance_on'), ratios.get('avoidance_off')
        start = robot.get('start_up', {}).get('avoidance_on', {})
        rates = (f"; rate ÷ bare on/off {fmt(on['rate_over_bare']['median'])}/"
                 f"{fmt(off['rate_over_bare']['median'])}, p99 ÷ bare "
                 f"{fmt(on['p99_over_bare']['median'])}/{fmt(off['p99_over_bare']['median'])}"
                 if on and off else '')
        add(f'13. corpus: {name} ({robot["dof"]} joints)',
            'tick on / off median µs; RMS / max mm',
            f"{fmt(tick['on']['median'])} / {fmt(tick['off']['median'])}; "
            f"{fmt(track['rms_mm'])} / {fmt(track['max_mm'])}",
            f"start-up: first command {fmt(start.get('first_command_s'))} s, collision model "
            f"ready {fmt(start.get('collision_ready_s'))} s (built in-process "
            f"{fmt(robot['collision_build_s']['median'])} s){rates}")


def robot_table(results: dict, fmt) -> str:
    """The per-robot table of the section (markdown), or '' when it did not run."""
    section = results.get('corpus')
    if not section:
        return ''
    head = ['| robot | joints | load ms | build s | arm_sim → state s | → command s on / off '
            '| → model ready s | tick on µs median / p99 | tick off µs median / p99 '
            '| rate ÷ bare on / off | p99 ÷ bare on / off | RMS / max mm |',
            '|' + ' --- |' * 12]
    rows = []
    for name, robot in section['robots'].items():
        start = robot.get('start_up', {})
        on, off = start.get('avoidance_on', {}), start.get('avoidance_off', {})
        ratios = robot.get('ratios', {})

        def ratio(key):
            if not ratios:
                return ''
            return (f"{fmt(ratios['avoidance_on'][key]['median'])} / "
                    f"{fmt(ratios['avoidance_off'][key]['median'])}")
        tick, track = robot['tick_us'], robot['tracking']
        rows.append(
            f"| {name} | {robot['dof']} | {fmt(1e3 * robot['model_load_s']['median'], 2)} | "
            f"{fmt(robot['collision_build_s']['median'], 2)} | "
            f"{fmt(robot.get('arm_sim_first_joint_state_s'), 2)} | "
            f"{fmt(on.get('first_command_s'), 2)} / {fmt(off.get('first_command_s'), 2)} | "
            f"{fmt(on.get('collision_ready_s'), 2)} | "
            f"{fmt(tick['on']['median'])} / {fmt(tick['on']['p99'])} | "
            f"{fmt(tick['off']['median'])} / {fmt(tick['off']['p99'])} | "
            f"{ratio('rate_over_bare')} | {ratio('p99_over_bare')} | "
            f"{fmt(track['rms_mm'], 2)} / {fmt(track['max_mm'], 2)} |")
    return '\n'.join(head + rows)
