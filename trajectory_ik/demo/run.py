"""The demo behind ``make demo``.

arm_sim and ik_controller run as two processes over DDS; the 7-DOF arm's hand follows a circle
and a figure-eight; a table of hand errors and a plot come out. It exits by itself.

    python -m trajectory_ik.demo [--output DIR] [--realtime] [--speed M_PER_S]
                                 [--record RUN.mcap] [--view [--port PORT]] [--no-animation]

By default the two processes run in lock-step (one physics step per command, exchanged over
DDS), so the numbers are the method's own and the same on any machine. ``--realtime`` paces
the simulator to the wall clock at 1 kHz and runs the controller on its timer and /clock.

A recorder process records the run (``--record``: every topic of the loop, into a rosbag2
MCAP recording that ``ros2 bag`` and Foxglove open; otherwise only what the animation needs,
into ``DIR/animation.mcap``), and after the run ``DIR/demo.gif`` is rendered from it: the arm
drawing the two paths. ``--view`` also starts ``arm_view`` and prints the address of its 3-D
view.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import os
import signal
import subprocess
import sys
import time
from typing import Optional

import numpy as np

from trajectory_ik.core.errors import TrajectoryIKError
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.demo.recording import ANIMATION_TOPICS
from trajectory_ik.demo.recording import start_recorder

SHAPES = ('circle', 'figure-eight')
EXECUTED_PATH = '/ik_controller/executed_path'
JOINT_STATES = '/joint_states'


def start_nodes(lockstep: bool, log_dir: str) -> list:
    """Start arm_sim and ik_controller as their own processes (as `ros2 run` would)."""
    env = dict(os.environ)
    common = ['--ros-args', '-p', f'lockstep:={str(lockstep).lower()}']
    # The controller runs on the simulator's /clock, so a simulator that falls behind the
    # wall clock slows the reference with it instead of leaving the arm behind.
    extra = {'arm_sim': [], 'ik_controller': ['-p', 'use_sim_time:=true']}
    processes = []
    for module in ('arm_sim', 'ik_controller'):
        log = open(os.path.join(log_dir, module + '.log'), 'w')
        processes.append(subprocess.Popen(
            [sys.executable, '-m', f'trajectory_ik.ros.{module}'] + common + extra[module],
            env=env, stdout=log, stderr=subprocess.STDOUT))
    return processes


def stop_nodes(processes: list) -> list:
    """SIGINT both nodes (they send zero velocity and exit 0); return their exit codes."""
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


class DemoClient:
    """Sends the trajectories and records the hand paths the controller reports.

    It listens only to ``~/reference_path`` and ``~/executed_path`` (2 Hz, the RViz outputs),
    so it hardly loads the machine: pairs of r_n and the measured hand f(q_n) every 20 ms.
    """

    def __init__(self, context):
        from nav_msgs.msg import Path
        import rclpy
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        self.node = rclpy.create_node('trajectory_ik_demo', context=context)
        self.reference = {}   # stamp [s] -> reference position r_n
        self.executed = {}    # stamp [s] -> measured hand position f(q_n)
        self.node.create_subscription(Path, '/ik_controller/reference_path',
                                      lambda m: self._on_path(m, self.reference), 10)
        self.node.create_subscription(Path, '/ik_controller/executed_path',
                                      lambda m: self._on_path(m, self.executed), 10)
        self.publisher = self.node.create_publisher(MultiDOFJointTrajectory,
                                                    '/ik_controller/trajectory', 10)

    @staticmethod
    def _on_path(msg, into: dict) -> None:
        for pose in msg.poses:
            p = pose.pose.position
            stamp = round(pose.header.stamp.sec + 1e-9 * pose.header.stamp.nanosec, 6)
            into[stamp] = np.array([p.x, p.y, p.z])

    @property
    def latest(self) -> float:
        """The newest instant both paths have reached [controller time, s]."""
        common = self.reference.keys() & self.executed.keys()
        return max(common) if common else -1.0

    def hand(self) -> np.ndarray:
        """The latest measured hand position."""
        return self.executed[max(self.executed)]

    def pairs(self, since: float) -> tuple:
        """(stamps, reference, executed) from ``since`` on, in time order."""
        stamps = sorted(t for t in self.reference.keys() & self.executed.keys() if t >= since)
        return (np.array(stamps), np.array([self.reference[t] for t in stamps]),
                np.array([self.executed[t] for t in stamps]))

    def send(self, times, positions, velocities):
        from builtin_interfaces.msg import Duration
        from geometry_msgs.msg import Transform
        from geometry_msgs.msg import Twist
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint
        msg = MultiDOFJointTrajectory()
        msg.header.frame_id = 'base_link'
        for t, p, v in zip(times, positions, velocities):
            transform = Transform()
            (transform.translation.x, transform.translation.y,
             transform.translation.z) = (float(x) for x in p)
            twist = Twist()
            twist.linear.x, twist.linear.y, twist.linear.z = (float(x) for x in v)
            msg.points.append(MultiDOFJointTrajectoryPoint(
                transforms=[transform], velocities=[twist],
                time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))))
        self.publisher.publish(msg)


def spin_for(executor, seconds: float, condition=None) -> bool:
    """Spin for up to ``seconds`` of wall time, or until ``condition()`` holds."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
        if condition is not None and condition():
            return True
    return condition is None


@dataclass
class DemoOptions:
    """What ``python -m trajectory_ik.demo`` was asked for (see the module docstring).

    Attributes:
        output: folder for the table's plot, the animation, the logs.
        lockstep: run the two nodes in lock-step (else real time at 1 kHz).
        speed: hand speed [m/s].
        record: where to record every topic (a ``.mcap`` file or a bag folder), or None.
        view: start ``arm_view`` on ``port`` (localhost).
        animation: render ``output/demo.gif`` after the run.
    """

    output: str = 'demo_output'
    lockstep: bool = True
    speed: float = 0.2
    record: Optional[str] = None
    view: bool = False
    port: int = 8080
    animation: bool = True

    @property
    def recording(self) -> Optional[str]:
        """The recording the run goes to: ``record``, else the animation's own, else none."""
        if self.record:
            return self.record
        return os.path.join(self.output, 'animation.mcap') if self.animation else None


def start_view(port: int, log_dir: str) -> subprocess.Popen:
    """Start ``arm_view`` serving its page on localhost:``port``."""
    log = open(os.path.join(log_dir, 'arm_view.log'), 'w')
    return subprocess.Popen([sys.executable, '-m', 'trajectory_ik.ros.arm_view', '--ros-args',
                             '-p', f'port:={port}'], stdout=log, stderr=subprocess.STDOUT)


def run_demo(options: DemoOptions) -> int:
    """Run the whole demo; return the process exit status."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    output = options.output
    os.makedirs(output, exist_ok=True)
    # Stay on this machine, in a domain of our own unless the caller chose one.
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
    recording = options.recording
    if options.record and os.path.exists(options.record):
        print(f'{options.record} exists already: record to a new name', file=sys.stderr)
        return 2
    if recording and not options.record and os.path.exists(recording):
        os.remove(recording)   # the animation's recording of an earlier run
    print(f'trajectory_ik demo: starting arm_sim and ik_controller '
          f"({'lock-step' if options.lockstep else 'real time, 1 kHz'}); logs in {output}/",
          flush=True)
    processes = start_nodes(options.lockstep, output)
    helpers = []   # stopped after the nodes, so the recording holds their last messages
    if recording:
        helpers.append(start_recorder(recording, output, None if options.record
                                      else ANIMATION_TOPICS))
    if options.view:
        helpers.append(start_view(options.port, output))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    executor = SingleThreadedExecutor(context=context)
    client = DemoClient(context)
    executor.add_node(client.node)
    # Who must be listening before the trajectories go: to the paths, us and the recorder (the
    # view listens to them only while a browser is connected); to the joint states, the
    # controller, the recorder and the view.
    path_listeners = 1 + bool(recording)
    state_listeners = 1 + bool(recording) + options.view
    results = None
    try:
        ready = spin_for(executor, 30.0, lambda: client.latest > 0.0
                         and client.publisher.get_subscription_count() > 0
                         and client.node.count_subscribers(EXECUTED_PATH) >= path_listeners
                         and client.node.count_subscribers(JOINT_STATES) >= state_listeners)
        if not ready or any(p.poll() is not None for p in processes + helpers):
            print('the nodes did not come up; see the logs', file=sys.stderr)
            return 1
        if options.view:
            _announce_view(options.port)
        spin_for(executor, 0.5)
        results = run_shapes(executor, client, options.speed)
        if options.view:
            _hold_view()
    finally:
        client.node.destroy_node()
        context.try_shutdown()
        codes = stop_nodes(processes)
        helper_codes = stop_nodes(helpers)
    if results is None:
        return 1
    print_table(results)
    plot = os.path.join(output, 'demo.png')
    write_plot(results, plot)
    print(f'plot written to {plot}; nodes exited with {codes}')
    if options.record:
        print(f'recording written to {options.record}')
    if helper_codes and any(code != 0 for code in helper_codes):
        print(f'the recorder or the view exited with {helper_codes}; see the logs',
              file=sys.stderr)
        return 1
    if options.animation:
        _write_animation(recording, os.path.join(output, 'demo.gif'), results)
    return 0 if all(code == 0 for code in codes) else 1


def run_shapes(executor, client: 'DemoClient', speed: float) -> Optional[dict]:
    """Send the circle, then the figure-eight; return their results (None: the loop stalled).

    Each result: reference and measured hand paths, errors, duration, length and ``began``,
    the controller time [s] the trajectory was sent at.
    """
    results = {}
    for shape in SHAPES:
        start = client.hand().copy()
        if shape == 'circle':
            times, positions, velocities = paths.circle(start, radius=0.1, speed=speed)
        else:
            times, positions, velocities = paths.figure_eight(start, size=0.12, speed=speed)
        began = client.latest   # the controller's own time (simulated in lock-step)
        client.send(times, positions, velocities)
        wall = time.monotonic()
        duration = times[-1] + 0.3
        next_report = 0.0
        while client.latest - began < duration:
            if time.monotonic() - wall > 20 * duration + 30:
                print('the loop stalled', file=sys.stderr)
                return None
            elapsed = client.latest - began
            if elapsed >= next_report:
                _, reference, executed = client.pairs(client.latest - 0.05)
                error = (np.linalg.norm(reference[-1] - executed[-1])
                         if len(reference) else 0.0)
                print(f'  {shape:>12}: {100 * min(elapsed / duration, 1):5.1f}%  '
                      f'hand error {1e3 * error:7.3f} mm', flush=True)
                next_report += 0.5
            spin_for(executor, 0.05)
        stamps, reference, executed = client.pairs(began)
        keep = stamps <= began + duration
        results[shape] = dict(
            reference=reference[keep], actual=executed[keep],
            errors=np.linalg.norm(reference[keep] - executed[keep], axis=1),
            duration=times[-1], length=_path_length(positions), began=began)
        spin_for(executor, 0.3)
    return results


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


def _write_animation(recording: str, path: str, results: dict, robot: str = 'arm7') -> None:
    """The animation of the run, rendered from its recording (one segment per shape).

    ``robot`` names the demo's camera in :data:`trajectory_ik.demo.animation.CAMERAS`: a demo
    of another robot (``--robot dual_arm``) adds its camera there and passes its name.
    """
    from trajectory_ik.demo.animation import animate
    from trajectory_ik.demo.animation import CAMERAS
    from trajectory_ik.demo.animation import Segment

    segments = [Segment(shape, r['began'], r['began'] + r['duration'] + 0.3)
                for shape, r in results.items()]
    started = time.monotonic()
    frames = animate(recording, path, segments=segments, camera=CAMERAS[robot])
    print(f'animation written to {path} ({frames} frames, '
          f'{os.path.getsize(path) / 1e6:.1f} MB, rendered in {time.monotonic() - started:.1f} s)')


def _path_length(positions: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1)))


def print_table(results: dict) -> None:
    """The per-trajectory table of hand errors."""
    print()
    print(f"{'trajectory':<14}{'length [m]':>11}{'time [s]':>10}{'RMS [mm]':>10}"
          f"{'max [mm]':>10}{'samples':>9}")
    for shape, r in results.items():
        e = r['errors']
        print(f'{shape:<14}{r["length"]:>11.3f}{r["duration"]:>10.2f}'
              f'{1e3 * np.sqrt(np.mean(e ** 2)):>10.4f}{1e3 * np.max(e):>10.4f}{len(e):>9d}')
    print()


def write_plot(results: dict, path: str) -> None:
    """Reference vs actual path (y–z plane) per trajectory, and hand error over time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(2, len(results), figsize=(5.5 * len(results), 8.5))
    axes = np.atleast_2d(axes).reshape(2, -1)
    for column, (shape, r) in enumerate(results.items()):
        top, bottom = axes[0, column], axes[1, column]
        top.plot(r['reference'][:, 1], r['reference'][:, 2], '--', lw=2.5, color='0.6',
                 label='reference traj(t)')
        top.plot(r['actual'][:, 1], r['actual'][:, 2], '-', lw=1.0, color='tab:orange',
                 label='hand (measured)')
        top.set_title(f'{shape}: hand path')
        top.set_xlabel('y [m]')
        top.set_ylabel('z [m]')
        top.set_aspect('equal', adjustable='datalim')
        top.legend(loc='upper right', fontsize=8)
        t = np.arange(len(r['errors'])) * r['duration'] / max(len(r['errors']), 1)
        bottom.plot(t, 1e3 * r['errors'], color='tab:blue', lw=0.8)
        bottom.set_title(f"{shape}: hand error, RMS {1e3 * np.sqrt(np.mean(r['errors'] ** 2)):.3f}"
                         ' mm')
        bottom.set_xlabel('time [s]')
        bottom.set_ylabel('|reference − hand| [mm]')
        bottom.grid(alpha=0.3)
    figure.suptitle('trajectory_ik: 7-DOF arm, ik_controller + arm_sim over ROS 2 topics')
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)


def main(argv=None) -> None:
    """Entry point of ``make demo``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--output', default='demo_output', help='folder for the plot and logs')
    parser.add_argument('--realtime', action='store_true',
                        help='pace the simulator to the wall clock instead of lock-step')
    parser.add_argument('--speed', type=float, default=0.2, help='hand speed [m/s]')
    parser.add_argument('--record', metavar='PATH',
                        help='record every topic into a rosbag2 MCAP recording (PATH.mcap: '
                        'one file; else a bag folder)')
    parser.add_argument('--view', action='store_true',
                        help='start arm_view and print the address of its 3-D view')
    parser.add_argument('--port', type=int, default=8080, help="arm_view's port (--view)")
    parser.add_argument('--no-animation', dest='animation', action='store_false',
                        help='do not render DIR/demo.gif')
    args = parser.parse_args(argv)
    options = DemoOptions(output=args.output, lockstep=not args.realtime, speed=args.speed,
                          record=args.record, view=args.view, port=args.port,
                          animation=args.animation)
    try:
        sys.exit(run_demo(options))
    except KeyboardInterrupt:
        sys.exit(130)
    except TrajectoryIKError as exc:
        print(f'trajectory_ik demo: {exc}', file=sys.stderr)
        sys.exit(1)


if __name__ == '__main__':
    main()
