"""``make bench`` section ``rate_ratio``: the 1 kHz control loop as processes, against its floor.

The issue's target: "With ``collision_avoidance: true`` (self-collision plus 10 obstacles),
``ik_controller`` as a process holds at least 0.99× the command rate of a bare rclpy 1 kHz timer
measured in the same run. Its p99 command interval must be within 1.25× the bare timer's."

One run of interleaved rounds; each round measures, in turn (the order rotating from round to
round), one command stream at a time on ``/forward_velocity_controller/commands``:

- ``bare``: the floor, ``bench/bare_timer_node.py``: a process with an rclpy 1 kHz timer on the
  executor the nodes spin (the events executor), publishing a Float64MultiArray of as many
  zeros as the arm has joints with ``ik_controller``'s command QoS, and nothing else;
- ``avoidance_on``: ``ik_controller`` as a process, collision avoidance on, with self-collision
  and the ten obstacles of ``bench/collision_bench.scene`` from a parameter file
  (``obstacles.*``, see docs/collision_avoidance.md), tracking a circle through the ready hand
  position, which dips into the box under it and passes the others;
- ``avoidance_off``: the same ``ik_controller`` with ``collision_avoidance: false`` and the same
  obstacles.

``arm_sim``, paced to the wall clock at 1 kHz, runs throughout all rounds (the bare ones too, so
the machine carries the same simulator either way; it takes the floor's zero commands then) and
is reset to the ready pose before each controller round, so every round's circle meets the
obstacles alike. The receiver is this bench process, on the events executor. A controller's
start-up is outside its window: the window opens once commands flow and the controller's
``/diagnostics`` says ``tracking`` (the circle sent, and sent again every
:data:`RESEND_TRAJECTORY_S` until then, up to :data:`TRACKING_DEADLINE_S`: a controller that
builds its collision model in the background and commands zeros meanwhile is waited for).

Per stream and round: the receiver's command rate [Hz] (commands received / window) and the
interval between commands (p50, p99, max [ms]); the CPU share of the stream's process, of
``arm_sim`` and of this receiver (``/proc/<pid>/stat`` utime + stime over the window, as a
fraction of one core); for the controllers, their own ``missed_periods`` and timer ticks from
``/diagnostics`` (the messages just before and just after the window). Per round, the ratios
rate(on)/rate(bare), rate(off)/rate(bare), p99(on)/p99(bare) and p99(off)/p99(bare); reported
are their medians over the rounds and their min and max. No in-process tick time is used.

The functions take ``bench``, the ``run_all`` module, for its process and ROS helpers.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Callable, Optional, Sequence

from collision_bench import scene
import numpy as np
from view_load import cpu_seconds
import yaml

from trajectory_ik.ros import names
from trajectory_ik.ros.obstacle_messages import obstacles_from_parameters

HERE = os.path.dirname(os.path.abspath(__file__))
VARIANTS = ('bare', 'avoidance_on', 'avoidance_off', 'avoidance_on_listened')
CONTROLLERS = VARIANTS[1:]
#: The reference topics a client listens to in the last variant: the controller then publishes
#: them, the joint reference every tick (as bytes), the poses and the error at reference_rate.
REFERENCE_TOPICS = ('joint_reference', 'reference_pose', 'current_pose', 'tracking_error')
#: The issue's targets, for the ratio of each controller stream to the bare timer's.
RATE_RATIO_TARGET = 0.99    # rate(controller) / rate(bare) at least this
P99_RATIO_TARGET = 1.25     # p99 interval(controller) / p99 interval(bare) at most this
#: Commands that must have arrived from a new process before its stream counts as flowing.
FLOWING_COMMANDS = 100
#: How long a new process may take to send its first FLOWING_COMMANDS commands [s].
START_TIMEOUT_S = 60.0
#: How long a controller may take from its first commands to report 'tracking' [s].
TRACKING_DEADLINE_S = 60.0
#: The circle is sent again this often until the controller reports 'tracking' [s].
RESEND_TRAJECTORY_S = 5.0
#: Spun after a stream flows and before its window opens: discovery and caches settle [s].
SETTLE_S = 0.3
#: Spun before a process starts, so what the one before it sent last is not counted for it [s].
DRAIN_S = 0.2
#: How long to wait after a window for the controller's next diagnostics (once a second) [s].
DIAGNOSTICS_WAIT_S = 1.5
#: States in which the controller runs the trajectory (at the box it is held back by avoidance).
RUNNING_STATES = ('tracking', 'velocity_limited', 'out_of_reach')
#: States before the controller can move the arm (no joint state yet; its collision model built).
NOT_READY_STATES = ('waiting', 'preparing')


# -- the obstacles' parameter file ---------------------------------------------------------------

def obstacle_parameters(obstacles) -> dict:
    """The ``obstacles`` block of a parameter file for ``obstacles`` (nested, YAML's form)."""
    block = {'names': []}
    for obstacle in obstacles:
        name = f'{obstacle.shape}_{obstacle.id}'
        block['names'].append(name)
        block[name] = {'type': obstacle.shape, 'size': [float(v) for v in obstacle.size],
                       'position': [float(v) for v in obstacle.position],
                       'orientation': [float(v) for v in obstacle.orientation],
                       'frame_id': obstacle.frame_id}
    return block


def flat_parameters(block: dict, prefix: str = 'obstacles') -> dict:
    """``block``'s values under the flat names ROS gives them (``obstacles.box_0.type`` ...)."""
    flat = {}
    for key, value in block.items():
        if isinstance(value, dict):
            flat.update(flat_parameters(value, f'{prefix}.{key}'))
        else:
            flat[f'{prefix}.{key}'] = value
    return flat


def write_parameter_file(path: str, obstacles) -> None:
    """Write ``ik_controller``'s parameter file with ``obstacles``; check it reads back as them.

    Raises:
        RuntimeError: when the controller's own parser reads other obstacles from the file.
    """
    block = obstacle_parameters(obstacles)
    with open(path, 'w') as handle:
        yaml.safe_dump({'ik_controller': {'ros__parameters': {'obstacles': block}}}, handle,
                       default_flow_style=None, sort_keys=False)
    with open(path) as handle:
        written = yaml.safe_load(handle)['ik_controller']['ros__parameters']['obstacles']
    parsed = obstacles_from_parameters(flat_parameters(written))

    def geometry(obstacle):
        return (obstacle.shape, tuple(np.round(obstacle.size, 12)),
                tuple(np.round(obstacle.position, 12)), tuple(np.round(obstacle.orientation, 9)),
                obstacle.frame_id)
    if [geometry(o) for o in parsed] != [geometry(o) for o in obstacles]:
        raise RuntimeError(f"{path} does not read back as the scene's obstacles")


# -- the receiver ---------------------------------------------------------------------------------

class Receiver:
    """The bench's end of the loop: commands and ``/diagnostics`` in, the circle and resets out.

    Args:
        bench: the ``run_all`` module.
        node: an rclpy node in ``arm_sim``'s domain.
        executor: the events executor spinning ``node``.
        domain: the ROS domain of ``node``, ``arm_sim`` and the streams.

    Attributes:
        arrivals: when each command arrived [s, ``time.perf_counter``].
        diagnostics: (arrival [s, ``time.monotonic``], key -> value) of each status of
            ``ik_controller`` on ``/diagnostics``.
    """

    def __init__(self, bench, node, executor, domain: int):
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        self.bench, self.node, self.executor, self.domain = bench, node, executor, domain
        self.arrivals, self.diagnostics = [], []
        clock = time.perf_counter
        node.create_subscription(Float64MultiArray, bench.COMMAND_TOPIC,
                                 lambda _: self.arrivals.append(clock()), bench.reliable())
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.trajectories = node.create_publisher(MultiDOFJointTrajectory,
                                                  '/ik_controller/trajectory', bench.reliable())
        self._trigger = Trigger
        self.reset_client = node.create_client(Trigger, '/arm_sim/reset')

    def listen_to_references(self) -> list:
        """Subscribe to the controller's reference topics (so it publishes them)."""
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64
        kinds = {'joint_reference': JointState, 'reference_pose': PoseStamped,
                 'current_pose': PoseStamped, 'tracking_error': Float64}
        return [self.node.create_subscription(kinds[topic], f'/ik_controller/{topic}',
                                              lambda _: None, 100)
                for topic in REFERENCE_TOPICS]

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name.startswith('ik_controller'):
                self.diagnostics.append(
                    (time.monotonic(), {kv.key: kv.value for kv in status.values}))

    def spin_until(self, condition, timeout: float) -> bool:
        """Spin until ``condition()`` holds or ``timeout`` [s] passed; whether it held."""
        return self.bench.spin_until(self.executor, condition, timeout)

    def drain(self) -> int:
        """Take what earlier processes sent (spin :data:`DRAIN_S`); the arrivals' count then."""
        self.bench.spin_timed(self.executor, DRAIN_S)
        return len(self.arrivals)

    def spin_while_running(self, process, condition, timeout: float, what: str) -> bool:
        """Spin until ``condition()`` holds or ``timeout`` [s] passed; whether it held.

        Raises:
            RuntimeError: when ``process`` (``what``) exits meanwhile.
        """
        held = self.spin_until(lambda: condition() or process.poll() is not None, timeout)
        if process.poll() is not None:
            raise RuntimeError(f'{what} exited with status {process.returncode} (its log: '
                               f'{process.log.name})')
        return held

    def wait_for_commands(self, process, since: int, what: str) -> None:
        """Spin until :data:`FLOWING_COMMANDS` commands arrived after index ``since``.

        Raises:
            RuntimeError: when they do not within :data:`START_TIMEOUT_S`, or ``process``
                (``what``) exits.
        """
        if not self.spin_while_running(
                process, lambda: len(self.arrivals) - since >= FLOWING_COMMANDS,
                START_TIMEOUT_S, what):
            raise RuntimeError(f'no commands from {what} within {START_TIMEOUT_S:g} s')

    def reset_arm(self) -> None:
        """Put the simulated arm back at its initial (ready) pose (``/arm_sim/reset``).

        Raises:
            RuntimeError: when arm_sim does not answer within :data:`START_TIMEOUT_S`.
        """
        if not self.spin_until(self.reset_client.service_is_ready, START_TIMEOUT_S):
            raise RuntimeError('arm_sim offers no ~/reset service')
        done = self.reset_client.call_async(self._trigger.Request())
        if not self.spin_until(done.done, START_TIMEOUT_S) or not done.result().success:
            raise RuntimeError('arm_sim did not reset')

    def state_since(self, since: float):
        """The controller's newest diagnostics state received after ``since`` [s, monotonic]."""
        if self.diagnostics and self.diagnostics[-1][0] > since:
            return self.diagnostics[-1][1].get('state')
        return None


# -- one stream, one round ------------------------------------------------------------------------

def interval_figures(arrivals, elapsed: float) -> dict:
    """The receiver's rate [Hz] and command intervals (p50, p99, max [ms]) over a window."""
    intervals = np.diff(np.asarray(arrivals, dtype=float)) * 1e3
    figures = {'commands_received': len(arrivals), 'window_s': elapsed,
               'receiver_rate_hz': len(arrivals) / elapsed if elapsed > 0 else float('nan')}
    if intervals.size:
        figures['interval_ms'] = {'p50': float(np.median(intervals)),
                                  'p99': float(np.percentile(intervals, 99)),
                                  'max': float(np.max(intervals))}
    else:
        figures['interval_ms'] = {'p50': float('nan'), 'p99': float('nan'),
                                  'max': float('nan')}
    return figures


def measure_window(receiver: Receiver, duration: float, stream, sim) -> dict:
    """Receive for ``duration`` [s]: the stream's figures and the CPU shares over the window.

    Args:
        receiver: the :class:`Receiver`.
        duration: the window [s].
        stream: the process publishing the commands (its CPU share is ``cpu_share``).
        sim: the ``arm_sim`` process.
    """
    first = len(receiver.arrivals)
    cpu_before = (cpu_seconds(stream.pid), cpu_seconds(sim.pid), time.process_time())
    elapsed = receiver.bench.spin_timed(receiver.executor, duration)
    cpu_after = (cpu_seconds(stream.pid), cpu_seconds(sim.pid), time.process_time())
    figures = interval_figures(receiver.arrivals[first:], elapsed)
    for key, before, after in zip(('cpu_share', 'arm_sim_cpu_share', 'receiver_cpu_share'),
                                  cpu_before, cpu_after):
        figures[key] = (after - before) / elapsed
    figures['command_publishers'] = receiver.node.count_publishers(receiver.bench.COMMAND_TOPIC)
    return figures


def measure_bare(bench, receiver: Receiver, model, duration: float, log_dir: str, sim,
                 name: str) -> dict:
    """One round of the floor: ``bare_timer_node.py`` started, measured and stopped."""
    from rclpy.qos import ReliabilityPolicy
    reliability = ('reliable' if names.STREAM.reliability == ReliabilityPolicy.RELIABLE
                   else 'best_effort')   # ik_controller's command QoS
    command = [sys.executable, os.path.join(HERE, 'bare_timer_node.py'),
               '--values', str(model.dof), '--depth', str(names.STREAM.depth),
               '--reliability', reliability, '--executor', 'events']
    first = receiver.drain()
    process = bench.start_process(command, receiver.domain, log_dir, name)
    try:
        receiver.wait_for_commands(process, first, 'the bare timer')
        bench.spin_timed(receiver.executor, SETTLE_S)
        figures = measure_window(receiver, duration, process, sim)
    finally:
        code = bench.stop_processes([process])[0]
    figures['exit_code'] = code
    return figures


def diagnostics_span(before, after) -> dict:
    """The controller's own timer figures between two of its diagnostics messages."""
    if before is None or after is None or 'missed_periods' not in after[1] \
            or 'missed_periods' not in before[1]:
        return {}
    span = after[0] - before[0]
    ticks = int(after[1]['timer_ticks']) - int(before[1]['timer_ticks'])
    missed = int(after[1]['missed_periods']) - int(before[1]['missed_periods'])
    return {'node_diagnostics_span_s': span, 'node_timer_ticks': ticks,
            'node_timer_rate_hz': ticks / span, 'node_missed_periods': missed,
            'node_missed_fraction': missed / (ticks + missed) if ticks + missed else 0.0}


def avoidance_seen(diagnostics) -> dict:
    """What the controller's diagnostics said of its collision avoidance over a window."""
    values = [v for _, v in diagnostics]
    pairs = [int(v['collision_pairs_within_influence']) for v in values
             if v.get('collision_pairs_within_influence', '').isdigit()]
    return {'reported_collision_avoidance': sorted({v.get('collision_avoidance', '?')
                                                    for v in values}),
            'closest_collision_pairs_seen': sorted({v['closest_collision_pair'] for v in values
                                                    if 'closest_collision_pair' in v}),
            'collision_pairs_within_influence_max': max(pairs) if pairs else 0}


def measure_controller(bench, receiver: Receiver, model, duration: float, log_dir: str, sim,
                       name: str, avoidance: bool, parameter_file: Optional[str] = None, *,
                       parameters: Sequence[str] = (), circle: Optional[Callable] = None,
                       resend_s: float = RESEND_TRAJECTORY_S) -> dict:
    """One round of ``ik_controller`` with avoidance on or off, tracking the circle.

    Besides the window's figures, the controller's start-up: from process start to its first
    command (``seconds_to_first_command``), to its first ``/diagnostics`` state past
    ``waiting`` and ``preparing`` (``seconds_to_ready``, to within the once-a-second
    diagnostics) and to ``tracking``; and ``started_epoch_s`` and ``log_file``, to find its
    log lines' times against its start.

    Args:
        bench: the ``run_all`` module.
        receiver: the :class:`Receiver`.
        model: the robot the controller drives (its joint count).
        duration: the window [s].
        log_dir: where the process's log goes.
        sim: the ``arm_sim`` process.
        name: the round's name (its log file's).
        avoidance: ``collision_avoidance``.
        parameter_file: a parameter file for the controller (the obstacles), or None.
        parameters: more ``name:=value`` parameters (another robot's description).
        circle: ``circle(seconds)`` gives (times [s], positions [m], velocities [m/s]) of a
            circle that lasts at least that long (default: ``bench.circle_for(model, ...)``,
            through the 7-DOF arm's ready hand).
        resend_s: the circle is sent again this often until the controller reports
            ``tracking`` [s] (a controller still building its collision model holds).
    """
    receiver.reset_arm()
    first = receiver.drain()
    first_diagnostics_of_process = len(receiver.diagnostics)
    command = bench.node_command('ik_controller',
                                 f'collision_avoidance:={str(avoidance).lower()}', *parameters)
    if parameter_file is not None:
        command += ['--params-file', parameter_file]
    started_epoch = time.time()
    started_clock = time.perf_counter()
    started = time.monotonic()
    process = bench.start_process(command, receiver.domain, log_dir, name)
    try:
        what = f'ik_controller ({name})'
        receiver.wait_for_commands(process, first, what)
        flowing = time.monotonic()
        first_command = receiver.arrivals[first] - started_clock
        if not receiver.spin_while_running(
                process, lambda: receiver.trajectories.get_subscription_count() > 0,
                START_TIMEOUT_S, what):
            raise RuntimeError(f'{what} takes no trajectory')
        # Long enough for the window after the last resend and the diagnostics after it.
        seconds = duration + resend_s + DIAGNOSTICS_WAIT_S + 2.0
        times, positions, velocities = (bench.circle_for(model, seconds) if circle is None
                                        else circle(seconds))
        message = bench.trajectory_message(times, positions, velocities)
        deadline = time.monotonic() + TRACKING_DEADLINE_S
        while True:
            sent = time.monotonic()
            receiver.trajectories.publish(message)
            if receiver.spin_while_running(
                    process, lambda: receiver.state_since(sent) == 'tracking',
                    min(resend_s, deadline - sent), what):
                break
            if time.monotonic() >= deadline:
                last = receiver.diagnostics[-1][1].get('state') if receiver.diagnostics else None
                raise RuntimeError(f'{what} did not report tracking within '
                                   f'{TRACKING_DEADLINE_S:g} s of its first commands (last '
                                   f'state: {last})')
        tracking = time.monotonic()
        before = receiver.diagnostics[-1]
        first_diagnostics = len(receiver.diagnostics) - 1
        figures = measure_window(receiver, duration, process, sim)
        closed = time.monotonic()
        receiver.spin_until(lambda: receiver.diagnostics[-1][0] > closed, DIAGNOSTICS_WAIT_S)
        after = receiver.diagnostics[-1] if receiver.diagnostics[-1][0] > closed else None
    finally:
        code = bench.stop_processes([process])[0]
    ready = next((arrival for arrival, values in
                  receiver.diagnostics[first_diagnostics_of_process:first_diagnostics + 1]
                  if values.get('state') not in NOT_READY_STATES), tracking)
    figures.update(diagnostics_span(before, after))
    figures.update(avoidance_seen(receiver.diagnostics[first_diagnostics:]))
    figures.update({'exit_code': code, 'collision_avoidance': avoidance,
                    'seconds_to_first_command': first_command,
                    'seconds_to_first_commands': flowing - started,
                    'seconds_to_ready': ready - started,
                    'started_epoch_s': started_epoch, 'log_file': process.log.name,
                    'seconds_to_tracking': tracking - started,
                    'state_at_start': before[1].get('state'),
                    'state_at_end': after[1].get('state') if after else None,
                    'running_at_end': bool(after and after[1].get('state') in RUNNING_STATES)})
    return figures


# -- the section ----------------------------------------------------------------------------------

def spread(values) -> dict:
    """Median, min and max of per-round values, and the values themselves."""
    a = np.asarray(values, dtype=float)
    return {'median': float(np.median(a)), 'min': float(np.min(a)), 'max': float(np.max(a)),
            'per_round': [float(v) for v in a]}


def variant_summary(runs: list) -> dict:
    """Medians over a stream's rounds of its figures."""
    def median(get):
        values = [get(r) for r in runs]
        values = [v for v in values if v is not None]
        return float(np.median(values)) if values else None
    out = {'rounds': len(runs),
           'receiver_rate_hz': median(lambda r: r['receiver_rate_hz']),
           'interval_ms': {key: median(lambda r, key=key: r['interval_ms'][key])
                           for key in ('p50', 'p99', 'max')},
           'cpu_share': median(lambda r: r['cpu_share']),
           'arm_sim_cpu_share': median(lambda r: r['arm_sim_cpu_share']),
           'receiver_cpu_share': median(lambda r: r['receiver_cpu_share'])}
    if runs and 'collision_avoidance' in runs[0]:
        out['node_missed_fraction'] = median(lambda r: r.get('node_missed_fraction'))
        out['node_timer_rate_hz'] = median(lambda r: r.get('node_timer_rate_hz'))
        out['seconds_to_tracking'] = median(lambda r: r['seconds_to_tracking'])
    return out


def bench_rate_ratio(bench, model, quick: bool, log_dir: str) -> dict:
    """The section: interleaved rounds of the three streams; ``bench`` is ``run_all``."""
    duration = 0.3 if quick else 10.0
    rounds = 1 if quick else 5   # the median of five shrugs off one round a stray load hit
    domain = bench.domain_id(120)
    obstacles = scene(bench.ready_hand(model))
    parameter_file = os.path.join(log_dir, 'rate_ratio_obstacles.yaml')
    write_parameter_file(parameter_file, obstacles)
    sim = bench.start_process(bench.node_command('arm_sim'), domain, log_dir,
                              'arm_sim_rate_ratio')
    try:
        with bench.ros_context(domain, 'events') as (_, node, executor):
            receiver = Receiver(bench, node, executor, domain)
            receiver.reset_arm()   # arm_sim up (its start-up loads both cores) before round 1
            runs = interleaved_rounds(bench, receiver, model, rounds, duration, log_dir, sim,
                                      'rate_ratio', parameter_file=parameter_file)
    finally:
        sim_code = bench.stop_processes([sim])[0]
    return {'duration_s': duration, 'rounds': rounds, 'control_rate_hz': 1000.0,
            'obstacles': len(obstacles), 'self_collision': True,
            'parameter_file': parameter_file, 'arm_sim_exit_code': sim_code,
            'targets': {'rate_ratio_at_least': RATE_RATIO_TARGET,
                        'p99_ratio_at_most': P99_RATIO_TARGET},
            'runs': runs, 'variants': {v: variant_summary(runs[v]) for v in VARIANTS},
            'ratios': ratios_to_bare(runs)}


def interleaved_rounds(bench, receiver: Receiver, model, rounds: int, duration: float,
                       log_dir: str, sim, prefix: str, variants=VARIANTS, **controller) -> dict:
    """``rounds`` rounds of the streams ``variants``, the order rotating from round to round.

    Args:
        bench: the ``run_all`` module.
        receiver: the :class:`Receiver` (``arm_sim`` up).
        model: the robot (its joint count: the bare timer sends as many values).
        rounds: how many rounds.
        duration: each stream's window [s].
        log_dir: where the processes' logs go.
        sim: the ``arm_sim`` process.
        prefix: the start of the processes' log names.
        **controller: what :func:`measure_controller` takes besides (``parameter_file``,
            ``parameters``, ``circle``, ``resend_s``).

    Returns:
        variant -> the figures of each of its rounds.
    """
    runs = {variant: [] for variant in variants}
    count = len(variants)
    for k in range(rounds):
        for variant in variants[k % count:] + variants[:k % count]:
            name = f'{prefix}_{variant}_{k}'
            if variant == 'bare':
                runs[variant].append(measure_bare(bench, receiver, model, duration, log_dir,
                                                  sim, name))
                continue
            listeners = receiver.listen_to_references() if variant.endswith('listened') else []
            try:
                runs[variant].append(measure_controller(
                    bench, receiver, model, duration, log_dir, sim, name,
                    variant.startswith('avoidance_on'), **controller))
            finally:
                for subscription in listeners:
                    receiver.node.destroy_subscription(subscription)
    return runs


def ratios_to_bare(runs: dict) -> dict:
    """Per controller variant, its rate and p99 interval over the bare timer's, round by round.

    Each is :func:`spread` of the per-round ratios; ``meets_targets`` compares their medians
    with :data:`RATE_RATIO_TARGET` and :data:`P99_RATIO_TARGET`.
    """
    out = {}
    bare = runs['bare']
    for variant in (v for v in CONTROLLERS if v in runs):
        rate = spread([c['receiver_rate_hz'] / b['receiver_rate_hz']
                       for b, c in zip(bare, runs[variant])])
        p99 = spread([c['interval_ms']['p99'] / b['interval_ms']['p99']
                      for b, c in zip(bare, runs[variant])])
        out[variant] = {'rate_over_bare': rate, 'p99_over_bare': p99,
                        'meets_targets': bool(rate['median'] >= RATE_RATIO_TARGET
                                              and p99['median'] <= P99_RATIO_TARGET)}
    return out


def table_rows(bench, results: dict, add) -> None:
    """Section 12's rows in ``run_all``'s table (``add(item, figure, ours, baseline, target)``)."""
    section = results.get('rate_ratio')
    if not section:
        return
    fmt = bench.fmt
    bare = section['variants']['bare']
    labels = {'avoidance_on_listened': 'the same, a client listening to the reference topics',
              'avoidance_on': 'collision avoidance on (self + 10 obstacles)',
              'avoidance_off': 'collision avoidance off (same obstacles)'}
    for variant in CONTROLLERS:
        ratios, figures = section['ratios'][variant], section['variants'][variant]
        rate, p99 = ratios['rate_over_bare'], ratios['p99_over_bare']
        missed = figures.get('node_missed_fraction')
        add(f'12. 1 kHz loop as processes, {labels[variant]}',
            'rate / p99 interval ÷ bare timer, median of rounds [min–max]',
            f"{fmt(rate['median'])}× [{fmt(rate['min'])}–{fmt(rate['max'])}]; p99 "
            f"{fmt(p99['median'])}× [{fmt(p99['min'])}–{fmt(p99['max'])}] "
            f"({'met' if ratios['meets_targets'] else 'not met'})",
            f"ik_controller {fmt(figures['receiver_rate_hz'], 5)} Hz, interval p50/p99/max "
            f"{fmt(figures['interval_ms']['p50'])}/{fmt(figures['interval_ms']['p99'])}/"
            f"{fmt(figures['interval_ms']['max'])} ms, {fmt(100 * figures['cpu_share'])} % of "
            f'a core, missed {fmt(None if missed is None else 100 * missed)} %; bare timer '
            f"{fmt(bare['receiver_rate_hz'], 5)} Hz, {fmt(bare['interval_ms']['p50'])}/"
            f"{fmt(bare['interval_ms']['p99'])}/{fmt(bare['interval_ms']['max'])} ms, "
            f"{fmt(100 * bare['cpu_share'])} % ({section['rounds']} rounds of "
            f"{section['duration_s']:g} s)",
            f'rate ≥ {RATE_RATIO_TARGET:g}×, p99 ≤ {P99_RATIO_TARGET:g}×')
