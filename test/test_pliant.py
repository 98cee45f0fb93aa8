"""Pliant tracking (the note's §7): soft joints, an offset from a test simulation, and arm_sim.

The pure part runs without ROS, in lock-step loops; the node tests spin arm_sim (and the real
ik_controller) in-process. Every test is deterministic.
"""
import math

import numpy as np
import pybullet as p
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from test_ros_closed_loop import trajectory_message
from trajectory_msgs.msg import MultiDOFJointTrajectory

from conftest import spin_until
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.errors import SimulationError
from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.core.tracking_controller import TrackingController
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.ros.arm_sim import ArmSimNode
from trajectory_ik.ros.conversions import seconds_to_time
from trajectory_ik.ros.ik_controller import IKControllerNode
from trajectory_ik.sim.arm_simulation import ArmSimulation
from trajectory_ik.sim.lockstep_harness import run_lockstep
from trajectory_ik.sim.lockstep_harness import run_lockstep_pliant
from trajectory_ik.sim.pliant_drive import PliantDrive

DT = 0.001
PUSH = np.array([0.0, 10.0, 0.0])      # 10 N sideways on the hand


@pytest.fixture(scope='module')
def arm7():
    return RobotModel.from_file(bundled.urdf_path('arm7'))


@pytest.fixture(scope='module')
def planar2():
    return RobotModel.from_file(bundled.urdf_path('planar2'))


def random_state(sim, seed):
    """Move the arm somewhere with some speed (random velocity commands)."""
    rng = np.random.default_rng(seed)
    for _ in range(60):
        sim.step(rng.uniform(-0.6, 0.6, sim.dof))


def circle_of(model):
    start = model.forward_kinematics(bundled.ready_pose(model.robot_name, model.dof))
    return paths.circle(start.translation, radius=0.1, speed=0.2)


def track_circle(model, drive_options=None):
    """Hand RMS error of the circle: pliant with ``drive_options``, or stiff servos (None)."""
    times, positions, velocities = circle_of(model)
    sim = ArmSimulation(model, time_step=DT)
    controller = TrackingController(model, DT)

    def send(k, t):
        if k == 1:
            controller.set_trajectory(t, times, positions, linear_velocities=velocities)
    try:
        if drive_options is None:
            return run_lockstep(controller, sim, times[-1] + 0.3, on_tick=send)
        drive = PliantDrive(sim, **drive_options)
        return run_lockstep_pliant(controller, drive, times[-1] + 0.3, on_tick=send)
    finally:
        sim.close()


# -- the offset: test client = save/restore, ≈ RNEA --------------------------------------------


@pytest.mark.parametrize('warm_start', [False, True])
def test_test_client_gives_the_same_offsets_as_save_restore(arm7, warm_start):
    """The robot-only second client is as exact as saveState/restoreState in the world."""
    with ArmSimulation(arm7) as sim:
        drive = PliantDrive(sim, test_iterations=30, warm_start=warm_start)
        rng = np.random.default_rng(3)
        for seed in range(4):
            random_state(sim, seed)
            q, v, _ = sim.joint_state()
            time_before = sim.time
            target = v + 0.002 * rng.standard_normal(7)
            fast = drive.test_offset(target)
            slow = drive.test_offset(target, method='save_restore')
            np.testing.assert_array_equal(fast, slow)
            # Rolled back exactly: the world is where it was.
            after_q, after_v, _ = sim.joint_state()
            np.testing.assert_array_equal(after_q, q)
            np.testing.assert_array_equal(after_v, v)
            assert sim.time == time_before and sim.solver_iterations == 50
            drive.step(q, v)  # (so that the warm start has a previous offset)


def test_converged_test_simulation_agrees_with_rnea(arm7):
    """With enough iterations the test step's torques are RNEA's, Coriolis and damping too."""
    with ArmSimulation(arm7) as sim:
        cold = PliantDrive(sim, test_iterations=1000, warm_start=False)
        rnea = PliantDrive(sim, offset_source='inverse_dynamics')
        random_state(sim, 5)
        q, v, _ = sim.joint_state()
        assert np.abs(v).max() > 0.3   # moving: Coriolis and joint damping take part
        target = v + 0.003 * np.sign(v)
        exact = rnea.inverse_dynamics_offset(target)
        np.testing.assert_allclose(cold.test_offset(target), exact, rtol=0, atol=1e-9)
        # 100 cold iterations are not enough here. Warm-started from a guess 0.01 N·m off
        # (the solver then has 0.01 N·m to find, not 30), the error is far smaller.
        cold_error = np.abs(PliantDrive(sim, test_iterations=100, warm_start=False)
                            .test_offset(target) - exact).max()
        assert cold_error > 1e-4
        warm = PliantDrive(sim, test_iterations=100)
        warm.warm_start_from(exact + 0.01)
        assert np.abs(warm.test_offset(target) - exact).max() < cold_error / 20.0


def test_mass_matrix_is_pybullets(arm7):
    """The implicit spring-damper uses Pinocchio's M(q): it is the inertia PyBullet integrates."""
    with ArmSimulation(arm7) as sim:
        drive = PliantDrive(sim)
        random_state(sim, 2)
        q = sim.joint_positions()
        bullet = np.array(p.calculateMassMatrix(sim.body, q.tolist(), physicsClientId=sim.client))
        np.testing.assert_allclose(drive.mass_matrix(q), bullet, rtol=1e-9, atol=1e-9)


def test_spring_damper_is_the_backward_euler_torque(arm7):
    """τ_pd = M (M + Δt G)⁻¹ (K e + G s): the PD evaluated at the end of the step."""
    with ArmSimulation(arm7) as sim:
        rng = np.random.default_rng(1)
        stiffness = rng.uniform(0.0, 500.0, 7)
        damping = rng.uniform(0.0, 50.0, 7)
        drive = PliantDrive(sim, stiffness=stiffness, damping=damping)
        q = sim.joint_positions()
        e, s = 0.01 * rng.standard_normal(7), 0.1 * rng.standard_normal(7)
        mass = drive.mass_matrix(q)
        g = damping + DT * stiffness
        expected = mass @ np.linalg.solve(mass + DT * np.diag(g), stiffness * e + g * s)
        np.testing.assert_allclose(drive.spring_damper(q, e + DT * s, s), expected,
                                   rtol=1e-10, atol=1e-10)
        # Its defining property: it equals K e_{n+1} + D s_{n+1} for the step it causes,
        # also when an external torque acts in the same step.
        for external in (np.zeros(7), 5.0 * rng.standard_normal(7)):
            torque = drive.spring_damper(q, e + DT * s, s, external)
            s_next = s - DT * np.linalg.solve(mass, torque + external)
            e_next = e + DT * s_next
            np.testing.assert_allclose(torque, stiffness * e_next + damping * s_next,
                                       rtol=0, atol=1e-9)


# -- the tests --------------------------------------------------------------------------


def test_circle_with_soft_gains_tracks_like_stiff_servos(arm7):
    """Soft joints (K = 50, D = 20): 10× better than without the offset, within 2× of stiff."""
    soft = dict(stiffness=50.0, damping=20.0)
    pliant = track_circle(arm7, soft)
    alone = track_circle(arm7, dict(soft, offset_source='none'))
    stiff = track_circle(arm7)
    assert alone.rms_error() > 0.05                     # the soft PD alone sags away
    assert pliant.rms_error() < alone.rms_error() / 10.0
    assert pliant.rms_error() < 2.0 * stiff.rms_error(), (pliant.rms_error(),
                                                          stiff.rms_error())
    assert np.ptp(pliant.actual[:, 1]) > 0.19 and np.ptp(pliant.actual[:, 2]) > 0.19
    # What the drive asked for, before the clip to the effort limits: it never needed to clip.
    assert np.all(np.abs(pliant.wanted) < arm7.limits.effort)
    np.testing.assert_array_equal(pliant.torques, pliant.wanted)


def push_and_release(model, stepper, sim):
    """Hold, push 10 N on the hand for 1 s, release for 1.5 s: hand offsets per step [m]."""
    hand = sim.tip_pose()[0]
    errors = []
    for k in range(2600):
        if k == 100:
            sim.set_external_wrench(model.tip_frame, PUSH)
        if k == 1100:
            sim.clear_external_wrenches()
        stepper()
        errors.append(np.linalg.norm(sim.tip_pose()[0] - hand))
    return np.array(errors)


def test_push_deflects_softly_and_the_arm_returns(arm7):
    stiffness, damping = 500.0, 50.0
    with ArmSimulation(arm7) as sim:
        drive = PliantDrive(sim, stiffness=stiffness, damping=damping)
        theta = sim.joint_positions()
        pliant = push_and_release(arm7, lambda: drive.step(theta, np.zeros(7)), sim)
    with ArmSimulation(arm7) as sim:
        controller = TrackingController(arm7, DT)   # stiff velocity servos, holding
        stiff = push_and_release(
            arm7, lambda: sim.step(controller.tick(sim.time, sim.joint_positions()).command),
            sim)
    deflection = pliant[1000:1100].mean()
    # The springs' own compliance, J K⁻¹ Jᵀ F: the offset keeps gravity compensated and
    # the spring-damper takes the push in its implicit step (it is not softened by it).
    jacobian = arm7.jacobian(theta)[:3]
    expected = np.linalg.norm(jacobian @ jacobian.T @ PUSH / stiffness)
    assert deflection == pytest.approx(expected, rel=0.03)
    assert deflection > 100.0 * stiff[1000:1100].mean()
    assert deflection > 5e-3
    # Released at step 1100: back below 1 mm within 1 s, and stays there.
    assert np.all(pliant[2100:] < 1e-3)
    assert pliant[-1] < 1e-5


def test_an_obstacle_stops_the_pliant_arm_with_a_small_force(arm7):
    """The hand is sent 6 cm down onto a table 3 cm below it: pliant presses it gently.

    The test simulation never sees the table (its client holds the robot alone).
    """
    start = arm7.forward_kinematics(bundled.ready_pose('arm7', 7)).translation
    goal = start + np.array([0.0, 0.0, -0.06])
    forces = {}
    for mode in ('pliant', 'stiff'):
        with ArmSimulation(arm7) as sim:
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.2, 0.2, 0.05],
                                           physicsClientId=sim.client)
            top = start[2] - 0.03
            table = p.createMultiBody(0.0, shape, basePosition=[start[0], start[1], top - 0.05],
                                      physicsClientId=sim.client)
            controller = TrackingController(arm7, DT)

            def send(k, t):
                if k == 1:
                    controller.set_trajectory(t, np.array([1.0]), goal[None, :])
            if mode == 'pliant':
                drive = PliantDrive(sim, stiffness=500.0, damping=50.0)
                record = run_lockstep_pliant(controller, drive, 2.0, on_tick=send)
                # Pressing gently: asked for well within the limits, never clipped.
                assert np.all(np.abs(record.wanted) < 0.5 * arm7.limits.effort)
            else:
                record = run_lockstep(controller, sim, 2.0, on_tick=send)
            contacts = p.getContactPoints(sim.body, table, physicsClientId=sim.client)
            forces[mode] = sum(contact[9] for contact in contacts)
            assert record.actual[-1][2] > start[2] - 0.035     # stopped on the table
    assert 0.0 < forces['pliant'] < 0.2 * forces['stiff'], forces


@pytest.mark.parametrize('warm_start', [False, True])
def test_more_test_iterations_never_make_holding_worse(planar2, warm_start):
    """The §7.2 study's arm held still with both links horizontal, n_iter ∈ {1, …, 100}."""
    theta = np.zeros(2)
    errors = []
    for iterations in (1, 5, 15, 50, 100):
        with ArmSimulation(planar2, solver_iterations=15, initial_positions=theta) as sim:
            drive = PliantDrive(sim, test_iterations=iterations, warm_start=warm_start)
            steady = []
            for k in range(3000):
                drive.step(theta, np.zeros(2))
                if k >= 2500:
                    steady.append(np.abs(theta - sim.joint_positions()).max())
            errors.append(float(np.mean(steady)))
    for fewer, more in zip(errors, errors[1:]):
        assert more <= 1.05 * fewer + 1e-9, errors
    if not warm_start:      # the note's finding: 15 iterations are far from enough
        assert errors[2] > 1e-2 and errors[3] < 1e-3 and errors[4] < 1e-5, errors
    else:
        assert errors[0] < 1e-5, errors


GAIN_GRID = [(k, d) for k in (0.0, 1.0, 50.0, 1e3, 1e5) for d in (0.0, 20.0, 1e4)
             if k or d]       # (with neither, the arm coasts: nothing to test)


@pytest.mark.parametrize('stiffness, damping', GAIN_GRID)
def test_implicit_spring_damper_is_stable_for_every_gain(arm7, stiffness, damping):
    """E = ½ sᵀMs + ½ eᵀKe never grows (exact offset: the PD alone is under test)."""
    with ArmSimulation(arm7) as sim:
        drive = PliantDrive(sim, stiffness=stiffness, damping=damping,
                            offset_source='inverse_dynamics')
        theta = sim.joint_positions()
        start = theta + min(0.02, 0.2 * 40.0 / max(stiffness, 1e-9)) * np.array(
            [1, -1, 1, -1, 1, -1, 1])
        sim.set_movable_state((list(start), [0.05] * 7))
        k = np.full(7, stiffness)
        energy = []
        for _ in range(400):
            q, v, _ = sim.joint_state()
            e, s = theta - q, -v
            energy.append(0.5 * s @ drive.mass_matrix(q) @ s + 0.5 * e @ (k * e))
            applied = drive.step(theta, np.zeros(7))
            assert not applied.saturated.any()
        energy = np.array(energy)
        assert np.all(np.diff(energy) <= 1e-4 * energy[0] + 1e-12), np.diff(energy).max()
        assert energy[-1] < energy[0]


def test_an_explicit_spring_damper_on_the_same_offset_diverges(arm7):
    """Why the PD is implicit: forward Euler with D = 20 blows up on arm7's light wrist."""
    with ArmSimulation(arm7) as sim:
        drive = PliantDrive(sim, offset_source='inverse_dynamics')
        theta = sim.joint_positions()
        sim.set_movable_state((list(theta), [0.01] * 7))
        for _ in range(50):
            q, v, _ = sim.joint_state()
            offset = drive.inverse_dynamics_offset(v, q, v)
            sim.step_torque(offset + 50.0 * (theta - q) + 20.0 * (0.0 - v))
        explicit = np.abs(sim.joint_velocities()).max()
    with ArmSimulation(arm7) as sim:
        drive = PliantDrive(sim, offset_source='inverse_dynamics')
        sim.set_movable_state((list(theta), [0.01] * 7))
        for _ in range(50):
            drive.step(theta, np.zeros(7))
        implicit = np.abs(sim.joint_velocities()).max()
    assert implicit < 0.01
    assert explicit > 100.0 * 0.01


def test_switching_modes_and_resetting_keep_torques_within_limits(arm7):
    """Velocity ↔ pliant every 0.25 s along a circle, and a reset: no torque spike."""
    times, positions, velocities = circle_of(arm7)
    limit = arm7.limits.effort
    with ArmSimulation(arm7) as sim:
        drive = PliantDrive(sim, stiffness=200.0, damping=30.0)
        controller = TrackingController(arm7, DT)
        efforts, steps_at_switch = [], []
        pliant = False
        for k in range(2000):
            t = sim.time
            if k == 1:
                controller.set_trajectory(t, times, positions, linear_velocities=velocities)
            if k % 250 == 0 and k > 0:
                pliant = not pliant
                drive.restart()
                steps_at_switch.append(len(efforts))
            if k == 1600:
                sim.reset()
                drive.restart()          # the drive follows a new trajectory from here
                controller.seed(sim.joint_positions(), sim.time)
            result = controller.tick(sim.time, sim.joint_positions())
            if pliant:          # what the drive asked for, before the clip to the limits
                efforts.append(drive.step(result.theta, result.omega).wanted)
            else:               # what PyBullet's servos applied (plus gravity compensation)
                sim.step(result.command)
                efforts.append(sim.joint_efforts())
        efforts = np.array(efforts)
        assert np.all(np.abs(efforts) < 0.5 * limit)
        # Not even close to them: the switches are smooth (a few % of the limits).
        jumps = np.abs(np.diff(efforts, axis=0)) / limit
        for at in steps_at_switch:
            assert jumps[at - 2:at + 2].max() < 0.05, (at, jumps[at - 2:at + 2].max())


def test_drive_validates_its_inputs(arm7):
    with ArmSimulation(arm7) as sim:
        drive = PliantDrive(sim)
        for options, message in [(dict(stiffness=-1.0), 'stiffness must be finite and >= 0'),
                                 (dict(damping=[1.0, 2.0]), 'damping needs one number or 7'),
                                 (dict(stiffness='soft'), 'stiffness must be a number'),
                                 (dict(offset_source='magic'), 'offset_source must be one of'),
                                 (dict(test_iterations=0), 'test_iterations must be an integer'),
                                 (dict(warm_start='yes'), 'warm_start must be true or false')]:
            with pytest.raises(SimulationError, match=message):
                drive.configure(**options)
        with pytest.raises(SimulationError, match='test_drive must be one of'):
            PliantDrive(sim, test_drive='rigid')
        with pytest.raises(SimulationError, match='target positions has 6 values'):
            drive.step(np.zeros(6), np.zeros(7))
        with pytest.raises(SimulationError, match='target velocities has non-finite'):
            drive.step(np.zeros(7), [0.0] * 6 + [math.nan])
        assert sim.steps == 0
        drive.configure(stiffness=[100.0] * 7)
        applied = drive.step(sim.joint_positions(), np.zeros(7))
        assert sim.steps == 1
        np.testing.assert_array_equal(sim.joint_efforts(), applied.torque)


# -- arm_sim in pliant mode ---------------------------------------------------------------------


def reference_message(model, theta, omega, stamp):
    msg = JointState(name=list(reversed(model.joint_names)))   # by name, any order
    msg.header.stamp = seconds_to_time(stamp)
    msg.position = [float(x) for x in reversed(theta)]
    msg.velocity = [float(x) for x in reversed(omega)]
    return msg


def test_node_parameters_for_pliant_mode(ros_context):
    sim = ArmSimNode(context=ros_context, parameter_overrides=[
        Parameter('control_mode', value='pliant'), Parameter('stiffness', value=300)])
    try:
        assert sim.control_mode == 'pliant'
        assert np.all(sim.drive.stiffness == 300.0)        # an integer is taken
        good = [Parameter('stiffness', value=[100.0, 100.0, 80.0, 80.0, 20.0, 10.0, 5.0]),
                Parameter('damping_gain', value=15.0), Parameter('test_solver_iterations',
                                                                 value=30),
                Parameter('offset_source', value='inverse_dynamics'),
                Parameter('test_warm_start', value=False),
                Parameter('control_mode', value='velocity')]
        assert all(r.successful for r in sim.set_parameters(good))
        for bad in [Parameter('stiffness', value=[1.0, 2.0]),
                    Parameter('stiffness', value=-5.0), Parameter('damping_gain', value='x'),
                    Parameter('damping_gain', value=[1.0] * 6 + [math.inf]),
                    Parameter('control_mode', value='torque'),
                    Parameter('offset_source', value='guess')]:
            result = sim.set_parameters([bad])[0]
            assert not result.successful and result.reason, bad.name
        sim.step()                                          # the changes apply between steps
        assert sim.control_mode == 'velocity'
        assert sim.drive.stiffness.tolist() == [100.0, 100.0, 80.0, 80.0, 20.0, 10.0, 5.0]
        assert np.all(sim.drive.damping == 15.0) and sim.drive.test_iterations == 30
        assert sim.drive.offset_source == 'inverse_dynamics' and not sim.drive.warm_start
    finally:
        sim.shutdown()
        sim.destroy_node()


def test_node_follows_a_reference_then_holds_when_it_goes_stale(ros_context, executor):
    import rclpy
    sim = ArmSimNode(context=ros_context, parameter_overrides=[
        Parameter('control_mode', value='pliant'), Parameter('real_time_factor', value=0.0),
        Parameter('stiffness', value=500.0), Parameter('damping_gain', value=50.0)])
    probe = rclpy.create_node('probe', context=ros_context)
    executor.add_node(sim)
    executor.add_node(probe)
    publisher = probe.create_publisher(JointState, '/ik_controller/joint_reference', 10)
    spin_until(executor, lambda: publisher.get_subscription_count() > 0)
    model = sim.model
    q0 = sim.sim.joint_positions()
    target = q0 + np.array([0.05, -0.05, 0.05, 0.05, 0.0, 0.0, 0.1])
    publisher.publish(reference_message(model, target, np.zeros(7), 1.0))
    spin_until(executor, lambda: sim._following)
    spin_until(executor, lambda: not sim._following, timeout_s=5.0)   # command_timeout: 0.1 s
    steps = sim.sim.steps
    spin_until(executor, lambda: sim.sim.steps > steps + 2000)
    # It went to the reference and holds there, still and pliant.
    np.testing.assert_allclose(sim.sim.joint_positions(), target, atol=1e-4)
    assert np.abs(sim.sim.joint_velocities()).max() < 1e-3
    assert np.all(np.abs(sim.sim.joint_efforts()) <= model.limits.effort)
    # A reference far from the arm (a controller that missed a reset) is not followed.
    publisher.publish(reference_message(model, q0 + 1.0, np.zeros(7), 2.0))
    steps = sim.sim.steps
    spin_until(executor, lambda: sim.sim.steps > steps + 200)
    assert not sim._following
    np.testing.assert_allclose(sim.sim.joint_positions(), target, atol=1e-4)


def test_lockstep_over_ros_switching_modes_and_resetting(ros_context, executor):
    """The real controller and arm_sim in lock-step: modes switch while the hand circles.

    One physics step per controller tick whatever the mode (the command and the reference of
    a tick never make two steps); torques stay within the effort limits; the hand tracks.
    """
    import rclpy
    sim = ArmSimNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('stiffness', value=200.0),
        Parameter('damping_gain', value=30.0)])
    controller = IKControllerNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True)])
    probe = rclpy.create_node('probe', context=ros_context)
    for node in (sim, controller, probe):
        executor.add_node(node)
    efforts, commands = [], [0]
    probe.create_subscription(JointState, '/joint_states',
                              lambda m: efforts.append(np.array(m.effort)), 1000)
    probe.create_subscription(Float64MultiArray, '/forward_velocity_controller/commands',
                              lambda m: commands.__setitem__(0, commands[0] + 1), 1000)
    publisher = probe.create_publisher(MultiDOFJointTrajectory, '/ik_controller/trajectory',
                                       10)
    spin_until(executor, lambda: controller.controller.seeded and sim.sim.time > 0.0)
    spin_until(executor, lambda: publisher.get_subscription_count() > 0)
    start = controller.controller.hand_state_now(0.0).position
    times, positions, velocities = paths.circle(start, radius=0.08, speed=0.2, ramp=0.3)
    publisher.publish(trajectory_message(times, positions, velocities))
    spin_until(executor, lambda: controller.state == 'tracking')
    counted = (sim.sim.steps, commands[0])
    pliant_steps = sim.pliant_steps
    errors = []
    for mode in ('pliant', 'velocity', 'pliant'):
        sim.set_parameters([Parameter('control_mode', value=mode)])
        begin = sim.sim.time
        spin_until(executor, lambda: sim.sim.time >= begin + 0.3, timeout_s=60.0)
        assert sim.control_mode == mode
        errors.append(controller.last_result.tracking_error)
    assert sim.pliant_steps - pliant_steps > 400
    # Exactly one step per controller tick (each tick sends one command).
    spin_until(executor, lambda: commands[0] - counted[1] >= sim.sim.steps - counted[0])
    assert sim.sim.steps - counted[0] == commands[0] - counted[1]
    assert max(errors) < 1e-3, errors
    # Reset in pliant mode: it holds the reset pose until the controller follows.
    client = probe.create_client(Trigger, '/arm_sim/reset')
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    spin_until(executor, future.done)
    assert future.result().success
    spin_until(executor, lambda: sim.sim.time > 0.2, timeout_s=30.0)
    np.testing.assert_allclose(sim.sim.joint_positions(), sim.sim.initial_positions,
                               atol=2e-3)
    spin_until(executor, lambda: len(efforts) > 10)
    assert np.all(np.abs(np.array(efforts)) <= sim.model.limits.effort + 1e-9)
