"""The bare rclpy ping-pong floor: a /joint_states message in, a command out, nothing between.

It takes what ik_controller takes (sensor_msgs/JointState on /joint_states, reliable) and answers
on the topic ik_controller answers on (std_msgs/Float64MultiArray on
/forward_velocity_controller/commands, reliable) with the positions it received, from the
subscription callback, on the same executor loop as the nodes' ``main()``. The cross-process
latency of the controller is measured against this in the same run (``bench/run_all.py``).

    python bench/echo_node.py [--executor single|events]
"""
import argparse
import signal

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--executor', choices=('single', 'events'), default='single')
    args = parser.parse_args()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    node = rclpy.create_node('echo')
    publisher = node.create_publisher(Float64MultiArray,
                                      '/forward_velocity_controller/commands', RELIABLE)
    reply = Float64MultiArray()

    def on_state(msg: JointState) -> None:
        reply.data = msg.position
        publisher.publish(reply)

    node.create_subscription(JointState, '/joint_states', on_state, RELIABLE)
    if args.executor == 'events':
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
