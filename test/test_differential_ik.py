"""The IK step of §3–§6: damped inverse, weights, exact null-space pullback, limits."""
import importlib.util
import os

import numpy as np
import pytest

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core.differential_ik import damped_pseudo_inverse
from trajectory_ik.core.differential_ik import damped_pseudo_inverse_svd
from trajectory_ik.core.differential_ik import damping_in_use
from trajectory_ik.core.differential_ik import DampingMode
from trajectory_ik.core.differential_ik import IKSettings
from trajectory_ik.core.differential_ik import null_space_projector
from trajectory_ik.core.differential_ik import position_safe_velocity
from trajectory_ik.core.differential_ik import scale_to_velocity_limits
from trajectory_ik.core.differential_ik import solve_step
from trajectory_ik.core.robot_model import RobotModel

RNG = np.random.default_rng(7)


@pytest.fixture(scope='module')
def arm7():
    return RobotModel.from_file(bundled.urdf_path('arm7'))


def random_poses(model, count):
    lower = np.maximum(model.limits.lower, -2.5)
    upper = np.minimum(model.limits.upper, 2.5)
    return [RNG.uniform(lower, upper) for _ in range(count)]


@pytest.mark.parametrize('rows', [3, 6])
@pytest.mark.parametrize('epsilon', [0.0, 0.02, 0.5])
def test_svd_form_equals_mxm_solve_form(arm7, rows, epsilon):
    for q in random_poses(arm7, 5):
        jacobian = arm7.jacobian(q)[:rows]
        expected = damped_pseudo_inverse_svd(jacobian, epsilon)
        np.testing.assert_allclose(damped_pseudo_inverse(jacobian, epsilon), expected,
                                   atol=1e-9)
        if epsilon > 0:  # and the closed form Jᵀ(JJᵀ + ε²I)⁻¹ written out
            gram = jacobian @ jacobian.T + epsilon ** 2 * np.eye(rows)
            closed = jacobian.T @ np.linalg.inv(gram)
            np.testing.assert_allclose(expected, closed, atol=1e-9)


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
        projector = null_space_projector(jacobian)
        np.testing.assert_allclose(jacobian @ projector, 0.0, atol=1e-12)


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


def test_damping_bounds_the_step_at_a_singularity(arm7):
    q = np.zeros(arm7.dof)   # fully stretched upward: singular for position
    jacobian = arm7.jacobian(q)[:3]
    delta_r = np.array([0.0, 0.0, 1e-3])   # further up: impossible
    step = solve_step(jacobian, delta_r, q, 0.001, IKSettings(epsilon=0.02))
    assert np.all(np.isfinite(step.delta_theta))
    assert np.linalg.norm(step.delta_theta) < 1e-2
    assert step.smallest_singular_value < 1e-9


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


def test_velocity_scaling_keeps_direction():
    velocity = np.array([3.0, -1.0, 0.5])
    limits = np.array([1.5, 2.0, np.inf])
    scaled, factor = scale_to_velocity_limits(velocity, limits)
    assert factor == pytest.approx(0.5)
    np.testing.assert_allclose(scaled, velocity * 0.5)
    assert np.all(np.abs(scaled) <= limits)
    same, one = scale_to_velocity_limits(velocity * 0.1, limits)
    assert one == 1.0 and np.array_equal(same, velocity * 0.1)


def test_position_safe_velocity_never_crosses_a_limit():
    lower, upper = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])
    position = np.array([0.999, -0.9995, 1.2])   # the last is already outside
    velocity = np.array([5.0, -5.0, 3.0])
    safe = position_safe_velocity(velocity, position, 0.001, lower, upper)
    after = position + safe * 0.001
    assert after[0] <= upper[0] + 1e-12 and after[1] >= lower[1] - 1e-12
    assert safe[2] == 0.0   # outside: may not go further out
    back = position_safe_velocity(np.array([0.0, 0.0, -3.0]), position, 0.001, lower, upper)
    assert back[2] == -3.0  # but may come back


# -- the fast path against the plain SVD implementation ------------------------------------------
# bench/reference_ik.py keeps solve_step as it was before it was optimised (one SVD of JD per
# solve, the exact projector from the SVD's range basis): the fast path must reproduce it.

def _load_reference():
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'bench', 'reference_ik.py')
    spec = importlib.util.spec_from_file_location('reference_ik', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_REFERENCE = _load_reference()


def reference_solve_step(jacobian, delta_r, theta, dt, settings, lower=None, upper=None):
    return _REFERENCE.solve_step(jacobian, delta_r, theta, dt, settings, lower=lower,
                                 upper=upper)


@pytest.fixture(params=['compiled', 'python'])
def fast_path(request, monkeypatch):
    """Run a test on the compiled fast path (Numba) and on the Python one."""
    from trajectory_ik.core import differential_ik
    if request.param == 'python':
        monkeypatch.setattr(differential_ik, '_COMPILED', None)
    elif differential_ik._COMPILED is None:
        pytest.skip('Numba is not installed (or TRAJECTORY_IK_JIT=0)')
    return request.param


def test_the_compiled_path_is_the_one_used_where_numba_is():
    from trajectory_ik.core import differential_ik
    from trajectory_ik.core.kernels import jit
    assert (differential_ik._COMPILED is not None) == jit.AVAILABLE


@pytest.fixture
def svd_calls(monkeypatch):
    """Count how often solve_step falls back to the SVD form."""
    from trajectory_ik.core import differential_ik
    calls = []
    original = differential_ik._solve_step_svd

    def counting(*args):
        calls.append(args)
        return original(*args)
    monkeypatch.setattr(differential_ik, '_solve_step_svd', counting)
    return calls


def assert_same_step(step, expected, tolerance=2e-11):
    """Fast and plain steps agree: Δθ to ``tolerance`` of its size, λ and diagnostics closely."""
    delta, damping, sigma_min, manipulability, locked = expected
    size = max(float(np.max(np.abs(delta))), 1e-300)
    assert np.max(np.abs(step.delta_theta - delta)) <= tolerance * size
    assert step.damping == pytest.approx(damping, rel=1e-11, abs=1e-15)
    assert step.smallest_singular_value == pytest.approx(sigma_min, rel=1e-12, abs=1e-15)
    assert step.manipulability == pytest.approx(manipulability, rel=1e-12, abs=1e-18)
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
        delta = expected[0]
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
        np.testing.assert_allclose(step.delta_theta, expected[0], rtol=tolerance, atol=1e-18)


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


@pytest.mark.parametrize('m', [1, 2, 3, 4, 5, 6])
def test_generated_kernels_solve_like_lapack(m):
    from trajectory_ik.core.differential_ik import _kernels
    step, damped = _kernels(m)
    rng = np.random.default_rng(m)
    for _ in range(50):
        a = rng.normal(size=(m, m + 3))
        gram = a @ a.T
        r, p = rng.normal(size=m), rng.normal(size=m)
        solved = step(gram.tolist(), r.tolist(), p.tolist(), 0.01, 0, 0.1, 0.0)
        if solved is None:   # only where κ may exceed the limit
            assert np.linalg.cond(gram) * m > 1e3
            continue
        x, damping = solved
        expected = (np.linalg.solve(gram + 0.01 * np.eye(m), r)
                    - 0.01 * np.linalg.solve(gram, p))
        np.testing.assert_allclose(x[:m], expected, rtol=1e-10, atol=1e-12)
        assert x[m] == 0.01 and damping == 0.1
        shifted = damped(gram.tolist(), r.tolist(), 1.0)
        if shifted is not None:
            np.testing.assert_allclose(shifted, np.linalg.solve(gram + np.eye(m), r),
                                       rtol=1e-10, atol=1e-12)
    # Not positive definite: refused.
    assert step((-np.eye(m)).tolist(), [1.0] * m, [0.0] * m, 0.0, 0, 0.1, 0.0) is None


def test_velocity_helpers_equal_their_plain_forms():
    rng = np.random.default_rng(3)
    specials = [0.0, -0.0, np.inf, np.nan, 1e300]
    for _ in range(300):
        velocity = rng.normal(size=7) * 3.0
        limits = rng.uniform(0.5, 3.0, size=7)
        if rng.random() < 0.3:
            limits[rng.integers(7)] = rng.choice([0.0, np.inf])
        if rng.random() < 0.2:
            velocity[rng.integers(7)] = rng.choice(specials)
        with np.errstate(divide='ignore', invalid='ignore'):
            ratio = np.abs(velocity) / limits
        worst = float(np.max(ratio, initial=0.0))
        scaled, factor = scale_to_velocity_limits(velocity, limits)
        if not np.isfinite(worst) or worst <= 1.0:
            assert scaled is velocity and factor == 1.0
        else:
            np.testing.assert_array_equal(scaled, velocity / worst)
            assert factor == 1.0 / worst
        position = rng.uniform(-1.5, 1.5, size=7)
        lower, upper = -np.ones(7), np.ones(7)
        lower[0], upper[0] = -np.inf, np.inf
        plain = np.clip(velocity, np.minimum(0.0, (lower - position) / 0.001),
                        np.maximum(0.0, (upper - position) / 0.001))
        np.testing.assert_array_equal(
            position_safe_velocity(velocity, position, 0.001, lower, upper), plain)
    assert scale_to_velocity_limits(np.zeros(0), np.zeros(0)) == (pytest.approx([]), 1.0)
