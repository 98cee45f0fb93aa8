"""Tests of sim.arm_simulation: the PyBullet arm against Pinocchio and the note's claims.

No ROS is needed. Every test builds its own simulations (each has its own physics client) and
is deterministic: random configurations come from seeded generators.
"""
import math
import os
import tempfile

import numpy as np
import pinocchio as pin
import pytest

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import RobotModel
from trajectory_ik.core import RobotModelError
from trajectory_ik.core import SimulationError
from trajectory_ik.core.resources import resolve_uri
from trajectory_ik.core.rotations import rotation_from_quaternion
from trajectory_ik.sim import ArmSimulation

ARMS = ('arm7', 'planar2', 'planar3')
# Two arm7 poses: at the first, 50 iterations of PyBullet's iterative solver converge to 1e-11;
# at the second (arm7's ready pose when this was written) they leave errors of 2e-3 rad/s.
EASY_POSE = (0.0, 0.5, 0.0, -1.5, 0.0, 1.0, 0.0)
HARD_POSE = (0.0, 0.6, 0.0, 1.5, 0.0, 0.9, 0.0)
# PyBullet reports link poses in single precision: about 1e-7 m and 1e-7 rad.
POSE_TOLERANCE = 1e-6


def load(arm, **kwargs):
    """Load the RobotModel of a bundled arm."""
    return RobotModel.from_file(bundled.urdf_path(arm), **kwargs)


def rotation_angle(quaternion_xyzw, rotation):
    """Angle [rad] of the rotation between a quaternion (x, y, z, w) and a rotation matrix."""
    x, y, z, w = quaternion_xyzw
    measured = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
    cosine = (np.trace(measured.T @ rotation) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, cosine)))


def random_configurations(model, count, seed):
    """``count`` configurations drawn uniformly inside the joint limits (±π where unlimited)."""
    rng = np.random.default_rng(seed)
    lower = np.where(np.isfinite(model.limits.lower), model.limits.lower, -math.pi)
    upper = np.where(np.isfinite(model.limits.upper), model.limits.upper, math.pi)
    return [rng.uniform(lower, upper) for _ in range(count)]


def chain_links(model, sim):
    """Links that both Pinocchio and PyBullet know (for the bundled arms: all of them)."""
    links = [name for name in sim.link_names if model.model.existFrame(name)]
    assert model.tip_frame in links and model.base_frame in links
    return links


def assert_poses_agree(model, sim, q):
    """Pinocchio's frame poses at ``q`` equal PyBullet's link poses, for every link."""
    for link in chain_links(model, sim):
        expected = model.frame_pose(q, link)
        position, quaternion = sim.link_pose(link)
        assert np.linalg.norm(position - expected.translation) < POSE_TOLERANCE, link
        assert abs(np.linalg.norm(quaternion) - 1.0) < POSE_TOLERANCE, link
        assert rotation_angle(quaternion, expected.rotation) < POSE_TOLERANCE, link


def gravity_torques(model, q, gravity=(0.0, 0.0, -9.81)):
    """Joint torques [N·m] that hold the arm still at ``q`` (RNEA with v = a = 0)."""
    zeros = np.zeros(model.dof)
    return model.inverse_dynamics(q, zeros, zeros, gravity)


def frame_jacobian(model, q, link):
    """6×n Jacobian of ``link``'s frame origin (LOCAL_WORLD_ALIGNED) for a full-chain model."""
    assert model.model.names[1:].tolist() == model.joint_names  # command order = chain order
    frame = model.model.getFrameId(link)
    return pin.computeFrameJacobian(model.model, model.data, q, frame,
                                    pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)


# -- kinematics: PyBullet agrees with Pinocchio --------------------------------------------------


@pytest.mark.parametrize('arm', ARMS)
def test_link_poses_match_pinocchio_at_random_configurations(arm):
    model = load(arm)
    with ArmSimulation(model) as sim:
        for q in random_configurations(model, 5, seed=len(arm)):
            sim.reset(positions=q)
            np.testing.assert_allclose(sim.joint_positions(), q, atol=1e-12)
            assert_poses_agree(model, sim, q)
            position, quaternion = sim.tip_pose()
            expected = model.forward_kinematics(q)
            assert np.linalg.norm(position - expected.translation) < POSE_TOLERANCE
            assert rotation_angle(quaternion, expected.rotation) < POSE_TOLERANCE


@pytest.mark.parametrize('arm', ARMS)
def test_link_poses_match_pinocchio_after_moving(arm):
    """After physics steps the poses still match FK at the measured positions."""
    model = load(arm)
    rng = np.random.default_rng(7)
    with ArmSimulation(model) as sim:
        for _ in range(5):
            command = rng.uniform(-0.5, 0.5, model.dof)
            for _ in range(20):
                sim.step(command)
        q = sim.joint_positions()
        assert np.abs(q - sim.initial_positions).max() > 1e-3  # it did move
        assert_poses_agree(model, sim, q)


def test_non_root_base_frame_expresses_poses_in_that_link():
    model = load('arm7', base_frame='link_2')
    assert model.joint_names == ['joint_a3', 'joint_a4', 'joint_a5', 'joint_a6', 'joint_a7']
    with ArmSimulation(model) as sim:
        base_position, base_quaternion = sim.link_pose('link_2')
        np.testing.assert_allclose(base_position, 0.0, atol=1e-12)
        assert rotation_angle(base_quaternion, np.eye(3)) < 1e-12
        for q in random_configurations(model, 4, seed=3):
            sim.reset(positions=q)
            assert_poses_agree(model, sim, q)


def test_uncontrolled_chain_joint_is_held_at_zero_as_the_model_assumes():
    joints = ['joint_a1', 'joint_a2', 'joint_a3', 'joint_a5', 'joint_a6', 'joint_a7']
    model = load('arm7', joints=joints)
    q = np.array([0.3, 0.6, -0.2, 0.4, 1.1, 0.1])
    with ArmSimulation(model, initial_positions=q) as sim:
        for _ in range(200):
            sim.step(np.full(6, 0.2))
        moved = sim.joint_positions()
        assert np.abs(moved - q).max() > 0.03
        assert_poses_agree(model, sim, moved)  # joint_a4 must still be at 0


def test_held_positions_are_held_and_checked():
    model = load('arm7', joints=['joint_a1', 'joint_a2', 'joint_a3', 'joint_a5', 'joint_a6',
                                 'joint_a7'])
    upper = load('arm7').limits.upper[3]   # joint_a4's, the held joint
    with ArmSimulation(model, held_positions={'joint_a4': 0.5}) as sim:
        assert sim.held_positions == {'joint_a4': 0.5}
        for _ in range(50):
            sim.step(np.full(6, 0.2))
        names, q, _, _ = sim.robot_joint_state()
        assert q[names.index('joint_a4')] == pytest.approx(0.5, abs=1e-6)
    for held, message in [({'joint_a1': 0.0}, r"\['joint_a1'\], which are not held joints"),
                          ({'joint_a4': math.nan}, 'must be finite, but is not for joint_a4'),
                          ({'joint_a4': upper + 0.1}, "puts joint 'joint_a4' at .*, outside its "
                                                      'limits')]:
        with pytest.raises(SimulationError, match=message):
            ArmSimulation(model, held_positions=held)


def test_a_held_joint_with_reversed_limits_is_held_as_pybullet_reads_it():
    # A description may give a joint nothing controls a lower limit above its upper: PyBullet
    # reads that as unlimited, and so does the simulator, rather than refuse the robot.
    with open(bundled.urdf_path('arm7')) as handle:
        urdf = handle.read()
    given = '<limit lower="-2.0944" upper="2.0944" velocity="2.27" effort="176"/>'
    assert urdf.count(given) == 1   # joint_a4's
    urdf = urdf.replace(given, '<limit lower="1" upper="-1" velocity="2.27" effort="176"/>')
    model = RobotModel(urdf, joints=['joint_a1', 'joint_a2', 'joint_a3', 'joint_a5',
                                     'joint_a6', 'joint_a7'])
    with ArmSimulation(model, held_positions={'joint_a4': 2.5}) as sim:
        for _ in range(50):
            sim.step(np.full(6, 0.2))
        names, q, _, _ = sim.robot_joint_state()
        assert q[names.index('joint_a4')] == pytest.approx(2.5, abs=1e-6)
    with pytest.raises(RobotModelError, match="joint 'joint_a4' has lower limit 1.0 above"):
        RobotModel(urdf)   # controlled, it is refused


# -- footnote *1: semi-implicit integration -------------------------------------------------------


def smooth_commands(count, time_step, seed):
    """Small, varying joint velocity commands [rad/s] for arm7 (the motors never saturate)."""
    rng = np.random.default_rng(seed)
    amplitude = rng.uniform(-0.05, 0.05, 7)
    return [amplitude * math.cos(3.0 * n * time_step) + 0.01 * rng.standard_normal(7)
            for n in range(count)]


@pytest.mark.parametrize('time_step', [0.001, 0.004])
@pytest.mark.parametrize('solver, pose', [('iterative', EASY_POSE), ('direct', HARD_POSE)])
def test_one_step_moves_exactly_time_step_times_command_against_gravity(time_step, solver, pose):
    """q_{n+1} = q_n + Δt·ω when the motor is strong enough, even on the first step from rest."""
    model = load('arm7')
    with ArmSimulation(model, time_step=time_step, solver=solver, initial_positions=pose) as sim:
        assert np.all(sim.joint_velocities() == 0.0)
        for omega in smooth_commands(100, time_step, seed=11):
            q_n = sim.joint_positions()
            sim.step(omega)
            q_next, v_next, efforts = sim.joint_state()
            # The premise: the motors were not saturated (else a smaller step is physics).
            assert np.all(np.abs(efforts) < model.limits.effort)
            np.testing.assert_allclose(q_next, q_n + time_step * omega, rtol=0, atol=1e-12)
            np.testing.assert_allclose(v_next, omega, rtol=0, atol=1e-9)
        assert sim.steps == 100
        assert sim.time == pytest.approx(100 * time_step, abs=1e-12)


def test_direct_solver_is_exact_where_50_iterations_are_not():
    """The integrator is semi-implicit whatever the solver; only the velocities differ."""
    model = load('arm7')
    worst = {}
    for solver, iterations in [('iterative', 50), ('iterative', 1000), ('direct', 50)]:
        with ArmSimulation(model, solver=solver, solver_iterations=iterations,
                           initial_positions=HARD_POSE) as sim:
            assert sim.solver == solver
            errors = []
            for omega in smooth_commands(100, sim.time_step, seed=11):
                q_n = sim.joint_positions()
                sim.step(omega)
                q_next, v_next, _ = sim.joint_state()
                # Semi-implicit Euler, q_{n+1} = q_n + Δt·v_{n+1}, always.
                np.testing.assert_allclose(q_next, q_n + sim.time_step * v_next, atol=1e-15)
                errors.append(np.abs(v_next - omega).max())
            worst[solver, iterations] = max(errors)
    assert worst['iterative', 50] > 1e-4
    assert worst['iterative', 1000] < 1e-9
    assert worst['direct', 50] < 1e-12


# -- holding, limits, reset -----------------------------------------------------------------------


@pytest.mark.parametrize('arm', ARMS)
def test_no_command_holds_the_arm_still_with_gravity_torques(arm):
    """step() holds against gravity; the motor torques are Pinocchio's gravity torques.

    The torque check also catches wrong masses (PyBullet gives a link without <inertial>
    1 kg, which would add newton-metres here).
    """
    model = load(arm)
    with ArmSimulation(model) as sim:
        q0 = sim.joint_positions()
        for _ in range(1000):  # 1 s
            sim.step()
        assert np.abs(sim.joint_positions() - q0).max() < 1e-4
        assert np.abs(sim.joint_velocities()).max() < 1e-4
        gravity = gravity_torques(model, q0)
        assert np.abs(gravity).max() > 1.0  # the arm really is loaded
        np.testing.assert_allclose(sim.joint_efforts(), gravity, rtol=0, atol=1e-3)


@pytest.mark.parametrize('solver', ['iterative', 'direct'])
def test_set_gravity_changes_the_holding_torques(solver):
    model = load('planar2')
    with ArmSimulation(model, solver=solver) as sim:
        q = sim.initial_positions
        for gravity in [(0.0, 0.0, 0.0), (0.0, 0.0, -2.0 * 9.81), (9.81, 0.0, 0.0)]:
            sim.set_gravity(gravity)
            np.testing.assert_array_equal(sim.gravity, gravity)
            sim.step()
            np.testing.assert_allclose(sim.joint_efforts(), gravity_torques(model, q, gravity),
                                       rtol=0, atol=1e-6)
        with pytest.raises(SimulationError, match='gravity must be three finite numbers'):
            sim.set_gravity([0.0, math.inf, 0.0])


def test_solver_iterations_decide_how_still_the_arm_is_held():
    """The servos alone hold the arm as exactly as the solver iterations allow.

    With gravity compensation (the default) they have nothing left to find, even with 5.
    """
    model = load('planar3')
    drift = {}
    for iterations in (5, 50):
        for compensated in (False, True):
            with ArmSimulation(model, solver_iterations=iterations,
                               gravity_compensation=compensated) as sim:
                assert sim.solver_iterations == iterations
                for _ in range(500):
                    sim.step()
                drift[iterations, compensated] = np.abs(sim.joint_positions()
                                                        - sim.initial_positions).max()
    assert drift[5, False] > 100 * drift[50, False]
    assert drift[5, True] < drift[5, False] / 100 and drift[5, True] < 1e-6, drift
    drift[50] = drift[50, False]
    with ArmSimulation(model, solver_iterations=5, gravity_compensation=False) as sim:
        sim.set_solver_iterations(50)
        assert sim.solver_iterations == 50
        for _ in range(500):
            sim.step()
        assert np.abs(sim.joint_positions() - sim.initial_positions).max() == pytest.approx(
            drift[50], abs=1e-12)
        for bad in (0, -3, 2.5, True, 'many'):
            with pytest.raises(SimulationError, match='solver_iterations'):
                sim.set_solver_iterations(bad)


@pytest.mark.parametrize('solver, steps, tolerance', [('iterative', 150, 1e-6),
                                                      ('direct', 300, 1e-9)])
def test_commands_above_the_velocity_limit_are_clipped_to_it(solver, steps, tolerance):
    model = load('arm7')
    limit = model.limits.velocity
    with ArmSimulation(model, solver=solver, initial_positions=EASY_POSE) as sim:
        # Run toward the middle of the ranges, ten times faster than allowed. (After 0.15 s
        # the arm nears poses where 50 iterations leave velocity errors of ~1e-4 rad/s: the
        # iterative solver's accuracy, not clipping.)
        direction = np.where(sim.initial_positions > 0.0, -1.0, 1.0)
        for _ in range(steps):
            sim.step(10.0 * limit * direction)
            assert np.all(np.abs(sim.joint_velocities()) <= limit + tolerance)
        np.testing.assert_allclose(sim.joint_velocities(), limit * direction, rtol=0,
                                   atol=tolerance)


def test_urdf_velocity_limits_not_pybullets_100_rad_per_s_clamp_decide():
    xml = bundled_xml('planar2').replace('type="revolute"', 'type="continuous"')
    xml = xml.replace('velocity="3.0" effort="60"', 'velocity="500" effort="5000"')
    model = RobotModel(xml)
    assert np.all(model.limits.velocity == 500.0)
    with ArmSimulation(model, initial_positions=[0.0, 0.0]) as sim:
        for _ in range(100):
            sim.step([150.0, 0.0])
        assert sim.joint_velocities()[0] == pytest.approx(150.0, abs=1e-6)


@pytest.mark.parametrize('compensated', [False, True])
def test_joint_limits_are_held_by_pybullets_limit_constraint(compensated):
    """Documented behaviour: driven into a limit, a joint stops there (the servo saturates).

    Without gravity compensation the servo pushes with the whole effort limit; with it, the
    gravity torque plus a servo of what is left of the effort: never more than the limit.
    """
    model = load('arm7')
    with ArmSimulation(model, initial_positions=EASY_POSE,
                       gravity_compensation=compensated) as sim:
        for _ in range(1000):  # joint_a4 from -1.5 toward its lower limit -2.0944 at -1 rad/s
            sim.step([0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
        assert sim.joint_positions()[3] == pytest.approx(model.limits.lower[3], abs=1e-4)
        limit = model.limits.effort[3]
        gravity = gravity_torques(model, sim.joint_positions())[3]
        expected = -limit if not compensated else gravity - (limit - abs(gravity))
        assert abs(gravity) > 1.0          # (the compensation is not nothing)
        assert sim.joint_efforts()[3] == pytest.approx(expected)
        assert abs(sim.joint_efforts()[3]) <= limit


def test_reset_restores_positions_velocities_time_and_efforts():
    model = load('arm7')
    with ArmSimulation(model, time_step=0.004) as sim:
        assert sim.time == 0.0 and sim.steps == 0
        np.testing.assert_array_equal(sim.joint_positions(), bundled.ready_pose('arm7', 7))
        for _ in range(10):
            sim.step(np.full(7, 0.5))
        assert sim.steps == 10 and sim.time == pytest.approx(0.04)
        assert np.abs(sim.joint_velocities()).min() > 0.1
        sim.reset()
        np.testing.assert_array_equal(sim.joint_positions(), sim.initial_positions)
        np.testing.assert_array_equal(sim.joint_velocities(), np.zeros(7))
        np.testing.assert_array_equal(sim.joint_efforts(), np.zeros(7))
        assert sim.time == 0.0 and sim.steps == 0
        q = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7])
        sim.reset(positions=q)
        np.testing.assert_array_equal(sim.joint_positions(), q)
        assert_poses_agree(model, sim, q)
        with pytest.raises(SimulationError, match='outside its limits'):
            sim.reset(positions=[0.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        np.testing.assert_array_equal(sim.joint_positions(), q)  # unchanged


def test_default_initial_positions():
    with ArmSimulation(load('planar3')) as sim:  # bundled: its ready pose
        np.testing.assert_array_equal(sim.joint_positions(), bundled.ready_pose('planar3', 3))
    model = load('arm7', base_frame='link_2')  # not a bundled joint set: middle of the ranges
    assert bundled.ready_pose(model.robot_name, model.dof) is None
    with ArmSimulation(model) as sim:
        np.testing.assert_array_equal(sim.joint_positions(), model.middle_of_range())


# -- external wrench: the motor torques change by -Jᵀ w ------------------------------------------


@pytest.mark.parametrize('link', ['tool0', 'link_4'])
@pytest.mark.parametrize('solver, pose', [('iterative', EASY_POSE), ('direct', HARD_POSE)])
def test_external_wrench_changes_the_holding_torques_by_jacobian_transpose(link, solver, pose):
    model = load('arm7')
    force = np.array([10.0, -5.0, 20.0])
    torque = np.array([1.0, 2.0, -1.0])
    with ArmSimulation(model, solver=solver, initial_positions=pose) as sim:
        q = sim.initial_positions
        held = gravity_torques(model, q)
        expected = held - frame_jacobian(model, q, link).T @ np.concatenate([force, torque])
        assert np.abs(expected - held).max() > 1.0
        sim.set_external_wrench(link, force, torque)
        for _ in range(20):  # applied at every step, not only the first
            sim.step()
            np.testing.assert_allclose(sim.joint_efforts(), expected, rtol=0, atol=1e-5)
        assert np.abs(sim.joint_positions() - q).max() < 1e-9  # still held
        sim.set_external_wrench(link, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])  # zeros clear it
        for _ in range(3):
            sim.step()
        np.testing.assert_allclose(sim.joint_efforts(), held, rtol=0, atol=1e-5)


def test_external_wrench_on_the_tip_matches_the_tip_jacobian_and_survives_reset():
    model = load('planar2')
    force = np.array([0.0, 0.0, -15.0])  # 1.5 kg hanging from the tool
    with ArmSimulation(model) as sim:
        sim.set_external_wrench('tool', force, [0.0, 0.0, 0.0])
        sim.step(np.array([0.3, -0.3]))
        sim.reset()
        sim.step()
        q = sim.initial_positions
        expected = gravity_torques(model, q) - model.jacobian(q)[:3].T @ force
        np.testing.assert_allclose(sim.joint_efforts(), expected, rtol=0, atol=1e-4)
        sim.clear_external_wrenches()
        sim.step()
        np.testing.assert_allclose(sim.joint_efforts(), gravity_torques(model, q), atol=1e-4)


def test_external_wrench_validation():
    with ArmSimulation(load('planar2')) as sim:
        with pytest.raises(SimulationError, match='no such link'):
            sim.set_external_wrench('hand', [1.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        with pytest.raises(SimulationError, match='three finite numbers'):
            sim.set_external_wrench('tool', [1.0, 0.0], [0.0, 0.0, 0.0])
        with pytest.raises(SimulationError, match='three finite numbers'):
            sim.set_external_wrench('tool', [1.0, 0.0, 0.0], [0.0, math.nan, 0.0])


# -- invalid input --------------------------------------------------------------------------------


def test_invalid_velocity_commands_raise_and_do_not_step():
    with ArmSimulation(load('arm7')) as sim:
        for bad, message in [(np.zeros(6), 'has 6 values but the arm has 7'),
                             (np.zeros(8), 'has 8 values'),
                             ([0.0] * 6 + [math.nan], 'non-finite'),
                             ([0.0] * 6 + [math.inf], 'non-finite'),
                             ('fast', 'list of numbers')]:
            with pytest.raises(SimulationError, match=message):
                sim.step(bad)
        assert sim.steps == 0
        np.testing.assert_array_equal(sim.joint_positions(), sim.initial_positions)


@pytest.mark.parametrize('options, message', [
    (dict(initial_positions=[0.0, 0.0]), 'initial_positions has 2 values but the arm has 7'),
    (dict(initial_positions=[0.0] * 6 + [math.nan]), 'finite, but is not for joint_a7'),
    (dict(initial_positions=[0.0, 2.5, 0, 0, 0, 0, 0]),
     r"puts joint 'joint_a2' at 2\.5, outside its limits \[-2\.0944, 2\.0944\]"),
    (dict(initial_positions='zero'), 'list of numbers'),
    (dict(time_step=0.0), 'time_step must be a finite number > 0'),
    (dict(time_step=math.nan), 'time_step'),
    (dict(gravity=(0.0, -9.81)), 'gravity must be three finite numbers'),
    (dict(solver_iterations=0), 'solver_iterations must be an integer >= 1'),
    (dict(solver='exact'), 'solver must be one of iterative, direct'),
])
def test_invalid_options_raise_one_clear_sentence(options, message):
    with pytest.raises(SimulationError, match=message):
        ArmSimulation(load('arm7'), **options)


def test_unknown_link_raises():
    with ArmSimulation(load('planar2')) as sim:
        with pytest.raises(SimulationError, match="no link 'hand'"):
            sim.link_pose('hand')


# -- clients, files and lifetime ------------------------------------------------------------------


def test_simulations_are_independent_physics_clients():
    model = load('planar2')
    with ArmSimulation(model) as first, ArmSimulation(model, gravity=(0.0, 0.0, 0.0)) as second:
        assert first.client != second.client
        for _ in range(100):
            first.step([1.0, 1.0])
        np.testing.assert_array_equal(second.joint_positions(), second.initial_positions)
        second.step()
        np.testing.assert_allclose(second.joint_efforts(), 0.0, atol=1e-9)  # its own gravity
        assert np.abs(first.joint_positions() - first.initial_positions).min() > 0.09


def test_close_is_idempotent_and_removes_the_temporary_urdf(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, 'tempdir', str(tmp_path))
    with ArmSimulation(load('planar2')) as sim:
        assert len(list(tmp_path.glob('*.urdf'))) == 1
        assert not sim.closed
    assert sim.closed
    assert list(tmp_path.glob('*.urdf')) == []
    sim.close()
    with pytest.raises(SimulationError, match='closed'):
        sim.step()
    with pytest.raises(SimulationError, match='closed'):
        sim.joint_positions()


# -- package:// and relative mesh filenames -------------------------------------------------------

TETRAHEDRON_STL = """solid tetrahedron
facet normal 0 0 -1
 outer loop
  vertex 0 0 0
  vertex 0 0.05 0
  vertex 0.05 0 0
 endloop
endfacet
facet normal 0 -1 0
 outer loop
  vertex 0 0 0
  vertex 0.05 0 0
  vertex 0 0 0.05
 endloop
endfacet
facet normal -1 0 0
 outer loop
  vertex 0 0 0
  vertex 0 0 0.05
  vertex 0 0.05 0
 endloop
endfacet
facet normal 0.577 0.577 0.577
 outer loop
  vertex 0.05 0 0
  vertex 0 0.05 0
  vertex 0 0 0.05
 endloop
endfacet
endsolid tetrahedron
"""


def bundled_xml(arm):
    """Read the text of a bundled URDF."""
    with open(bundled.urdf_path(arm), encoding='utf-8') as handle:
        return handle.read()


def fake_ament_prefix(root, package):
    """Make an install prefix the ament index knows, with one mesh in the package's share."""
    marker = root / 'share' / 'ament_index' / 'resource_index' / 'packages'
    marker.mkdir(parents=True)
    (marker / package).write_text('')
    meshes = root / 'share' / package / 'meshes'
    meshes.mkdir(parents=True)
    (meshes / 'tip.stl').write_text(TETRAHEDRON_STL)
    return meshes / 'tip.stl'


def with_mesh(xml, filename):
    """planar2 with a mesh as the tool link's visual and collision geometry."""
    geometry = f'<geometry><mesh filename="{filename}" scale="1 1 1"/></geometry>'
    tool = f'<link name="tool"><visual>{geometry}</visual><collision>{geometry}</collision></link>'
    return xml.replace('<link name="tool"/>', tool)


def test_resolve_uri_finds_package_relative_file_and_absolute_paths(tmp_path, monkeypatch):
    mesh = fake_ament_prefix(tmp_path / 'prefix', 'fake_arm_description')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'prefix'))
    directory = os.path.dirname(os.path.dirname(str(mesh)))
    assert resolve_uri('package://fake_arm_description/meshes/tip.stl') == str(mesh)
    assert resolve_uri('meshes/tip.stl', base_directory=directory) == str(mesh)
    assert resolve_uri(f'file://{mesh}') == str(mesh)
    assert resolve_uri(str(mesh), base_directory='/elsewhere') == str(mesh)
    with pytest.raises(RobotModelError, match="package 'no_such_package' is not in the ament"):
        resolve_uri('package://no_such_package/m.stl')
    with pytest.raises(SimulationError, match='file missing: meshes/none.stl'):
        resolve_uri('meshes/none.stl', base_directory=directory, error=SimulationError)


def test_loads_urdf_with_package_and_relative_meshes(tmp_path, monkeypatch):
    mesh = fake_ament_prefix(tmp_path / 'prefix', 'fake_arm_description')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'prefix'))
    for filename, directory in [('package://fake_arm_description/meshes/tip.stl', None),
                                ('meshes/tip.stl', str(mesh.parent.parent))]:
        model = RobotModel(with_mesh(bundled_xml('planar2'), filename))
        with ArmSimulation(model, urdf_directory=directory) as sim:
            sim.step()
            assert_poses_agree(model, sim, sim.joint_positions())
    broken = RobotModel(with_mesh(bundled_xml('planar2'), 'package://no_such_package/m.stl'))
    with pytest.raises(SimulationError, match='cannot resolve package://no_such_package'):
        ArmSimulation(broken)
    assert os.path.isfile(mesh)


# -- torque stepping, test steps, snapshots (what pliant tracking is built from) -----------------


def test_step_torque_applies_clipped_torques_and_velocity_mode_comes_back():
    model = load('arm7')
    with ArmSimulation(model, initial_positions=EASY_POSE) as sim:
        q0 = sim.initial_positions
        gravity = gravity_torques(model, q0)
        for _ in range(200):      # gravity compensation alone holds it (to the 1e-15s)
            applied = sim.step_torque(gravity)
        np.testing.assert_array_equal(applied, gravity)
        np.testing.assert_array_equal(sim.joint_efforts(), gravity)
        assert np.abs(sim.joint_positions() - q0).max() < 1e-9
        assert sim.steps == 200 and sim.time == pytest.approx(0.2)
        # Beyond the effort limits: clipped, and reported as applied.
        huge = np.full(7, 1e5)
        np.testing.assert_array_equal(sim.step_torque(huge), model.limits.effort)
        np.testing.assert_array_equal(sim.joint_state()[2], model.limits.effort)
        sim.reset()
        sim.step_torque(np.zeros(7))    # no torque: it falls
        assert np.abs(sim.joint_velocities()).max() > 1e-3
        sim.step()                      # velocity mode again: the motors hold it
        np.testing.assert_allclose(sim.joint_velocities(), 0.0, atol=1e-9)
        for bad, message in [(np.zeros(6), 'has 6 values'), ([math.nan] * 7, 'non-finite')]:
            with pytest.raises(SimulationError, match=message):
                sim.step_torque(bad)


def test_step_drive_is_a_velocity_step_that_keeps_the_clock():
    model = load('arm7')
    target = np.array([0.1, -0.1, 0.2, 0.0, -0.2, 0.1, 0.3])
    with ArmSimulation(model, initial_positions=EASY_POSE) as a, \
            ArmSimulation(model, initial_positions=EASY_POSE, gravity_compensation=False) as b:
        torques = a.step_drive(target)     # (a rigid drive: no gravity compensation)
        b.step(target)
        np.testing.assert_array_equal(torques, b.joint_efforts())
        np.testing.assert_array_equal(a.joint_positions(), b.joint_positions())
        assert a.steps == 0 and a.time == 0.0
        # With base torques (a warm start) the total is the same, up to the solver.
        a.reset()
        warm = a.step_drive(target, base_torques=torques + 0.5)
        np.testing.assert_allclose(warm, torques, atol=1e-6)
        with pytest.raises(SimulationError, match='drive velocity has 2 values'):
            a.step_drive([0.0, 0.0])


def test_movable_state_restores_another_simulation_exactly():
    joints = ['joint_a1', 'joint_a2', 'joint_a3', 'joint_a5', 'joint_a6', 'joint_a7']
    model = load('arm7', joints=joints)        # joint_a4 is held: part of the state too
    rng = np.random.default_rng(4)
    with ArmSimulation(model) as first, ArmSimulation(model) as second:
        assert first.held_joint_names == ['joint_a4']
        for _ in range(30):
            first.step(rng.uniform(-0.5, 0.5, 6))
        state = first.movable_state()
        assert len(state[0]) == len(state[1]) == 7
        second.set_movable_state(state)
        assert second.steps == 0
        for sim in (first, second):
            sim.step(np.full(6, 0.1))
        np.testing.assert_array_equal(first.joint_positions(), second.joint_positions())
        np.testing.assert_array_equal(first.joint_velocities(), second.joint_velocities())


def test_holding_torques_with_a_tilted_base_frame_are_the_whole_robots():
    """A base that is not the root: the holding torques are the chain's RNEA in its axes.

    Wrenches and gravity act in world axes; turned into the base frame's, RNEA and Jᵀ w of the
    chain give the torques that hold the arm.
    """
    # arm7 with its shoulder mounted tilted: link_2's axes are not the world's.
    xml = bundled_xml('arm7').replace('<origin xyz="0 0 0.2025" rpy="0 0 0"/>',
                                      '<origin xyz="0 0 0.2025" rpy="0.4 0.3 0"/>', 1)
    model = RobotModel(xml, base_frame='link_2')
    with ArmSimulation(model, solver='direct') as sim:
        assert sim.wrenches.active == {}
        force, torque = np.array([3.0, -4.0, -10.0]), np.array([1.0, 0.5, 0.0])
        sim.set_external_wrench('tool0', force, torque)
        q = sim.initial_positions
        sim.step()
        root_in_base = rotation_from_quaternion(sim.link_pose(sim.link_names[0])[1])
        base_force, base_torque = root_in_base @ force, root_in_base @ torque
        gravity = root_in_base @ sim.gravity
        assert not np.allclose(gravity, sim.gravity)   # link_2 is tilted
        expected = (model.inverse_dynamics(q, np.zeros(5), np.zeros(5), gravity)
                    - model.jacobian(q).T @ np.concatenate([base_force, base_torque]))
        np.testing.assert_allclose(sim.joint_efforts(), expected, atol=1e-5)
