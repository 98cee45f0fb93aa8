"""The demos' command line, and the pliant demo's push with the nodes as processes.

The push: in lock-step (one physics step per command or reference, exchanged over DDS),
arm_sim starts in pliant mode; the demo's own client sends a circle and pushes the hand through
``arm_sim/external_wrench``, stamped for a time after the trajectory's start (so the push lands
on the same physics step in every run); then the same in velocity mode (stiff servos). The
judge is what the controller reports: the reference and the measured hand.
"""
from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
import rclpy

from conftest import spin_until
from trajectory_ik.demo.controller_client import ControllerClient
from trajectory_ik.demo.motions import ModeSwitch
from trajectory_ik.demo.motions import Motion
from trajectory_ik.demo.motions import Push
from trajectory_ik.demo.motions import WRENCH_TOPIC
from trajectory_ik.demo.run import main
from trajectory_ik.demo.run import parser
from trajectory_ik.demo.run import run_shapes
from trajectory_ik.demo.run import start_nodes
from trajectory_ik.demo.run import stop_nodes

PUSH = Push(start=0.4, duration=0.4, force=(0.0, 8.0, 0.0))
MOTIONS = (Motion('pliant', 'circle', 'pliant', PUSH),
           Motion('stiff', 'circle', 'velocity', PUSH))
SPEED = 0.4            # [m/s]: a short circle, about 2 s
START_TIMEOUT_S = 60.0


@pytest.fixture
def pushed(ros_context, executor, tmp_path, monkeypatch):
    """The demo's run_shapes over MOTIONS: its results by label."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_context.get_domain_id()))
    processes = start_nodes(True, str(tmp_path), ['-p', 'control_mode:=pliant'])
    client = ControllerClient(rclpy.create_node('trajectory_ik_demo', context=ros_context))
    executor.add_node(client.node)
    wrenches = client.node.create_publisher(WrenchStamped, WRENCH_TOPIC, 10)
    try:
        spin_until(executor, lambda: client.latest > 0.0
                   and client.publisher.get_subscription_count() > 0
                   and wrenches.get_subscription_count() > 0, timeout_s=START_TIMEOUT_S)
        switch = ModeSwitch(client.node, executor)
        results = run_shapes(executor, client, SPEED, MOTIONS, switch, wrenches)
    finally:
        codes = stop_nodes(processes)
    assert codes == [0, 0], [(tmp_path / f'{name}.log').read_text()
                             for name in ('arm_sim', 'ik_controller')]
    assert results is not None
    return results


def test_the_soft_arm_yields_to_the_push_and_comes_back_the_stiff_one_does_not(pushed):
    pliant, stiff = pushed['pliant'], pushed['stiff']
    for result in (pliant, stiff):
        before = result['errors'][result['times'] < PUSH.start]
        assert len(before) > 10 and before.max() < 1e-4    # tracking, not yet pushed
    # Pushed at the stamped time: the soft arm gives way by centimetres within 0.3 s.
    early = pliant['errors'][(pliant['times'] >= PUSH.start)
                             & (pliant['times'] < PUSH.start + 0.3)]
    assert early[0] < 1e-3 < 1e-2 < early[-1]
    assert pliant['pushed'] > 0.03
    assert stiff['pushed'] < 1e-4
    assert pliant['pushed'] > 300 * stiff['pushed']
    # Released, the soft arm comes back onto the circle: within 1 mm at the end.
    assert pliant['end'] < 1e-3 and stiff['end'] < 1e-4
    np.testing.assert_allclose(pliant['actual'][-1], pliant['reference'][-1], atol=1e-3)


def test_one_command_line_lists_every_demo_and_refuses_what_a_demo_does_not_take(capsys):
    text = parser().format_help()
    for option in ('--robot {arm7,dual_arm}', '--pliant', '--record', '--view', '--realtime',
                   '--no-animation', '--speed', '--output', '--port'):
        assert option in text, option
    for argv, refused in ((['--robot', 'dual_arm', '--pliant'], '--pliant'),
                          (['--robot', 'dual_arm', '--record', 'x.mcap'], '--record'),
                          (['--robot', 'nao'], "invalid choice: 'nao'")):
        with pytest.raises(SystemExit) as stopped:
            main(argv)
        assert stopped.value.code == 2 and refused in capsys.readouterr().err, argv
