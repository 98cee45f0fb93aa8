"""Shared test fixtures: ROS kept on this machine, a fresh context and domain per test."""
import contextlib
import itertools
import os
import random
import sys
import tempfile
import time

import domain_coordinator
import pytest

# The bench's measurements (bench/) are importable, so a test checks what the bench reports
# by the same definition.
sys.path.insert(1, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                'bench'))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 90))
# Converted meshes go to a cache of the test run's own, not the user's home.
os.environ['XDG_CACHE_HOME'] = tempfile.mkdtemp(prefix='trajectory_ik-test-cache-')

# Domain ids are reserved machine-wide (domain_coordinator binds a port per id), so test runs
# in parallel (several checkouts, CI beside a developer) never share one; each test's
# reservations are released when it ends.
_reservations = contextlib.ExitStack()
_start = random.Random(os.getpid()).randrange(100)


def _selector():
    count = itertools.count(_start)
    return lambda: next(count) % 100 + 1


def test_domain_id() -> int:
    """A ROS domain id no other process on this machine uses while the current test runs."""
    return _reservations.enter_context(domain_coordinator.domain_id(_selector()))


test_domain_id.__test__ = False  # a helper, not a test


def held_domain_id():
    """A domain id reserved until the ``with`` ends, for fixtures that outlive one test.

    :func:`test_domain_id`'s reservations end with each test: a module's rig still running in
    its domain after that would be heard by whichever test, in another worker, takes it next.
    """
    return domain_coordinator.domain_id(_selector())


@pytest.fixture(autouse=True)
def _release_domain_ids():
    yield
    _reservations.close()


@pytest.fixture
def ros_context():
    """An initialised rclpy context in a domain no other test uses at the same time."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=test_domain_id())
    yield context
    context.try_shutdown()


@pytest.fixture
def executor(ros_context):
    """A single-threaded executor on that context; nodes added to it are destroyed after."""
    from rclpy.executors import SingleThreadedExecutor
    ex = SingleThreadedExecutor(context=ros_context)
    yield ex
    for node in list(ex.get_nodes()):
        ex.remove_node(node)
        node.destroy_node()
    ex.shutdown()


def spin_until(executor, condition, timeout_s=10.0, step_s=0.01):
    """Spin until ``condition()`` is true; fail the test after ``timeout_s`` of wall time."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f'condition not met within {timeout_s} s')
        executor.spin_once(timeout_sec=step_s)
