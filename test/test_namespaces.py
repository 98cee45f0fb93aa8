"""Two robots side by side, remapped topics and parameter files as users write them: processes.

Every pair of nodes runs as processes started the way ``ros2 run`` starts them, in a domain of
the test's own, in lock-step (so the loops are deterministic whatever the machine's load); a
client node in this process sends trajectories and waits on their statuses.
"""
import contextlib

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from conftest import spin_until
from conftest import test_domain_id
from rig import trajectory_message
from test_processes import NodeProcess
from trajectory_ik.core import bundled_robots
from trajectory_ik.core import RobotModel
from trajectory_ik.ros.ik_controller.status import STATUS_QOS

LOCKSTEP = ['-p', 'lockstep:=true']
DEADLINE_S = 120.0   # generous: four processes on a loaded 2-core machine


def start_pair(stack, domain, *ros_args, namespace=None, sim_args=()):
    """arm_sim and ik_controller as processes, in lock-step, under ``namespace`` if given.

    Returns the processes, started at once; wait for them with :func:`wait_ready`.
    """
    names = ['-r', f'__ns:={namespace}'] if namespace else []
    return [stack.enter_context(NodeProcess.node(name, domain, *names, *LOCKSTEP, *ros_args,
                                                 *extra))
            for name, extra in (('arm_sim', list(sim_args)), ('ik_controller', []))]


def wait_ready(processes):
    """Wait until every node said it runs."""
    for process in processes:
        process.wait_for_line('simulating' if 'arm_sim' in process.argv[2] else 'controlling',
                              DEADLINE_S)


class Client:
    """Sends trajectories to the controllers and collects their statuses and joint states."""

    def __init__(self, context, namespaces):
        self.node = rclpy.create_node('namespace_client', context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.statuses = {ns: [] for ns in namespaces}
        self.states = {ns: [] for ns in namespaces}
        self.trajectories = {}
        for ns in namespaces:
            prefix = f'{ns}/' if ns else '/'
            self.node.create_subscription(
                DiagnosticStatus, f'{prefix}ik_controller/trajectory_status',
                lambda m, ns=ns: m.message != 'running' and self.statuses[ns].append(m.message),
                STATUS_QOS)
            self.node.create_subscription(
                JointState, f'{prefix}joint_states',
                lambda m, ns=ns: self.states[ns].append(np.array(m.position)), 10)
            self.trajectories[ns] = self.node.create_publisher(
                MultiDOFJointTrajectory, f'{prefix}ik_controller/trajectory', 10)

    def wait(self, condition, what: str = '') -> None:
        """Spin until ``condition()``, ``what`` is awaited (a test failure after DEADLINE_S)."""
        try:
            spin_until(self.executor, condition, timeout_s=DEADLINE_S)
        except AssertionError:
            counts = [len(s) for s in self.states.values()]
            raise AssertionError(f'{what}: not within {DEADLINE_S} s; statuses '
                                 f'{self.statuses}, joint states {counts}') from None

    def close(self):
        self.node.destroy_node()


@pytest.fixture
def context():
    context = rclpy.Context()
    domain = test_domain_id()
    rclpy.init(context=context, domain_id=domain)
    context.test_domain = domain
    yield context
    context.try_shutdown()


ARM7 = RobotModel.from_file(bundled_robots.urdf_path('arm7'))
READY = bundled_robots.ready_pose('arm7', 7)


def line_from_ready(offset):
    hand = ARM7.forward_kinematics(READY).translation
    return trajectory_message([0.5, 1.0], [hand + offset, hand + 2 * np.asarray(offset)])


def test_two_robots_in_their_own_namespaces_track_independently(context):
    with contextlib.ExitStack() as stack:
        left = start_pair(stack, context.test_domain, namespace='/left')
        # One simulator publishes /clock for everybody (both would clash). The right arm is
        # pliant: it follows its own controller's joint reference, found in its namespace.
        right = start_pair(stack, context.test_domain, namespace='/right',
                           sim_args=['-p', 'publish_clock:=false', '-p', 'control_mode:=pliant'])
        wait_ready(left + right)
        client = Client(context, ['/left', '/right'])
        try:
            client.wait(lambda: all(len(s) > 0 for s in client.states.values())
                        and all(p.get_subscription_count()
                                for p in client.trajectories.values()))
            client.trajectories['/left'].publish(line_from_ready([0.0, 0.04, 0.0]))
            client.trajectories['/right'].publish(line_from_ready([0.0, 0.0, -0.03]))
            client.wait(lambda: all(s[-1:] == ['finished'] for s in client.statuses.values()),
                        'both finished')
            client.states['/left'].clear()
            client.states['/right'].clear()
            client.wait(lambda: all(len(s) > 5 for s in client.states.values()))
            hands = {ns: ARM7.forward_kinematics(states[-1]).translation
                     for ns, states in client.states.items()}
            start = ARM7.forward_kinematics(READY).translation
            np.testing.assert_allclose(hands['/left'] - start, [0.0, 0.08, 0.0], atol=1e-3)
            np.testing.assert_allclose(hands['/right'] - start, [0.0, 0.0, -0.06], atol=2e-3)
            assert client.statuses['/left'] == ['accepted', 'finished']
            assert client.statuses['/right'] == ['accepted', 'finished']
        finally:
            client.close()


def test_every_topic_can_be_remapped(context):
    remap = ['-r', 'forward_velocity_controller/commands:=/my_controller/commands',
             '-r', 'joint_states:=/robot/joint_states']
    with contextlib.ExitStack() as stack:
        wait_ready(start_pair(stack, context.test_domain, *remap))
        client = Client(context, [''])
        try:
            probe = []
            client.node.create_subscription(Float64MultiArray, '/my_controller/commands',
                                            lambda m: probe.append(m), 10)
            robot = []
            client.node.create_subscription(JointState, '/robot/joint_states',
                                            lambda m: robot.append(m), 10)
            client.wait(lambda: client.trajectories[''].get_subscription_count() and probe
                        and robot)
            client.trajectories[''].publish(line_from_ready([0.03, 0.0, 0.0]))
            client.wait(lambda: client.statuses[''][-1:] == ['finished'])
            assert not client.states['']   # nothing on the default name
            hand = ARM7.forward_kinematics(np.array(robot[-1].position)).translation
            start = ARM7.forward_kinematics(READY).translation
            np.testing.assert_allclose(hand - start, [0.06, 0.0, 0.0], atol=1e-3)
        finally:
            client.close()


def parameters_of(context, node_name, names):
    node = rclpy.create_node('parameter_reader', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        client = AsyncParameterClient(node, node_name)
        assert client.wait_for_services(timeout_sec=DEADLINE_S)
        future = client.get_parameters(names)
        spin_until(executor, future.done, timeout_s=DEADLINE_S)
        return {name: parameter_value_to_python(value)
                for name, value in zip(names, future.result().values)}
    finally:
        node.destroy_node()


def test_integers_for_doubles_from_a_file_and_resolved_values_read_back(context, tmp_path):
    parameters = tmp_path / 'params.yaml'
    parameters.write_text('ik_controller:\n  ros__parameters:\n    control_rate: 500\n'
                          '    joint_weights: [1, 1, 1, 2, 1, 1, 1]\n    epsilon: 0\n'
                          'arm_sim:\n  ros__parameters:\n    stiffness: 500\n'
                          '    gravity: [0, 0, -9]\n')
    with contextlib.ExitStack() as stack:
        wait_ready([stack.enter_context(NodeProcess.node(
            name, context.test_domain, '--params-file', str(parameters), '-p',
            'pullback_gain:=2')) for name in ('arm_sim', 'ik_controller')])
        got = parameters_of(context, 'ik_controller', [
            'control_rate', 'joint_weights', 'epsilon', 'joints', 'base_frame', 'tip_frame',
            'pullback_gain'])
        assert got['control_rate'] == 500.0 and isinstance(got['control_rate'], float)
        assert list(got['joint_weights']) == [1.0, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0]
        assert got['epsilon'] == 0.0 and isinstance(got['epsilon'], float)
        assert list(got['joints']) == ARM7.joint_names
        assert (got['base_frame'], got['tip_frame']) == ('base_link', 'tool0')
        assert got['pullback_gain'] == 2.0 and isinstance(got['pullback_gain'], float)
        rest = {}

        def rest_pose_set():   # the first measured pose, once the controller has one
            rest.update(parameters_of(context, 'ik_controller', ['rest_pose']))
            return rest['rest_pose'] is not None
        Client(context, []).wait(rest_pose_set)
        np.testing.assert_allclose(rest['rest_pose'], READY, atol=1e-3)
        sim = parameters_of(context, 'arm_sim', ['stiffness', 'gravity', 'initial_positions',
                                                 'joints'])
        assert sim['stiffness'] == 500.0 and list(sim['gravity']) == [0.0, 0.0, -9.0]
        np.testing.assert_allclose(sim['initial_positions'], READY)
        assert list(sim['joints']) == ARM7.joint_names


MISTAKES = {
    'out of range': ('-p', 'epsilon:=-1.0', "parameter 'epsilon' = -1.0: expected a number ≥ 0"),
    'a number for a string': ('-p', 'damping:=42', "parameter 'damping' = 42: expected one of "
                              'constant, manipulability, singular_value'),
    'a string for a number': ('-p', 'control_rate:=fast', "parameter 'control_rate' = 'fast'"),
    'too few values': ('-p', 'joint_weights:=[1.0, 2.0]', 'expected 7 values (one per joint)'),
    'broken YAML': ('--params-file', 'BROKEN', "Couldn't parse params file"),
}


def test_parameter_mistakes_stop_the_node_with_one_sentence(tmp_path):
    broken = tmp_path / 'broken.yaml'
    broken.write_text('ik_controller:\n  ros__parameters:\n    epsilon: [1, 2\n')
    with contextlib.ExitStack() as stack:
        processes = {mistake: stack.enter_context(NodeProcess.node(
            'ik_controller', test_domain_id(), flag, str(broken) if value == 'BROKEN' else value))
            for mistake, (flag, value, _) in MISTAKES.items()}   # all at once: they are quick
        for mistake, process in processes.items():
            assert process.process.wait(DEADLINE_S) == 1, process.describe()
            assert 'Traceback' not in process.output, process.describe()
            last = process.stderr_lines[-1]
            words = MISTAKES[mistake][2]
            assert last.startswith('IKControllerNode: ') and words in last, process.describe()
