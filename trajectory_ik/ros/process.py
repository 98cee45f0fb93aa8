"""The ``main()`` both nodes share: spin until Ctrl-C or SIGTERM, then exit cleanly."""
from __future__ import annotations

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from trajectory_ik.core.errors import TrajectoryIKError

# Signals seen by run_node's handlers; code that blocks during start-up (waiting for a robot
# description) checks it and gives up, so Ctrl-C works there too.
STOP_REQUESTED: list = []


def run_node(node_class, args=None) -> int:
    """Spin a node until Ctrl-C or SIGTERM and return the exit status.

    0 after Ctrl-C or SIGTERM (no traceback); 1 with one sentence on stderr when the node
    cannot start (a bad robot description or parameter). The node's ``shutdown()`` runs
    before the context ends, so its last messages (zero velocity) still go out.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)

    # Our own handlers, so the node can still publish its final zero before the context ends.
    # They only note the request: an exception raised from a handler can surface inside
    # rclpy's C++ code (e.g. while it converts a message it takes) as a RuntimeError.
    stop_requested = STOP_REQUESTED

    def request_stop(signum, _frame):
        stop_requested.append(signum)

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    node = None
    code = 0
    try:
        node = node_class()
        # The events executor: about a third of the CPU time per callback of the
        # SingleThreadedExecutor (measured here: 92 µs against 320 µs per 1 kHz subscription
        # message, 71 µs against 200 µs per timer period), which a 1 kHz node on two cores needs.
        # Spun 0.1 s at a time (until a future nobody completes), so the signal flag above is
        # seen; within those 0.1 s the executor runs callbacks without coming back to Python.
        executor = EventsExecutor()
        executor.add_node(node)
        never = Future()
        while rclpy.ok() and not stop_requested:
            executor.spin_until_future_complete(never, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except TrajectoryIKError as exc:
        print(f'{node_class.__name__}: {exc}', file=sys.stderr)
        code = 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            try:
                node.shutdown()
            except Exception:  # the context may already be gone; nothing left to tell
                pass
            node.destroy_node()
        rclpy.try_shutdown()
    return code
