"""ik_controller's ROS-free parts, called directly, each decision pinned down.

Joint-state input, lock-step ticks, parameter changes, resynchronisation, guarded callbacks.
The node's own tests (test_ik_controller_node.py, test_bad_input.py) drive the same parts over
topics.
"""
import logging
import math

import numpy as np
import pytest

from trajectory_ik.core import AvoidanceBuild
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import CollisionAvoidance
from trajectory_ik.core import CollisionSettings
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.core.declarations import from_values
from trajectory_ik.ros.cdr import JointStateWriter
from trajectory_ik.ros.ik_controller.joint_states import JointStateInput
from trajectory_ik.ros.ik_controller.joint_states import LockstepTicks
from trajectory_ik.ros.ik_controller.joint_states import MeasuredJoints
from trajectory_ik.ros.ik_controller.parameters import controller_declarations
from trajectory_ik.ros.ik_controller.parameters import controller_settings
from trajectory_ik.ros.ik_controller.parameters import ParameterChanges
from trajectory_ik.ros.throttled_log import ThrottledWarnings

ARM = RobotModel.from_file(bundled.urdf_path('arm7'))
READY = bundled.ready_pose('arm7', 7)
DT = 0.001


def warnings():
    return ThrottledWarnings(logging.getLogger('test_controller_parts'))


def default_values(dof: int) -> dict:
    """Every ik_controller parameter at its default, as the node's table holds them."""
    return {name: declaration.default_for(dof)
            for name, declaration in controller_declarations().items()}


def arm_on_a_lift() -> RobotModel:
    """arm7 on a torso lift it does not command (world → torso_lift → base_link)."""
    xml = open(bundled.urdf_path('arm7')).read()
    lift = ('<link name="world"/><joint name="torso_lift" type="prismatic">'
            '<parent link="world"/><child link="base_link"/><axis xyz="0 0 1"/>'
            '<limit lower="0" upper="0.5" effort="500" velocity="0.2"/></joint>')
    return RobotModel(xml.replace('</robot>', lift + '</robot>'),
                      joints=[f'joint_a{i}' for i in range(1, 8)])


# -- joint states in ------------------------------------------------------------------------------

def test_joint_state_bytes_become_q_and_what_cannot_be_used_is_said():
    model = arm_on_a_lift()
    controller = TrackingController(model, DT, ControllerSettings())
    measured = MeasuredJoints(timeout=0.1)
    said = warnings()
    joint_states = JointStateInput(model, controller, measured, said)
    writer = JointStateWriter(model.joint_names + ['torso_lift'])
    zeros = np.zeros(8)
    assert joint_states.take(writer.serialize(5, 0, np.r_[READY, 0.2], zeros, zeros))
    np.testing.assert_array_equal(measured.q, READY)
    assert measured.stamp == 5.0 and model.uncontrolled_positions.tolist() == [0.2]
    # A NaN lift: the arm's positions are taken, the lift is not (the model keeps 0.2).
    assert joint_states.take(writer.serialize(5, 1000, np.r_[READY, math.nan], zeros, zeros))
    assert model.uncontrolled_positions.tolist() == [0.2]
    assert not joint_states.take(writer.serialize(4, 900_000_000, np.r_[READY, 0.3], zeros,
                                                  zeros))
    assert 'older than the last one' in said.latest and measured.stamp == pytest.approx(5.000001)
    nan_arm = READY.copy()
    nan_arm[3] = math.nan
    assert not joint_states.take(writer.serialize(6, 0, np.r_[nan_arm, 0.3], zeros, zeros))
    assert 'non-finite positions' in said.latest
    short = JointStateWriter(model.joint_names[:6])
    assert not joint_states.take(short.serialize(7, 0, READY[:6], zeros[:6], zeros[:6]))
    assert "lacks joints ['joint_a7']" in said.latest
    assert not joint_states.take(b'\x00\x01\x00\x00junk')
    assert 'not a sensor_msgs' in said.latest
    np.testing.assert_array_equal(measured.q, READY)   # none of them replaced q
    assert model.uncontrolled_positions.tolist() == [0.2]


# -- lock-step ticks ------------------------------------------------------------------------------

def test_lockstep_ticks_answer_each_new_state_once_and_only_when_heard():
    measured = MeasuredJoints(timeout=0.1, lockstep=True)
    listeners = [0]
    ticks = LockstepTicks(measured, lambda: listeners[0])
    measured.take(READY, 1.0, None)
    assert ticks.due() is None                  # no one would hear the answer
    listeners[0] = 1
    assert ticks.due() == 1.0                   # offered again, heard now: answered
    assert ticks.due() is None                  # the handshake's repeat: answered already
    measured.take(READY, 1.001, READY)
    assert ticks.due() == 1.001 and measured.resync_reason is None
    measured.take(READY, 0.0, READY)            # the simulation was reset
    assert ticks.due() == 0.0
    assert measured.resync_reason == 'simulation time went backwards'


def test_lockstep_silence_means_the_simulator_is_gone_only_when_long():
    measured = MeasuredJoints(timeout=0.05, lockstep=True)
    ticks = LockstepTicks(measured, lambda: 1, silence=0.2)
    assert not ticks.gone()                     # nothing measured yet: nothing lost
    measured.take(READY, 1.0, None)
    measured.received -= 0.1                    # older than the timeout, not the silence
    assert not ticks.gone()
    measured.received -= 0.15
    assert ticks.gone()
    measured.timeout = 1.0                      # the longer of the two counts
    assert not ticks.gone()


# -- resynchronising ------------------------------------------------------------------------------

@pytest.mark.parametrize('lockstep', [False, True])
def test_the_resync_reason_is_taken_once_and_stale_states_count_off_lockstep(lockstep):
    measured = MeasuredJoints(timeout=0.1, lockstep=lockstep)
    assert measured.take_resync_reason() is None
    measured.resync_reason = 'the measured joints jumped 0.70 rad'
    assert measured.take_resync_reason(stale=True) == 'the measured joints jumped 0.70 rad'
    assert measured.resync_reason is None and measured.take_resync_reason() is None
    # Back from stale states: off lock-step the arm may have moved, in lock-step it cannot.
    assert measured.take_resync_reason(stale=True) == (None if lockstep
                                                       else 'joint states are back')
    assert measured.take_resync_reason(fault=True) == 'joint states are back'


# -- parameter changes ----------------------------------------------------------------------------

@pytest.fixture(scope='module')
def avoidance():
    build = AvoidanceBuild(ARM, factory=lambda *args, **kwargs: CollisionAvoidance(
        *args, **kwargs, samples=300), background=False)
    assert build.poll()
    return build


def test_parameter_changes_are_checked_together_and_applied_at_the_next_tick(avoidance):
    values = default_values(ARM.dof)
    controller = TrackingController(ARM, DT, controller_settings(values),
                                    collision_avoidance=avoidance.avoidance)
    assert isinstance(controller.settings.joint_weights, np.ndarray)
    measured = MeasuredJoints(values['joint_state_timeout'])
    changes = ParameterChanges(values, controller, avoidance, measured)
    assert changes.error(values) is None
    assert "'foo' is not a link" in changes.error({**values,
                                                   'disabled_collision_pairs': ['link_1 foo']})
    assert 'larger than safety_distance' in changes.error({**values, 'influence_distance': 0.01})
    values.update(epsilon=0.05, joint_weights=[2.0] * ARM.dof, joint_state_timeout=0.5,
                  safety_distance=0.03)
    changes.apply()                             # nothing was set: nothing changes
    assert controller.settings.epsilon == 0.02 and measured.timeout == 0.1
    changes.taken([])
    assert changes.due
    changes.apply()
    assert not changes.due
    assert controller.settings.epsilon == 0.05 and measured.timeout == 0.5
    np.testing.assert_array_equal(controller.settings.joint_weights, [2.0] * ARM.dof)
    assert avoidance.settings.safety_distance == 0.03
    avoidance.update_settings(from_values(CollisionSettings, default_values(ARM.dof)))


# -- guarded callbacks ----------------------------------------------------------------------------

def test_a_guarded_callback_turns_its_exception_into_a_warning():
    said = warnings()
    got = []

    def callback(msg):
        got.append(msg)
        if msg == 'odd':
            raise ValueError('no such thing')
    guarded = said.guarded(callback, 'target pose')
    guarded('fine')
    assert said.latest == ''
    guarded('odd')                              # does not raise
    assert got == ['fine', 'odd']
    assert said.latest == "target pose ignored: internal error ValueError('no such thing')"
