"""Real robots, end to end as processes: a xacro description, two arms, an arm on a torso.

The nodes run as users start them (``python -m trajectory_ik.ros.<node> --ros-args ...``), in
real time, each group of tests on processes started once for it (class-scoped), in a ROS
domain reserved for it machine-wide. A probe node in this process talks to them through
topics, services and parameters. Assertions are on what the nodes do (hand poses, statuses,
their output), never on how long it took.
"""
import contextlib
import math
import os
import time

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
import domain_coordinator
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Transform
from geometry_msgs.msg import Twist
import numpy as np
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory
from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint

from test_processes import NodeProcess
from test_processes import PYBULLET_BANNER
from trajectory_ik.core import RobotModel
from trajectory_ik.core.resources import own_share_directory
from trajectory_ik.core.xacro_description import expand_xacro
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.ros import names
from trajectory_ik.ros.conversions import vector_array
from trajectory_ik.ros.ik_controller.status import STATUS_QOS

SHARE = own_share_directory()
XACRO = os.path.join(SHARE, 'urdf', 'dual_arm.urdf.xacro')
DUAL_CONFIG = os.path.join(SHARE, 'config', 'dual_arm.yaml')
LEFT = [f'left_joint_a{i}' for i in range(1, 8)]
READY = [0.0, 0.6, 0.0, 1.5, 0.0, 0.9, 0.0]
DEADLINE_S = 60.0


def strings(values) -> str:
    """A string array as a ``-p name:=[...]`` value."""
    return '[' + ','.join(values) + ']'


class World:
    """Processes of one test class, and a probe node in their domain."""

    def __init__(self, domain: int):
        self.domain = domain
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node('real_robots_probe', context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.processes = {}
        self._never = Future()

    def start(self, name: str, module: str, *ros_args) -> NodeProcess:
        self.processes[name] = NodeProcess.node(module, self.domain, *ros_args)
        return self.processes[name]

    def watch_hand(self, depth: int) -> None:
        """ik_controller's hand (``self.hand``) and arm_sim's hand pose (``self.simulated``)."""
        self.hand = Hand(self, 'ik_controller')
        self.simulated = []
        self.node.create_subscription(PoseStamped, '/arm_sim/end_effector_pose',
                                      self.simulated.append, depth)

    def wait(self, condition, what: str, timeout: float = DEADLINE_S) -> None:
        """Spin until ``condition()``; fail after ``timeout`` [s] or if a node exits."""
        deadline = time.monotonic() + timeout
        while not condition():
            for process in self.processes.values():
                assert process.process.poll() is None, process.describe()
            if time.monotonic() > deadline:
                raise AssertionError(f'{what}: not within {timeout} s')
            # 20 ms of callbacks at a time, in the executor's own loop: the probe keeps up
            # with 1 kHz topics (it is the torso's controller in lock-step).
            self.executor.spin_until_future_complete(self._never, timeout_sec=0.02)

    def close(self) -> None:
        for process in self.processes.values():
            process.kill()
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@contextlib.contextmanager
def world():
    """A World in a domain reserved for as long as it lives."""
    with domain_coordinator.domain_id() as domain:
        made = World(domain)
        try:
            yield made
        finally:
            made.close()


class Hand:
    """One controller seen from the probe: its hand pose, statuses, and where to send to."""

    def __init__(self, world: World, controller: str):
        self.poses, self.statuses = [], []
        world.node.create_subscription(PoseStamped, f'/{controller}/current_pose',
                                       lambda m: self.poses.append(m), 100)
        world.node.create_subscription(
            DiagnosticStatus, f'/{controller}/trajectory_status',
            lambda m: self.statuses.append({kv.key: kv.value for kv in m.values}), STATUS_QOS)
        self.trajectories = world.node.create_publisher(
            MultiDOFJointTrajectory, f'/{controller}/trajectory', names.RELIABLE)

    def position(self) -> np.ndarray:
        return vector_array(self.poses[-1].pose.position)

    def send(self, times, positions, velocities=None) -> None:
        msg = MultiDOFJointTrajectory()
        for i, (t, p) in enumerate(zip(times, positions)):
            transform = Transform()
            (transform.translation.x, transform.translation.y,
             transform.translation.z) = (float(v) for v in p)
            twist = Twist()
            if velocities is not None:
                twist.linear.x, twist.linear.y, twist.linear.z = (float(v) for v in velocities[i])
            msg.points.append(MultiDOFJointTrajectoryPoint(
                transforms=[transform], velocities=[twist],
                time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9)))))
        self.trajectories.publish(msg)

    def status(self, status: str):
        return next((s for s in self.statuses if s.get('status') == status), None)


def line(start, offset, duration_s=2.0, count=20):
    """A smooth straight move by ``offset`` [m], at rest at both ends."""
    times = np.linspace(duration_s / count, duration_s, count)
    s = 0.5 * (1.0 - np.cos(math.pi * times / duration_s))
    return times, np.asarray(start) + s[:, None] * np.asarray(offset)


# -- a xacro description: an arm built from a macro, with an argument ------------------------


@pytest.fixture(scope='class')
def xacro_arm():
    """arm_sim and ik_controller on the dual-arm xacro with forearm_length:=0.5, left arm."""
    robot = ['-p', f'urdf_path:={XACRO}', '-p', "xacro_args:=['forearm_length:=0.5']"]
    with world() as made:
        made.start('arm_sim', 'arm_sim', *robot, '-p', 'controllers:=[left_arm_controller]',
                   '-p', f'left_arm_controller.joints:={strings(LEFT)}')
        made.start('ik_controller', 'ik_controller', *robot, '-p', f'joints:={strings(LEFT)}',
                   '-p', 'tip_frame:=left_tool0',
                   '-r', 'forward_velocity_controller/commands:=left_arm_controller/commands')
        made.watch_hand(depth=100)
        made.wait(lambda: made.hand.poses and made.simulated
                  and made.hand.trajectories.get_subscription_count(), 'both nodes up')
        yield made


class TestXacroArm:

    def test_arm_sim_says_what_it_fixed_in_its_own_words_not_pybullets(self, xacro_arm):
        output = xacro_arm.processes['arm_sim'].output
        assert 'b3Warning' not in output and 'No inertial data' not in output, output
        notes = [line for line in output.splitlines() if 'links without mass' in line]
        assert len(notes) == 1 and 'left_tool0' in notes[0], output
        assert 'Traceback' not in output

    def test_both_nodes_build_the_arm_the_xacro_argument_made(self, xacro_arm):
        made = xacro_arm
        made.wait(lambda: made.hand.poses and made.simulated, 'poses')
        controller_hand = made.hand.position()
        simulated_hand = vector_array(made.simulated[-1].pose.position)
        np.testing.assert_allclose(controller_hand, simulated_hand, atol=1e-5)
        # The argument changed the arm: 0.1 m more forearm than the default's.
        models = {length: RobotModel(expand_xacro(XACRO, [f'forearm_length:={length}']),
                                     tip_frame='left_tool0', joints=LEFT)
                  for length in (0.4, 0.5)}
        hands = {length: model.forward_kinematics(np.array(READY)).translation
                 for length, model in models.items()}
        np.testing.assert_allclose(simulated_hand, hands[0.5], atol=1e-4)
        assert np.linalg.norm(hands[0.5] - hands[0.4]) > 0.05

    def test_the_hand_follows_a_trajectory(self, xacro_arm):
        hand = xacro_arm.hand
        start = hand.position()
        times, points = line(start, [0.0, 0.05, -0.03])
        hand.send(times, points)
        xacro_arm.wait(lambda: hand.status('finished') or hand.status('aborted')
                       or hand.status('rejected'), 'the trajectory done')
        assert hand.status('finished'), hand.statuses
        xacro_arm.wait(lambda: np.linalg.norm(hand.position() - points[-1]) < 1e-3,
                       'the hand at the end of the line')


def test_a_xacro_mistake_stops_arm_sim_with_the_file_and_line(ros_context):
    with NodeProcess.node('arm_sim', ros_context.get_domain_id(), '-p', f'urdf_path:={XACRO}',
                          '-p', "xacro_args:=['forearm_length:=long']") as sim:
        assert sim.wait() == 1, sim.describe()
    lines = [line for line in sim.stderr_lines
             if line.strip() and not line.startswith(PYBULLET_BANNER)]
    assert len(lines) == 1, sim.describe()                          # one sentence
    assert 'xacro cannot expand' in lines[0] and 'dual_arm.urdf.xacro' in lines[0]
    assert 'arm7_macro.xacro, line 46, in macro' in lines[0], lines[0]
    assert 'forearm_length - 0.1845' in lines[0]


# -- two arms, two controllers -----------------------------------------------------------------


@pytest.fixture(scope='class')
def two_arms():
    """arm_sim and left_ik, right_ik as config/dual_arm.yaml says, in lock-step.

    (arm_sim steps once both controllers have answered each state: the hands' errors are the
    method's own whatever the machine's load.)
    """
    lockstep = ['-p', 'lockstep:=true']
    with world() as made:
        made.start('arm_sim', 'arm_sim', '--params-file', DUAL_CONFIG, *lockstep)
        for side in ('left', 'right'):
            made.start(f'{side}_ik', 'ik_controller', '-r', f'__node:={side}_ik',
                       '-r', f'forward_velocity_controller/commands:={side}_arm_controller/'
                       'commands', '--params-file', DUAL_CONFIG, *lockstep)
        made.hands = {side: Hand(made, f'{side}_ik') for side in ('left', 'right')}
        made.wait(lambda: all(h.poses and h.trajectories.get_subscription_count()
                              for h in made.hands.values()), 'the three nodes up')
        yield made


class TestTwoArms:

    def test_each_controller_draws_its_own_shape_at_the_same_time(self, two_arms):
        left, right = two_arms.hands['left'], two_arms.hands['right']
        errors = {'left': [], 'right': []}
        for side in errors:
            two_arms.node.create_subscription(
                Float64, f'/{side}_ik/tracking_error',
                lambda m, s=side: errors[s].append(m.data), 10000)
        circle = paths.circle(left.position(), radius=0.06, speed=0.12)
        eight = paths.figure_eight(right.position(), size=0.08, speed=0.12)
        left.send(*circle)
        right.send(*eight)
        two_arms.wait(lambda: left.statuses and right.statuses
                      and all(h.status('finished') or h.status('aborted')
                              for h in (left, right)), 'both shapes done')
        assert left.status('finished') and right.status('finished'), (
            left.statuses, right.statuses)
        for side, hand, (_, points, _) in (('left', left, circle), ('right', right, eight)):
            rms = math.sqrt(np.mean(np.square(errors[side])))
            assert 0.0 < rms < 1e-4, (side, rms)
            np.testing.assert_allclose(hand.position(), points[-1], atol=2e-3)
        # The two hands moved in their own places (the shapes are 0.6 m apart in y).
        assert left.position()[1] > 0.1 > -0.1 > right.position()[1]

    def test_the_other_arm_and_the_held_joints_hold_still(self, two_arms):
        commands = []
        two_arms.node.create_subscription(Float64MultiArray, '/left_arm_controller/commands',
                                          lambda m: commands.append(m.data), 100)
        two_arms.wait(lambda: len(commands) > 10, 'the left controller commanding')
        right = two_arms.hands['right']
        before = right.position()
        two_arms.wait(lambda: len(commands) > 1000, 'a second of left commands')
        np.testing.assert_allclose(right.position(), before, atol=1e-6)


# -- an arm on a torso that another controller lifts ------------------------------------------


@pytest.fixture(scope='class')
def torso_arm():
    """arm_sim with a torso group and a left arm group; ik_controller on the left arm only.

    In lock-step: the probe is the torso's controller, answering each state with a command.
    """
    lockstep = ['-p', 'lockstep:=true']
    with world() as made:
        made.start('arm_sim', 'arm_sim', '-p', f'urdf_path:={XACRO}', *lockstep,
                   '-p', 'controllers:=[torso_controller,left_arm_controller]',
                   '-p', 'torso_controller.joints:=[torso_lift_joint]',
                   '-p', f'left_arm_controller.joints:={strings(LEFT)}',
                   '-p', 'tip_frame:=left_tool0')     # its end_effector_pose: the left hand
        made.start('ik_controller', 'ik_controller', '-p', f'urdf_path:={XACRO}', *lockstep,
                   '-p', f'joints:={strings(LEFT)}', '-p', 'tip_frame:=left_tool0',
                   '-p', 'base_frame:=base_link',
                   '-r', 'forward_velocity_controller/commands:=left_arm_controller/commands')
        made.watch_hand(depth=1000)
        torso = made.node.create_publisher(Float64MultiArray, '/torso_controller/commands',
                                           names.RELIABLE)
        made.lift = {'speed': 0.0, 'until': -1.0, 'torso': []}

        def answer(state):   # the torso's controller: a command for each state
            stamp = state.header.stamp.sec + 1e-9 * state.header.stamp.nanosec
            made.lift['torso'].append((stamp, state.position[
                list(state.name).index('torso_lift_joint')]))
            torso.publish(Float64MultiArray(
                data=[made.lift['speed'] if stamp < made.lift['until'] else 0.0]))
        made.node.create_subscription(JointState, '/joint_states', answer, 100)
        made.wait(lambda: made.hand.poses and made.simulated and torso.get_subscription_count()
                  and made.hand.trajectories.get_subscription_count(), 'both nodes up')
        yield made


class TestArmOnATorso:

    def test_the_hand_stays_on_its_path_while_the_torso_lifts_the_arm(self, torso_arm):
        made = torso_arm
        hand = made.hand
        start = vector_array(made.simulated[-1].pose.position)
        times, points = line(start, [0.0, 0.04, 0.0], duration_s=3.0, count=30)
        now = made.simulated[-1].header.stamp.sec + 1e-9 * made.simulated[-1].header.stamp.nanosec
        made.lift.update(speed=0.05, until=now + 2.0)     # 5 cm/s for 2 s: 10 cm up
        hand.send(times, points)
        made.wait(lambda: hand.status('finished') or hand.status('aborted'), 'done')
        assert hand.status('finished'), [s.get('reason') for s in hand.statuses]
        lifted = made.lift['torso'][-1][1] - made.lift['torso'][0][1]
        # It did lift: 10 cm on the probe's schedule, give or take the steps its answers came
        # late at the start and at the stop on a busy machine (3.4 mm short once in CI).
        assert lifted == pytest.approx(0.1, abs=0.02)
        # Where the hand is, in the base frame, as PyBullet has it: at the end of the line,
        # 10 cm of torso lift notwithstanding.
        hand_now = vector_array(made.simulated[-1].pose.position)
        assert np.linalg.norm(hand_now - points[-1]) < 2e-3, (hand_now, points[-1])
