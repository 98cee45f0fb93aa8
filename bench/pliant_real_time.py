"""Pliant tracking in real time against the stiff servos, both nodes as processes at 1 kHz.

    python bench/pliant_real_time.py [--runs N] [--output DIR]

arm_sim and ik_controller run as two processes over DDS on unsynchronised clocks (no
lock-step), on the bundled 7-DOF arm with default gains. The hand draws a 4 cm circle (2 cm
radius) in 4 s, once with stiff velocity servos (``control_mode: velocity``) and once pliantly
(``control_mode: pliant``), in turn, ``runs`` times; between runs arm_sim is reset. The error is
the controller's own ``~/tracking_error`` (reference vs. measured hand, every tick) while the
trajectory runs, without the ticks just after a stall of a process (:func:`undisturbed_rms`;
the share left out is reported). Reported: the RMS of each run and the median over runs of each mode, and the
median of the per-pair ratios pliant / stiff (the target: at most 1.5).

Used by ``bench/run_all.py`` (section ``pliant_real_time``) and runnable alone.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from trajectory_ik.demo import example_paths as paths  # noqa: E402
from trajectory_ik.demo.controller_client import trajectory_message  # noqa: E402

RADIUS_M = 0.02
DURATION_S = 4.0
RAMP_S = 0.5
MODES = ('velocity', 'pliant')
#: A gap between two of the controller's error messages longer than this is a stall of a
#: process (the controller, or the receiver), and the ticks until SETTLE_S after it are left out
#: of the comparison, in both modes alike [s]: on a busy 2-core machine a 60 ms stall now and
#: then costs either mode the hand's travel in that time, and which run it hits is chance.
STALL_GAP_S = 0.01
SETTLE_S = 0.2
#: After arm_sim's reset the controller takes the arm up again before a run starts [s].
SETTLE_AFTER_RESET_S = 1.0


def undisturbed_rms(receipts, errors) -> tuple:
    """RMS of ``errors`` [m] over the ticks no stall disturbed, and the share left out.

    When stalls disturbed every tick (a machine that busy), the RMS is over all of them and the
    share left out is 1.

    Args:
        receipts: when each error message was received [s, monotonic], in order.
        errors: the controller's ``~/tracking_error`` values [m].
    """
    receipts, errors = np.asarray(receipts, dtype=float), np.asarray(errors, dtype=float)
    kept = np.ones(len(errors), dtype=bool)
    for k in np.flatnonzero(np.diff(receipts) > STALL_GAP_S) + 1:
        kept[k:] &= receipts[k:] > receipts[k] + SETTLE_S
    share = 1.0 - float(np.mean(kept)) if len(kept) else 1.0
    if not np.any(kept):
        kept[:] = True
    return float(np.sqrt(np.mean(errors[kept] ** 2))), share


def circle(start) -> tuple:
    """The 4 cm circle through ``start``, taking 4 s with its speed ramps."""
    speed = 2 * math.pi * RADIUS_M / (DURATION_S - RAMP_S)   # each ramp costs ramp/2 of cruise
    return paths.circle(start, radius=RADIUS_M, speed=speed, ramp=RAMP_S)


def _spin(executor, condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


def compare(runs: int, domain: int, log_dir: str) -> dict:
    """Run the two modes in turn ``runs`` times each; RMS errors [mm] and their ratios."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from std_msgs.msg import Float64
    from std_srvs.srv import Trigger
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    # The error of every tick (reference_rate 1 kHz): the stalls are told by gaps between them.
    arguments = {'arm_sim': [], 'ik_controller': ['--ros-args', '-p', 'reference_rate:=1000.0']}
    processes = [subprocess.Popen([sys.executable, '-m', f'trajectory_ik.ros.{name}',
                                   *arguments[name]], env=env,
                                  stdout=open(os.path.join(log_dir, f'{name}.log'), 'w'),
                                  stderr=subprocess.STDOUT, cwd=ROOT)
                 for name in ('arm_sim', 'ik_controller')]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('pliant_real_time', context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    errors, receipts, hands, stamps = [], [], [], []

    def on_error(msg) -> None:
        receipts.append(time.monotonic())
        errors.append(msg.data)
    node.create_subscription(Float64, '/ik_controller/tracking_error', on_error, 10000)
    node.create_subscription(PoseStamped, '/ik_controller/current_pose',
                             lambda m: hands.append(m.pose.position), 10)
    from sensor_msgs.msg import JointState
    node.create_subscription(JointState, '/joint_states', lambda m: stamps.append(
        (time.monotonic(), m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)), 10000)
    trajectories = node.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory',
                                         10)
    parameters = AsyncParameterClient(node, 'arm_sim')
    reset = node.create_client(Trigger, '/arm_sim/reset')
    result = {'radius_m': RADIUS_M, 'duration_s': DURATION_S, 'runs': {m: [] for m in MODES},
              'real_time_factor': {m: [] for m in MODES}, 'left_out': {m: [] for m in MODES}}
    try:
        if not _spin(executor, lambda: hands and trajectories.get_subscription_count()
                     and reset.service_is_ready() and parameters.services_are_ready(), 60.0):
            raise RuntimeError('the nodes did not come up')
        for _ in range(runs):
            for mode in MODES:
                done = parameters.set_parameters([Parameter('control_mode', value=mode)])
                _spin(executor, done.done, 10.0)
                done = reset.call_async(Trigger.Request())
                _spin(executor, done.done, 10.0)
                _spin(executor, lambda: False, SETTLE_AFTER_RESET_S)
                start = hands[-1]
                times, points, speeds = circle((start.x, start.y, start.z))
                count, first = len(errors), len(stamps)
                trajectories.publish(trajectory_message(times, points, speeds))
                _spin(executor, lambda: False, times[-1] + 0.3)
                (w0, s0), (w1, s1) = stamps[first], stamps[-1]
                result['real_time_factor'][mode].append((s1 - s0) / (w1 - w0))
                rms, left_out = undisturbed_rms(receipts[count:], errors[count:])
                result['runs'][mode].append(1e3 * rms)
                result['left_out'][mode].append(left_out)
        stiff, pliant = (np.array(result['runs'][m]) for m in MODES)
        result['stiff_rms_mm'] = float(np.median(stiff))
        result['pliant_rms_mm'] = float(np.median(pliant))
        result['ratio'] = float(np.median(pliant / stiff))
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
        for process in processes:
            process.terminate()
        result['exit_codes'] = [process.wait(timeout=20) for process in processes]
    return result


def bench_pliant_real_time(bench, quick: bool, log_dir: str) -> dict:
    """Section 11 of ``make bench``: five pairs of runs (one with ``--quick``)."""
    return compare(1 if quick else 5, bench.domain_id(110), log_dir)


def table_rows(bench, results: dict, add) -> None:
    """The row of section 11 in the results table (``add(item, figure, ...)``)."""
    pliant = results.get('pliant_real_time')
    if not pliant:
        return
    add('11. pliant tracking in real time', 'RMS mm, 4 cm circle in 4 s (median of runs)',
        bench.fmt(pliant['pliant_rms_mm']),
        f"stiff servos {bench.fmt(pliant['stiff_rms_mm'])} mm; pliant / stiff "
        f"{bench.fmt(pliant['ratio'])}× (median of per-pair ratios)", '≤ 1.5× stiff')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--runs', type=int, default=5)
    parser.add_argument('--output', default=None)
    args = parser.parse_args(argv)
    log_dir = tempfile.mkdtemp(prefix='pliant_real_time_')
    domain = int(os.environ.get('ROS_DOMAIN_ID', str(100 + os.getpid() % 90)))
    result = compare(args.runs, domain, log_dir)
    print(json.dumps(result, indent=2))
    if args.output:
        os.makedirs(args.output, exist_ok=True)
        with open(os.path.join(args.output, 'pliant_real_time.json'), 'w') as handle:
            json.dump(result, handle, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
