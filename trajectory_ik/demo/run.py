"""The demo behind ``make demo``.

arm_sim and ik_controller run as two processes over DDS; the 7-DOF arm's hand follows a circle
and a figure-eight; a table of hand errors and a plot come out. It exits by itself.

    python -m trajectory_ik.demo [--output DIR] [--realtime] [--speed M_PER_S] [--pliant]
                                 [--record RUN.mcap] [--view [--port PORT]] [--no-animation]
                                 [--robot {arm7,dual_arm}]

By default the two processes run in lock-step (one physics step per command, exchanged over
DDS), so the numbers are the method's own and the same on any machine. ``--realtime`` paces
the simulator to the wall clock at 1 kHz and runs the controller on its timer and /clock.

A recorder process records the run (``--record``: every topic of the loop, into a rosbag2
MCAP recording that ``ros2 bag`` and Foxglove open; otherwise only what the animation needs,
into ``DIR/animation.mcap``), and after the run ``DIR/demo.gif`` is rendered from it: the arm
drawing the two paths. ``--view`` also starts ``arm_view`` and prints the address of its 3-D
view.

``--pliant`` runs arm_sim in pliant mode and pushes the hand aside during each shape, then
draws the circle again with stiff servos and the same push (:mod:`.motions`); its table adds
the deviations the pushes caused, and its pictures are ``DIR/pliant.png`` and
``DIR/pliant.gif``. ``--robot dual_arm`` is the two-arm demo (:func:`run_dual_arm`).

What a demo shows of its results is the table of hand errors (:func:`print_table`) and the
plot of the paths (:func:`write_plot`). Each result (by label) holds the reference and
measured hand positions (N, 3) [m], their ``times`` since the trajectory's start [s] and
``errors`` [m], its ``duration`` [s] and ``length`` [m], and after a push (:mod:`.motions`)
``push`` [N] and the deviations ``pushed`` and ``end`` [m].
"""
from __future__ import annotations

import argparse
from contextlib import contextmanager
from dataclasses import dataclass
import os
import signal
import subprocess
import sys
import time
from typing import Optional, Sequence

import numpy as np

from trajectory_ik.core import TrajectoryIKError
from trajectory_ik.core.resources import own_share_directory
from trajectory_ik.demo.controller_client import ControllerClient
from trajectory_ik.demo.controller_client import spin_for
from trajectory_ik.demo.motions import DEMO_MOTIONS
from trajectory_ik.demo.motions import ModeSwitch
from trajectory_ik.demo.motions import Motion
from trajectory_ik.demo.motions import PLIANT_MOTIONS
from trajectory_ik.demo.motions import PLIANT_PUSH
from trajectory_ik.demo.motions import push_deviations
from trajectory_ik.demo.motions import shape_path
from trajectory_ik.demo.motions import WRENCH_TOPIC
from trajectory_ik.demo.recording import animation_topics
from trajectory_ik.ros.names import COMMAND_TOPIC
from trajectory_ik.ros.names import JOINT_STATES_TOPIC

JOINT_STATES = '/' + JOINT_STATES_TOPIC
COMMANDS = '/' + COMMAND_TOPIC
#: How long a trajectory may take to be accepted [s of wall time].
ACCEPT_TIMEOUT_S = 30.0
ROBOTS = ('arm7', 'dual_arm')


def start_process(module: str, ros_args: Sequence[str], log_dir: str,
                  name: str = '') -> subprocess.Popen:
    """``trajectory_ik.ros.<module>`` as a process of its own (as `ros2 run` would).

    Its output goes to ``log_dir/<name>.log`` (``name``: default the module's).
    """
    log = open(os.path.join(log_dir, (name or module) + '.log'), 'w')
    return subprocess.Popen([sys.executable, '-m', f'trajectory_ik.ros.{module}', '--ros-args',
                             *ros_args], stdout=log, stderr=subprocess.STDOUT)


def start_nodes(lockstep: bool, log_dir: str, arm_sim_args: Sequence[str] = ()) -> list:
    """Start arm_sim and ik_controller as their own processes."""
    common = ['-p', f'lockstep:={str(lockstep).lower()}']
    # The controller runs on the simulator's /clock, so a simulator that falls behind the
    # wall clock slows the reference with it instead of leaving the arm behind.
    return [start_process('arm_sim', common + list(arm_sim_args), log_dir),
            start_process('ik_controller', common + ['-p', 'use_sim_time:=true'], log_dir)]


def start_view(port: int, log_dir: str) -> subprocess.Popen:
    """Start ``arm_view`` serving its page on localhost:``port``."""
    return start_process('arm_view', ['-p', f'port:={port}'], log_dir)


def start_recorder(path: str, log_dir: str, topics: Optional[Sequence[str]] = None,
                   ros_args: Sequence[str] = ()) -> subprocess.Popen:
    """Start the recorder process, writing to ``path`` (``topics``: default all it knows).

    ``ros_args`` come first after ``--ros-args`` (a ``--params-file`` naming the robot).
    """
    topic_args = [] if topics is None else ['-p', f"topics:=[{', '.join(topics)}]"]
    return start_process('recorder', [*ros_args, '-p', f'path:={path}', *topic_args], log_dir)


def stop_nodes(processes: list) -> list:
    """SIGINT the processes (nodes send zero velocity and exit 0); return their exit codes."""
    for process in processes:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    codes = []
    for process in processes:
        try:
            codes.append(process.wait(timeout=15))
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            codes.append('killed')
    return codes


@dataclass
class DemoOptions:
    """What ``python -m trajectory_ik.demo`` was asked for (see the module docstring).

    Attributes:
        output: folder for the table's plot, the animation, the logs.
        lockstep: run the nodes in lock-step (else real time at 1 kHz).
        speed: hand speed [m/s].
        record: where to record every topic (a ``.mcap`` file or a bag folder), or None.
        view: start ``arm_view`` on ``port`` (localhost).
        animation: render ``output/<name>.gif`` after the run.
        pliant: the pliant demo (arm_sim in pliant mode, pushes; see :mod:`.motions`).
        robot: ``arm7``, or ``dual_arm`` for the two-arm demo (:func:`run_dual_arm`).
    """

    output: str = 'demo_output'
    lockstep: bool = True
    speed: float = 0.2
    record: Optional[str] = None
    view: bool = False
    port: int = 8080
    animation: bool = True
    pliant: bool = False
    robot: str = 'arm7'

    @property
    def name(self) -> str:
        """The name of the demo's plot and animation: ``demo``, ``pliant`` or ``dual_arm``."""
        if self.robot == 'dual_arm':
            return 'dual_arm'
        return 'pliant' if self.pliant else 'demo'

    @property
    def recording(self) -> Optional[str]:
        """The recording the run goes to: ``record``, else the animation's own, else none."""
        if self.record:
            return self.record
        return os.path.join(self.output, 'animation.mcap') if self.animation else None


def begin(options: DemoOptions, banner: str) -> int:
    """Make the output folder, drop an earlier run's animation recording, say what starts.

    Returns:
        The ROS domain the run is in: this machine only, in a domain of our own unless the
        caller chose one.
    """
    os.makedirs(options.output, exist_ok=True)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    domain = int(os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50)))
    recording = options.recording
    if recording and not options.record and os.path.exists(recording):
        os.remove(recording)   # the animation's recording of an earlier run
    print(f"{banner} ({'lock-step' if options.lockstep else 'real time, 1 kHz'}); logs in "
          f'{options.output}/', flush=True)
    return domain


@contextmanager
def demo_node(domain: int, name: str, executor_type):
    """The demo's own node in ``domain``, spun by an ``executor_type``; yields both."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node(name, context=context)
    executor = executor_type(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


def came_up(executor, processes: list, timeout_s: float, condition) -> bool:
    """Spin until ``condition()`` holds with every process alive; else say so (False)."""
    if spin_for(executor, timeout_s, condition) and all(p.poll() is None for p in processes):
        return True
    print('the nodes did not come up; see the logs', file=sys.stderr)
    return False


def run_demo(options: DemoOptions) -> int:
    """Run the whole demo; return the process exit status."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor

    if options.record and os.path.exists(options.record):
        print(f'{options.record} exists already: record to a new name', file=sys.stderr)
        return 2
    domain = begin(options, 'trajectory_ik demo: starting arm_sim'
                   f"{' in pliant mode' if options.pliant else ''} and ik_controller")
    recording, output = options.recording, options.output
    processes = start_nodes(options.lockstep, output,
                            ['-p', 'control_mode:=pliant'] if options.pliant else ())
    helpers = []   # stopped after the nodes, so the recording holds their last messages
    if recording:
        helpers.append(start_recorder(recording, output, None if options.record
                                      else animation_topics(pushes=options.pliant)))
    if options.view:
        helpers.append(start_view(options.port, output))
    results = None
    try:
        with demo_node(domain, 'trajectory_ik_demo', SingleThreadedExecutor) as (node, executor):
            client = ControllerClient(node)
            wrenches = (node.create_publisher(WrenchStamped, WRENCH_TOPIC, 10)
                        if options.pliant else None)
            # Who must be listening before the trajectories go: to the paths, us and the
            # recorder (the view listens to them only while a browser is connected); to the
            # joint states, the controller, the recorder and the view; to the commands, arm_sim
            # and a full recording's recorder (met late, it records a run without its first
            # commands); to the pushes, arm_sim.
            listeners = 1 + bool(recording)
            if not came_up(executor, processes + helpers, 30.0, lambda: (
                    client.answers(listeners)
                    and node.count_subscribers(JOINT_STATES) >= listeners + options.view
                    and node.count_subscribers(COMMANDS) >= 1 + bool(options.record)
                    and (wrenches is None or wrenches.get_subscription_count() > 0))):
                return 1
            if options.view:
                _announce_view(options.port)
            spin_for(executor, 0.5)
            switch = ModeSwitch(node, executor) if options.pliant else None
            if switch is not None:
                switch.mode = 'pliant'   # as started
            motions = PLIANT_MOTIONS if options.pliant else DEMO_MOTIONS
            results = run_shapes(executor, client, options.speed, motions, switch, wrenches)
            if options.view:
                _hold_view()
    finally:
        codes = stop_nodes(processes)
        helper_codes = stop_nodes(helpers)
    if results is None:
        return 1
    return report(options, results, codes, helper_codes,
                  [(label, r['began'], r['began'] + r['duration'] + 0.3)
                   for label, r in results.items()])


def print_table(results: dict) -> None:
    """The per-trajectory table of hand errors (and of the pushes' deviations, if any)."""
    pushed = any('push' in r for r in results.values())
    width = max([14] + [len(label) + 2 for label in results])
    print()
    print(f"{'trajectory':<{width}}{'length [m]':>11}{'time [s]':>10}{'RMS [mm]':>10}"
          f"{'max [mm]':>10}{'samples':>9}" + (f"{'push [N]':>10}{'end [mm]':>10}"
                                               if pushed else ''))
    for label, r in results.items():
        e = r['errors']
        row = (f'{label:<{width}}{r["length"]:>11.3f}{r["duration"]:>10.2f}'
               f'{1e3 * np.sqrt(np.mean(e ** 2)):>10.4f}{1e3 * np.max(e):>10.4f}{len(e):>9d}')
        if 'push' in r:
            row += f'{r["push"]:>10.1f}{1e3 * r["end"]:>10.4f}'
        print(row)
    print()


#: The title of each demo's plot.
PLOT_TITLES = {
    'demo': 'trajectory_ik: 7-DOF arm, ik_controller + arm_sim over ROS 2 topics',
    'pliant': 'trajectory_ik: arm_sim in pliant mode (soft joints) vs stiff servos, pushed',
    'dual_arm': 'trajectory_ik: two arms of one robot, two ik_controllers, one arm_sim',
}


def write_plot(results: dict, path: str, title: str = PLOT_TITLES['demo']) -> None:
    """Reference vs actual path (y–z plane) per trajectory, and hand error over time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(2, len(results), figsize=(5.5 * len(results), 8.5))
    axes = np.atleast_2d(axes).reshape(2, -1)
    for column, (label, r) in enumerate(results.items()):
        top, bottom = axes[0, column], axes[1, column]
        top.plot(r['reference'][:, 1], r['reference'][:, 2], '--', lw=2.5, color='0.6',
                 label='reference traj(t)')
        top.plot(r['actual'][:, 1], r['actual'][:, 2], '-', lw=1.0, color='tab:orange',
                 label='hand (measured)')
        top.set_title(f'{label}: hand path')
        top.set_xlabel('y [m]')
        top.set_ylabel('z [m]')
        top.set_aspect('equal', adjustable='datalim')
        top.legend(loc='upper right', fontsize=8)
        bottom.plot(r['times'], 1e3 * r['errors'], color='tab:blue', lw=0.8)
        bottom.set_title(f"{label}: hand error, RMS {1e3 * np.sqrt(np.mean(r['errors'] ** 2)):.3f}"
                         ' mm')
        bottom.set_xlabel('time [s]')
        bottom.set_ylabel('|reference − hand| [mm]')
        bottom.grid(alpha=0.3)
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)


def report(options: DemoOptions, results: dict, codes: list, helper_codes: list,
           segments: Sequence[tuple]) -> int:
    """Table, plot and animation of a finished run; return the exit status.

    ``segments``: what the animation shows, ``(caption, start, end)`` each (:class:`.Segment`).
    """
    output, recording = options.output, options.recording
    print_table(results)
    if options.pliant:
        print(f'push: {PLIANT_PUSH.describe()} of each trajectory; end: the hand '
              'error at the end\n')
    plot = os.path.join(output, options.name + '.png')
    write_plot(results, plot, PLOT_TITLES[options.name])
    print(f'plot written to {plot}; nodes exited with {codes}')
    if options.record:
        print(f'recording written to {options.record}')
    if helper_codes and any(code != 0 for code in helper_codes):
        print(f'the recorder or the view exited with {helper_codes}; see the logs',
              file=sys.stderr)
        return 1
    if options.animation:
        from trajectory_ik.demo.animation import Segment
        from trajectory_ik.demo.animation import write_animation
        write_animation(recording, os.path.join(output, options.name + '.gif'),
                        [Segment(*segment) for segment in segments], robot=options.robot)
    return 0 if all(code == 0 for code in codes) else 1


def started(executor, client: ControllerClient, sequence: int) -> Optional[float]:
    """Wait for trajectory ``sequence``'s start [controller time, s] (None: not accepted).

    Raises:
        TrajectoryError: if the controller rejected it.
    """
    spin_for(executor, ACCEPT_TIMEOUT_S, lambda: client.start_time(sequence) is not None)
    return client.start_time(sequence)


def run_shapes(executor, client: ControllerClient, speed: float,
               motions: Sequence[Motion] = DEMO_MOTIONS, switch: Optional[ModeSwitch] = None,
               wrenches=None) -> Optional[dict]:
    """Draw each motion's shape in turn; return their results (None: the loop stalled).

    Args:
        executor, client: spinning the demo's node; the controller's client.
        speed: hand speed [m/s].
        motions: what to draw, in which control mode, with which push.
        switch: sets arm_sim's control mode (needed by motions that name one).
        wrenches: the publisher of ``arm_sim/external_wrench`` (needed by pushes).

    Returns:
        By label: reference and measured hand paths, ``times`` since the start [s], errors,
        duration, length, ``began`` (the controller time [s] the trajectory started at), and
        with a push, ``push`` [N] and the :func:`.motions.push_deviations`.
    """
    results = {}
    for motion in motions:
        if motion.control_mode is not None:
            switch.set(motion.control_mode)
        times, positions, velocities = shape_path(motion.shape, client.hand().copy(), speed)
        began = started(executor, client, client.send(times, positions, velocities))
        if began is None:
            print(f'{motion.label}: the trajectory was not accepted', file=sys.stderr)
            return None
        if motion.push is not None:
            for msg in motion.push.messages(began):
                wrenches.publish(msg)
        if not follow(executor, {motion.label: (client, began)}, times[-1] + 0.3):
            return None
        results[motion.label] = result = client.drawn(began, times, positions)
        if motion.push is not None:
            result.update(push=float(np.linalg.norm(motion.push.force)),
                          **push_deviations(result['times'], result['errors'], motion.push))
        spin_for(executor, 0.3)
    return results


def follow(executor, drawing: dict, duration: float) -> bool:
    """Spin until each controller's paths reach its start + ``duration`` [s], showing progress.

    ``drawing``: by label, ``(client, began)``, began the controller time [s] its trajectory
    started at. False (said on stderr) if the loop stalled.
    """
    wall = time.monotonic()
    next_report = 0.0
    while True:
        elapsed = min(client.latest - began for client, began in drawing.values())
        if elapsed >= duration:
            return True
        if time.monotonic() - wall > 30 * duration + 30:
            print('the loop stalled', file=sys.stderr)
            return False
        if elapsed >= next_report:
            for label, (client, began) in drawing.items():
                _, reference, executed = client.pairs(client.latest - 0.05)
                error = np.linalg.norm(reference[-1] - executed[-1]) if len(reference) else 0.0
                progress = max(min((client.latest - began) / duration, 1), 0)
                print(f'  {label:>20}: {100 * progress:5.1f}%  hand error {1e3 * error:7.3f} mm',
                      flush=True)
            next_report += 0.5
        spin_for(executor, 0.05)


#: Each arm of the two-arm robot: its controller's name, its command group, and the shape
#: its hand draws.
DUAL_ARMS = (('left_ik', 'left_arm_controller', 'circle'),
             ('right_ik', 'right_arm_controller', 'figure-eight'))
DUAL_ARM_SPEED = 0.15   # [m/s], each hand


def dual_arm_config() -> str:
    """The parameter file of the two-arm set-up."""
    return os.path.join(own_share_directory(), 'config', 'dual_arm.yaml')


def start_dual_arm_nodes(output: str, lockstep: bool) -> list:
    """arm_sim and the two controllers of the two-arm robot, started as a user types them."""
    common = ['--params-file', dual_arm_config(), '-p', f'lockstep:={str(lockstep).lower()}']
    processes = [start_process('arm_sim', common, output)]
    for name, group, _ in DUAL_ARMS:
        processes.append(start_process(
            'ik_controller', ['-r', f'__node:={name}',
                              '-r', f'forward_velocity_controller/commands:={group}/commands',
                              *common], output, name))
    return processes


def draw_both_shapes(executor, hands: dict) -> dict:
    """Send each hand its shape at once; wait until both are drawn; return their results.

    Returns:
        By "controller: shape", as :meth:`.ControllerClient.drawn` gives them; empty if a
        trajectory was not accepted or the loop stalled.
    """
    plans = {}
    for name, _, shape in DUAL_ARMS:
        hand = hands[name]
        times, positions, velocities = shape_path(shape, hand.hand().copy(), DUAL_ARM_SPEED,
                                                  radius=0.08, size=0.1)
        plans[name] = (shape, hand.send(times, positions, velocities), times, positions)
    began = {name: started(executor, hands[name], plan[1]) for name, plan in plans.items()}
    if None in began.values():
        print('the trajectories were not accepted', file=sys.stderr)
        return {}
    labels = {name: f'{name}: {plan[0]}' for name, plan in plans.items()}
    if not follow(executor, {labels[name]: (hands[name], began[name]) for name in plans},
                  max(plan[2][-1] for plan in plans.values()) + 0.3):
        return {}
    return {labels[name]: hands[name].drawn(began[name], times, positions)
            for name, (_, _, times, positions) in plans.items()}


def run_dual_arm(options: DemoOptions) -> int:
    """Run the two-arm demo (``--robot dual_arm``); return the exit status.

    One robot, two controllers, two hands drawing two shapes at once. The bundled dual-arm
    robot (``urdf/dual_arm.urdf.xacro``) runs in one arm_sim with a command group per arm, and
    each arm has its own ik_controller (``left_ik``, ``right_ik``), started the way
    ``config/dual_arm.yaml`` says: renamed with ``-r __node:=...`` and their commands remapped
    to their group's topic. The left hand draws a circle, the right hand a figure-eight, at the
    same time; a table of hand errors and a plot (``DIR/dual_arm.png``) come out. A recorder
    (with the same parameter file, so its ``robot_description`` is the whole robot) records the
    joint states and both controllers' paths into ``DIR/animation.mcap``, and after the run
    ``DIR/dual_arm.gif`` is rendered from it, as for the single arm.

    In lock-step, arm_sim steps once both controllers answered each state; ``--realtime`` runs
    the controllers on their timers.
    """
    from rclpy.experimental import EventsExecutor

    domain = begin(options, 'trajectory_ik dual-arm demo: arm_sim, left_ik and right_ik')
    recording, output = options.recording, options.output
    processes = start_dual_arm_nodes(output, options.lockstep)
    topics = animation_topics([name for name, _, _ in DUAL_ARMS])
    recorder = [start_recorder(recording, output, topics, ros_args=[
        '--params-file', dual_arm_config()])] if recording else []
    results = {}
    try:
        with demo_node(domain, 'trajectory_ik_dual_arm_demo', EventsExecutor) as ros:
            node, executor = ros
            hands = {name: ControllerClient(node, name) for name, _, _ in DUAL_ARMS}
            listeners = 1 + bool(recording)   # of each path: us and the recorder
            if not came_up(executor, processes + recorder, 60.0, lambda: all(
                    hand.answers(listeners) for hand in hands.values())
                    and node.count_subscribers(JOINT_STATES) >= len(DUAL_ARMS) + bool(recording)):
                return 1
            wall = time.monotonic()
            results = draw_both_shapes(executor, hands)
            if results:
                print(f'both shapes drawn in {time.monotonic() - wall:.1f} s of wall time')
    finally:
        codes = stop_nodes(processes)
        recorder_codes = stop_nodes(recorder)
    if not results:
        return 1
    start = min(r['began'] for r in results.values())
    end = max(r['began'] + r['duration'] for r in results.values()) + 0.3
    return report(options, results, codes, recorder_codes, [(', '.join(results), start, end)])


def _announce_view(port: int) -> None:
    print(f'arm_view: the 3-D view is at http://127.0.0.1:{port} (open it in a browser)',
          flush=True)
    if sys.stdin.isatty():
        input('press Enter to start the trajectories ')


def _hold_view() -> None:
    if sys.stdin.isatty():
        try:
            input('done: press Enter (or Ctrl-C) to close the view ')
        except EOFError:
            pass


def parser() -> argparse.ArgumentParser:
    """The command line of ``python -m trajectory_ik.demo`` (every demo's options)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--robot', choices=ROBOTS, default='arm7',
                        help='arm7: the 7-DOF arm (default); dual_arm: two arms of one robot, '
                        'two controllers (takes --output, --realtime, --no-animation)')
    parser.add_argument('--output', default='demo_output', help='folder for the plot and logs')
    parser.add_argument('--realtime', action='store_true',
                        help='pace the simulator to the wall clock instead of lock-step')
    parser.add_argument('--speed', type=float, default=0.2, help='hand speed [m/s]')
    parser.add_argument('--pliant', action='store_true',
                        help='arm_sim in pliant mode (soft joints), the hand pushed aside '
                        'during each shape, then the circle with stiff servos and the same '
                        'push: DIR/pliant.png and DIR/pliant.gif')
    parser.add_argument('--record', metavar='PATH',
                        help='record every topic into a rosbag2 MCAP recording (PATH.mcap: '
                        'one file; else a bag folder)')
    parser.add_argument('--view', action='store_true',
                        help='start arm_view and print the address of its 3-D view')
    parser.add_argument('--port', type=int, default=8080, help="arm_view's port (--view)")
    parser.add_argument('--no-animation', dest='animation', action='store_false',
                        help='do not render the animation (DIR/demo.gif, pliant.gif or '
                        'dual_arm.gif)')
    return parser


def main(argv=None) -> None:
    """Entry point of ``make demo`` and ``python -m trajectory_ik.demo``."""
    command_line = parser()
    args = command_line.parse_args(argv)
    if args.robot == 'dual_arm':
        defaults = command_line.parse_args([])
        others = [f'--{name.replace("_", "-")}' for name in ('speed', 'pliant', 'record', 'view',
                                                             'port')
                  if getattr(args, name) != getattr(defaults, name)]
        if others:
            command_line.error(f"--robot dual_arm does not take {', '.join(others)}")
    given = vars(args)
    options = DemoOptions(lockstep=not given.pop('realtime'), **given)
    try:
        sys.exit(run_dual_arm(options) if args.robot == 'dual_arm' else run_demo(options))
    except KeyboardInterrupt:
        sys.exit(130)
    except TrajectoryIKError as exc:
        print(f'trajectory_ik demo: {exc}', file=sys.stderr)
        sys.exit(1)


if __name__ == '__main__':
    main()
