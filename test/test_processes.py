"""Both nodes as separate processes, started the way users start them.

Each test runs ``python -m trajectory_ik.<node>`` (what the ``ik_controller`` and ``arm_sim``
executables run) in a ROS domain of its own, talks to it from a helper node in this process
(its own rclpy context, same domain), and kills whatever is left in the end. Every wait is
for an event (a line printed, messages counted, a status or a diagnostic state) with a
deadline generous for a loaded machine; none asserts how long something took.
"""
import contextlib
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import threading
import time

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Transform
import numpy as np
import pytest
from rcl_interfaces.srv import GetParameters
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory
from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint

from conftest import spin_until
from conftest import test_domain_id
from trajectory_ik.ros.ik_controller.status import STATUS_QOS

ROOT = Path(__file__).resolve().parents[1]
MODULES = {'ik_controller': 'trajectory_ik.ros.ik_controller',
           'arm_sim': 'trajectory_ik.ros.arm_sim'}
READY_LINES = {'ik_controller': 'controlling', 'arm_sim': 'simulating'}
CLASS_NAMES = {'ik_controller': 'IKControllerNode', 'arm_sim': 'ArmSimNode'}
COMMAND_TOPIC = '/forward_velocity_controller/commands'
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
START_TIMEOUT_S = 90.0     # generous: imports and DDS start-up on a loaded 2-core machine
EXIT_TIMEOUT_S = 30.0
EVENT_TIMEOUT_S = 30.0     # for messages of running nodes
#: The controller's joint_state_timeout here: a loaded machine's pauses are no stale states.
PATIENT = ('-p', 'joint_state_timeout:=1.0')
PYBULLET_BANNER = 'pybullet build time:'   # what importing pybullet prints, not ours


class NodeProcess:
    """One process, its stdout and stderr collected line by line while it runs.

    Use as a context manager: on leaving, a process still running is killed.
    """

    def __init__(self, argv, domain_id, *, env=None, cwd=ROOT):
        environment = dict(os.environ if env is None else env)
        environment.update({
            'ROS_DOMAIN_ID': str(domain_id),
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
            'PYTHONUNBUFFERED': '1',
            'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
            'RCUTILS_COLORIZED_OUTPUT': '0',
        })
        self.argv = [str(a) for a in argv]
        self.process = subprocess.Popen(
            self.argv, cwd=cwd, env=environment, stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, errors='replace',
            start_new_session=True)   # a Ctrl-C on the test run does not reach it directly
        self.stdout_lines, self.stderr_lines = [], []
        self._readers = [threading.Thread(target=self._read, args=(stream, lines), daemon=True)
                         for stream, lines in ((self.process.stdout, self.stdout_lines),
                                               (self.process.stderr, self.stderr_lines))]
        for reader in self._readers:
            reader.start()

    @classmethod
    def node(cls, name, domain_id, *ros_args, **kwargs):
        """``python -m`` the module of node ``name`` with ``--ros-args ros_args`` if any."""
        argv = [sys.executable, '-m', MODULES[name]]
        if ros_args:
            argv += ['--ros-args', *ros_args]
        return cls(argv, domain_id, **kwargs)

    @staticmethod
    def _read(stream, lines):
        for line in stream:
            lines.append(line.rstrip('\n'))
        stream.close()

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.kill()

    def kill(self):
        """Kill the process if it still runs, and reap it."""
        if self.process.poll() is None:
            self.process.kill()
        try:
            self.process.wait(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pass
        for reader in self._readers:
            reader.join(timeout=2.0)

    @property
    def output(self) -> str:
        """Return everything printed so far, stdout then stderr."""
        return '\n'.join(['--- stdout:', *self.stdout_lines, '--- stderr:', *self.stderr_lines])

    def describe(self) -> str:
        """Describe the command, its status and its output, for failure messages."""
        return f'{" ".join(self.argv)}\nstatus: {self.process.poll()}\n{self.output}'

    def wait_for_line(self, text: str, timeout_s: float = START_TIMEOUT_S) -> str:
        """Return the first output line containing ``text``; fail on an exit or timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.stderr_lines + self.stdout_lines:
                if text in line:
                    return line
            if self.process.poll() is not None:
                self._join_readers()
                if any(text in line for line in self.stderr_lines + self.stdout_lines):
                    continue
                raise AssertionError(f'exited before printing {text!r}:\n{self.describe()}')
            if time.monotonic() > deadline:
                raise AssertionError(f'no {text!r} within {timeout_s} s:\n{self.describe()}')
            time.sleep(0.02)

    def wait(self, timeout_s: float = EXIT_TIMEOUT_S) -> int:
        """Wait for the exit (failing after ``timeout_s``); return the status."""
        try:
            code = self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f'still running after {timeout_s} s:\n{self.describe()}')
        self._join_readers()
        return code

    def _join_readers(self):
        """Wait until both pipes are read to their end (the process has exited)."""
        for reader in self._readers:
            reader.join(timeout=EXIT_TIMEOUT_S)
            assert not reader.is_alive(), f'output not closed:\n{self.describe()}'

    def stop(self, signum=signal.SIGINT, timeout_s: float = EXIT_TIMEOUT_S) -> int:
        """Send ``signum`` and wait for the exit; return the status."""
        self.process.send_signal(signum)
        return self.wait(timeout_s)


def assert_clean_exit(proc: NodeProcess, code: int) -> None:
    """Status 0 and no traceback anywhere in the output."""
    assert code == 0, proc.describe()
    assert 'Traceback' not in proc.output, proc.describe()


def is_zero(values) -> bool:
    return all(v == 0.0 for v in values)


def trajectory_from(pose: PoseStamped, offset=(0.0, 0.05, 0.0), duration_s=2.0, step_s=0.1,
                    smooth=True):
    """Move the hand by ``offset`` [m] over ``duration_s``, keeping its orientation.

    Smooth: at rest at both ends (a cosine profile); else at one speed all along.
    """
    msg = MultiDOFJointTrajectory()   # zero stamp: start on receipt; empty frame: base_frame
    start = pose.pose.position
    count = int(round(duration_s / step_s))
    for i in range(1, count + 1):
        t = i * step_s
        s = 0.5 * (1.0 - math.cos(math.pi * t / duration_s)) if smooth else t / duration_s
        transform = Transform()
        transform.translation.x = start.x + s * offset[0]
        transform.translation.y = start.y + s * offset[1]
        transform.translation.z = start.z + s * offset[2]
        transform.rotation = pose.pose.orientation
        point = MultiDOFJointTrajectoryPoint(transforms=[transform])
        point.time_from_start = Duration(sec=int(t), nanosec=int(round((t % 1.0) * 1e9)))
        msg.points.append(point)
    return msg


class Statuses:
    """The controller's ~/trajectory_status messages, as dicts of their values."""

    def __init__(self, node):
        self.messages = []
        node.create_subscription(DiagnosticStatus, '/ik_controller/trajectory_status',
                                 self._record_status, STATUS_QOS)

    def _record_status(self, msg):
        self.messages.append({kv.key: kv.value for kv in msg.values})

    def words(self):
        """The status words received, in order (the periodic *running* ones left out)."""
        return [m['status'] for m in self.messages if m['status'] != 'running']


class ControllerDiagnostics:
    """The controller's /diagnostics statuses (arm_sim publishes there too)."""

    def __init__(self, node):
        self.states = []
        node.create_subscription(DiagnosticArray, '/diagnostics', self._record_array, 10)

    def _record_array(self, msg):
        for status in msg.status:
            if status.name.startswith('ik_controller'):
                values = {kv.key: kv.value for kv in status.values}
                self.states.append(values['state'])


@pytest.fixture
def domain(ros_context):
    """Return the domain of this test's helper context (conftest gives each its own)."""
    return ros_context.get_domain_id()


@pytest.fixture
def probe(ros_context, executor):
    """Create a helper node in this process, in the domain of the nodes under test."""
    import rclpy
    node = rclpy.create_node('process_probe', context=ros_context)
    executor.add_node(node)
    return node


class Recorder:
    """Keep every message of one topic with its wall arrival time."""

    def __init__(self, node, msg_type, topic, qos=RELIABLE):
        self.messages = []
        self.subscription = node.create_subscription(msg_type, topic, self._record, qos)

    def _record(self, msg):
        self.messages.append((time.monotonic(), msg))


# -- clean stop on SIGINT and SIGTERM -------------------------------------------------------------

@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_each_node_exits_cleanly_on_signal(signum, domain, probe, executor):
    commands = Recorder(probe, Float64MultiArray, COMMAND_TOPIC)
    with contextlib.ExitStack() as stack:
        procs = {name: stack.enter_context(NodeProcess.node(name, domain)) for name in MODULES}
        for name, proc in procs.items():
            proc.wait_for_line(READY_LINES[name])
        # Signal them while the loop runs: the controller is commanding the simulated arm.
        spin_until(executor, lambda: len(commands.messages) >= 20, timeout_s=START_TIMEOUT_S)
        for proc in procs.values():
            proc.process.send_signal(signum)
        for proc in procs.values():
            assert_clean_exit(proc, proc.wait())


# -- the last command is zero ---------------------------------------------------------------------

def wait_for_last_zero(executor, probe, commands, controller):
    """After the controller exited: its final command in, and it gone from the graph."""
    spin_until(executor, lambda: commands.messages and is_zero(commands.messages[-1][1].data)
               and probe.count_publishers(COMMAND_TOPIC) == 0, timeout_s=EVENT_TIMEOUT_S)
    assert controller.process.poll() is not None


def stop_mid_trajectory(signum, domain, probe, executor, *controller_args):
    """Stop the controller with ``signum`` while it moves the arm.

    Returns every command it sent and how many had come before the signal.
    """
    commands = Recorder(probe, Float64MultiArray, COMMAND_TOPIC,
                        QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    poses = Recorder(probe, PoseStamped, '/ik_controller/current_pose', 10)
    statuses = Statuses(probe)
    publisher = probe.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory',
                                       QoSProfile(depth=10,
                                                  reliability=ReliabilityPolicy.RELIABLE))
    with NodeProcess.node('arm_sim', domain) as sim, \
            NodeProcess.node('ik_controller', domain, *PATIENT, *controller_args) as controller:
        sim.wait_for_line('simulating')
        controller.wait_for_line('controlling')
        spin_until(executor, lambda: poses.messages and publisher.get_subscription_count() > 0,
                   timeout_s=START_TIMEOUT_S)
        probe.destroy_subscription(poses.subscription)   # one pose is all we need
        pose = poses.messages[-1][1]
        assert pose.header.frame_id == 'base_link'

        # Slow and long (30 s at one speed): still under way when stopped, however loaded.
        publisher.publish(trajectory_from(pose, offset=(0.0, 0.15, 0.0), duration_s=30.0,
                                          smooth=False))
        spin_until(executor, lambda: 'accepted' in statuses.words(),
                   timeout_s=EVENT_TIMEOUT_S)
        seen = len(commands.messages)

        def moving():   # commands since the trajectory was accepted that move the arm
            return sum(1 for _, m in commands.messages[seen:]
                       if max(abs(v) for v in m.data) > 1e-3)
        spin_until(executor, lambda: moving() >= 50, timeout_s=EVENT_TIMEOUT_S)
        assert statuses.words() == ['accepted'], statuses.messages   # still under way
        assert controller.process.poll() is None, controller.describe()

        controller.process.send_signal(signum)
        before = len(commands.messages)
        assert_clean_exit(controller, controller.wait())
        wait_for_last_zero(executor, probe, commands, controller)
        received = [list(m.data) for _, m in commands.messages]
        assert len(received[-1]) == 7, received[-1]
        assert not is_zero(received[before - 1]), 'the arm was not moving when stopped'
        assert sim.process.poll() is None, sim.describe()
        assert_clean_exit(sim, sim.stop(signal.SIGINT))
    return received, before


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_controller_stopped_mid_trajectory_leaves_zero_velocity_last(signum, domain, probe,
                                                                     executor):
    stop_mid_trajectory(signum, domain, probe, executor)


def test_with_a_jerk_limit_the_stop_at_shutdown_ramps_within_the_limits(domain, probe,
                                                                        executor):
    jerk, acceleration, dt = 200.0, 2.0, 0.001
    received, before = stop_mid_trajectory(
        signal.SIGTERM, domain, probe, executor, '-p', f'max_joint_jerk:={jerk}',
        '-p', f'max_joint_acceleration:={acceleration}')
    # From the last command before the signal to the final zero: one command a period, each
    # within the acceleration and the jerk of the one before (the finite differences a drive
    # like Franka's checks), and more than one of them: a ramp, not a jump.
    ramp = np.array(received[before - 3:])
    assert len(ramp) > 5 and not np.any(ramp[-1])
    accelerations = np.diff(ramp, axis=0) / dt
    jerks = np.diff(accelerations, axis=0) / dt
    assert np.abs(accelerations).max() <= acceleration * (1 + 1e-9)
    assert np.abs(jerks).max() <= jerk * (1 + 1e-9)


# -- start-up failures ----------------------------------------------------------------------------

def failure_cases(tmp):
    """(parameter arguments, words the one sentence must contain) per broken start-up."""
    missing = tmp / 'no_such_robot.urdf'
    return {
        'missing urdf_path': (['-p', f'urdf_path:={missing}'],
                              ['urdf_path', str(missing), 'does not exist']),
        'malformed robot_description': (['-p', 'robot_description:=<robot name="x"><link'],
                                        ['robot description', 'XML']),
        'unknown tip_frame': (['-p', 'tip_frame:=nope'], ['tip_frame', "'nope'"]),
        'joint not in the chain': (['-p', 'joints:=[joint_a1, nope]'], ["'nope'", 'chain']),
    }


FAILURES = ['missing urdf_path', 'malformed robot_description', 'unknown tip_frame',
            'joint not in the chain']


def start_and_fail(args):
    """Start both nodes with ``args`` at once; return {name: (process, status)}."""
    domain = test_domain_id()
    with contextlib.ExitStack() as stack:
        procs = {name: stack.enter_context(NodeProcess.node(name, domain, *args))
                 for name in MODULES}
        return {name: (proc, proc.wait(START_TIMEOUT_S)) for name, proc in procs.items()}


def error_sentence(name, proc):
    """Return the line on stderr that starts with the node's class name (the sentence)."""
    prefix = CLASS_NAMES[name] + ': '
    lines = [line for line in proc.stderr_lines if line.startswith(prefix)]
    assert len(lines) == 1, proc.describe()
    return lines[0]


@pytest.mark.parametrize('case', FAILURES)
def test_start_up_failure_is_one_sentence_and_non_zero(case, tmp_path):
    args, words = failure_cases(tmp_path)[case]
    for name, (proc, code) in start_and_fail(args).items():
        assert code == 1, proc.describe()   # the README: exit status 1
        assert 'Traceback' not in proc.output, proc.describe()
        sentence = error_sentence(name, proc)
        assert proc.stderr_lines[-1] == sentence, proc.describe()   # the last word is said
        for word in words:
            assert word in sentence, proc.describe()
        assert READY_LINES[name] not in proc.output, proc.describe()


def test_malformed_xml_says_where_and_nothing_else(tmp_path):
    args, _ = failure_cases(tmp_path)['malformed robot_description']
    for name, (proc, code) in start_and_fail(args).items():
        assert code == 1, proc.describe()
        sentence = error_sentence(name, proc)
        said = [line for line in proc.stderr_lines if not line.startswith(PYBULLET_BANNER)]
        assert said == [sentence], proc.describe()
        assert 'line 1' in sentence, proc.describe()   # where the XML breaks, from lxml


def test_urdf_file_with_encoding_declaration_loads(tmp_path, domain):
    text = (ROOT / 'urdf' / 'planar3.urdf').read_text(encoding='utf-8')
    text = re.sub(r'^<\?xml[^>]*\?>\s*', '', text)
    urdf = tmp_path / 'planar3_utf8.urdf'
    urdf.write_text('<?xml version="1.0" encoding="UTF-8"?>\n' + text, encoding='utf-8')
    with NodeProcess.node('ik_controller', domain, '-p', f'urdf_path:={urdf}') as controller:
        controller.wait_for_line('controlling planar3')
        assert_clean_exit(controller, controller.stop(signal.SIGINT))


# -- a parameter file -----------------------------------------------------------------------------

def get_parameter(probe, executor, node_name, parameter):
    client = probe.create_client(GetParameters, f'/{node_name}/get_parameters')
    try:
        assert client.wait_for_service(timeout_sec=10.0), f'no /{node_name}/get_parameters'
        future = client.call_async(GetParameters.Request(names=[parameter]))
        spin_until(executor, future.done, timeout_s=10.0)
        return future.result().values[0]
    finally:
        probe.destroy_client(client)


def test_params_file_runs_both_nodes_on_planar3(domain, probe, executor):
    states = Recorder(probe, JointState, '/joint_states')
    commands = Recorder(probe, Float64MultiArray, COMMAND_TOPIC)
    args = ('--params-file', 'config/planar3.yaml')   # relative to the working directory
    with NodeProcess.node('arm_sim', domain, *args) as sim, \
            NodeProcess.node('ik_controller', domain, *args) as controller:
        sim_line = sim.wait_for_line('simulating')
        controller_line = controller.wait_for_line('controlling')
        assert 'simulating planar3 (3 joints)' in sim_line, sim_line
        assert 'controlling planar3' in controller_line, controller_line
        joints = re.search(r'joints \[([^\]]*)\]', controller_line).group(1)
        joint_names = [n.strip().strip("'") for n in joints.split(',')]
        assert len(joint_names) == 3, controller_line

        spin_until(executor, lambda: states.messages and commands.messages,
                   timeout_s=START_TIMEOUT_S)
        assert list(states.messages[-1][1].name) == joint_names
        assert len(commands.messages[-1][1].data) == 3
        # A value only the file sets (the default is 1.0).
        assert get_parameter(probe, executor, 'ik_controller',
                             'pullback_gain').double_value == 2.0
        assert_clean_exit(controller, controller.stop(signal.SIGINT))
        assert_clean_exit(sim, sim.stop(signal.SIGINT))


# -- restarting either node while the other runs ------------------------------------------------

def largest(messages):
    """The largest |value| in a list of (time, Float64MultiArray)."""
    return max((max((abs(v) for v in m.data), default=0.0) for _, m in messages), default=0.0)


def test_restarting_either_node_recovers_without_a_jump(domain, probe, executor):
    commands = Recorder(probe, Float64MultiArray, COMMAND_TOPIC)
    states = Recorder(probe, JointState, '/joint_states', 10)
    poses = Recorder(probe, PoseStamped, '/ik_controller/current_pose', 10)
    statuses = Statuses(probe)
    diagnostics = ControllerDiagnostics(probe)
    publisher = probe.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory',
                                       QoSProfile(depth=10,
                                                  reliability=ReliabilityPolicy.RELIABLE))

    def more(recorder, count):
        """Wait for ``count`` more messages; return them."""
        seen = len(recorder.messages)
        spin_until(executor, lambda: len(recorder.messages) >= seen + count,
                   timeout_s=EVENT_TIMEOUT_S)
        return recorder.messages[seen:]

    with NodeProcess.node('arm_sim', domain) as sim:
        sim.wait_for_line('simulating')
        for _ in range(2):   # the controller comes and goes while the simulator runs
            with NodeProcess.node('ik_controller', domain, *PATIENT) as controller:
                controller.wait_for_line('controlling')
                # A fresh controller starts from the arm where it is: it holds, no jump.
                assert largest(more(commands, 50)) < 1e-2
                assert_clean_exit(controller, controller.stop(signal.SIGTERM))
                wait_for_last_zero(executor, probe, commands, controller)
            # Without commands the simulator holds the arm still (300 of its steps here).
            held = more(states, 301)
            first, last = held[0][1].position, held[-1][1].position
            assert max(abs(a - b) for a, b in zip(first, last)) < 1e-3

    with NodeProcess.node('ik_controller', domain, *PATIENT) as controller:
        controller.wait_for_line('controlling')
        for attempt in range(2):   # the simulator comes and goes while the controller runs
            with NodeProcess.node('arm_sim', domain) as sim:
                sim.wait_for_line('simulating')
                poses.messages.clear()
                spin_until(executor, lambda: poses.messages
                           and publisher.get_subscription_count() > 0,
                           timeout_s=START_TIMEOUT_S)
                # Restarted at its initial pose: the controller resumes from it, no jump.
                assert largest(more(commands, 300)) < 1e-2
                if attempt == 0:   # move the arm away, so the next simulator starts elsewhere
                    seen = len(commands.messages)
                    publisher.publish(trajectory_from(poses.messages[-1][1],
                                                      offset=(0.0, 0.08, 0.0),
                                                      duration_s=0.6))
                    spin_until(executor, lambda: 'finished' in statuses.words()
                               or 'aborted' in statuses.words(), timeout_s=EVENT_TIMEOUT_S)
                    assert statuses.words() == ['accepted', 'finished'], statuses.messages
                    assert largest(commands.messages[seen:]) > 1e-2   # it did move
                assert_clean_exit(sim, sim.stop(signal.SIGTERM))
            # The controller sees stale joint states: it says so, and commands zero velocity.
            diagnostics.states.clear()
            spin_until(executor, lambda: 'stale' in diagnostics.states,
                       timeout_s=EVENT_TIMEOUT_S)
            # (The first of them may have been on their way before: up to a queue's depth.)
            assert all(is_zero(m.data) for _, m in more(commands, 200)[100:])
        assert_clean_exit(controller, controller.stop(signal.SIGINT))
