"""``make soak``: the closed loop at 1 kHz in real time for a long while; is anything growing?

Starts arm_sim and ik_controller as processes (real time, 1 kHz), replaces the trajectory every
second with a new small random path around the hand, and at the end prints the growth of each
process's resident memory (after a warm-up) and the control periods the controller missed.
Not part of ``make test``.

    python scripts/soak.py [--seconds 600]
"""
import argparse
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np


def rss_kib(pid: int) -> int:
    """Resident set size of a process [KiB]."""
    with open(f'/proc/{pid}/status') as status:
        for line in status:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return 0


def main() -> int:
    """Run the soak; exit 0 if memory grew less than 5 MB in each process."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=600.0)
    parser.add_argument('--warmup', type=float, default=20.0)
    args = parser.parse_args()
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(120 + os.getpid() % 60))
    import rclpy
    from builtin_interfaces.msg import Duration
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped, Transform
    from rclpy.executors import SingleThreadedExecutor
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    processes = {name: subprocess.Popen([sys.executable, '-m', f'trajectory_ik.{name}_node'],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for name in ('arm_sim', 'ik_controller')}
    rclpy.init(domain_id=int(os.environ['ROS_DOMAIN_ID']))
    node = rclpy.create_node('soak')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    state = {'hand': None, 'diagnostics': {}}
    node.create_subscription(PoseStamped, '/ik_controller/current_pose', lambda m: state.update(
        hand=np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])), 1)

    def on_diagnostics(msg):
        for status in msg.status:
            if status.name.startswith('ik_controller'):
                state['diagnostics'] = {v.key: v.value for v in status.values}
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
    publisher = node.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory', 10)
    rng = random.Random(1)
    try:
        deadline = time.monotonic() + 30
        while state['hand'] is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        home = state['hand'].copy()
        begin = time.monotonic()
        rss_start = None
        sent = 0
        while time.monotonic() - begin < args.seconds:
            if rss_start is None and time.monotonic() - begin > args.warmup:
                rss_start = {n: rss_kib(p.pid) for n, p in processes.items()}
                missed_start = int(state['diagnostics'].get('missed_periods', 0))
                ticks_start = int(state['diagnostics'].get('timer_ticks', 0))
            msg = MultiDOFJointTrajectory()
            for k in range(1, 11):
                target = home + np.array([0.0, rng.uniform(-0.05, 0.05),
                                          rng.uniform(-0.05, 0.05)])
                transform = Transform()
                (transform.translation.x, transform.translation.y,
                 transform.translation.z) = (float(v) for v in target)
                msg.points.append(MultiDOFJointTrajectoryPoint(
                    transforms=[transform], time_from_start=Duration(nanosec=k * 150_000_000)))
            publisher.publish(msg)
            sent += 1
            until = time.monotonic() + 1.0
            while time.monotonic() < until:
                executor.spin_once(timeout_sec=0.05)
            if sent % 60 == 0:
                print(f'{time.monotonic() - begin:6.0f} s: {sent} trajectories, '
                      f"missed periods {state['diagnostics'].get('missed_periods')}", flush=True)
        rss_end = {n: rss_kib(p.pid) for n, p in processes.items()}
        diagnostics = state['diagnostics']
    finally:
        for p in processes.values():
            p.send_signal(signal.SIGINT)
        codes = {n: p.wait(timeout=15) for n, p in processes.items()}
        node.destroy_node()
        rclpy.try_shutdown()
    missed = int(diagnostics.get('missed_periods', 0)) - missed_start
    ticks = int(diagnostics.get('timer_ticks', 0)) - ticks_start
    print(f'\nsoak: {args.seconds:.0f} s, {sent} trajectories replaced, exit codes {codes}')
    for name in processes:
        growth = (rss_end[name] - rss_start[name]) / 1024
        print(f'  {name}: RSS {rss_start[name] / 1024:.1f} -> {rss_end[name] / 1024:.1f} MiB '
              f'(growth {growth:+.2f} MiB)')
    share = 100.0 * missed / max(ticks + missed, 1)
    print(f'  ik_controller: {ticks} ticks, {missed} missed periods ({share:.2f} %)')
    grew = any((rss_end[n] - rss_start[n]) / 1024 > 5.0 for n in processes)
    return 1 if grew else 0


if __name__ == '__main__':
    sys.exit(main())
