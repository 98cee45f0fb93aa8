"""Where a control tick's time goes: pyinstrument trees and line_profiler tables.

    python bench/profile_tick.py [--ticks N] [--output DIR]

Profiles, with no executor in the way (the callbacks are called directly, in a loop):

* ``controller``: ``TrackingController.tick`` on a circle (the IK side of a tick);
* ``node``: one ``ik_controller`` period as the executor runs it — the ``/joint_states``
  callback, then the timer callback (tick, command and reference messages, publishing).

Writes ``DIR/profile_controller.txt`` and ``DIR/profile_node.txt`` (pyinstrument call trees)
and ``DIR/lines_controller.txt`` / ``DIR/lines_node.txt`` (line_profiler, per line of the hot
functions), and prints the tick times with and without each profiler. Needs the bench-only
profilers (bench/requirements.txt).
"""
from __future__ import annotations

import argparse
import io
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from trajectory_ik.core import bundled_robots as bundled  # noqa: E402
from trajectory_ik.core import RobotModel  # noqa: E402
from trajectory_ik.demo import example_paths as paths  # noqa: E402

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def controller_loop(model):
    """A function running ``count`` controller ticks on a circle, and its hot functions."""
    from trajectory_ik.core import ControllerSettings
    from trajectory_ik.core import TrackingController
    q0 = bundled.ready_pose(model.robot_name, model.dof)
    controller = TrackingController(model, 0.001, ControllerSettings())
    controller.tick(0.0, q0)
    start = model.forward_kinematics(q0).translation
    times, positions, velocities = paths.circle(start, radius=0.1, speed=0.2, turns=20)
    controller.set_trajectory(0.001, times, positions, linear_velocities=velocities)
    state = {'t': 0.001, 'q': q0}

    def run(count):
        for _ in range(count):
            state['t'] += 0.001
            result = controller.tick(state['t'], state['q'])
            state['q'] = state['q'] + result.command * 0.001
    import trajectory_ik.core.differential_ik as dik
    import trajectory_ik.core.tracking_controller as tc
    hot = [tc.TrackingController.tick, tc.TrackingController._ik_step, dik.solve_step,
           dik._fast_solve]
    hot += [getattr(tc.TrackingController, name) for name in ('_step_bounds', 'hand_state_now',
                                                              '_with_offset')
            if hasattr(tc.TrackingController, name)]
    return run, hot


def node_loop(model):
    """A function running ``count`` node periods (joint state in, timer tick), and hot code.

    The node's callbacks are reached the way the executor reaches them: the ``/joint_states``
    subscription's (serialized bytes, as DDS hands them over), the trajectory subscription's
    and the control timer's.
    """
    import rclpy
    from builtin_interfaces.msg import Duration
    from geometry_msgs.msg import Transform
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint
    from trajectory_ik.core import TrackingController
    from trajectory_ik.ros.cdr import JointStateWriter
    from trajectory_ik.ros.ik_controller import IKControllerNode
    from trajectory_ik.ros.joint_state_decoding import JointStateDecoder
    from trajectory_ik.ros.ik_controller.joint_states import MeasuredJoints
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '77')))
    node = IKControllerNode(context=context)
    callbacks = {subscription.topic_name: subscription.callback
                 for subscription in node.subscriptions}
    on_joint_state = callbacks['/joint_states']
    timer, = node.timers     # off lock-step, the control timer is the node's only one
    on_timer = timer.callback
    writer = JointStateWriter(model.joint_names)
    zeros = np.zeros(model.dof)
    state = {'q': bundled.ready_pose(model.robot_name, model.dof), 'stamp': 0.0}

    def period():
        state['stamp'] += 0.001
        sec = int(state['stamp'])
        on_joint_state(writer.serialize(sec, int(round((state['stamp'] - sec) * 1e9)),
                                        state['q'], zeros, zeros))
        on_timer()
        if node.last_result is not None:
            state['q'] = state['q'] + node.last_result.command * 0.001

    period()
    start = model.forward_kinematics(state['q']).translation
    times, positions, _ = paths.circle(start, radius=0.1, speed=0.2, turns=20)
    msg = MultiDOFJointTrajectory()
    for t, p in zip(times, positions):
        transform = Transform()
        transform.translation.x, transform.translation.y, transform.translation.z = map(float, p)
        msg.points.append(MultiDOFJointTrajectoryPoint(transforms=[transform], time_from_start=(
            Duration(sec=int(t), nanosec=int(round((t % 1.0) * 1e9))))))
    callbacks['/ik_controller/trajectory'](msg)
    deadline = time.monotonic() + 30.0
    while node.state != 'tracking':   # converted in the background, taken up by a tick
        if time.monotonic() > deadline:
            raise RuntimeError('ik_controller did not take the circle')
        period()

    def run(count):
        for _ in range(count):
            period()
    hot = [on_timer.__func__, JointStateDecoder.decode_bytes, MeasuredJoints.take,
           TrackingController.tick]

    def close():
        node.destroy_node()
        context.try_shutdown()
    return run, hot, close


def timed(run, count) -> np.ndarray:
    durations = np.empty(count)
    clock = time.perf_counter
    for k in range(count):
        started = clock()
        run(1)
        durations[k] = clock() - started
    return durations * 1e6


def profile(name, run, hot, ticks, output):
    from line_profiler import LineProfiler
    from pyinstrument import Profiler
    run(200)   # warm up
    plain = timed(run, ticks)
    profiler = Profiler(interval=0.0001)
    profiler.start()
    run(ticks)
    profiler.stop()
    with open(os.path.join(output, f'profile_{name}.txt'), 'w') as handle:
        handle.write(profiler.output_text(unicode=True, color=False, show_all=False))
    lines = LineProfiler(*hot)
    lines.enable_by_count()
    run(ticks)
    lines.disable_by_count()
    text = io.StringIO()
    lines.print_stats(stream=text, output_unit=1e-6, stripzeros=True)
    with open(os.path.join(output, f'lines_{name}.txt'), 'w') as handle:
        handle.write(text.getvalue())
    print(f'{name}: tick median {np.median(plain):.1f} µs, p99 {np.percentile(plain, 99):.1f} '
          f'µs over {ticks} ticks; profiles in {output}/profile_{name}.txt, lines_{name}.txt')


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--ticks', type=int, default=5000)
    parser.add_argument('--output', default=os.path.join(ROOT, 'bench_output'))
    args = parser.parse_args(argv)
    os.makedirs(args.output, exist_ok=True)
    model = RobotModel.from_file(bundled.urdf_path('arm7'))
    run, hot = controller_loop(model)
    profile('controller', run, hot, args.ticks, args.output)
    run, hot, close = node_loop(model)
    try:
        profile('node', run, hot, args.ticks, args.output)
    finally:
        close()
    return 0


if __name__ == '__main__':
    sys.exit(main())
