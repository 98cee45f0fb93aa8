"""Shared test fixtures: ROS kept on this machine, a fresh context and domain per test."""
import itertools
import os
import tempfile
import time

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 90))
# Converted meshes go to a cache of the test run's own, not the user's home.
os.environ['XDG_CACHE_HOME'] = tempfile.mkdtemp(prefix='trajectory_ik-test-cache-')

_domains = itertools.count()


def test_domain_id() -> int:
    """A domain for one test: the run's own range, a new id each time."""
    base = int(os.environ['ROS_DOMAIN_ID'])
    return 1 + (base + next(_domains)) % 200


test_domain_id.__test__ = False  # a helper, not a test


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
