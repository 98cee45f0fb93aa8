"""``make bench`` sections 6 and 8: the controller's start-up time and its memory footprint.

6. ``startup``: from ``ik_controller`` process start to its first command (arm_sim running),
   beside the same for a bare rclpy node on the same topics (``echo_node.py``: what rclpy's
   start-up and DDS discovery cost alone), and how long Python takes to import the node's
   modules.
8. ``memory``: resident memory (RSS) of ``ik_controller``: its modules imported, and the running
   node right after its first command and during a soak-like run (tracking one circle after
   another with arm_sim at 1 kHz), beside the floor it is built on in the same run: rclpy
   alone, and rclpy with Pinocchio. Also which form the kernels run in (:mod:`.kernels.jit`).

Each process is started fresh; RSS is read from ``/proc/<pid>/status`` (VmRSS, and VmHWM for
the peak). The functions take ``bench``, the ``run_all`` module, for its process and ROS
helpers (run_all imports this module, so it cannot import run_all back).
"""
from __future__ import annotations

import json
import subprocess
import sys
import time


def status_mib(pid: int, key: str = 'VmRSS') -> float:
    """A ``/proc/<pid>/status`` memory figure of a process [MiB]."""
    with open(f'/proc/{pid}/status') as status:
        for line in status:
            if line.startswith(key + ':'):
                return int(line.split()[1]) / 1024.0
    return float('nan')


def imported_footprint(bench, statement: str, domain: int) -> dict:
    """RSS [MiB] of a fresh Python process right after running ``statement`` (imports).

    Also the number of modules loaded and the form the kernels run in (asked after the RSS
    is read, so the figure is the statement's alone).
    """
    code = (f'{statement}\nimport json, sys\n'
            'status = dict(line.split(":", 1) for line in open("/proc/self/status"))\n'
            'rss, modules = int(status["VmRSS"].split()[0]) / 1024, len(sys.modules)\n'
            'from trajectory_ik.core.kernels import jit\n'
            'print(json.dumps({"rss_mib": rss, "modules": modules, "kernels": jit.BACKEND}))')
    started = time.perf_counter()
    out = subprocess.run([sys.executable, '-c', code], env=bench.ros_env(domain), check=True,
                         capture_output=True, text=True, cwd=bench.ROOT).stdout
    result = json.loads(out.strip().splitlines()[-1])
    result['seconds'] = time.perf_counter() - started
    return result


def bench_memory(bench, model, quick: bool, log_dir: str) -> dict:
    """RSS of the floor (rclpy, Pinocchio), of the node's modules and of the running node."""
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    domain = bench.domain_id(50)
    statements = {'rclpy': 'import rclpy', 'rclpy_and_pinocchio': 'import rclpy, pinocchio',
                  'ik_controller_modules': 'import trajectory_ik.ros.ik_controller.node'}
    result = {'units': 'MiB (resident set size)', 'imports': {
        name: imported_footprint(bench, statement, domain)
        for name, statement in statements.items()}}
    duration = 1.0 if quick else 30.0
    samples = []
    with bench.ros_context(domain) as (_, node, executor):
        commands = []
        node.create_subscription(Float64MultiArray, bench.COMMAND_TOPIC,
                                 lambda _: commands.append(time.monotonic()), bench.reliable())
        publisher = node.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory',
                                          bench.reliable())
        sim = bench.start_process(bench.node_command('arm_sim'), domain, log_dir, 'arm_sim_mem')
        controller = bench.start_process(bench.node_command('ik_controller'), domain, log_dir,
                                         'ik_controller_mem')
        try:
            if not bench.spin_until(executor, lambda: commands, 60.0):
                raise RuntimeError('no command from ik_controller')
            result['node_after_first_command'] = status_mib(controller.pid)
            bench.spin_until(executor, lambda: publisher.get_subscription_count() > 0, 10.0)
            times, positions, velocities = bench.circle_for(model, 4.0)
            message = bench.trajectory_message(times, positions, velocities)
            started = time.monotonic()
            next_circle = started
            while time.monotonic() - started < duration:
                if time.monotonic() >= next_circle:   # a new circle every few seconds
                    publisher.publish(message)
                    next_circle += min(times[-1], 4.0)
                bench.spin_until(executor, lambda: False, 0.25)
                samples.append(status_mib(controller.pid))
            result['node_during_run'] = bench.summary(samples)
            result['node_peak'] = status_mib(controller.pid, 'VmHWM')
            result['commands_during_run_hz'] = sum(
                1 for t in commands if t >= started) / (time.monotonic() - started)
        finally:
            result['exit_codes'] = bench.stop_processes([controller, sim])
    result['run_s'] = duration
    return result


def bench_startup(bench, model, quick: bool, log_dir: str) -> dict:
    """From process start to the first command (arm_sim already running), a few times.

    Beside it, in turns, the floor: ``echo_node.py``, a bare rclpy process that answers the
    first joint state on the command topic (start-up, discovery and one message, no more).
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    repeats = 1 if quick else 5
    domain = bench.domain_id(40)
    starts = {'ik_controller': (bench.node_command('ik_controller'), []),
              'echo_floor': ([sys.executable, bench.os.path.join(bench.HERE, 'echo_node.py'),
                              '--executor', 'events'], [])}
    sim_times = []
    with bench.ros_context(domain) as (_, node, executor):
        states, commands = [], []
        node.create_subscription(JointState, '/joint_states',
                                 lambda _: states.append(time.monotonic()), bench.reliable())
        node.create_subscription(Float64MultiArray, bench.COMMAND_TOPIC,
                                 lambda _: commands.append(time.monotonic()), bench.reliable())
        started = time.monotonic()
        sim = bench.start_process(bench.node_command('arm_sim'), domain, log_dir,
                                  'arm_sim_startup')
        try:
            if not bench.spin_until(executor, lambda: states, 60.0):
                raise RuntimeError('no joint states from arm_sim')
            sim_times.append(states[0] - started)
            for k in range(repeats):
                for name, (command, times) in starts.items():
                    bench.spin_until(executor, lambda: False, 0.3)   # the last one's zeros
                    commands.clear()
                    started = time.monotonic()
                    process = bench.start_process(command, domain, log_dir,
                                                  f'{name}_startup_{k}')
                    try:
                        if not bench.spin_until(executor, lambda: commands, 60.0):
                            raise RuntimeError(f'no command from {name}')
                        times.append(commands[0] - started)
                    finally:
                        bench.stop_processes([process])
        finally:
            bench.stop_processes([sim])
    result = {'ik_controller_to_first_command_s': bench.summary(starts['ik_controller'][1]),
              'echo_floor_to_first_command_s': bench.summary(starts['echo_floor'][1]),
              'arm_sim_to_first_joint_state_s': bench.summary(sim_times)}
    if not quick:   # how much of it is Python importing the node's modules
        statement = 'import trajectory_ik.ros.ik_controller.node'
        result['python_import_ik_controller_node_s'] = bench.summary(
            [imported_footprint(bench, statement, domain)['seconds'] for _ in range(3)])
    return result


def startup_rows(bench, results: dict, add) -> None:
    """The rows of section 6 in the results table (``add(item, figure, ...)``)."""
    startup = results.get('startup')
    if startup:
        add('6. start-up', 'process start → first command s (median)',
            bench.fmt(startup['ik_controller_to_first_command_s']['median']),
            'bare rclpy echo node (the same topics) '
            f"{bench.fmt(startup['echo_floor_to_first_command_s']['median'])} s; arm_sim → "
            f"first state {bench.fmt(startup['arm_sim_to_first_joint_state_s']['median'])} s; "
            "importing the node's modules "
            f"{bench.fmt(startup.get('python_import_ik_controller_node_s', {}).get('median'))} s",
            '< 1 s')


def memory_rows(bench, results: dict, add) -> None:
    """The rows of section 8 in the results table (``add(item, figure, ...)``)."""
    memory = results.get('memory')
    if memory:
        imports = memory['imports']
        floor = (f"rclpy alone {bench.fmt(imports['rclpy']['rss_mib'])}, rclpy + Pinocchio "
                 f"{bench.fmt(imports['rclpy_and_pinocchio']['rss_mib'])} MiB")
        add('8. ik_controller memory', 'RSS MiB: modules imported / after first command',
            f"{bench.fmt(imports['ik_controller_modules']['rss_mib'])} / "
            f"{bench.fmt(memory['node_after_first_command'])}",
            f"{floor}; kernels: {imports['ik_controller_modules']['kernels']}", '< 150 MiB')
        add('8. ik_controller memory, soak-like run', 'RSS MiB median / max / peak (HWM)',
            f"{bench.fmt(memory['node_during_run']['median'])} / "
            f"{bench.fmt(memory['node_during_run']['max'])} / {bench.fmt(memory['node_peak'])}",
            f"{memory['run_s']:g} s tracking circles with arm_sim; {floor}", '< 150 MiB')
