"""Pliant tracking (the note's §7): soft joints, an offset from a test simulation, and arm_sim.

The pure part runs without ROS, in lock-step loops; the node tests spin arm_sim (and the real
ik_controller) in-process and talk to them through topics, services and parameters, in
lock-step. Every test is deterministic.
"""
import math

from geometry_msgs.msg import PoseStamped
import numpy as np
import pybullet as p
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from arm_sim_probe import efforts
from arm_sim_probe import positions
from arm_sim_probe import SimProbe
from lockstep_harness import run_lockstep
from lockstep_harness import run_lockstep_pliant
from pliant_variants import save_restore_offset
from pliant_variants import StudyDrive
from test_ros_closed_loop import trajectory_message
from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import RobotModel
from trajectory_ik.core import SimulationError
from trajectory_ik.core import TrackingController
from trajectory_ik.demo import example_paths as paths
from trajectory_ik.ros.conversions import vector_array
from trajectory_ik.ros.ik_controller import IKControllerNode
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import PliantDrive
from trajectory_ik.sim.pliant.reference import ReadDelay
from unsynchronised_harness import ClockModel
from unsynchronised_harness import run_unsynchronised
from unsynchronised_harness import WALL_START_S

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
        drive = StudyDrive(sim, **drive_options)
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
            slow = save_restore_offset(drive, target)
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
    alone = track_circle(arm7, dict(soft, offset=False))
    stiff = track_circle(arm7)
    assert alone.rms_error() > 0.05                     # the soft PD alone sags away
    assert pliant.rms_error() < alone.rms_error() / 10.0
    assert pliant.rms_error() < 2.0 * stiff.rms_error(), (pliant.rms_error(),
                                                          stiff.rms_error())
    assert np.ptp(pliant.actual[:, 1]) > 0.19 and np.ptp(pliant.actual[:, 2]) > 0.19
    # What the drive asked for, before the clip to the effort limits: it never needed to clip.
    assert np.all(np.abs(pliant.wanted) < arm7.limits.effort)
    np.testing.assert_array_equal(pliant.torques, pliant.wanted)


def real_time_rms(model, mode, seed, clocks=ClockModel()):
    """RMS hand error [m] of a 4 cm circle in 4 s on two unsynchronised jittery clocks."""
    with ArmSimulation(model) as sim:
        controller = TrackingController(model, DT)
        drive = PliantDrive(sim) if mode == 'pliant' else None
        started = []

        def send(t, q):
            if not started and t > WALL_START_S + 0.3:
                start = model.forward_kinematics(q).translation
                speed = 2 * math.pi * 0.02 / 3.5          # (the ramps take 0.5 s of it)
                times, positions, velocities = paths.circle(start, radius=0.02, speed=speed)
                controller.set_trajectory(t, times, positions, linear_velocities=velocities)
                started.append(t)
        errors = run_unsynchronised(controller, sim, 4.5, drive=drive, seed=seed, on_tick=send,
                                    clocks=clocks)
        if drive is not None:
            drive.close()
    moving = errors[300:]                                  # from the trajectory's start on
    assert moving.max() > 0.0
    return float(np.sqrt(np.mean(moving ** 2)))


def test_in_real_time_pliant_tracks_as_well_as_the_stiff_servos(arm7):
    """Both sides on their own jittery clocks, a stall now and then, messages in flight.

    The simulator evaluates the reference at each step's own time from the stamped samples
    (:mod:`trajectory_ik.sim.pliant.reference`); then the pliant hand is within 1.5× of the
    stiff servos' on the same circle, for the median of three seeded runs.
    """
    ratios = [real_time_rms(arm7, 'pliant', seed) / real_time_rms(arm7, 'stiff', seed)
              for seed in range(3)]
    assert np.median(ratios) < 1.5, ratios


def test_after_stalls_of_either_process_pliant_tracks_as_well_as_the_stiff_servos(arm7):
    """A busy machine: each timer now and then 60 ms late, the controller's or the simulator's.

    Soft joints alone would take the best part of a second to undo the jump between where the
    reference was extrapolated to and where it resumes (about 3 mm RMS here, 5× the stiff
    servos'); the target that re-joins it
    (:class:`trajectory_ik.sim.pliant.reference.RejoinFilter`) with the controller's own
    extrapolation keeps the pliant arm within the stiff servos' error.
    """
    busy = ClockModel(stall_probability=0.003, stall_s=0.06)
    for seed in (0, 1):
        stiff = real_time_rms(arm7, 'stiff', seed, busy)
        pliant = real_time_rms(arm7, 'pliant', seed, busy)
        assert pliant < 1.5 * stiff, (seed, pliant, stiff)


def test_at_any_phase_of_the_two_timers_pliant_tracks_as_the_stiff_servos(arm7):
    """The phase between the two timers does not matter.

    ROS timers keep their grids, so the phase between the controller's and the simulator's
    stays what it was at start, anywhere within a period, and with it the age of the state the
    controller reads. The follower measures that age
    (:class:`trajectory_ik.sim.pliant.reference.ReadDelay`) and
    leads the reference by it: the pliant hand is as good as the stiff servos at every phase
    (with a lead of one period instead, it was 2–4× worse at some).
    """
    for phase in (0.0001, 0.0005, 0.0007, 0.0009):
        clocks = ClockModel(phase_s=phase, stall_probability=0.0, latency_s=0.0001)
        stiff = real_time_rms(arm7, 'stiff', 0, clocks)
        pliant = real_time_rms(arm7, 'pliant', 0, clocks)
        assert pliant < 1.2 * stiff, (phase, pliant, stiff)


@pytest.mark.parametrize('phase, age', [(0.0002, 0.0012), (0.0006, 0.0006), (0.00095, 0.00095)])
def test_the_read_delay_is_when_the_controller_reads_the_state_a_step_makes(phase, age):
    """The age of the newest state the controller has at its tick.

    Two timers on 1 ms grids, the controller's ``phase`` after the simulator's; a step takes
    0.2 ms, a state 0.1 ms to the controller, a reference 0.5 ms back (its tick, then transport).
    At its tick the controller has the newest state that has arrived: at 0.2 ms the one of the
    step a period before (1.2 ms old), at 0.6 ms this one.
    """
    delay = ReadDelay(default=0.001)
    assert delay.lead == 0.001                     # one period until it knows better
    step_cost, period = 0.0002, 0.001
    for k in range(400):
        start = 1000.0 + k * period
        delay.stepped(start, start + step_cost)
        tick = start + phase
        delay.reference(tick + period)   # stamped for the next tick, arriving later
    assert delay.lead == pytest.approx(age, abs=2e-5)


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
        with pytest.raises(SimulationError, match='target positions has 6 values'):
            drive.step(np.zeros(6), np.zeros(7))
        with pytest.raises(SimulationError, match='target velocities has non-finite'):
            drive.step(np.zeros(7), [0.0] * 6 + [math.nan])
        assert sim.steps == 0
        drive.configure(stiffness=[100.0] * 7)
        applied = drive.step(sim.joint_positions(), np.zeros(7))
        assert sim.steps == 1
        np.testing.assert_array_equal(sim.joint_efforts(), applied.torque)


# -- arm_sim in pliant mode, through its topics, services and parameters -----------------------


def test_pliant_parameters_are_checked_read_back_and_switch_the_mode(ros_context):
    sim = SimProbe(ros_context, lockstep=True, stiffness=300)     # an integer is taken
    try:
        assert sim.get('stiffness', 'control_mode') == [300.0, 'velocity']
        assert sim.references.get_subscription_count() == 0   # velocity mode: not listening
        good = dict(stiffness=[100.0, 100.0, 80.0, 80.0, 20.0, 10.0, 5.0], damping_gain=15,
                    test_solver_iterations=30, offset_source='inverse_dynamics',
                    test_warm_start=False, control_mode='pliant')
        assert all(result.successful for result in sim.set(**good))
        assert sim.get(*good) == [good['stiffness'], 15.0, 30, 'inverse_dynamics', False,
                                  'pliant']
        for name, value, reason in [('stiffness', [1.0, 2.0], 'expected 7 values'),
                                    ('stiffness', -5.0, '≥ 0'),
                                    ('damping_gain', 'x', 'expected one number or a list'),
                                    ('damping_gain', [1.0] * 6 + [math.inf], 'finite'),
                                    ('offset_source', 'guess', 'expected one of')]:
            result, = sim.set(**{name: value})
            assert not result.successful and reason in result.reason, (name, result.reason)
        # The mode applies at the next step: then arm_sim listens to the joint reference.
        sim.exchange({'forward_velocity_controller': np.zeros(7)})
        sim.wait(lambda: sim.references.get_subscription_count() == 1, 'the reference heard')
    finally:
        sim.close()


def reference_steps(sim, names, targets, velocities):
    """Lock-step pliant: one reference per step, stamped for its end; the states after."""
    states = []
    for theta, omega in zip(targets, velocities):
        before = sim.stamp()
        sim.publish_reference(list(reversed(names)), theta[::-1], omega[::-1],   # by name
                              before + DT)
        sim.wait(lambda: sim.stamp() > before, 'the step on the reference')
        states.append(sim.states[-1])
    return states


def test_in_lockstep_the_arm_follows_its_reference_and_ignores_a_far_one(ros_context, arm7):
    sim = SimProbe(ros_context, lockstep=True, control_mode='pliant', stiffness=500.0,
                   damping_gain=50.0)
    try:
        names = arm7.joint_names
        q0 = positions(sim.states[-1], names)
        goal = q0 + np.array([0.05, -0.05, 0.05, 0.05, 0.0, 0.0, 0.1])
        s = np.linspace(0.0, 1.0, 500)[:, None]
        ramp = 3 * s ** 2 - 2 * s ** 3                      # a smooth move in 0.5 s
        targets = q0 + ramp * (goal - q0)
        speeds = np.gradient(targets, DT, axis=0)
        states = reference_steps(sim, names, targets, speeds)
        states += reference_steps(sim, names, [goal] * 300, [np.zeros(7)] * 300)   # hold
        errors = [np.abs(positions(state, names) - theta).max()
                  for state, theta in zip(states, list(targets) + [goal] * 300)]
        assert max(errors) < 2e-3, max(errors)            # it tracks as if stiff
        np.testing.assert_allclose(positions(states[-1], names), goal, atol=1e-5)
        # Never near the effort limits (a clipped torque would sit at the limit).
        assert np.all(np.abs([efforts(state, names) for state in states])
                      < 0.5 * arm7.limits.effort)
        # A reference far from the arm (a controller that missed a reset): a step, holding.
        far = reference_steps(sim, names, [q0 + 1.0] * 50, [np.zeros(7)] * 50)
        np.testing.assert_allclose(positions(far[-1], names), goal, atol=1e-5)
    finally:
        sim.close()


def test_lockstep_over_ros_switching_modes_and_resetting(ros_context):
    """The real controller and arm_sim in lock-step: modes switch while the hand circles.

    One physics step per controller tick whatever the mode (the command and the reference of
    a tick never make two steps); the torques stay far from the effort limits; the hand tracks.
    """
    controller = IKControllerNode(context=ros_context, parameter_overrides=[
        Parameter('lockstep', value=True)])
    sim = SimProbe(ros_context, lockstep=True, stiffness=200.0, damping_gain=30.0)
    sim.executor.add_node(controller)
    try:
        commands, errors, hands = [], [], []
        node = sim.probe
        node.create_subscription(Float64MultiArray, '/forward_velocity_controller/commands',
                                 lambda m: commands.append(m.data[0]), 10000)
        node.create_subscription(Float64, '/ik_controller/tracking_error',
                                 lambda m: errors.append(m.data), 10000)
        node.create_subscription(PoseStamped, '/ik_controller/current_pose',
                                 lambda m: hands.append(vector_array(m.pose.position)), 10000)
        trajectories = node.create_publisher(MultiDOFJointTrajectory,
                                             '/ik_controller/trajectory', 10)
        sim.wait(lambda: hands and trajectories.get_subscription_count(), 'the controller up')
        times, points, speeds = paths.circle(hands[-1], radius=0.08, speed=0.2, ramp=0.3)
        trajectories.publish(trajectory_message(times, points, speeds))
        sim.wait(lambda: sim.stamp() > 0.2, 'tracking')
        for mode in ('pliant', 'velocity', 'pliant'):
            assert sim.set(control_mode=mode)[0].successful
            begin, count = sim.stamp(), len(commands)
            sim.wait(lambda: sim.stamp() >= begin + 0.3, f'0.3 s in {mode} mode', 60.0)
            assert max(errors[-250:]) < 1e-3, (mode, max(errors[-250:]))
            # Exactly one step per controller tick (each tick sends one command).
            sim.wait(lambda: len(commands) - count >= round((sim.stamp() - begin) / DT),
                     'the commands counted')
            assert len(commands) - count == round((sim.stamp() - begin) / DT)
        assert np.ptp(np.array(hands)[:, 1]) > 0.05              # the hand did circle
        # Reset in pliant mode: it holds the reset pose until the controller follows.
        assert sim.reset().success
        sim.wait(lambda: 0.2 < sim.stamp() < 1.0, 'after the reset')
        np.testing.assert_allclose(positions(sim.states[-1], controller.model.joint_names),
                                   bundled.ready_pose('arm7', 7), atol=2e-3)
        assert np.all(np.abs([state.effort for state in sim.states[-500:]])
                      < 0.5 * controller.model.limits.effort)
    finally:
        sim.close()
        controller.destroy_node()
