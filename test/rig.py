"""A test rig: the real ik_controller node on an in-process PyBullet arm.

The node is fed through its own callbacks and closes the loop on the simulated arm.
Deterministic: lock-step, simulated time, no spinning needed.
"""
import time

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Transform
import numpy as np
import rclpy
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory
from trajectory_msgs.msg import MultiDOFJointTrajectoryPoint

from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.ik_controller import IKControllerNode
from trajectory_ik.sim.arm_simulation import ArmSimulation


class Rig:
    """The controller node plus a simulated arm; ``run(n)`` closes the loop n ticks."""

    def __init__(self, context, **parameters):
        overrides = [Parameter('lockstep', value=True)]
        overrides += [Parameter(k, value=v) for k, v in parameters.items()]
        self.node = IKControllerNode(context=context, parameter_overrides=overrides)
        self.model = self.node.model
        self.sim = ArmSimulation(self.model, time_step=0.001)
        self.dt = 0.001
        self.t = 1.0
        self.commands = []           # every command the node published, in order
        self.sent_at = []            # the node's measured joints when it published each
        self.errors = []             # the node's tracking error after each tick [m]
        publish = self.node.command_pub.publish

        def record(msg):
            if isinstance(msg, bytes):   # the node publishes commands serialized
                msg = deserialize_message(msg, Float64MultiArray)
            self.commands.append(np.array(msg.data, dtype=float))
            q = self.node._q
            self.sent_at.append(None if q is None else np.array(q))
            publish(msg)
        self.node.command_pub.publish = record
        # Lock-step ticks need a matched command subscriber (someone to hear them).
        self.listener = rclpy.create_node('rig_listener', context=context)
        self.listener.create_subscription(Float64MultiArray, self.node.command_pub.topic_name,
                                          lambda m: None, 10)
        deadline = time.monotonic() + 10.0
        while self.node.command_pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, 'command subscriber never matched'
            time.sleep(0.01)

    def close(self):
        """Release the simulator and nodes."""
        self.sim.close()
        self.listener.destroy_node()
        self.node.destroy_node()

    def joint_state(self, q=None, *, names=None, stamp=None):
        """A JointState of the simulated arm (or of ``q``), stamped at the rig's time."""
        q = self.sim.joint_positions() if q is None else q
        msg = JointState(name=list(names or self.model.joint_names),
                         position=[float(v) for v in q])
        msg.header.stamp = seconds_to_time(self.t if stamp is None else stamp)
        return msg

    def run(self, ticks: int, on_tick=None):
        """Close the loop for ``ticks`` periods; return the hand positions (PyBullet)."""
        hands = np.empty((ticks, 3))
        for k in range(ticks):
            if on_tick is not None:
                on_tick(k)
            before = len(self.commands)
            # As the subscription hands it over: serialized (the node's fast path).
            self.node._on_serialized_joint_state(serialize_message(self.joint_state()))
            if not self.node.lockstep:   # a timer node: tick it as its timer would
                self.node._tick(self.t)
            command = self.commands[-1] if len(self.commands) > before else None
            if self.node.last_result is not None:
                self.errors.append(self.node.last_result.tracking_error)
            self.sim.step(command)
            self.t += self.dt
            hands[k] = self.sim.tip_pose()[0]
        return hands

    def hand(self):
        """The simulated hand position [m]."""
        return self.sim.tip_pose()[0]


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


def assert_safe(model, commands, positions=None, dt=0.001):
    """Assert every command is finite, within the velocity limits, and safe.

    Safe: given the positions it was sent at, it carries no joint past a position limit
    within one period.
    """
    commands = np.asarray(commands)
    assert np.all(np.isfinite(commands))
    assert np.all(np.abs(commands) <= model.limits.velocity * (1 + 1e-9))
    if positions is not None:
        after = np.asarray(positions) + commands * dt
        inside = (np.asarray(positions) >= model.limits.lower) & (
            np.asarray(positions) <= model.limits.upper)
        ok = (after >= model.limits.lower - 1e-9) & (after <= model.limits.upper + 1e-9)
        assert np.all(ok | ~inside)
