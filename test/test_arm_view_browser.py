"""arm_view in a real browser: headless Chromium shows the robot, and the robot moves.

The demo's own processes (arm_sim and ik_controller in lock-step, arm_view beside them) run;
Chromium opens the page; once the robot is drawn a circle is sent, and two screenshots a
second apart, while the hand goes round, must show the robot in different places. Skipped,
saying so, where Debian's ``chromium`` is not installed (``.ci/run`` installs it).
"""
import socket
import time

import headless_browser
import numpy as np
import pytest

from conftest import spin_until
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.demo.run import DemoClient
from trajectory_ik.demo.run import start_nodes
from trajectory_ik.demo.run import start_view
from trajectory_ik.demo.run import stop_nodes

pytestmark = pytest.mark.skipif(
    not headless_browser.available(),
    reason="chromium is missing: the browser test needs Debian's chromium package "
           '(apt-get install chromium; .ci/run installs it)')

WIDTH, HEIGHT = 640, 480
# Where the view's camera puts the robot: the canvas below the browser's own notices.
REGION = (slice(int(0.3 * HEIGHT), HEIGHT), slice(int(0.15 * WIDTH), int(0.95 * WIDTH)))
DRAWN_PIXELS = 800        # of the bundled arm's orange, in the region (it covers ~3000)
START_TIMEOUT_S = 90.0


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def robot_mask(image) -> np.ndarray:
    """The bundled arm's orange links in the robot's region (any lighting the view uses)."""
    hsv = np.asarray(image.convert('HSV'), dtype=int)[REGION]
    hue, saturation, value = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    return (hue >= 8) & (hue <= 34) & (saturation >= 60) & (value >= 100)


@pytest.fixture
def loop(ros_context, executor, tmp_path, monkeypatch):
    """The demo's nodes and arm_view running; yields (client, port, log folder)."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_context.get_domain_id()))
    port = free_port()
    processes = start_nodes(True, str(tmp_path)) + [start_view(port, str(tmp_path))]
    client = DemoClient(ros_context)
    executor.add_node(client.node)
    try:
        # Up: the loop runs (we hear its paths) and arm_view has joined its joint states.
        spin_until(executor, lambda: client.latest > 0.0
                   and client.node.count_subscribers('/joint_states') >= 2,
                   timeout_s=START_TIMEOUT_S)
        yield client, port, tmp_path
    finally:
        codes = stop_nodes(processes)
    assert codes == [0, 0, 0], [(tmp_path / f'{name}.log').read_text()
                                for name in ('arm_sim', 'ik_controller', 'arm_view')]


def test_the_view_draws_the_robot_and_it_moves(loop, executor):
    client, port, logs = loop
    with headless_browser.HeadlessChromium(WIDTH, HEIGHT) as browser:
        browser.open(f'http://127.0.0.1:{port}')
        deadline = time.monotonic() + START_TIMEOUT_S
        while robot_mask(shot := browser.screenshot()).sum() < DRAWN_PIXELS:
            assert time.monotonic() < deadline, (
                f'no robot on the page after {START_TIMEOUT_S} s: '
                f'{robot_mask(shot).sum()} robot pixels\n{(logs / "arm_view.log").read_text()}')
        # The robot is drawn; now make it move: a slow circle, about 13 s long.
        times, positions, velocities = paths.circle(client.hand().copy(), radius=0.1,
                                                    speed=0.05)
        began = client.latest
        client.send(times, positions, velocities)
        spin_until(executor, lambda: client.latest - began > 1.0, timeout_s=START_TIMEOUT_S)
        first = browser.screenshot()
        time.sleep(1.0)
        second = browser.screenshot()
        seen = client.latest
        spin_until(executor, lambda: client.latest > seen, timeout_s=START_TIMEOUT_S)
        running = client.latest - began   # at least as long as it ran at the screenshot
    first.save(logs / 'first.png')
    second.save(logs / 'second.png')
    assert running < times[-1], 'the circle ended before the second screenshot'
    before, after = robot_mask(first), robot_mask(second)
    assert before.sum() >= DRAWN_PIXELS and after.sum() >= DRAWN_PIXELS
    overlap = (before & after).sum() / (before | after).sum()
    assert overlap < 0.9, f'the robot did not move between the screenshots (IoU {overlap:.2f})'
