"""The arm_sim node in-process: command timeout, bad commands, clock and stamps."""
import math
import time

import numpy as np
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from conftest import spin_until
from trajectory_ik.ros.arm_sim import ArmSimNode
from trajectory_ik.ros.conversions import time_to_seconds


def start(ros_context, executor, **parameters):
    import rclpy
    sim = ArmSimNode(context=ros_context, parameter_overrides=[
        Parameter(k, value=v) for k, v in parameters.items()])
    probe = rclpy.create_node('sim_probe', context=ros_context)
    executor.add_node(sim)
    executor.add_node(probe)
    states, clocks = [], []
    probe.create_subscription(JointState, '/joint_states', states.append, 100)
    probe.create_subscription(Clock, '/clock', clocks.append, 100)
    commands = probe.create_publisher(Float64MultiArray,
                                      '/forward_velocity_controller/commands', 10)
    spin_until(executor, lambda: commands.get_subscription_count() > 0 and states)
    return sim, commands, states, clocks


def spin_for(executor, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.005)


def test_commands_apply_and_time_out_to_holding_still(ros_context, executor):
    sim, commands, states, _ = start(ros_context, executor, command_timeout=0.1)
    command = [0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    end = time.monotonic() + 0.4
    while time.monotonic() < end:          # a sender at ~100 Hz
        commands.publish(Float64MultiArray(data=command))
        spin_for(executor, 0.01)
    assert states[-1].velocity[0] > 0.35     # the joint moves as commanded
    spin_for(executor, 0.4)                  # the sender went quiet: past command_timeout
    held = np.array(states[-1].position)
    assert np.max(np.abs(states[-1].velocity)) < 1e-3
    spin_for(executor, 0.3)
    np.testing.assert_allclose(states[-1].position, held, atol=1e-4)


def test_bad_commands_are_ignored(ros_context, executor):
    sim, commands, states, _ = start(ros_context, executor, command_timeout=1.0)
    spin_for(executor, 0.1)
    held = np.array(states[-1].position)
    for bad in ([1.0, 2.0], [math.nan] + [0.0] * 6, [math.inf] * 7, []):
        commands.publish(Float64MultiArray(data=bad))
        spin_for(executor, 0.05)
    assert np.max(np.abs(states[-1].velocity)) < 1e-3
    np.testing.assert_allclose(states[-1].position, held, atol=1e-4)
    commands.publish(Float64MultiArray(data=[0.0, 0.3] + [0.0] * 5))
    spin_for(executor, 0.1)
    assert states[-1].velocity[1] > 0.25    # and good ones still work after them


def test_joint_states_are_stamped_in_simulation_time(ros_context, executor):
    sim, _, states, clocks = start(ros_context, executor, real_time_factor=0.0)
    spin_until(executor, lambda: len(clocks) > 200 and len(states) > 200)
    assert states[-1].name == sim.model.joint_names
    assert len(states[-1].position) == len(states[-1].velocity) == len(states[-1].effort) == 7
    stamps = np.array([time_to_seconds(s.header.stamp) for s in states])
    assert np.all(np.diff(stamps) > 0)                       # simulated time moves on
    steps = np.round(np.diff(stamps) / 0.001)
    assert np.all(steps >= 1) and np.median(steps) == 1      # one time_step per state
    clock_times = {round(time_to_seconds(c.clock), 6) for c in clocks}
    assert {round(t, 6) for t in stamps[-50:]} <= clock_times


def test_commands_in_any_wire_form_apply(ros_context, executor):
    """A command with a layout (dimensions) is read by rclpy's conversion, the same."""
    from std_msgs.msg import MultiArrayDimension
    sim, commands, states, _ = start(ros_context, executor, command_timeout=1.0)
    assert sim._read_commands_fast and sim._state_writer is not None   # the fast forms agree
    command = Float64MultiArray(data=[0.0, 0.0, 0.3] + [0.0] * 4)
    command.layout.dim.append(MultiArrayDimension(label='joints', size=7, stride=7))
    commands.publish(command)
    spin_for(executor, 0.1)
    assert states[-1].velocity[2] > 0.25
    np.testing.assert_allclose(sim._command, command.data)
    commands.publish(Float64MultiArray(data=[0.0] * 6 + [-0.2]))   # the plain form
    spin_for(executor, 0.1)
    np.testing.assert_allclose(sim._command, [0.0] * 6 + [-0.2])
    assert states[-1].velocity[6] < -0.15


def test_undecodable_command_bytes_are_ignored(ros_context):
    sim = ArmSimNode(context=ros_context)
    try:
        sim._on_serialized_command(b'\x00\x01\x00\x00' + b'\x07' * 30)
        assert sim._command is None      # held still, not crashed
        sim._on_serialized_command(
            b'\x00\x01\x00\x00' + bytes(8) + b'\x07\x00\x00\x00' + bytes(4)
            + np.full(7, 0.25).tobytes())
        np.testing.assert_array_equal(sim._command, np.full(7, 0.25))
    finally:
        sim.shutdown()
        sim.destroy_node()
