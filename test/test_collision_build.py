"""The collision model is built only when wanted, in the background, while the arm holds.

The core class with a build the test releases (:class:`AvoidanceBuild` with a factory that
waits on an event); the node in lock-step, with avoidance switched on at run time and with a
robot whose one fine mesh takes a moment to load; both executables as processes, stopped
during such a build and started on a mesh that cannot be read.
"""
import threading

from lxml import etree
import numpy as np
import pytest
from rclpy.parameter import Parameter
import trimesh

from rig import DEADLINE_S
from rig import Rig
from rig import trajectory_message
from test_left_out_pairs import ARM as TOOLED_ARM
from test_processes import assert_clean_exit
from test_processes import NodeProcess
from trajectory_ik.core import AvoidanceBuild
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import CollisionAvoidance
from trajectory_ik.core import CollisionSettings
from trajectory_ik.core import MeshError
from trajectory_ik.core import Obstacle
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController

ARM = RobotModel.from_file(bundled.urdf_path('arm7'))
READY = bundled.ready_pose('arm7', 7)


class HeldFactory:
    """Builds a CollisionAvoidance when released; counts its calls and what it was given."""

    def __init__(self, error=None):
        self.release = threading.Event()
        self.calls = []
        self.error = error

    def __call__(self, model, settings, obstacles, **kwargs):
        self.calls.append((settings, tuple(obstacles)))
        assert self.release.wait(DEADLINE_S)
        if self.error is not None:
            raise self.error
        return CollisionAvoidance(model, settings, obstacles, samples=200, **kwargs)


def finished(build):
    assert build.wait(DEADLINE_S)
    return build


# -- AvoidanceBuild ------------------------------------------------------------------------------

def test_nothing_is_built_while_avoidance_is_off():
    factory = HeldFactory()
    build = AvoidanceBuild(ARM, CollisionSettings(collision_avoidance=False), factory=factory)
    build.set_obstacles([Obstacle('sphere', (0.1,), (0.5, 0.0, 0.5), id=1)])
    build.update_settings(CollisionSettings(collision_avoidance=False, safety_distance=0.03))
    assert factory.calls == [] and not build.building and not build.holding
    assert not build.poll() and build.avoidance is None and build.closest is None


def test_switched_on_it_builds_once_while_holding_and_hands_over_the_latest():
    factory = HeldFactory()
    build = AvoidanceBuild(ARM, CollisionSettings(collision_avoidance=False), factory=factory)
    build.update_settings(CollisionSettings())   # on
    assert build.building and build.holding and len(factory.calls) == 1
    assert not build.poll()
    later = CollisionSettings(safety_distance=0.03, influence_distance=0.12)
    ball = Obstacle('sphere', (0.05,), (0.5, 0.0, 0.5), id=7)
    build.update_settings(later)      # while it builds: kept, handed over with it
    build.set_obstacles([ball])
    factory.release.set()
    finished(build)
    assert build.poll() and not build.poll()   # handed over once
    assert build.ready and not build.holding and build.error is None
    avoidance = build.avoidance
    assert avoidance.settings == later
    assert factory.calls[0][1] == ()   # built without the ball, given it after
    TrackingController(ARM, 0.001, collision_avoidance=avoidance).tick(0.0, READY)
    assert ('link_7', ball.label) in avoidance.checked_pairs   # swapped in at a step
    build.update_settings(CollisionSettings(collision_avoidance=False))
    build.update_settings(CollisionSettings())
    assert len(factory.calls) == 1 and build.ready   # off and on again: nothing rebuilt


def test_a_build_that_fails_says_why_and_keeps_holding():
    factory = HeldFactory(error=MeshError("cannot load the collision mesh of link 'x'"))
    factory.release.set()
    build = finished(AvoidanceBuild(ARM, CollisionSettings(), factory=factory))
    assert not build.poll() and not build.ready and build.holding
    assert build.error == "cannot load the collision mesh of link 'x'"
    build.update_settings(CollisionSettings(safety_distance=0.03))
    assert len(factory.calls) == 1   # not tried again and again


def test_pair_lists_are_checked_against_links_before_and_geometry_after():
    factory = HeldFactory()
    build = AvoidanceBuild(ARM, CollisionSettings(), factory=factory)
    unknown = CollisionSettings(disabled_collision_pairs=['link_1 nope'])
    no_geometry = CollisionSettings(disabled_collision_pairs=['link_2 tool0'])
    assert "'nope' is not a link of the robot" in build.link_pairs_error(unknown)
    assert build.link_pairs_error(no_geometry) is None   # a link: only the model can tell
    factory.release.set()
    finished(build).poll()
    assert "'tool0' is not a link with collision geometry" in build.link_pairs_error(
        no_geometry)


# -- the node ------------------------------------------------------------------------------------

@pytest.fixture
def rig(ros_context):
    made = []

    def make(**kwargs):
        made.append(Rig(ros_context, **kwargs))
        return made[-1]
    yield make
    for each in made:
        each.close()


def test_switched_on_at_run_time_the_arm_holds_until_the_model_is_built(rig):
    arm = rig(collision_avoidance=False, sim_parameters={'initial_positions': READY})
    node = arm.node
    assert node.collision.avoidance is None and not node.collision.building
    arm.run(5)
    hand = arm.hand()
    status = arm.send(trajectory_message([1.0], [hand + [0.0, 0.05, 0.0]]))
    assert status['status'] == 'accepted'
    arm.run(100)
    assert arm.set_parameters([Parameter('collision_avoidance', value=True)])[0].successful
    held = []   # the commands of the ticks that found it not yet built
    while node.collision.avoidance is None:
        command = arm.exchange(arm.joint_state())
        arm.t += arm.dt
        if node.collision.avoidance is None:
            held.append(command)
        assert len(held) < 10000, 'the collision model was never built'
    assert held and all(np.all(command == 0.0) for command in held)   # holding meanwhile
    assert node.state != 'preparing'
    aborted = arm.wait_status(1, 'aborted')
    assert 'collision avoidance was switched on' in aborted['reason']
    assert node.controller.collision_avoidance is node.collision.avoidance
    status = arm.send(trajectory_message([1.0], [arm.hand() + [0.0, -0.05, 0.0]]))
    assert status['status'] == 'accepted'
    arm.run(1200)
    assert float(arm.wait_status(2, 'finished')['max_tracking_error_m']) < 1e-3


def test_links_touching_in_the_start_pose_are_left_out_and_the_arm_moves_at_once(rig):
    start = [0.0, 2.45, -1.0]   # the forearm within the safety distance of the camera
    arm = rig(robot_description=TOOLED_ARM, tip_frame='gripper',
              sim_parameters={'initial_positions': start, 'gravity': (0.0, 0.0, 0.0)})
    arm.run(2)
    disabled = arm.node.collision.avoidance.self_pairs.disabled(0.02)
    assert disabled[('camera', 'forearm')] == 'start'
    assert disabled[('cover', 'hand')] == 'default'
    hand = arm.hand()
    assert arm.send(trajectory_message([1.0], [hand + [0.03, 0.0, 0.03]]))['status'] == \
        'accepted'
    arm.run(1300)
    done = arm.wait_status(1, 'finished')
    assert float(done['max_tracking_error_m']) < 1e-3   # never held back


@pytest.fixture(scope='module')
def fine_mesh_arm(tmp_path_factory):
    """arm7 with a tool of a few hundred thousand triangles on its flange (a scan)."""
    directory = tmp_path_factory.mktemp('fine_mesh')
    trimesh.creation.icosphere(subdivisions=7, radius=0.04).export(
        str(directory / 'scanned_tool.stl'))
    root = etree.fromstring(ARM.urdf_xml.encode())
    tool = etree.SubElement(root, 'link', name='scanned_tool')
    collision = etree.SubElement(tool, 'collision')
    etree.SubElement(collision, 'origin', xyz='0 0 0.05')
    etree.SubElement(etree.SubElement(collision, 'geometry'), 'mesh',
                     filename=str(directory / 'scanned_tool.stl'))
    joint = etree.SubElement(root, 'joint', name='scanned_tool_joint', type='fixed')
    etree.SubElement(joint, 'parent', link='tool0')
    etree.SubElement(joint, 'child', link='scanned_tool')
    path = directory / 'arm_with_tool.urdf'
    path.write_text(etree.tostring(root, encoding='unicode'))
    return path


def test_a_slow_build_leaves_the_node_answering_and_holding(rig, fine_mesh_arm):
    arm = rig(urdf_path=str(fine_mesh_arm), tip_frame='tool0', collision_model_built=False,
              sim_parameters={'initial_positions': READY})
    node = arm.node
    assert node.collision.building   # the constructor did not wait for it
    answers = arm.set_parameters([Parameter('epsilon', value=0.03)])   # answered meanwhile
    assert answers[0].successful
    command = arm.exchange(arm.joint_state())
    arm.t += arm.dt
    if node.collision.avoidance is None:   # (a build this big takes longer than all this)
        assert node.state == 'preparing' and np.all(command == 0.0)
        status = arm.send(trajectory_message([1.0], [arm.hand() + [0.0, 0.05, 0.0]]))
        assert status['status'] == 'rejected'
        assert 'collision model is being built' in status['reason']
    assert node.collision.wait(DEADLINE_S)
    arm.run(2)
    assert node.collision.ready and node.state == 'holding'
    tool = [body for body in node.collision.avoidance.collision.bodies
            if body.link == 'scanned_tool']
    assert len(tool) == 1 and tool[0].shape.geometry.num_points < 1000


def test_stopping_during_a_slow_build_is_a_clean_exit(fine_mesh_arm, domain):
    with NodeProcess.node('ik_controller', domain, '-p', f'urdf_path:={fine_mesh_arm}') as proc:
        proc.wait_for_line('controlling')
        assert_clean_exit(proc, proc.stop())
        assert 'collision model built' not in proc.output


def test_a_mesh_that_cannot_be_read_stops_the_controller_with_one_sentence(tmp_path, domain):
    (tmp_path / 'broken.stl').write_text('solid nothing here')
    root = etree.fromstring(ARM.urdf_xml.encode())
    link = root.find("link[@name='link_7']")
    collision = etree.SubElement(link, 'collision')
    etree.SubElement(etree.SubElement(collision, 'geometry'), 'mesh',
                     filename=str(tmp_path / 'broken.stl'))
    path = tmp_path / 'broken_arm.urdf'
    path.write_text(etree.tostring(root, encoding='unicode'))
    with NodeProcess.node('ik_controller', domain, '-p', f'urdf_path:={path}') as proc:
        assert proc.wait() == 1, proc.describe()
        sentences = [line for line in proc.stderr_lines if line.startswith('IKControllerNode: ')]
        assert len(sentences) == 1, proc.describe()
        assert 'cannot build the collision model' in sentences[0]
        assert "link 'link_7'" in sentences[0] and 'broken.stl' in sentences[0]
        assert 'with collision_avoidance false' in sentences[0]   # the way on without it
        assert 'Traceback' not in proc.output


@pytest.fixture
def domain(ros_context):
    return ros_context.get_domain_id()
