"""Test rigs: the real ik_controller node on an in-process PyBullet arm, over ROS topics.

Both rigs spin the events executor the shipped nodes spin, and every exchange with the node
goes through its topics and its parameter service; tests read only the node's public state.

- :class:`Rig` runs the node in lock-step (one tick per joint state): each period the rig
  publishes the arm's joint state as serialized bytes (what DDS delivers), waits for the
  command that answers it, and steps the simulated arm with that command.
- :class:`ClockedRig` runs the node as users do, on its control timer, with
  ``use_sim_time``: the rig publishes ``/clock`` itself, so each advance of one period is
  exactly one timer tick, whatever the machine's load.

Deterministic either way: no test waits for a window of wall time to pass, and every wait
has a deadline generous for a loaded machine. Where the node drops an input without an
answer, the rig brackets it with *sentinels*: inputs on the same topic that the node rejects
with a warning naming them, so that once the second sentinel's warning is there, the input
between them has been handled, and the warnings between the two are its own.
"""
import itertools
import time

from builtin_interfaces.msg import Duration
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Transform
from geometry_msgs.msg import TwistStamped
from geometry_msgs.msg import Vector3
import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory
from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint
from visualization_msgs.msg import Marker
from visualization_msgs.msg import MarkerArray

from trajectory_ik.ros import names
from trajectory_ik.ros.conversions import fill_pose
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.ik_controller import IKControllerNode
from trajectory_ik.ros.ik_controller.status import STATUS_QOS
from trajectory_ik.ros.obstacle_messages import MARKER_SHAPES
from trajectory_ik.sim import ArmSimulation

#: Longest wait for an answer from the node (wall time) before a test fails [s].
DEADLINE_S = 30.0
#: The rigs' joint_state_timeout unless a test sets one [s]: so long that a loaded machine's
#: pauses never make the node stop for stale joint states by themselves.
PATIENT_TIMEOUT_S = 600.0
_SENTINELS = itertools.count(1)


def wait(executor, condition, what: str, timeout: float = DEADLINE_S) -> None:
    """Spin ``executor`` until ``condition()``; fail the test after ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'{what}: not within {timeout} s')
        executor.spin_once(timeout_sec=0.01)


class _NodeRig:
    """What both rigs share: the node, its simulated arm, and a client node on its topics."""

    def __init__(self, context, node_parameters: dict, sim_parameters=None,
                 collision_model_built=True):
        parameters = {'joint_state_timeout': PATIENT_TIMEOUT_S, **node_parameters}
        self.node = IKControllerNode(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in parameters.items()])
        self.model = self.node.model
        # Built in the background: until it is, the node holds the arm (tests start after,
        # unless they are about that).
        if collision_model_built:
            assert self.node.collision.wait(DEADLINE_S), 'the collision model was not built'
        self.sim = ArmSimulation(self.model, time_step=0.001, **(sim_parameters or {}))
        self.dt = 0.001
        self.commands, self.sent_at, self.errors, self.statuses = [], [], [], []
        self.omegas = []
        self.expected_commands = 0
        self.trajectories_sent = 0
        self.client = rclpy.create_node('rig', context=context)
        client = self.client
        self.states = client.create_publisher(JointState, names.JOINT_STATES_TOPIC,
                                              names.RELIABLE)
        self.trajectories = client.create_publisher(
            MultiDOFJointTrajectory, '/ik_controller/trajectory', names.RELIABLE)
        self.targets = client.create_publisher(PoseStamped, '/ik_controller/target_pose',
                                               names.RELIABLE)
        self.twists = client.create_publisher(TwistStamped, '/ik_controller/target_twist',
                                              names.RELIABLE)
        client.create_subscription(Float64MultiArray, self.node.outputs.command_pub.topic_name,
                                   self._record_command, names.RELIABLE, raw=True)
        client.create_subscription(DiagnosticStatus, '/ik_controller/trajectory_status',
                                   self._record_status, STATUS_QOS)
        self.parameter_client = AsyncParameterClient(client, 'ik_controller')
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(client)
        self.wait(lambda: all(p.get_subscription_count() for p in (
            self.states, self.trajectories, self.targets, self.twists))
            and self.node.outputs.command_pub.get_subscription_count(), 'topics matched')

    def close(self):
        """Release the simulator and nodes."""
        self.sim.close()
        self.executor.shutdown()
        self.client.destroy_node()
        self.node.destroy_node()

    def wait(self, condition, what: str, timeout: float = DEADLINE_S) -> None:
        """Spin until ``condition()``; fail after ``timeout`` [s] of wall time."""
        wait(self.executor, condition, what, timeout)

    def _record_command(self, data: bytes):
        self.commands.append(np.array(deserialize_message(data, Float64MultiArray).data,
                                      dtype=float))

    def _record_status(self, msg: DiagnosticStatus):
        status = {kv.key: kv.value for kv in msg.values}
        status['level'] = msg.level[0] if isinstance(msg.level, bytes) else msg.level
        self.statuses.append(status)

    def take_commands(self, count: int, what: str = 'commands') -> list:
        """Wait for ``count`` more commands than expected so far; return them.

        Asserts that no further command came meanwhile.
        """
        first = self.expected_commands
        self.expected_commands += count
        self.wait(lambda: len(self.commands) >= self.expected_commands, what)
        assert len(self.commands) == self.expected_commands, (
            f'{len(self.commands) - self.expected_commands} commands more than {what}')
        return self.commands[first:]

    def joint_state(self, q=None, *, names=None, stamp=None) -> JointState:
        """A JointState of the simulated arm (or of ``q``), stamped at the rig's time."""
        q = self.sim.joint_positions() if q is None else q
        msg = JointState(name=list(names or self.model.joint_names),
                         position=[float(v) for v in q])
        msg.header.stamp = seconds_to_time(self.t if stamp is None else stamp)
        return msg

    def hand(self):
        """The simulated hand position [m]."""
        return self.sim.tip_pose()[0]

    # -- inputs the node may drop without an answer: bracketed by sentinels -----------------

    def _bracketed(self, publish_sentinel, publish_input, text: str, what: str) -> list:
        """Publish sentinel, input, sentinel; return the warnings the input gave, in order."""
        first, last = next(_SENTINELS), next(_SENTINELS)
        publish_sentinel(f'sentinel-{first}')
        publish_input()
        publish_sentinel(f'sentinel-{last}')
        marks = [text % f'sentinel-{first}', text % f'sentinel-{last}']

        def positions():
            recent = list(self.node.warnings.recent)
            found = [next((i for i, w in enumerate(recent) if mark in w), None) for mark in marks]
            return found if None not in found else None
        self.wait(lambda: positions() is not None, f'the node handled {what}')
        begin, end = positions()
        return list(self.node.warnings.recent)[begin + 1:end]

    def _sentinel_state(self, name: str) -> None:
        # Rejected at once, for the name given twice, with a warning naming it.
        self.states.publish(serialize_message(JointState(name=[name, name],
                                                         position=[0.0, 0.0])))

    def state_warnings(self, msg) -> list:
        """Publish a joint state (or its bytes) bracketed by sentinels; return its warnings.

        In lock-step, an accepted state is answered: take that command with
        :meth:`take_answer`.
        """
        data = serialize_message(msg) if isinstance(msg, JointState) else msg
        return self._bracketed(self._sentinel_state, lambda: self.states.publish(data),
                               "['%s']", 'the joint state')

    def target_warnings(self, msg: PoseStamped) -> list:
        """Publish a target pose bracketed by sentinels; return the warnings it gave."""
        def sentinel(name):
            pose = PoseStamped()
            pose.header.frame_id = name   # rejected for its frame
            pose.pose.orientation.w = 1.0
            self.targets.publish(pose)
        return self._bracketed(sentinel, lambda: self.targets.publish(msg), "'%s'",
                               'the target pose')

    # -- trajectories, targets, parameters --------------------------------------------------

    def send(self, msg: MultiDOFJointTrajectory) -> dict:
        """Send a trajectory and wait for its verdict; return that status (accepted/rejected)."""
        self.trajectories_sent += 1
        sequence = self.trajectories_sent
        self.trajectories.publish(msg)
        self.wait(lambda: self.verdict(sequence) is not None,
                  f'status of trajectory {sequence}')
        return self.verdict(sequence)

    def verdict(self, sequence: int):
        """The accepted or rejected status of the ``sequence``-th trajectory sent, or None."""
        return self.status_of(sequence, 'accepted') or self.status_of(sequence, 'rejected')

    def status_of(self, sequence: int, status: str):
        """The status ``status`` of the ``sequence``-th trajectory sent, or None."""
        return next((s for s in self.statuses if s['sequence'] == str(sequence)
                     and s['status'] == status), None)

    def wait_status(self, sequence: int, status: str) -> dict:
        """Wait for the status ``status`` of the ``sequence``-th trajectory sent; return it."""
        wait(self.executor, lambda: self.status_of(sequence, status) is not None,
             f'{status} status of trajectory {sequence}')
        return self.status_of(sequence, status)

    def send_target(self, position, orientation=(0.0, 0.0, 0.0, 1.0), frame_id=''):
        """Stream a target pose and wait until the controller follows it."""
        self.targets.publish(target_pose(position, orientation, frame_id))
        target = np.asarray(position, dtype=float)

        def following():
            source = self.node.controller.reference_source
            return getattr(source, 'target_position', None) is not None and np.array_equal(
                source.target_position, target)
        self.wait(following, 'the target pose taken')

    def set_parameters(self, parameters) -> list:
        """Set parameters through the node's parameter service; return the results."""
        self.wait(lambda: self.parameter_client.services_are_ready(),
                  'the parameter service')
        future = self.parameter_client.set_parameters(parameters)
        self.wait(future.done, 'the parameter service answered')
        return future.result().results


class Rig(_NodeRig):
    """The controller node in lock-step plus a simulated arm; ``run(n)`` closes the loop.

    Attributes:
        node: the IKControllerNode (read its public state only).
        sim: the in-process ArmSimulation.
        commands: every command the node published, in order (arrays).
        sent_at: the joints (command order) each answered state carried, in order.
        errors: the node's tracking error after each tick of :meth:`run` [m].
        omegas: the velocity targets ω after each tick of :meth:`run` [rad/s].
        statuses: every trajectory status received (dicts of its values, plus 'level').
        t: the stamp of the next joint state [s].
    """

    def __init__(self, context, *, sim_parameters=None, collision_model_built=True,
                 **parameters):
        super().__init__(context, {'lockstep': True, **parameters}, sim_parameters,
                         collision_model_built)
        self.t = 1.0

    def exchange(self, msg: JointState):
        """Publish a joint state; return the command that answers it (the only one)."""
        self.states.publish(serialize_message(msg))
        return self.take_answer(msg)

    def take_answer(self, msg: JointState):
        """Wait for the one command answering ``msg`` (published); note what it answered."""
        command = self.take_commands(1, 'the answer to a joint state')[0]
        self.sent_at.append(np.array([msg.position[list(msg.name).index(name)]
                                      for name in self.model.joint_names]))
        return command

    def publish_ignored(self, msg) -> list:
        """Publish a joint state the node must reject; return the warnings it gave.

        Asserts that it got no answer, and that the next good state is answered.
        """
        warnings = self.state_warnings(msg)
        self.t += self.dt      # its own stamp: were the bad one taken, this is answered too
        self.exchange(self.joint_state())
        self.t += self.dt
        return warnings

    def offer(self, msg: JointState, q) -> tuple:
        """Publish a joint state the node may take or not; return the one answer, warnings.

        A good state of joints ``q`` with the same stamp follows it: if the node took the
        first, it answered it and the second is the same moment again (not answered); if
        not, the second is answered. Either way exactly one command, for joints ``q``
        (so ``q`` must be what the first says, where the node could take it).
        """
        warnings = self.state_warnings(msg)
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        return self.exchange(self.joint_state(q, stamp=stamp)), warnings

    def run(self, ticks: int, on_tick=None):
        """Close the loop for ``ticks`` periods; return the hand positions (PyBullet)."""
        hands = np.empty((ticks, 3))
        for k in range(ticks):
            if on_tick is not None:
                on_tick(k)
            command = self.exchange(self.joint_state())
            result = self.node.last_result   # this tick's: the command came at its end
            self.errors.append(result.tracking_error)
            self.omegas.append(result.omega)
            self.sim.step(command)
            self.t += self.dt
            hands[k] = self.sim.tip_pose()[0]
        return hands


class ClockedRig(_NodeRig):
    """The controller node on its control timer, clocked by ``/clock`` from the rig.

    Each :meth:`tick` advances the simulated clock by one period: one timer tick, one
    command. :meth:`run` publishes the arm's joint state, waits until the node has it, then
    ticks: a closed loop in step with the clock.

    Attributes:
        t: the simulated time now [s] (the joint states' stamps).
    """

    def __init__(self, context, *, sim_parameters=None, **parameters):
        super().__init__(context, {'lockstep': False, 'use_sim_time': True, **parameters},
                         sim_parameters)
        self.period_ns = int(round(1e9 / self.node.options.control_rate))
        self.dt = self.period_ns * 1e-9
        self.now_ns = 1_000_000_000
        self.clock = self.client.create_publisher(Clock, names.CLOCK_TOPIC, 10)
        self.wait(lambda: self.clock.get_subscription_count() > 0, '/clock matched')
        self._publish_clock()   # the first /clock: the timer's first call, without a state
        self.wait(lambda: self.node.periods.ticks == 1, 'the node on simulated time')

    @property
    def t(self) -> float:
        """The simulated time now [s]."""
        return self.now_ns * 1e-9

    def _publish_clock(self) -> None:
        self.clock.publish(Clock(clock=Time(sec=self.now_ns // 1_000_000_000,
                                            nanosec=self.now_ns % 1_000_000_000)))

    def publish_state(self, msg: JointState) -> None:
        """Publish a joint state and wait until the node holds it as the latest."""
        self.states.publish(serialize_message(msg))
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.wait(lambda: self.node.measured.stamp == stamp, 'the joint state taken')

    def tick(self) -> np.ndarray:
        """Advance the clock one period; return the command of that timer tick."""
        self.now_ns += self.period_ns
        self._publish_clock()
        return self.take_commands(1, 'the command of a timer tick')[0]

    def run(self, ticks: int):
        """Close the loop for ``ticks`` periods (state, tick, step); return the hands [m]."""
        hands = np.empty((ticks, 3))
        for k in range(ticks):
            q = self.sim.joint_positions()
            self.publish_state(self.joint_state(q))
            command = self.tick()
            self.sent_at.append(q)
            self.errors.append(self.node.last_result.tracking_error)
            self.omegas.append(self.node.last_result.omega)
            self.sim.step(command)
            hands[k] = self.sim.tip_pose()[0]
        return hands


def target_pose(position, orientation=(0.0, 0.0, 0.0, 1.0), frame_id='') -> PoseStamped:
    """A PoseStamped of a hand position and orientation (xyzw)."""
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, position)
    (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
     msg.pose.orientation.w) = map(float, orientation)
    return msg


def trajectory_message(times, positions, *, stamp=0.0, frame_id='', quaternions=None):
    """A MultiDOFJointTrajectory of hand positions (and orientations) at given times."""
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = frame_id
    msg.header.stamp = seconds_to_time(stamp)
    for i, (t, p) in enumerate(zip(times, positions)):
        transform = Transform()
        transform.translation.x, transform.translation.y, transform.translation.z = (
            float(v) for v in p)
        if quaternions is not None:
            (transform.rotation.x, transform.rotation.y, transform.rotation.z,
             transform.rotation.w) = (float(v) for v in quaternions[i])
        point = MultiDOFJointTrajectoryPoint(transforms=[transform])
        seconds = max(float(t), 0.0)
        point.time_from_start = Duration(sec=int(seconds),
                                         nanosec=int(round((seconds % 1.0) * 1e9)))
        if t < 0:
            point.time_from_start = Duration(sec=-1, nanosec=0)
        msg.points.append(point)
    return msg


def obstacle_markers(obstacles, base_frame: str) -> MarkerArray:
    """A MarkerArray of ``obstacles`` (the inverse of ``apply_marker_array``), to send them."""
    shapes = {shape: kind for kind, shape in MARKER_SHAPES.items()}
    message = MarkerArray()
    for obstacle in obstacles:
        marker = Marker(ns=obstacle.namespace, id=obstacle.id, type=shapes[obstacle.shape],
                        action=Marker.ADD)
        marker.header.frame_id = obstacle.frame_id or base_frame
        fill_pose(marker.pose, obstacle.position, obstacle.orientation)
        size = obstacle.size
        if obstacle.shape == 'box':
            marker.scale = Vector3(x=size[0], y=size[1], z=size[2])
        elif obstacle.shape == 'sphere':
            marker.scale = Vector3(x=2 * size[0], y=2 * size[0], z=2 * size[0])
        else:
            marker.scale = Vector3(x=2 * size[0], y=2 * size[0], z=size[1])
        message.markers.append(marker)
    return message


def assert_safe(model, commands, positions, dt=0.001):
    """Assert every command is finite, within the velocity limits, and position-safe.

    Position-safe: from the positions it was sent at, one period of it carries no joint past a
    position limit (a joint outside may only move back).
    """
    commands = np.asarray(commands)
    positions = np.asarray(positions)
    assert commands.shape == positions.shape, (commands.shape, positions.shape)
    assert np.all(np.isfinite(commands))
    assert np.all(np.abs(commands) <= model.limits.velocity * (1 + 1e-9))
    after = positions + commands * dt
    inside = (positions >= model.limits.lower) & (positions <= model.limits.upper)
    ok = (after >= model.limits.lower - 1e-9) & (after <= model.limits.upper + 1e-9)
    assert np.all(ok | ~inside)


def assert_acceleration_bounded(model, omegas, max_joint_acceleration, dt=0.001) -> float:
    """Assert |Δω| ≤ max_joint_acceleration·Δt every tick; return the largest |Δω|/(a·Δt)."""
    steps = np.abs(np.diff(np.asarray(omegas), axis=0))
    bound = max_joint_acceleration * dt
    assert steps.max() <= bound * (1 + 1e-9), (steps.max(), bound)
    return float(steps.max() / bound)
