"""The two-arm demo: one robot, two controllers, two hands drawing two shapes at once.

    python -m trajectory_ik.demo --robot dual_arm [--output DIR] [--realtime]

The bundled dual-arm robot (``urdf/dual_arm.urdf.xacro``) runs in one arm_sim with a command
group per arm, and each arm has its own ik_controller (``left_ik``, ``right_ik``), started the
way ``config/dual_arm.yaml`` says: renamed with ``-r __node:=...`` and their commands remapped
to their group's topic. The left hand draws a circle, the right hand a figure-eight, at the
same time; a table of hand errors and a plot (``DIR/dual_arm.png``) come out.

By default the processes run in lock-step (arm_sim steps once both controllers answered each
state), so the numbers are the method's own on any machine; ``--realtime`` paces the simulator
to the wall clock at 1 kHz and runs the controllers on their timers.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from trajectory_ik.core.resources import own_share_directory
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.demo.run import print_table
from trajectory_ik.demo.run import spin_for
from trajectory_ik.demo.run import stop_nodes

#: Each arm: its controller's name, its command group, and the shape its hand draws.
ARMS = (('left_ik', 'left_arm_controller', 'circle'),
        ('right_ik', 'right_arm_controller', 'figure-eight'))


def config_path() -> str:
    """The parameter file of the two-arm set-up."""
    return os.path.join(own_share_directory(), 'config', 'dual_arm.yaml')


def node_commands(lockstep: bool) -> dict:
    """The command lines of arm_sim and the two controllers, as a user types them."""
    common = ['--params-file', config_path(), '-p', f'lockstep:={str(lockstep).lower()}']
    commands = {'arm_sim': [sys.executable, '-m', 'trajectory_ik.ros.arm_sim', '--ros-args',
                            *common]}
    for name, group, _ in ARMS:
        commands[name] = [sys.executable, '-m', 'trajectory_ik.ros.ik_controller', '--ros-args',
                          '-r', f'__node:={name}',
                          '-r', f'forward_velocity_controller/commands:={group}/commands',
                          *common]
    return commands


class HandRecorder:
    """One controller's reference and measured hand paths (its 2 Hz RViz outputs)."""

    def __init__(self, node, name: str):
        from nav_msgs.msg import Path
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        self.reference, self.executed = {}, {}
        node.create_subscription(Path, f'/{name}/reference_path',
                                 lambda m: self._on_path(m, self.reference), 10)
        node.create_subscription(Path, f'/{name}/executed_path',
                                 lambda m: self._on_path(m, self.executed), 10)
        self.publisher = node.create_publisher(MultiDOFJointTrajectory, f'/{name}/trajectory',
                                               10)

    @staticmethod
    def _on_path(msg, into: dict) -> None:
        for pose in msg.poses:
            p, stamp = pose.pose.position, pose.header.stamp
            into[round(stamp.sec + 1e-9 * stamp.nanosec, 6)] = np.array([p.x, p.y, p.z])

    @property
    def latest(self) -> float:
        """The newest instant both paths have reached [controller time, s] (−1: none)."""
        common = self.reference.keys() & self.executed.keys()
        return max(common) if common else -1.0

    def pairs(self, since: float, until: float) -> tuple:
        """(reference, executed) positions between two instants, in time order."""
        stamps = sorted(t for t in self.reference.keys() & self.executed.keys()
                        if since <= t <= until)
        return (np.array([self.reference[t] for t in stamps]),
                np.array([self.executed[t] for t in stamps]))

    def send(self, times, positions, velocities) -> None:
        """Send timed hand waypoints, in the controller's base frame, to start on receipt."""
        from builtin_interfaces.msg import Duration
        from geometry_msgs.msg import Transform
        from geometry_msgs.msg import Twist
        from trajectory_msgs.msg import MultiDOFJointTrajectory
        from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint
        msg = MultiDOFJointTrajectory()
        for t, p, v in zip(times, positions, velocities):
            transform, twist = Transform(), Twist()
            (transform.translation.x, transform.translation.y,
             transform.translation.z) = (float(x) for x in p)
            twist.linear.x, twist.linear.y, twist.linear.z = (float(x) for x in v)
            msg.points.append(MultiDOFJointTrajectoryPoint(
                transforms=[transform], velocities=[twist],
                time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))))
        self.publisher.publish(msg)


def shape_from(shape: str, start: np.ndarray) -> tuple:
    """The timed waypoints of a shape through the hand's ``start`` (y–z plane)."""
    if shape == 'circle':
        return paths.circle(start, radius=0.08, speed=0.15)
    return paths.figure_eight(start, size=0.1, speed=0.15)


def run(output: str, lockstep: bool) -> int:
    """Run the two-arm demo; return the exit status."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    os.makedirs(output, exist_ok=True)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(150 + os.getpid() % 50))
    print(f'trajectory_ik dual-arm demo: arm_sim, left_ik and right_ik '
          f"({'lock-step' if lockstep else 'real time, 1 kHz'}); logs in {output}/", flush=True)
    processes = [subprocess.Popen(command, stdout=open(os.path.join(output, f'{name}.log'), 'w'),
                                  stderr=subprocess.STDOUT)
                 for name, command in node_commands(lockstep).items()]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    node = rclpy.create_node('trajectory_ik_dual_arm_demo', context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    hands = {name: HandRecorder(node, name) for name, _, _ in ARMS}
    results = {}
    try:
        if not spin_for(executor, 60.0, lambda: all(
                hand.latest > 0.0 and hand.publisher.get_subscription_count()
                for hand in hands.values())) or any(p.poll() is not None for p in processes):
            print('the nodes did not come up; see the logs', file=sys.stderr)
            return 1
        plans = {}
        for name, _, shape in ARMS:
            hand = hands[name]
            plans[name] = (shape, hand.latest, shape_from(shape, hand.executed[hand.latest]))
            hand.send(*plans[name][2])
        duration = max(plan[2][0][-1] for plan in plans.values()) + 0.3
        wall = time.monotonic()
        if not spin_for(executor, 30 * duration + 30, lambda: all(
                hands[name].latest - began >= duration for name, (_, began, _) in plans.items())):
            print('the loop stalled', file=sys.stderr)
            return 1
        for name, (shape, began, (times, positions, _)) in plans.items():
            reference, executed = hands[name].pairs(began, began + times[-1] + 0.3)
            results[f'{name}: {shape}'] = dict(
                reference=reference, actual=executed, duration=times[-1],
                errors=np.linalg.norm(reference - executed, axis=1),
                length=float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1))))
        print(f'both shapes drawn in {time.monotonic() - wall:.1f} s of wall time')
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
        codes = stop_nodes(processes)
    print_table(results)
    write_plot(results, os.path.join(output, 'dual_arm.png'))
    print(f"plot written to {os.path.join(output, 'dual_arm.png')}; nodes exited with {codes}")
    return 0 if all(code == 0 for code in codes) else 1


def write_plot(results: dict, path: str) -> None:
    """Each hand's reference and measured path in the y–z plane, side by side."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4.8))
    for axis, (title, r) in zip(np.atleast_1d(axes), results.items()):
        axis.plot(r['reference'][:, 1], r['reference'][:, 2], '--', lw=2.5, color='0.6',
                  label='reference traj(t)')
        axis.plot(r['actual'][:, 1], r['actual'][:, 2], '-', lw=1.0, color='tab:orange',
                  label='hand (measured)')
        rms = 1e3 * np.sqrt(np.mean(r['errors'] ** 2))
        axis.set_title(f'{title} (RMS {rms:.3f} mm)')
        axis.set_xlabel('y [m]')
        axis.set_ylabel('z [m]')
        axis.set_aspect('equal', adjustable='datalim')
        axis.legend(loc='upper right', fontsize=8)
    figure.suptitle('trajectory_ik: two arms of one robot, two ik_controllers, one arm_sim')
    figure.tight_layout()
    figure.savefig(path, dpi=90)
    plt.close(figure)


def chosen(argv) -> bool:
    """Whether the demo's command line asks for this demo (``--robot dual_arm``)."""
    return any(a == '--robot=dual_arm' or (a == '--robot' and argv[i + 1:i + 2] == ['dual_arm'])
               for i, a in enumerate(argv))


def main(argv=None) -> None:
    """Entry point of ``python -m trajectory_ik.demo --robot dual_arm``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--robot', choices=('dual_arm',), required=True)
    parser.add_argument('--output', default='demo_output', help='folder for the plot and logs')
    parser.add_argument('--realtime', action='store_true',
                        help='pace the simulator to the wall clock instead of lock-step')
    args = parser.parse_args(argv)
    try:
        sys.exit(run(args.output, not args.realtime))
    except KeyboardInterrupt:
        sys.exit(130)
