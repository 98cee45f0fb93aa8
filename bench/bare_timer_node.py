"""The bare floor of the 1 kHz loop: an rclpy timer that publishes a command, nothing else.

A process of its own with one node and one timer at ``--rate`` [Hz], spun as the nodes' ``main()``
spins (``trajectory_ik/ros/process.py``: the events executor, ``spin_until_future_complete`` on a
future nobody completes, 0.1 s at a time). Each tick publishes a std_msgs/Float64MultiArray of
``--values`` zeros on ``/forward_velocity_controller/commands``, reliable, ``--depth`` deep
(``bench/rate_ratio.py`` passes the depth and reliability of ``trajectory_ik.ros.names.STREAM``,
the QoS ``ik_controller`` publishes its commands with), as bytes serialized once at start
(``ik_controller`` writes its command's bytes too), so a tick costs only the timer's dispatch
and the publish: what any rclpy 1 kHz command publisher pays on this machine. It imports rclpy
and the message alone (``trajectory_ik.ros`` would bring Pinocchio in), so it starts in well
under a second. ``bench/rate_ratio.py`` judges ``ik_controller``'s command stream against this
one in the same run.

    python bench/bare_timer_node.py [--values N] [--rate HZ] [--depth N]
        [--reliability reliable|best_effort] [--executor events|single]

SIGINT or SIGTERM ends it (exit status 0).
"""
import argparse
import signal
import sys

import rclpy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from std_msgs.msg import Float64MultiArray

COMMAND_TOPIC = '/forward_velocity_controller/commands'
RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE,
               'best_effort': ReliabilityPolicy.BEST_EFFORT}


def make_executor(kind: str):
    """The executor ``kind`` names: 'events' (what the nodes spin) or 'single'."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--values', type=int, default=7,
                        help="numbers per command (the arm's joint count)")
    parser.add_argument('--rate', type=float, default=1000.0, help='timer rate [Hz]')
    parser.add_argument('--depth', type=int, default=200, help="the publisher's history depth")
    parser.add_argument('--reliability', choices=tuple(RELIABILITY), default='reliable')
    parser.add_argument('--executor', choices=('events', 'single'), default='events')
    args = parser.parse_args(argv)
    stop_requests = []
    signal.signal(signal.SIGINT, lambda *_: stop_requests.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop_requests.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('bare_timer')
    qos = QoSProfile(depth=args.depth, reliability=RELIABILITY[args.reliability])
    publisher = node.create_publisher(Float64MultiArray, COMMAND_TOPIC, qos)
    command_bytes = serialize_message(Float64MultiArray(data=[0.0] * args.values))
    node.create_timer(1.0 / args.rate, lambda: publisher.publish(command_bytes))
    executor = make_executor(args.executor)
    executor.add_node(node)
    never = Future()
    try:
        while rclpy.ok() and not stop_requests:
            executor.spin_until_future_complete(never, timeout_sec=0.1)
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
