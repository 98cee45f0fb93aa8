"""Robot descriptions as they ship: every arm PyBullet brings in ``pybullet_data``, and ours.

Each is used exactly as its package ships it (no copy, no edit): the files in the installed
``pybullet_data`` directory, and the bundled arms. Per robot: the parameters both nodes are
started with (the description, and where the default chain is not the arm, its joints and
tip), a start pose away from its singularities and from self-collision, and the plane of the
circle its hand draws (a planar arm's own plane). The tests (test/test_corpus.py) and
``make bench`` (the corpus section) share this list.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import os
from typing import Dict, Tuple

import pybullet_data

from trajectory_ik.core import bundled_robots as bundled

PYBULLET_DATA = pybullet_data.getDataPath()
#: The circle's plane: y–z (an arm reaching out along x), or x–z (a planar arm's own plane).
YZ = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
XZ = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
DUAL_ARM_LEFT = [f'left_joint_a{i}' for i in range(1, 8)]


@dataclass(frozen=True)
class CorpusRobot:
    """One robot of the corpus.

    Attributes:
        name: what the tests and the bench call it.
        urdf_path: its description, as shipped.
        start: the joint positions it starts from [rad], command order.
        parameters: what both nodes are given besides ``urdf_path`` (joints, tip_frame).
        axes: the plane of its circle.
    """

    name: str
    urdf_path: str
    start: Tuple[float, ...]
    parameters: Dict[str, object] = field(default_factory=dict)
    axes: tuple = YZ


def _pybullet(relative: str) -> str:
    return os.path.join(PYBULLET_DATA, relative)


IIWA_START = (0.0, 0.6, 0.0, -1.2, 0.0, 0.9, 0.0)
XARM6_START = (0.0, -0.4, -0.8, 0.0, 1.2, 0.0)

ROBOTS = (
    CorpusRobot('kuka_iiwa', _pybullet('kuka_iiwa/model.urdf'), IIWA_START),
    # The same arm with the narrower limits of PyBullet's VR demo: its elbow only bends one way.
    CorpusRobot('kuka_iiwa_vr_limits', _pybullet('kuka_iiwa/model_vr_limits.urdf'),
                (0.0, -0.6, 0.0, 1.2, 0.0, -0.9, 0.0)),
    CorpusRobot('kuka_iiwa_free_base', _pybullet('kuka_iiwa/model_free_base.urdf'),
                IIWA_START),
    CorpusRobot('franka_panda', _pybullet('franka_panda/panda.urdf'),
                (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)),
    CorpusRobot('xarm6', _pybullet('xarm/xarm6_robot.urdf'), XARM6_START),
    CorpusRobot('xarm6_white', _pybullet('xarm/xarm6_robot_white.urdf'), XARM6_START),
    CorpusRobot('xarm6_with_gripper', _pybullet('xarm/xarm6_with_gripper.urdf'), XARM6_START),
    CorpusRobot('arm7', bundled.urdf_path('arm7'), bundled.READY_POSES['arm7']),
    CorpusRobot('planar2', bundled.urdf_path('planar2'), bundled.READY_POSES['planar2'],
                axes=XZ),
    CorpusRobot('planar3', bundled.urdf_path('planar3'), bundled.READY_POSES['planar3'],
                axes=XZ),
    CorpusRobot('dual_arm', os.path.join(os.path.dirname(bundled.urdf_path()),
                                         'dual_arm.urdf.xacro'),
                bundled.READY_POSES['dual_arm'],
                {'joints': DUAL_ARM_LEFT, 'tip_frame': 'left_tool0'}),
)
