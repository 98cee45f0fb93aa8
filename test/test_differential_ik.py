"""The IK step of §3–§6: damped inverse, weights, exact null-space pullback, limits.

Every property is checked on the step as production computes it (the compiled kernel, with the
reference form where it refuses) and, through the ``fast_path`` fixture, on the kernel's
plain-Python form as well; and the fast step is compared with the reference (SVD) form.
"""
import numpy as np
import pinocchio as pin
import pytest

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import DampingMode
from trajectory_ik.core import differential_ik
from trajectory_ik.core import IKSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import solve_step
from trajectory_ik.core import step_toward
from trajectory_ik.core.differential_ik import damping_in_use
from trajectory_ik.core.differential_ik import reference_step
from trajectory_ik.core.differential_ik import row_space_basis
from trajectory_ik.core.kernels import ik_step
from trajectory_ik.core.kernels import jit

RNG = np.random.default_rng(7)


@pytest.fixture(scope='module')
def arm7():
    return RobotModel.from_file(bundled.urdf_path('arm7'))


@pytest.fixture(params=['in use', 'plain python'])
def fast_path(request, monkeypatch):
    """Run a test on the kernels in use (AOT, JIT or Python) and on their plain-Python form."""
    if request.param == 'plain python':
        for name in ('solve_fast', 'solve_svd', 'solve_toward'):
            monkeypatch.setattr(ik_step, name, jit.python_form(getattr(ik_step, name)))
    return request.param


@pytest.fixture
def svd_calls(monkeypatch):
    """Count how often solve_step falls back to the reference form."""
    calls = []
    original = differential_ik.reference_step

    def counting(*args, **kwargs):
        calls.append(args)
        return original(*args, **kwargs)
    monkeypatch.setattr(differential_ik, 'reference_step', counting)
    return calls


def random_poses(model, count):
    lower = np.maximum(model.limits.lower, -2.5)
    upper = np.minimum(model.limits.upper, 2.5)
    return [RNG.uniform(lower, upper) for _ in range(count)]


@pytest.mark.parametrize('rows', [3, 6])
@pytest.mark.parametrize('epsilon', [0.0, 0.02, 0.5])
def test_svd_form_equals_mxm_solve_form(arm7, rows, epsilon):
    """The reference (SVD) form's J#, column by column, is Jᵀ(JJᵀ + λ²I)⁻¹."""
    for q in random_poses(arm7, 5):
        jacobian = arm7.jacobian(q)[:rows]
        expected = np.column_stack([reference_step(
            jacobian, delta_r, q, 0.001, IKSettings(epsilon=epsilon)).delta_theta
            for delta_r in np.eye(rows)])
        # Jᵀ (J Jᵀ + λ² I)⁻¹ by an m×m solve (λ > 0 where J loses rank; not at these poses).
        gram = jacobian @ jacobian.T + epsilon ** 2 * np.eye(rows)
        np.testing.assert_allclose(np.linalg.solve(gram, jacobian).T, expected, atol=1e-9)
        if epsilon > 0:  # and the closed form Jᵀ(JJᵀ + ε²I)⁻¹ written out
            gram = jacobian @ jacobian.T + epsilon ** 2 * np.eye(rows)
            closed = jacobian.T @ np.linalg.inv(gram)
            np.testing.assert_allclose(expected, closed, atol=1e-9)


@pytest.mark.usefixtures('fast_path')
@pytest.mark.parametrize('rows', [3, 6])
def test_undamped_step_is_exact_for_any_weights(arm7, rows):
    for q in random_poses(arm7, 5):
        jacobian = arm7.jacobian(q)[:rows]
        delta_r = RNG.normal(size=rows) * 1e-3
        weights = RNG.uniform(0.1, 10.0, size=arm7.dof)
        step = solve_step(jacobian, delta_r, q, 0.001,
                          IKSettings(epsilon=0.0, joint_weights=weights))
        np.testing.assert_allclose(jacobian @ step.delta_theta, delta_r, atol=1e-12)
        # ... and equals the weighted minimum-norm solution W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹Δr.
        w_inv = np.diag(1.0 / weights)
        expected = w_inv @ jacobian.T @ np.linalg.solve(jacobian @ w_inv @ jacobian.T, delta_r)
        np.testing.assert_allclose(step.delta_theta, expected, atol=1e-12)


@pytest.mark.usefixtures('fast_path')
def test_heavier_joint_moves_less(arm7):
    q = np.array(bundled.READY_POSES['arm7'])
    jacobian = arm7.jacobian(q)[:3]
    delta_r = np.array([1e-3, 0.5e-3, -1e-3])
    light = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.0)).delta_theta
    for joint in range(arm7.dof):
        weights = np.ones(arm7.dof)
        weights[joint] = 100.0
        heavy = solve_step(jacobian, delta_r, q, 0.001,
                           IKSettings(epsilon=0.0, joint_weights=weights)).delta_theta
        if abs(light[joint]) > 1e-9:
            assert abs(heavy[joint]) < 0.9 * abs(light[joint])
        np.testing.assert_allclose(jacobian @ heavy, delta_r, atol=1e-12)


@pytest.mark.usefixtures('fast_path')
@pytest.mark.parametrize('epsilon', [0.0, 0.02, 0.3])
def test_pullback_never_moves_the_hand(arm7, epsilon):
    """J·D·P̃ = 0 even with damping: the pullback term leaves the hand where it is."""
    for q in random_poses(arm7, 5):
        jacobian = arm7.jacobian(q)[:3]
        weights = RNG.uniform(0.5, 5.0, size=arm7.dof)
        rest = random_poses(arm7, 1)[0]
        without = solve_step(jacobian, np.zeros(3), q, 0.01,
                             IKSettings(epsilon=epsilon, joint_weights=weights))
        pulled = solve_step(jacobian, np.zeros(3), q, 0.01, IKSettings(
            epsilon=epsilon, joint_weights=weights, rest_pose=rest, pullback_gain=5.0))
        assert np.allclose(without.delta_theta, 0.0)
        assert np.linalg.norm(pulled.delta_theta) > 1e-4          # it does act (KDL #46)
        np.testing.assert_allclose(jacobian @ pulled.delta_theta, 0.0, atol=1e-12)
        _, s, vt = np.linalg.svd(jacobian)
        basis = row_space_basis(s, vt)   # the projector I − J⁺J of the pullback
        np.testing.assert_allclose(jacobian @ (np.eye(arm7.dof) - basis @ basis.T), 0.0,
                                   atol=1e-12)


@pytest.mark.usefixtures('fast_path')
def test_pullback_brings_redundant_arm_to_rest_pose_with_the_hand_still():
    model = RobotModel.from_file(bundled.urdf_path('planar3'))
    q = np.array(bundled.READY_POSES['planar3'])
    hand = model.forward_kinematics(q).translation.copy()
    rest = np.array([-0.2, 0.4, 1.2])
    settings = IKSettings(epsilon=0.0, rest_pose=rest, pullback_gain=20.0)
    distance0 = np.linalg.norm(q - rest)
    for _ in range(2000):
        jacobian = model.jacobian(q)[[0, 2]]          # the arm's plane: x and z
        delta_r = (hand - model.forward_kinematics(q).translation)[[0, 2]]
        q = q + solve_step(jacobian, delta_r, q, 0.001, settings).delta_theta
    np.testing.assert_allclose(model.forward_kinematics(q).translation, hand, atol=1e-9)
    # It cannot reach the rest pose exactly (the hand is held) but gets much closer.
    assert np.linalg.norm(q - rest) < 0.5 * distance0


@pytest.mark.usefixtures('fast_path')
def test_rank_deficient_jacobian_is_handled():
    """A planar arm's position Jacobian has a zero row: no NaN, exact in the plane."""
    model = RobotModel.from_file(bundled.urdf_path('planar2'))
    q = np.array(bundled.READY_POSES['planar2'])
    jacobian = model.jacobian(q)[:3]
    delta_r = np.array([1e-3, 5e-3, -1e-3])   # y cannot be reached
    step = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.0))
    assert np.all(np.isfinite(step.delta_theta))
    np.testing.assert_allclose((jacobian @ step.delta_theta)[[0, 2]], delta_r[[0, 2]],
                               atol=1e-12)


def test_damping_modes():
    s = np.array([0.8, 0.3, 0.05])
    assert damping_in_use(DampingMode.CONSTANT, 0.1, s, 0.01) == 0.1
    # Far from singular: no damping at all in the adaptive modes.
    assert damping_in_use(DampingMode.MANIPULABILITY, 0.1, s, 0.01) == 0.0
    assert damping_in_use(DampingMode.SINGULAR_VALUE, 0.1, s, 0.01) == 0.0
    # Near singular: it ramps in, up to ε at σ = 0.
    w = np.prod(s)
    assert damping_in_use(DampingMode.MANIPULABILITY, 0.1, s, 2 * w) == pytest.approx(0.05)
    assert damping_in_use(DampingMode.SINGULAR_VALUE, 0.1, s, 0.1) == pytest.approx(
        0.1 * np.sqrt(1 - 0.25))
    assert damping_in_use(DampingMode.SINGULAR_VALUE, 0.1, np.array([1.0, 0.0]), 0.1) == 0.1


@pytest.mark.usefixtures('fast_path')
def test_damping_bounds_the_step_at_a_singularity(arm7):
    q = np.zeros(arm7.dof)   # fully stretched upward: singular for position
    jacobian = arm7.jacobian(q)[:3]
    delta_r = np.array([0.0, 0.0, 1e-3])   # further up: impossible
    step = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.02))
    assert np.all(np.isfinite(step.delta_theta))
    assert np.linalg.norm(step.delta_theta) < 1e-2
    assert step.smallest_singular_value < 1e-9


@pytest.mark.usefixtures('fast_path')
def test_joint_locked_at_limit_and_others_compensate(arm7):
    q = np.array(bundled.READY_POSES['arm7'])
    jacobian = arm7.jacobian(q)[:3]
    delta_r = np.array([2e-3, 1e-3, -1e-3])
    free = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.0)).delta_theta
    joint = int(np.argmax(np.abs(free)))
    lower, upper = arm7.limits.lower.copy(), arm7.limits.upper.copy()
    # Put a limit just beyond the joint's position, in the direction it wants to go.
    if free[joint] > 0:
        upper[joint] = q[joint] + 0.1 * free[joint]
    else:
        lower[joint] = q[joint] + 0.1 * free[joint]
    step = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.0),
                      lower=lower, upper=upper)
    assert step.locked_joints == [joint]
    target = q + step.delta_theta
    assert lower[joint] - 1e-12 <= target[joint] <= upper[joint] + 1e-12
    np.testing.assert_allclose(jacobian @ step.delta_theta, delta_r, atol=1e-12)


# -- the fast path against the reference (SVD) form ----------------------------------------------

_REFERENCE_STEP = reference_step   # not the one svd_calls counts


def reference_solve_step(jacobian, delta_r, theta, dt, settings, lower=None, upper=None):
    return _REFERENCE_STEP(jacobian, delta_r, theta, dt, settings, lower=lower, upper=upper)


def assert_same_step(step, expected, tolerance=2e-11):
    """Fast and plain steps agree: Δθ to ``tolerance`` of its size, λ and diagnostics closely."""
    delta, damping, locked = expected.delta_theta, expected.damping, expected.locked_joints
    sigma_min, manipulability = expected.smallest_singular_value, expected.manipulability
    assert isinstance(step, differential_ik.IKStep)
    size = max(float(np.max(np.abs(delta))), 1e-300)
    assert np.max(np.abs(step.delta_theta - delta)) <= tolerance * size
    assert step.damping == pytest.approx(damping, rel=1e-11, abs=1e-15)
    assert step.smallest_singular_value == pytest.approx(sigma_min, rel=1e-12, abs=1e-15)
    # (abs: a rank-deficient JD's w is its rounding-level σ_min, ~1e-17, times the rest)
    assert step.manipulability == pytest.approx(manipulability, rel=1e-12, abs=1e-16)
    assert step.locked_joints == locked


@pytest.mark.usefixtures('fast_path')
@pytest.mark.parametrize('rows', [3, 6])
def test_fast_step_equals_the_plain_svd_step(arm7, rows, svd_calls):
    """Random poses, weights, damping modes, ε (0 too), pullback on and off, locked joints."""
    rng = np.random.default_rng(11 + rows)
    modes = list(DampingMode)
    lower_range = np.maximum(arm7.limits.lower, -2.8)
    upper_range = np.minimum(arm7.limits.upper, 2.8)
    errors = []
    count = 600
    for trial in range(count):
        q = rng.uniform(lower_range, upper_range)
        jacobian = arm7.jacobian(q)[:rows]
        delta_r = rng.normal(size=rows) * 10.0 ** rng.uniform(-5, -2)
        settings = IKSettings(
            epsilon=float(rng.choice([0.0, 1e-3, 0.02, 0.3])), damping=modes[trial % 3],
            damping_threshold=float(rng.choice([0.0, 0.005, 0.01, 0.1, 0.5])),
            joint_weights=None if trial % 4 == 0 else rng.uniform(0.1, 10.0, arm7.dof),
            rest_pose=None if trial % 5 == 0 else rng.uniform(lower_range, upper_range),
            pullback_gain=float(rng.choice([0.0, 1.0, 20.0])))
        lower = upper = None
        if trial % 2:   # limits just around some joints, so that they lock
            lower, upper = arm7.limits.lower.copy(), arm7.limits.upper.copy()
            for joint in rng.choice(arm7.dof, size=rng.integers(1, 3), replace=False):
                lower[joint] = q[joint] - abs(rng.normal()) * 1e-4
                upper[joint] = q[joint] + abs(rng.normal()) * 1e-4
        step = solve_step(jacobian, delta_r, q, 0.001, settings, lower=lower, upper=upper)
        expected = reference_solve_step(jacobian, delta_r, q, 0.001, settings, lower, upper)
        assert_same_step(step, expected)
        delta = expected.delta_theta
        errors.append(np.max(np.abs(step.delta_theta - delta)) / np.max(np.abs(delta)))
    assert np.median(errors) < 1e-13 and np.percentile(errors, 99) < 5e-12
    assert len(svd_calls) < 0.5 * count   # the fast path did most of them


@pytest.mark.usefixtures('fast_path')
def test_fast_step_at_the_ready_pose_takes_the_fast_path_and_is_exact(arm7, svd_calls):
    q = np.array(bundled.READY_POSES['arm7'])
    for rows in (3, 6):
        jacobian = arm7.jacobian(q)[:rows]
        delta_r = np.linspace(-1e-3, 2e-3, rows)
        for settings in (IKSettings(), IKSettings(epsilon=0.0),
                         IKSettings(rest_pose=q + 0.2, pullback_gain=1.0,
                                    joint_weights=np.linspace(0.5, 3.0, 7)),
                         IKSettings(damping=DampingMode.MANIPULABILITY, damping_threshold=1.0,
                                    rest_pose=q - 0.1, pullback_gain=5.0),
                         IKSettings(damping=DampingMode.SINGULAR_VALUE, damping_threshold=0.01,
                                    rest_pose=q - 0.1, pullback_gain=5.0)):
            step = solve_step(jacobian, delta_r, q, 0.001, settings,
                              lower=arm7.limits.lower, upper=arm7.limits.upper)
            expected = reference_solve_step(jacobian, delta_r, q, 0.001, settings,
                                            arm7.limits.lower, arm7.limits.upper)
            assert_same_step(step, expected, tolerance=1e-12)
    assert svd_calls == []


@pytest.mark.usefixtures('fast_path')
@pytest.mark.parametrize('arm, rows', [('planar2', [0, 1, 2]), ('planar3', [0, 1, 2]),
                                       ('planar3', [0, 2]), ('planar2', [0, 2])])
def test_fast_step_on_planar_and_rank_deficient_jacobians(arm, rows):
    """Planar arms: a zero row (rank-deficient), or square and redundant plane Jacobians."""
    model = RobotModel.from_file(bundled.urdf_path(arm))
    rng = np.random.default_rng(5)
    for trial in range(100):
        q = rng.uniform(np.maximum(model.limits.lower, -2.5), np.minimum(model.limits.upper, 2.5))
        jacobian = model.jacobian(q)[rows]
        delta_r = rng.normal(size=len(rows)) * 1e-3
        settings = IKSettings(epsilon=float(rng.choice([0.0, 0.02])),
                              damping=list(DampingMode)[trial % 3], damping_threshold=0.05,
                              rest_pose=rng.uniform(-1.0, 1.0, model.dof), pullback_gain=2.0)
        step = solve_step(jacobian, delta_r, q, 0.001, settings)
        expected = reference_solve_step(jacobian, delta_r, q, 0.001, settings)
        assert np.all(np.isfinite(step.delta_theta))
        assert_same_step(step, expected)


@pytest.mark.usefixtures('fast_path')
def test_fast_step_at_singularities_matches_the_svd_form(arm7):
    """Stretched out (σ_min = 0) and nearly so: the result is the SVD form's, damped or not."""
    stretched = np.zeros(arm7.dof)
    for offset in (0.0, 1e-9, 1e-6, 1e-3):
        q = stretched + offset
        for rows in (3, 6):
            jacobian = arm7.jacobian(q)[:rows]
            for settings in (IKSettings(epsilon=0.02, rest_pose=q + 0.3, pullback_gain=1.0),
                             IKSettings(epsilon=0.02),
                             IKSettings(epsilon=0.05, damping=DampingMode.SINGULAR_VALUE,
                                        damping_threshold=0.05),
                             IKSettings(epsilon=0.05, damping=DampingMode.MANIPULABILITY,
                                        damping_threshold=0.05)):
                delta_r = np.full(rows, 1e-4)
                step = solve_step(jacobian, delta_r, q, 0.001, settings)
                expected = reference_solve_step(jacobian, delta_r, q, 0.001, settings)
                assert_same_step(step, expected)


@pytest.mark.usefixtures('fast_path')
def test_fast_step_accepts_what_the_plain_one_accepts(arm7):
    """Lists, float32 Jacobians, weights as lists, string damping modes: same results."""
    q = np.array(bundled.READY_POSES['arm7'])
    jacobian = arm7.jacobian(q)[:3]
    delta_r = np.array([1e-3, -2e-3, 5e-4])
    settings = IKSettings(damping='manipulability', damping_threshold=1.0,
                          joint_weights=[1.0, 2.0, 1.0, 3.0, 1.0, 1.0, 0.5],
                          rest_pose=q + 0.1, pullback_gain=1.0)
    expected = reference_solve_step(jacobian, delta_r, q, 0.001, replace_weights(settings))
    for j, r in ((jacobian, delta_r), (jacobian.tolist(), delta_r),
                 (jacobian, delta_r.tolist()), (jacobian.astype(np.float32), delta_r)):
        step = solve_step(j, r, q, 0.001, settings)
        tolerance = 1e-6 if getattr(j, 'dtype', None) == np.float32 else 1e-12
        np.testing.assert_allclose(step.delta_theta, expected.delta_theta, rtol=tolerance,
                                   atol=1e-18)


def replace_weights(settings):
    from dataclasses import replace
    return replace(settings, joint_weights=np.asarray(settings.joint_weights, dtype=float))


@pytest.mark.usefixtures('fast_path')
def test_fast_step_result_is_its_own(arm7):
    """Δθ does not alias the inputs; mutating the weights afterwards changes the next step."""
    q = np.array(bundled.READY_POSES['arm7'])
    jacobian = arm7.jacobian(q)[:3]
    weights = np.ones(arm7.dof)
    settings = IKSettings(joint_weights=weights, rest_pose=q + 0.1, pullback_gain=1.0)
    first = solve_step(jacobian, np.full(3, 1e-3), q, 0.001, settings)
    kept = first.delta_theta.copy()
    weights[0] = 50.0   # in place: the cached D² must not be reused
    second = solve_step(jacobian, np.full(3, 1e-3), q, 0.001, settings)
    np.testing.assert_array_equal(first.delta_theta, kept)
    expected = reference_solve_step(jacobian, np.full(3, 1e-3), q, 0.001, settings)
    assert_same_step(second, expected, tolerance=1e-12)
    assert not np.allclose(first.delta_theta, second.delta_theta)


# -- one step from θ toward a target pose, kinematics included ---------------------------------

@pytest.mark.usefixtures('fast_path')
@pytest.mark.parametrize('rows', [3, 6])
def test_step_toward_is_the_step_with_the_jacobian_and_error_at_theta(arm7, rows, svd_calls):
    """Random poses, targets, settings and limits: the reference step on J(θ), Δr(θ)."""
    rng = np.random.default_rng(21 + rows)
    low, high = np.maximum(arm7.limits.lower, -2.8), np.minimum(arm7.limits.upper, 2.8)
    for trial in range(200):
        q = rng.uniform(low, high)
        pose, jacobian = arm7.tip_pose_and_jacobian(q)
        position = pose.translation + rng.normal(size=3) * 10.0 ** rng.uniform(-5, -2)
        rotation = pin.exp3(rng.normal(size=3) * 10.0 ** rng.uniform(-4, 0.4)) @ pose.rotation
        settings = IKSettings(
            epsilon=float(rng.choice([0.0, 0.02, 0.3])), damping=list(DampingMode)[trial % 3],
            damping_threshold=float(rng.choice([0.01, 0.1])),
            joint_weights=None if trial % 3 == 0 else rng.uniform(0.5, 2.0, arm7.dof),
            rest_pose=rng.uniform(low, high), pullback_gain=float(rng.choice([0.0, 5.0])))
        lower, upper = (None, None) if trial % 2 else (arm7.limits.lower, arm7.limits.upper)
        step = step_toward(arm7, q, position, rotation if rows == 6 else None, 0.001, settings,
                           lower=lower, upper=upper)
        delta_r = position - pose.translation
        if rows == 6:
            delta_r = np.r_[delta_r, pin.log3(rotation @ pose.rotation.T)]
        expected = reference_solve_step(jacobian[:rows], delta_r, q, 0.001, settings, lower,
                                        upper)
        assert_same_step(step, expected, tolerance=1e-10)
    assert len(svd_calls) < 100


@pytest.mark.usefixtures('fast_path')
def test_step_toward_takes_the_reference_form_at_a_singularity(arm7, svd_calls):
    q = np.zeros(arm7.dof)   # stretched: the position Jacobian loses rank
    pose, jacobian = arm7.tip_pose_and_jacobian(q)
    settings = IKSettings(epsilon=0.02, rest_pose=q + 0.3, pullback_gain=1.0)
    target = pose.translation + [1e-3, 0.0, 1e-3]
    step = step_toward(arm7, q, target, None, 0.001, settings)
    expected = reference_solve_step(jacobian[:3], target - pose.translation, q, 0.001, settings)
    assert_same_step(step, expected)
    assert len(svd_calls) == 1


@pytest.mark.usefixtures('fast_path')
def test_step_toward_rotation_error_is_log3_up_to_half_a_turn(arm7):
    """Undamped, unweighted: J Δθ = Δr, whose rotation rows are log(R* Rᵀ), near π too."""
    q = np.array(bundled.READY_POSES['arm7'])
    pose, jacobian = arm7.tip_pose_and_jacobian(q)
    rng = np.random.default_rng(4)
    for angle in [0.0, 1e-12, 1e-7, 1e-3, 0.5, 2.0, 2.9, 3.0, 3.1, np.pi - 1e-6, np.pi - 1e-9]:
        axis = rng.normal(size=3)
        rotation = pin.exp3(angle * axis / np.linalg.norm(axis)) @ pose.rotation
        step = step_toward(arm7, q, pose.translation, rotation, 0.001, IKSettings(epsilon=0.0))
        expected = pin.log3(rotation @ pose.rotation.T)
        np.testing.assert_allclose((jacobian @ step.delta_theta)[3:], expected, rtol=0,
                                   atol=1e-9 * max(angle, 1e-3))
        np.testing.assert_allclose((jacobian @ step.delta_theta)[:3], 0.0, atol=1e-12)


def test_step_toward_says_what_does_not_fit(arm7):
    q = np.zeros(arm7.dof)
    with pytest.raises(ValueError, match='step_toward takes'):
        step_toward(arm7, q[:3], np.zeros(3), None, 0.001, IKSettings())
    with pytest.raises(ValueError, match='step_toward takes'):
        step_toward(arm7, q, np.zeros(2), None, 0.001, IKSettings())
    with pytest.raises(ValueError, match='step_toward takes'):
        step_toward(arm7, q, np.zeros(3), np.eye(2), 0.001, IKSettings())


@pytest.mark.usefixtures('fast_path')
def test_a_prepared_step_toward_takes_its_settings_once(arm7):
    """A StepToward copies the settings it is made with: later changes do not count."""
    from trajectory_ik.core import StepToward
    q = np.array(bundled.READY_POSES['arm7'])
    weights = np.ones(arm7.dof)
    settings = IKSettings(joint_weights=weights, rest_pose=q + 0.1, pullback_gain=1.0)
    toward = StepToward(arm7, 0.001, settings, lower=arm7.limits.lower, upper=arm7.limits.upper)
    target = arm7.forward_kinematics(q).translation + 1e-3
    expected = step_toward(arm7, q, target, None, 0.001, settings, lower=arm7.limits.lower,
                           upper=arm7.limits.upper)
    weights[0] = 50.0   # after it was made: no change
    for _ in range(2):
        np.testing.assert_array_equal(toward(q, target).delta_theta, expected.delta_theta)
    heavy = StepToward(arm7, 0.001, settings, lower=arm7.limits.lower,
                       upper=arm7.limits.upper)(q, target)
    assert abs(heavy.delta_theta[0]) < 0.5 * abs(expected.delta_theta[0])
    with pytest.raises(ValueError, match='for 7 joints'):
        StepToward(arm7, 0.001, IKSettings(joint_weights=np.ones(3)))
