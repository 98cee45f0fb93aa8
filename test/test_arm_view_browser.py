"""arm_view in a real browser: headless Chromium shows the robot, and the robot moves.

The demo's own processes (arm_sim and ik_controller in lock-step, arm_view beside them) run;
Chromium opens the page; once the robot is drawn the hand moves 0.2 m and holds, and the page
must come to show the robot elsewhere (within a deadline: software WebGL on a busy machine draws
late, but it must draw). Skipped, saying so, where Debian's ``chromium`` is not installed
(``.ci/run`` installs it).
"""
import time

import headless_browser
import numpy as np
import pytest
import rclpy
from viewer_client import free_port

from conftest import spin_until
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.demo.controller_client import ControllerClient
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


def robot_mask(image) -> np.ndarray:
    """The bundled arm's orange links in the robot's region (any lighting the view uses)."""
    hsv = np.asarray(image.convert('HSV'), dtype=int)[REGION]
    hue, saturation, value = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    return (hue >= 8) & (hue <= 34) & (saturation >= 60) & (value >= 100)


def intersection_over_union(first: np.ndarray, second: np.ndarray) -> float:
    """How much two masks overlap: 1 for the same pixels, 0 for none in common."""
    return (first & second).sum() / max((first | second).sum(), 1)


@pytest.fixture
def loop(ros_context, executor, tmp_path, monkeypatch):
    """The demo's nodes and arm_view running; yields (client, port, log folder)."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_context.get_domain_id()))
    port = free_port()
    processes = start_nodes(True, str(tmp_path)) + [start_view(port, str(tmp_path))]
    client = ControllerClient(rclpy.create_node('trajectory_ik_demo', context=ros_context))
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
        first = shot
        # The robot is drawn; now move the hand 0.2 m, across the circle the demo draws, and hold
        # it there: the page must come to show the robot elsewhere, however slowly it renders.
        start = client.hand().copy()
        across = paths.circle(start, radius=0.1)[1]
        far = across[np.argmax(np.linalg.norm(across - start, axis=1))]
        times, positions, velocities = paths.line(start, far, speed=0.1)
        sequence = client.send(times, positions, velocities)
        spin_until(executor, lambda: 'finished' in client.statuses.get(sequence, {}),
                   timeout_s=START_TIMEOUT_S)
        # The hand's paths come a moment after the status: the hand is there when they say so.
        spin_until(executor, lambda: np.linalg.norm(client.hand() - start) > 0.15,
                   timeout_s=START_TIMEOUT_S)
        before = robot_mask(first)
        deadline = time.monotonic() + START_TIMEOUT_S
        while (overlap := intersection_over_union(before, robot_mask(
                second := browser.screenshot()))) >= 0.9 and time.monotonic() < deadline:
            time.sleep(0.2)
    first.save(logs / 'first.png')
    second.save(logs / 'second.png')
    assert robot_mask(second).sum() >= DRAWN_PIXELS
    assert overlap < 0.9, (f'the page still shows the robot where it was, {START_TIMEOUT_S} s '
                           f'after the hand moved (IoU {overlap:.2f})')
