"""A probe for the arm_sim node in-process: it talks to it only through topics and services.

The node runs on the events executor the shipped nodes spin. The probe publishes velocity
commands on each group's topic and joint references, records every joint state arm_sim
publishes, sets parameters through the parameter services and calls ``~/reset``. In lock-step
(``lockstep: true``) :meth:`SimProbe.exchange` is one closed-loop step: commands out, the next
state back, whatever the machine's load.
"""
import time

import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.parameter import parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from trajectory_ik.ros import names
from trajectory_ik.ros.arm_sim import ArmSimNode
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.conversions import time_to_seconds

#: Longest wait for the node (wall time) before a test fails [s].
DEADLINE_S = 30.0


class SimProbe:
    """arm_sim plus a probe node on one events executor.

    Args:
        context: the rclpy context (the ``ros_context`` fixture).
        parameters: arm_sim's parameter overrides; commands go to the groups of
            ``controllers`` (default: the default group).

    Attributes:
        states: every joint state received, in order (JointState messages).
    """

    def __init__(self, context, **parameters):
        groups = parameters.get('controllers', ['forward_velocity_controller'])
        self.node = ArmSimNode(context=context, parameter_overrides=[
            Parameter(name, value=value) for name, value in parameters.items()])
        self.probe = rclpy.create_node('sim_probe', context=context)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        self.states = []
        self.probe.create_subscription(JointState, '/joint_states', self.states.append, 10000)
        self.commands = {group: self.probe.create_publisher(
            Float64MultiArray, f'/{group}/commands', names.RELIABLE) for group in groups}
        self.references = self.probe.create_publisher(
            JointState, '/ik_controller/joint_reference', names.RELIABLE)
        self.parameters = AsyncParameterClient(self.probe, 'arm_sim')
        self.reset_client = self.probe.create_client(Trigger, '/arm_sim/reset')
        self.wait(lambda: all(p.get_subscription_count() for p in self.commands.values())
                  and self.states, 'arm_sim up and matched')

    def close(self) -> None:
        """Shut the node and the probe down."""
        self.node.shutdown()
        self.executor.shutdown()
        self.probe.destroy_node()
        self.node.destroy_node()

    def wait(self, condition, what: str, timeout: float = DEADLINE_S) -> None:
        """Spin until ``condition()``; fail the test after ``timeout`` [s]."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f'{what}: not within {timeout} s')
            self.executor.spin_once(timeout_sec=0.01)

    def stamp(self, state=None) -> float:
        """The stamp of a joint state (default: the latest) [s]."""
        return time_to_seconds((state or self.states[-1]).header.stamp)

    def joints(self, state=None) -> dict:
        """Positions, velocities and efforts of a joint state (default: the latest), by name."""
        state = state or self.states[-1]
        return {name: (p, v, e) for name, p, v, e
                in zip(state.name, state.position, state.velocity, state.effort)}

    def publish(self, group: str, values) -> None:
        """Publish a command for ``group`` (a message, or bytes as they are)."""
        self.commands[group].publish(values if isinstance(values, (bytes, Float64MultiArray))
                                     else Float64MultiArray(data=[float(v) for v in values]))

    def exchange(self, commands: dict):
        """Lock-step: send ``{group: values}``, wait for the next state, return it."""
        stamp = self.stamp()
        for group, values in commands.items():
            self.publish(group, values)
        self.wait(lambda: self.stamp() > stamp, 'the state after the commands')
        return self.states[-1]

    def publish_reference(self, joint_names, theta, omega, stamp: float) -> None:
        """Publish a joint reference, by name, stamped ``stamp`` [s]."""
        msg = JointState(name=list(joint_names), position=[float(v) for v in theta],
                         velocity=[float(v) for v in omega])
        msg.header.stamp = seconds_to_time(stamp)
        self.references.publish(msg)

    def set(self, **values):
        """Set parameters through the parameter service; return the results."""
        future = self.parameters.set_parameters([Parameter(k, value=v)
                                                 for k, v in values.items()])
        self.wait(future.done, 'the parameters set')
        return future.result().results

    def get(self, *parameter_names):
        """Read parameters back through the parameter service, as Python values."""
        future = self.parameters.get_parameters(list(parameter_names))
        self.wait(future.done, 'the parameters read')
        return [parameter_value_to_python(value) for value in future.result().values]

    def reset(self):
        """Call ``~/reset``; return the response."""
        self.wait(lambda: self.reset_client.service_is_ready(), 'the reset service')
        future = self.reset_client.call_async(Trigger.Request())
        self.wait(future.done, 'the reset')
        return future.result()


def velocities(state, joint_names) -> np.ndarray:
    """The velocities of ``joint_names`` in a joint state."""
    index = {name: i for i, name in enumerate(state.name)}
    return np.array([state.velocity[index[name]] for name in joint_names])


def positions(state, joint_names) -> np.ndarray:
    """The positions of ``joint_names`` in a joint state."""
    index = {name: i for i, name in enumerate(state.name)}
    return np.array([state.position[index[name]] for name in joint_names])


def efforts(state, joint_names) -> np.ndarray:
    """The efforts of ``joint_names`` in a joint state."""
    index = {name: i for i, name in enumerate(state.name)}
    return np.array([state.effort[index[name]] for name in joint_names])
