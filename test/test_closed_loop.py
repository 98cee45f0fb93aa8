"""Controller and PyBullet together, in-process lock-step (no ROS): how well the hand tracks."""
import numpy as np
import pytest

from lockstep_harness import run_lockstep
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.sim import ArmSimulation


@pytest.fixture(scope='module')
def arm7():
    return RobotModel.from_file(bundled.urdf_path('arm7'))


def track(model, times, positions, velocities, duration, **settings):
    sim = ArmSimulation(model, time_step=0.001)
    controller = TrackingController(model, 0.001, ControllerSettings(**settings))
    orientations = None

    def send(k, t):
        if k == 1:
            controller.set_trajectory(t, times, positions, orientations,
                                      linear_velocities=velocities)
    try:
        return run_lockstep(controller, sim, duration, on_tick=send), controller
    finally:
        sim.close()


def test_circle_is_tracked_below_a_millimetre(arm7):
    start = arm7.forward_kinematics(bundled.ready_pose('arm7', 7)).translation
    times, positions, velocities = paths.circle(start, radius=0.1, speed=0.2)
    record, _ = track(arm7, times, positions, velocities, times[-1] + 0.3)
    assert record.rms_error() < 1e-3
    assert record.max_error() < 2e-3
    # The hand really went round: the path spans the circle's diameter.
    assert np.ptp(record.actual[:, 1]) > 0.19 and np.ptp(record.actual[:, 2]) > 0.19
    # Commands stayed within the URDF velocity limits, joints within their ranges.
    assert np.all(np.abs(record.commands) <= arm7.limits.velocity + 1e-9)
    assert np.all(record.positions >= arm7.limits.lower - 1e-6)
    assert np.all(record.positions <= arm7.limits.upper + 1e-6)


def test_literal_note_form_drifts_over_a_long_run(arm7):
    start = arm7.forward_kinematics(bundled.ready_pose('arm7', 7)).translation
    times, positions, velocities = paths.circle(start, radius=0.1, speed=0.3, turns=4)
    duration = times[-1] + 0.2
    corrected, _ = track(arm7, times, positions, velocities, duration)
    literal, _ = track(arm7, times, positions, velocities, duration, model_correction=False)
    # The literal form integrates r_{n+1} − r_n and never corrects: its error grows.
    assert literal.rms_error() > 5 * corrected.rms_error()
    late = slice(len(literal.times) // 2, None)
    assert np.mean(literal.errors[late]) > np.mean(literal.errors[:len(literal.times) // 4])


def test_orientation_tracking_holds_the_hand_orientation(arm7):
    start_pose = arm7.forward_kinematics(bundled.ready_pose('arm7', 7))
    times, positions, velocities = paths.circle(start_pose.translation, radius=0.08,
                                                speed=0.15)
    import pinocchio as pin
    sim = ArmSimulation(arm7, time_step=0.001)
    errors = {}
    for track_orientation in (False, True):
        sim.reset()
        controller = TrackingController(arm7, 0.001, ControllerSettings(
            track_orientation=track_orientation))
        worst = [0.0]

        def send(k, t):
            if k == 1:
                controller.set_trajectory(t, times, positions, linear_velocities=velocities)
            if k > 1:
                q = sim.joint_positions()
                rotation = arm7.forward_kinematics(q).rotation
                worst[0] = max(worst[0], np.linalg.norm(
                    pin.log3(rotation @ start_pose.rotation.T)))
        record = run_lockstep(controller, sim, times[-1] + 0.2, on_tick=send)
        errors[track_orientation] = (worst[0], record.rms_error())
    sim.close()
    assert errors[True][0] < 2e-3              # orientation held (rad)
    assert errors[False][0] > 10 * errors[True][0]   # position-only lets it wander
    assert errors[True][1] < 1e-3              # and position is still tracked


def test_pullback_reaches_rest_pose_while_hand_holds():
    model = RobotModel.from_file(bundled.urdf_path('planar3'))
    sim = ArmSimulation(model, time_step=0.001)
    rest = np.array([-0.1, 0.5, 1.3])
    controller = TrackingController(model, 0.001, ControllerSettings(
        rest_pose=rest, pullback_gain=5.0))
    q0 = sim.joint_positions()
    hand0 = model.forward_kinematics(q0).translation
    record = run_lockstep(controller, sim, 3.0)
    sim.close()
    q = record.positions[-1]
    assert np.linalg.norm(q - rest) < 0.6 * np.linalg.norm(q0 - rest)
    assert np.max(record.errors) < 1e-3
    np.testing.assert_allclose(model.forward_kinematics(q).translation, hand0, atol=1e-3)


def test_unreachable_target_is_approached_with_bounded_velocity(arm7):
    start = arm7.forward_kinematics(bundled.ready_pose('arm7', 7)).translation
    far = start + np.array([1.5, 0.0, 0.0])         # well beyond reach
    record, controller = track(arm7, np.array([1.0]), far[None, :], None, 2.0)
    assert np.all(np.isfinite(record.commands))
    assert np.all(np.abs(record.commands) <= arm7.limits.velocity + 1e-9)
    reach = np.linalg.norm(record.actual[-1] - far)
    assert reach < np.linalg.norm(start - far) - 0.2   # it went as far as it could


@pytest.mark.parametrize('change', [
    dict(joint_weights=np.array([4.0] + [1.0] * 6), epsilon=0.1),
    dict(rest_pose=np.array([0.3, 0.6, 0.0, 1.5, 0.0, 0.9, 0.0]), pullback_gain=3.0),
    dict(track_orientation=True),
])
def test_retuning_mid_motion_is_cross_faded(arm7, change):
    """A settings change while the hand moves is blended in: the command has no step.

    The hand stays on its path either way.
    """
    from dataclasses import replace
    start = arm7.forward_kinematics(bundled.ready_pose('arm7', 7)).translation
    times, positions, velocities = paths.circle(start, radius=0.08, speed=0.15, ramp=0.3)
    steps = {}
    for blend_time in (0.0, 0.25):
        sim = ArmSimulation(arm7, time_step=0.001)
        # (No acceleration limits here: they would smooth an instant switch by themselves.)
        controller = TrackingController(arm7, 0.001, ControllerSettings(
            settings_blend_time=blend_time, max_joint_acceleration=1e6,
            max_hand_acceleration=1e6))

        def send(k, t):
            if k == 1:
                controller.set_trajectory(t, times, positions, linear_velocities=velocities)
            if k == 1000:
                controller.update_settings(replace(controller.settings, **change))
        record = run_lockstep(controller, sim, 1.6, on_tick=send)
        sim.close()
        jumps = np.abs(np.diff(record.commands, axis=0)).max(axis=1)
        steps[blend_time] = jumps[995:1300].max()
        assert record.max_error() < 3e-4   # on its path (0.3 mm) through the change
        for key, value in change.items():
            assert np.all(getattr(controller.settings, key) == value)
    assert steps[0.25] < 0.1                   # rad/s per tick, through the change
    assert steps[0.0] > 3 * steps[0.25]        # an instant switch would jump


def test_settings_are_frozen_and_each_new_set_is_the_one_the_step_uses(arm7):
    """The IK step's settings are made once per settings object: a new object is new settings."""
    from dataclasses import FrozenInstanceError
    from dataclasses import replace
    controller = TrackingController(arm7, 0.001, ControllerSettings(settings_blend_time=0.0))
    q = bundled.ready_pose('arm7', 7)
    assert controller.tick(0.0, q).damping == 0.02
    with pytest.raises(FrozenInstanceError):
        controller.settings.epsilon = 0.5   # bypassing update_settings would skip its blend
    controller.update_settings(replace(controller.settings, epsilon=0.5))
    assert controller.tick(0.001, q).damping == 0.5


def test_late_and_irregular_ticks_still_track(arm7):
    """Ticks every 1–4 simulator steps (real time on a busy machine) still track.

    The arm keeps each command until the next one; the virtual trajectory follows the time
    that really passed, so tracking stays about as good as in lock-step.
    """
    sim = ArmSimulation(arm7, time_step=0.001)
    controller = TrackingController(arm7, 0.001)
    start = arm7.forward_kinematics(sim.joint_positions()).translation
    times, positions, velocities = paths.circle(start, radius=0.1, speed=0.2)
    rng = np.random.default_rng(0)
    controller.tick(0.0, sim.joint_positions())
    controller.set_trajectory(0.0, times, positions, linear_velocities=velocities)
    command, next_tick, errors, hand_errors = None, 0, [], []
    while sim.time < times[-1]:
        if sim.steps >= next_tick:
            result = controller.tick(sim.time, sim.joint_positions())
            command = result.command
            errors.append(result.tracking_error)
            next_tick = sim.steps + int(rng.integers(1, 5))
        sim.step(command)
        reference = controller.hand_state_now(sim.time).position
        hand_errors.append(np.linalg.norm(reference - sim.tip_pose()[0]))
    sim.close()
    assert np.sqrt(np.mean(np.square(errors))) < 1e-4
    assert np.sqrt(np.mean(np.square(hand_errors))) < 5e-4   # between ticks too


def test_without_numba_the_same_loop_tracks_the_same(arm7, tmp_path):
    """TRAJECTORY_IK_JIT=0 runs every kernel as plain Python: the same commands, to rounding."""
    import json
    import os
    import subprocess
    import sys
    bench = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'bench')
    script = (
        f'import json, sys, numpy as np\nsys.path.insert(0, {bench!r})\n'
        'from trajectory_ik.core import bundled_robots as bundled\n'
        'from trajectory_ik.core.kernels import jit\n'
        'from trajectory_ik.demo import example_paths as paths\n'
        'from lockstep_harness import run_lockstep\n'
        'from trajectory_ik.core.robot_model import RobotModel\n'
        'from trajectory_ik.sim.arm_simulation import ArmSimulation\n'
        'from trajectory_ik.core.tracking_controller import ControllerSettings\n'
        'from trajectory_ik.core.tracking_controller import TrackingController\n'
        'model = RobotModel.from_file(bundled.urdf_path("arm7"))\n'
        'start = model.forward_kinematics(bundled.ready_pose("arm7", 7)).translation\n'
        'times, positions, velocities = paths.circle(start, radius=0.1, speed=0.2, turns=0.5)\n'
        'sim = ArmSimulation(model, time_step=0.001)\n'
        'controller = TrackingController(model, 0.001, ControllerSettings())\n'
        'def send(k, t):\n'
        '    if k == 1:\n'
        '        controller.set_trajectory(t, times, positions, linear_velocities=velocities)\n'
        'record = run_lockstep(controller, sim, 1.0, on_tick=send)\n'
        'json.dump({"jit": jit.AVAILABLE, "commands": record.commands.tolist(),\n'
        '           "rms": record.rms_error()}, open(sys.argv[1], "w"))\n')
    results = {}
    for flag in ('1', '0'):
        out = tmp_path / f'jit{flag}.json'
        subprocess.run([sys.executable, '-c', script, str(out)], check=True, timeout=120,
                       env={**os.environ, 'TRAJECTORY_IK_JIT': flag}, capture_output=True)
        results[flag] = json.loads(out.read_text())
    assert results['0']['jit'] is False
    compiled, plain = (np.array(results[f]['commands']) for f in ('1', '0'))
    assert np.max(np.abs(compiled - plain)) < 1e-9 * np.max(np.abs(compiled))
    assert results['0']['rms'] < 1e-3 and results['0']['rms'] == pytest.approx(
        results['1']['rms'], rel=1e-6)
