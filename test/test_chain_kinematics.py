"""The compiled chain kinematics against Pinocchio: its own URDF reader, model and Jacobian.

The reference is the whole robot as ``pinocchio.buildModelFromXML`` reads it (urdfdom, every
joint movable), at the same joint positions: the tip pose in ``base_frame`` and the tip's
LOCAL_WORLD_ALIGNED Jacobian, in base axes. Checked on the bundled arms, the description
fixtures of ``test/descriptions`` and random chains with unaligned axes, prismatic and
continuous joints, fixed joints between them, branches off the chain and uncontrolled joints on
it; in the kernels' form in use and in their plain-Python form.
"""
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.core.kernels import chain as chain_kernel
from trajectory_ik.core.kernels import jit
from trajectory_ik.demo import example_paths as paths

DESCRIPTIONS = Path(__file__).resolve().parent / 'descriptions'
# (URDF text, base_frame, tip_frame) of every arm the kernel is checked on.
ARMS = {name: (Path(bundled.urdf_path(name)).read_text(), '', '')
        for name in ('arm7', 'planar2', 'planar3')}
ARMS.update({'my_arm': ((DESCRIPTIONS / 'my_arm.urdf').read_text(), 'world', 'tool0'),
             'my_panda': ((DESCRIPTIONS / 'my_panda.urdf').read_text(), 'panda_link0',
                          'panda_hand'),
             'my_lift_arm': ((DESCRIPTIONS / 'my_lift_arm.urdf').read_text(), 'base_link',
                             'tool_link')})


def pinocchio_reference(xml, model, q, held=()):
    """(pose, Jacobian) of the tip in base_frame by Pinocchio's own model of the whole URDF."""
    full = pin.buildModelFromXML(xml)
    data = full.createData()
    q_full = pin.neutral(full)
    for name, value in list(zip(model.joint_names, q)) + list(held):
        joint = full.joints[full.getJointId(name)]
        if joint.nq == 2:   # continuous: (cos, sin)
            q_full[joint.idx_q:joint.idx_q + 2] = np.cos(value), np.sin(value)
        else:
            q_full[joint.idx_q] = value
    tip = full.getFrameId(model.tip_frame)
    jacobian = pin.computeFrameJacobian(full, data, q_full, tip, pin.LOCAL_WORLD_ALIGNED)
    pin.updateFramePlacements(full, data)
    base = data.oMf[full.getFrameId(model.base_frame)]
    rotate = np.kron(np.eye(2), base.rotation.T)
    columns = [full.joints[full.getJointId(name)].idx_v for name in model.joint_names]
    return base.inverse() * data.oMf[tip], rotate @ jacobian[:, columns]


def assert_like_pinocchio(xml, model, q, held=()):
    pose, jacobian = model.tip_pose_and_jacobian(q)
    expected_pose, expected_jacobian = pinocchio_reference(xml, model, q, held)
    np.testing.assert_allclose(pose.homogeneous, expected_pose.homogeneous, rtol=0, atol=1e-12)
    np.testing.assert_allclose(jacobian, expected_jacobian, rtol=0, atol=1e-12)
    # The plain-Python form of the kernel gives the same, to rounding.
    plain_pose, plain_jacobian = np.empty((4, 3)), np.empty((6, model.dof))
    assert jit.python_form(chain_kernel.tip_kinematics)(
        model.kinematic_chain, np.asarray(q, dtype=float), plain_pose, plain_jacobian)
    np.testing.assert_allclose(plain_pose[:3], pose.rotation, rtol=0, atol=1e-14)
    np.testing.assert_allclose(plain_pose[3], pose.translation, rtol=0, atol=1e-14)
    np.testing.assert_allclose(plain_jacobian, jacobian, rtol=0, atol=1e-14)


@pytest.mark.parametrize('arm', list(ARMS))
def test_tip_pose_and_jacobian_equal_pinocchio_on_every_arm(arm):
    xml, base, tip = ARMS[arm]
    model = RobotModel(xml, base_frame=base, tip_frame=tip)
    rng = np.random.default_rng(len(arm))
    for _ in range(20):
        low = np.where(np.isfinite(model.limits.lower), model.limits.lower, -4.0)
        high = np.where(np.isfinite(model.limits.upper), model.limits.upper, 4.0)
        assert_like_pinocchio(xml, model, rng.uniform(low, high))


def random_robot(rng, count):
    """URDF text of a random tree: a chain base → tip, branches with movable joints off it."""
    def origin():
        return (f'<origin xyz="{" ".join(f"{v:.6f}" for v in rng.uniform(-0.3, 0.3, 3))}" '
                f'rpy="{" ".join(f"{v:.6f}" for v in rng.uniform(-3.1, 3.1, 3))}"/>')

    def axis():
        choice = rng.integers(3)
        if choice == 0:
            return ' '.join(f'{v:.6f}' for v in rng.normal(size=3))   # unaligned
        return ' '.join(['1 0 0', '0 -1 0', '0 0 1'][rng.integers(3)].split())

    links = ['<link name="base"/>']
    joints = []
    parent = 'base'
    chain = []
    for i in range(count):
        kind = rng.choice(['revolute', 'prismatic', 'continuous', 'fixed'], p=[.4, .2, .2, .2])
        name = f'j{i}'
        limit = ('' if kind in ('fixed', 'continuous') else
                 '<limit lower="-3" upper="3" effort="10" velocity="1"/>')
        joints.append(f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
                      f'<child link="l{i}"/>{origin()}<axis xyz="{axis()}"/>{limit}</joint>')
        mass = (f'<inertial><mass value="{rng.uniform(0.1, 2):.3f}"/><inertia ixx="0.01" '
                'ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>')
        links.append(f'<link name="l{i}">{mass}</link>')
        if kind != 'fixed':
            chain.append(name)
        if rng.random() < 0.4:   # a movable branch off the chain (folded in the model)
            joints.append(f'<joint name="b{i}" type="revolute"><parent link="l{i}"/>'
                          f'<child link="b{i}"/>{origin()}<axis xyz="0 0 1"/>'
                          '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
            links.append(f'<link name="b{i}">{mass}</link>')
        parent = f'l{i}'
    return (f'<robot name="random">{"".join(links)}{"".join(joints)}</robot>', chain,
            parent)


def test_random_chains_with_uncontrolled_joints_equal_pinocchio():
    rng = np.random.default_rng(3)
    checked = 0
    for trial in range(12):
        xml, movable, tip = random_robot(rng, 10)
        if len(movable) < 2:
            continue
        controlled = list(rng.permutation(movable))[:max(1, len(movable) - 2)]
        model = RobotModel(xml, base_frame='base', tip_frame=tip, joints=controlled)
        assert model.uncontrolled_joint_names == [n for n in movable if n not in controlled]
        assert model.model.njoints == len(movable) + 1   # the branches stay folded
        for _ in range(5):
            held = rng.uniform(-2.0, 2.0, len(model.uncontrolled_joint_names))
            model.set_uncontrolled_positions(held)
            q = rng.uniform(-3.0, 3.0, model.dof)
            assert_like_pinocchio(xml, model, q, zip(model.uncontrolled_joint_names, held))
            checked += 1
    assert checked >= 40


def test_the_controller_tracks_as_with_pinocchio_kinematics():
    """The tick on the compiled kinematics gives the commands of the tick on Pinocchio's."""
    class PinocchioKinematics(RobotModel):
        """The same model, its tip pose and Jacobian from Pinocchio (as before the kernel)."""

        def tip_pose_and_jacobian(self, q):
            jacobian = pin.computeFrameJacobian(self.model, self.data, np.asarray(q, float),
                                                self.tip_frame_id, pin.LOCAL_WORLD_ALIGNED)
            return self.data.oMf[self.tip_frame_id].copy(), jacobian

    commands = []
    for kind in (RobotModel, PinocchioKinematics):
        model = kind.from_file(bundled.urdf_path('arm7'))
        q = bundled.ready_pose('arm7', 7)
        controller = TrackingController(model, 0.001, ControllerSettings(track_orientation=True))
        start = model.forward_kinematics(q).translation
        times, positions, velocities = paths.circle(start, radius=0.05, speed=0.2, turns=0.5)
        run = []
        for k in range(1500):
            t = 0.001 * k
            if k == 1:
                controller.set_trajectory(t, times, positions, linear_velocities=velocities)
            result = controller.tick(t, q)
            q = q + result.command * 0.001 * 0.98   # an arm that lags a little
            run.append(result.command)
        commands.append(np.array(run))
    compiled, reference = commands
    assert np.max(np.abs(reference)) > 0.1
    np.testing.assert_allclose(compiled, reference, rtol=0, atol=1e-9 * np.max(np.abs(reference)))
