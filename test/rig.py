"""A test rig: the real ik_controller node on an in-process PyBullet arm, over ROS topics.

The node runs in lock-step (one tick per joint state), spun by the events executor the shipped
nodes spin. Each tick the rig publishes the arm's joint state as serialized bytes (what DDS
delivers), waits for the command that answers it, and steps the simulated arm with that
command: deterministic whatever the machine's load, and every exchange goes through topics.
Trajectories are sent on the node's topic and waited for until their status says they were
accepted or rejected.
"""
import time

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from geometry_msgs.msg import Transform
from geometry_msgs.msg import TwistStamped
import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory
from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint

from trajectory_ik.ros import names
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.ik_controller import IKControllerNode
from trajectory_ik.ros.trajectory_status import STATUS_QOS
from trajectory_ik.sim.arm_simulation import ArmSimulation

#: Longest wait for an answer from the node (wall time) before a test fails [s].
DEADLINE_S = 20.0


def wait(executor, condition, what: str, timeout: float = DEADLINE_S) -> None:
    """Spin ``executor`` until ``condition()``; fail the test after ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'{what}: not within {timeout} s')
        executor.spin_once(timeout_sec=0.01)


class Rig:
    """The controller node plus a simulated arm; ``run(n)`` closes the loop for n ticks.

    Attributes:
        node: the IKControllerNode (read its public state only).
        sim: the in-process ArmSimulation.
        commands: every command the node published, in order (arrays).
        sent_at: the joints published before each command (the q it answered).
        errors: the node's tracking error after each tick [m].
        statuses: every trajectory status received (dicts of its values, plus 'level').
        t: the stamp of the next joint state [s].
    """

    def __init__(self, context, *, sim_parameters=None, **parameters):
        overrides = [Parameter('lockstep', value=True)]
        overrides += [Parameter(k, value=v) for k, v in parameters.items()]
        self.node = IKControllerNode(context=context, parameter_overrides=overrides)
        self.model = self.node.model
        self.sim = ArmSimulation(self.model, time_step=0.001, **(sim_parameters or {}))
        self.dt = 0.001
        self.t = 1.0
        self.commands, self.sent_at, self.errors, self.statuses = [], [], [], []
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
        self._answer = None
        client.create_subscription(Float64MultiArray, self.node.command_pub.topic_name,
                                   self._on_command, names.RELIABLE, raw=True)
        client.create_subscription(DiagnosticStatus, '/ik_controller/trajectory_status',
                                   self._on_status, STATUS_QOS)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(client)
        wait(self.executor, lambda: all(p.get_subscription_count() for p in (
            self.states, self.trajectories, self.targets, self.twists))
            and self.node.command_pub.get_subscription_count(), 'topics matched')

    def close(self):
        """Release the simulator and nodes."""
        self.sim.close()
        self.executor.shutdown()
        self.client.destroy_node()
        self.node.destroy_node()

    def _on_command(self, data: bytes):
        command = np.array(deserialize_message(data, Float64MultiArray).data, dtype=float)
        self.commands.append(command)
        if self._answer is not None and not self._answer.done():
            self._answer.set_result(command)

    def _on_status(self, msg: DiagnosticStatus):
        status = {kv.key: kv.value for kv in msg.values}
        status['level'] = msg.level[0] if isinstance(msg.level, bytes) else msg.level
        self.statuses.append(status)

    def joint_state(self, q=None, *, names=None, stamp=None) -> JointState:
        """A JointState of the simulated arm (or of ``q``), stamped at the rig's time."""
        q = self.sim.joint_positions() if q is None else q
        msg = JointState(name=list(names or self.model.joint_names),
                         position=[float(v) for v in q])
        msg.header.stamp = seconds_to_time(self.t if stamp is None else stamp)
        return msg

    def exchange(self, msg: JointState):
        """Publish a joint state; return the command it was answered with.

        A state the node rejects gets no answer: then the next good state's command comes
        first (one publisher, one subscriber: in order), so ``exchange`` of a bad state is
        followed by one of a good state, and the answers counted.
        """
        self._answer = Future()
        self.states.publish(serialize_message(msg))
        self.executor.spin_until_future_complete(self._answer, timeout_sec=DEADLINE_S)
        assert self._answer.done(), 'the node did not answer a joint state'
        return self._answer.result()

    def publish_ignored(self, msg) -> None:
        """Publish a joint state the node must reject: no answer, then a good one answered.

        Asserts that the good state's answer is the only one (the bad one got none).
        """
        count = len(self.commands)
        self.states.publish(serialize_message(msg) if isinstance(msg, JointState) else msg)
        self.t += self.dt
        self.exchange(self.joint_state())
        assert len(self.commands) == count + 1, 'a rejected joint state was answered'

    def run(self, ticks: int, on_tick=None):
        """Close the loop for ``ticks`` periods; return the hand positions (PyBullet)."""
        hands = np.empty((ticks, 3))
        for k in range(ticks):
            if on_tick is not None:
                on_tick(k)
            q = self.sim.joint_positions()
            command = self.exchange(self.joint_state(q))
            self.sent_at.append(q)
            if self.node.last_result is not None:
                self.errors.append(self.node.last_result.tracking_error)
            self.sim.step(command)
            self.t += self.dt
            hands[k] = self.sim.tip_pose()[0]
        return hands

    def hand(self):
        """The simulated hand position [m]."""
        return self.sim.tip_pose()[0]

    def send(self, msg: MultiDOFJointTrajectory) -> dict:
        """Send a trajectory and wait for its verdict; return that status (accepted/rejected)."""
        self.trajectories_sent += 1
        sequence = str(self.trajectories_sent)
        self.trajectories.publish(msg)

        def verdict():
            return next((s for s in self.statuses if s['sequence'] == sequence
                         and s['status'] in ('accepted', 'rejected')), None)
        wait(self.executor, lambda: verdict() is not None, f'status of trajectory {sequence}')
        return verdict()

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
        msg = PoseStamped()
        msg.header.frame_id = frame_id
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, position)
        (msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z,
         msg.pose.orientation.w) = map(float, orientation)
        self.targets.publish(msg)
        target = np.asarray(position, dtype=float)

        def following():
            source = self.node.controller.reference_source
            return getattr(source, 'target_position', None) is not None and np.array_equal(
                source.target_position, target)
        wait(self.executor, following, 'the target pose taken')

    def spin(self, seconds: float) -> None:
        """Let the nodes handle what arrived (for messages that change nothing visible)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)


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
