"""The two-arm demo: one robot, two controllers, two hands drawing two shapes at once.

    python -m trajectory_ik.demo --robot dual_arm [--output DIR] [--realtime] [--no-animation]

The bundled dual-arm robot (``urdf/dual_arm.urdf.xacro``) runs in one arm_sim with a command
group per arm, and each arm has its own ik_controller (``left_ik``, ``right_ik``), started the
way ``config/dual_arm.yaml`` says: renamed with ``-r __node:=...`` and their commands remapped
to their group's topic. The left hand draws a circle, the right hand a figure-eight, at the
same time; a table of hand errors and a plot (``DIR/dual_arm.png``) come out. A recorder
(with the same parameter file, so its ``robot_description`` is the whole robot) records the
joint states and both controllers' paths into ``DIR/animation.mcap``, and after the run
``DIR/dual_arm.gif`` is rendered from it, as for the single arm.

By default the processes run in lock-step (arm_sim steps once both controllers answered each
state), so the numbers are the method's own on any machine; ``--realtime`` paces the simulator
to the wall clock at 1 kHz and runs the controllers on their timers.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from trajectory_ik.core.resources import own_share_directory
from trajectory_ik.demo.controller_client import ControllerClient
from trajectory_ik.demo.controller_client import spin_for
from trajectory_ik.demo.motions import shape_path
from trajectory_ik.demo.recording import animation_topics
from trajectory_ik.demo.recording import start_recorder
from trajectory_ik.demo.report import PLOT_TITLES
from trajectory_ik.demo.report import print_table
from trajectory_ik.demo.report import write_plot
from trajectory_ik.demo.run import ACCEPT_TIMEOUT_S
from trajectory_ik.demo.run import DemoOptions
from trajectory_ik.demo.run import ros_domain
from trajectory_ik.demo.run import stop_nodes

#: Each arm: its controller's name, its command group, and the shape its hand draws.
ARMS = (('left_ik', 'left_arm_controller', 'circle'),
        ('right_ik', 'right_arm_controller', 'figure-eight'))
SPEED = 0.15   # [m/s], each hand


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


def start_processes(output: str, lockstep: bool, recording) -> list:
    """The three nodes, and the recorder when there is a ``recording`` to write."""
    processes = [subprocess.Popen(command, stdout=open(os.path.join(output, f'{name}.log'), 'w'),
                                  stderr=subprocess.STDOUT)
                 for name, command in node_commands(lockstep).items()]
    if recording:
        processes.append(start_recorder(
            recording, output, animation_topics([name for name, _, _ in ARMS]),
            ros_args=['--params-file', config_path()]))
    return processes


def draw_shapes(executor, hands: dict) -> dict:
    """Send each hand its shape at once; wait until both are drawn; return their results.

    Returns:
        By "controller: shape", as :func:`.run.run_shapes` gives them; empty if a trajectory
        was not accepted or the loop stalled.
    """
    plans = {}
    for name, _, shape in ARMS:
        hand = hands[name]
        times, positions, velocities = shape_path(shape, hand.hand().copy(), SPEED,
                                                  radius=0.08, size=0.1)
        plans[name] = (shape, hand.send(times, positions, velocities), times, positions)
    if not spin_for(executor, ACCEPT_TIMEOUT_S, lambda: all(
            hands[name].start_time(sequence) is not None
            for name, (_, sequence, _, _) in plans.items())):
        print('the trajectories were not accepted', file=sys.stderr)
        return {}
    began = {name: hands[name].start_time(plan[1]) for name, plan in plans.items()}
    duration = max(plan[2][-1] for plan in plans.values()) + 0.3
    if not spin_for(executor, 30 * duration + 30, lambda: all(
            hands[name].latest - began[name] >= duration for name in plans)):
        print('the loop stalled', file=sys.stderr)
        return {}
    results = {}
    for name, (shape, _, times, positions) in plans.items():
        end = began[name] + times[-1] + 0.3
        stamps, reference, executed = hands[name].pairs(began[name], end)
        results[f'{name}: {shape}'] = dict(
            reference=reference, actual=executed, duration=times[-1], times=stamps - began[name],
            errors=np.linalg.norm(reference - executed, axis=1), began=began[name],
            length=float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1))))
    return results


def run(options: DemoOptions) -> int:
    """Run the two-arm demo; return the exit status."""
    import rclpy
    from rclpy.experimental import EventsExecutor

    output = options.output
    os.makedirs(output, exist_ok=True)
    domain = ros_domain()
    recording = options.recording
    if recording and os.path.exists(recording):
        os.remove(recording)   # the animation's recording of an earlier run
    print(f'trajectory_ik dual-arm demo: arm_sim, left_ik and right_ik '
          f"({'lock-step' if options.lockstep else 'real time, 1 kHz'}); logs in {output}/",
          flush=True)
    processes = start_processes(output, options.lockstep, recording)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('trajectory_ik_dual_arm_demo', context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    hands = {name: ControllerClient(node, name) for name, _, _ in ARMS}
    listeners = 1 + bool(recording)   # of each path: us and the recorder
    results = {}
    try:
        if not spin_for(executor, 60.0, lambda: all(
                hand.latest > 0.0 and hand.publisher.get_subscription_count()
                and node.count_subscribers(f'/{name}/executed_path') >= listeners
                for name, hand in hands.items())
                and node.count_subscribers('/joint_states') >= len(ARMS) + bool(recording)) \
                or any(p.poll() is not None for p in processes):
            print('the nodes did not come up; see the logs', file=sys.stderr)
            return 1
        wall = time.monotonic()
        results = draw_shapes(executor, hands)
        if results:
            print(f'both shapes drawn in {time.monotonic() - wall:.1f} s of wall time')
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
        codes = stop_nodes(processes)
    if not results:
        return 1
    print_table(results)
    plot = os.path.join(output, 'dual_arm.png')
    write_plot(results, plot, PLOT_TITLES['dual_arm'])
    print(f'plot written to {plot}; processes exited with {codes}')
    if options.animation:
        from trajectory_ik.demo.animation import Segment
        from trajectory_ik.demo.animation import write_demo_animation
        start = min(r['began'] for r in results.values())
        end = max(r['began'] + r['duration'] for r in results.values()) + 0.3
        write_demo_animation(recording, os.path.join(output, 'dual_arm.gif'),
                             [Segment(', '.join(results), start, end)], robot='dual_arm')
    return 0 if all(code == 0 for code in codes) else 1
