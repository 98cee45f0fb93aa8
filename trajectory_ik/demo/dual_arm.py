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
import sys
import time

from trajectory_ik.core.resources import own_share_directory
from trajectory_ik.demo.controller_client import ControllerClient
from trajectory_ik.demo.motions import shape_path
from trajectory_ik.demo.recording import animation_topics
from trajectory_ik.demo.run import begin
from trajectory_ik.demo.run import came_up
from trajectory_ik.demo.run import demo_node
from trajectory_ik.demo.run import DemoOptions
from trajectory_ik.demo.run import follow
from trajectory_ik.demo.run import JOINT_STATES
from trajectory_ik.demo.run import report
from trajectory_ik.demo.run import start_process
from trajectory_ik.demo.run import start_recorder
from trajectory_ik.demo.run import started
from trajectory_ik.demo.run import stop_nodes

#: Each arm: its controller's name, its command group, and the shape its hand draws.
ARMS = (('left_ik', 'left_arm_controller', 'circle'),
        ('right_ik', 'right_arm_controller', 'figure-eight'))
SPEED = 0.15   # [m/s], each hand


def config_path() -> str:
    """The parameter file of the two-arm set-up."""
    return os.path.join(own_share_directory(), 'config', 'dual_arm.yaml')


def start_nodes(output: str, lockstep: bool) -> list:
    """arm_sim and the two controllers, started as a user types them."""
    common = ['--params-file', config_path(), '-p', f'lockstep:={str(lockstep).lower()}']
    processes = [start_process('arm_sim', common, output)]
    for name, group, _ in ARMS:
        processes.append(start_process(
            'ik_controller', ['-r', f'__node:={name}',
                              '-r', f'forward_velocity_controller/commands:={group}/commands',
                              *common], output, name))
    return processes


def draw_shapes(executor, hands: dict) -> dict:
    """Send each hand its shape at once; wait until both are drawn; return their results.

    Returns:
        By "controller: shape", as :meth:`.ControllerClient.drawn` gives them; empty if a
        trajectory was not accepted or the loop stalled.
    """
    plans = {}
    for name, _, shape in ARMS:
        hand = hands[name]
        times, positions, velocities = shape_path(shape, hand.hand().copy(), SPEED,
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


def run(options: DemoOptions) -> int:
    """Run the two-arm demo; return the exit status."""
    from rclpy.experimental import EventsExecutor

    domain = begin(options, 'trajectory_ik dual-arm demo: arm_sim, left_ik and right_ik')
    recording, output = options.recording, options.output
    processes = start_nodes(output, options.lockstep)
    recorder = [start_recorder(recording, output, animation_topics([name for name, _, _ in ARMS]),
                               ros_args=['--params-file', config_path()])] if recording else []
    results = {}
    try:
        with demo_node(domain, 'trajectory_ik_dual_arm_demo', EventsExecutor) as ros:
            node, executor = ros
            hands = {name: ControllerClient(node, name) for name, _, _ in ARMS}
            listeners = 1 + bool(recording)   # of each path: us and the recorder
            if not came_up(executor, processes + recorder, 60.0, lambda: all(
                    hand.answers(listeners) for hand in hands.values())
                    and node.count_subscribers(JOINT_STATES) >= len(ARMS) + bool(recording)):
                return 1
            wall = time.monotonic()
            results = draw_shapes(executor, hands)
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
