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

# Signals seen by run_node's handlers. Code that blocks during start-up (waiting for a robot
# description) asks stop_requested() and gives up, so Ctrl-C works there too.
_STOP_REQUESTS: list = []


def stop_requested() -> bool:
    """Whether SIGINT or SIGTERM came since the node's process started."""
    return bool(_STOP_REQUESTS)


def _start_rclpy(args) -> None:
    """rclpy.init, with a parameter file it cannot read told in one sentence."""
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # RCLError: rcl's arguments and parameter files
        detail = str(exc).split(', at ')[0]
        raise TrajectoryIKError(f'cannot start: {detail}') from None


def run_node(node_class, args=None) -> int:
    """Spin a node until Ctrl-C or SIGTERM and return the exit status.

    0 after Ctrl-C or SIGTERM (no traceback); 1 with one sentence on stderr when the node
    cannot start (a bad robot description, parameter or parameter file), or finds after start
    that it cannot go on (its ``fatal_error``: a collision model that cannot be built). The node's
    ``shutdown()`` runs before the context ends, so its last messages (zero velocity) still
    go out.
    """
    # Our own handlers, so the node can still publish its final zero before the context ends.
    # They only note the request: an exception raised from a handler can surface inside
    # rclpy's C++ code (e.g. while it converts a message it takes) as a RuntimeError.
    def request_stop(signum, _frame):
        _STOP_REQUESTS.append(signum)

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    node = None
    code = 0
    try:
        _start_rclpy(args)
        node = node_class()
        # The events executor: a fraction of the Python work per callback of the
        # SingleThreadedExecutor, which a 1 kHz node on two cores needs. Spun 0.1 s at a time
        # (until a future nobody completes), so the stop request above is seen; within those
        # 0.1 s the executor runs callbacks without coming back to Python.
        executor = EventsExecutor()
        executor.add_node(node)
        never = Future()
        while rclpy.ok() and not _STOP_REQUESTS:
            executor.spin_until_future_complete(never, timeout_sec=0.1)
            fatal = getattr(node, 'fatal_error', None)   # found after start (in the background)
            if fatal is not None:
                raise fatal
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
