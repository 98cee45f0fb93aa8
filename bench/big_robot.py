"""``make bench`` section 9, ``big_robot``: the 7-DOF arm alone vs. inside a 100-joint robot.

The big robot is generated here: a mobile base on four wheels, a torso lift (a prismatic joint
on the arm's chain that the controller does not command), a head, the bundled 7-DOF arm with a
two-finger gripper, a second arm like it, and sensor masts, every link with an inertial, a box
visual and a mesh collision (the meshes are never read: the controller's model does not load
them). Measured side by side: loading the controller's model (URDF text to RobotModel), and
the controller tick (``TrackingController.tick`` on a circle) for the arm alone and for the
same arm as the chain from ``world`` to ``tool0`` of the big robot, in interleaved rounds.
"""
from __future__ import annotations

import re
import time

import numpy as np

from trajectory_ik.core import bundled_robots as bundled
from trajectory_ik.core import ControllerSettings
from trajectory_ik.core import RobotModel
from trajectory_ik.core import TrackingController
from trajectory_ik.demo import example_paths as paths

JOINTS = 100


def _link(name: str, size: float = 0.05) -> str:
    return (f'<link name="{name}"><inertial><mass value="1.0"/><inertia ixx="0.01" ixy="0" '
            'ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial><visual><geometry><box '
            f'size="{size} {size} {size}"/></geometry></visual><collision><geometry><mesh '
            f'filename="package://big_robot_description/meshes/{name}.stl"/></geometry>'
            '</collision></link>')


def _joint(name: str, kind: str, parent: str, child: str, xyz: str = '0 0 0.1',
           axis: str = '0 0 1') -> str:
    limit = '' if kind in ('fixed', 'continuous') else (
        '<limit lower="-1.5" upper="1.5" effort="50" velocity="1"/>' if kind == 'revolute'
        else '<limit lower="0" upper="0.4" effort="500" velocity="0.2"/>')
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child '
            f'link="{child}"/><origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>{limit}'
            '</joint>')


def _arm(prefix: str) -> str:
    """The bundled arm's links and joints, names prefixed (its root link is ``base_link``)."""
    body = open(bundled.urdf_path('arm7')).read()
    body = body[body.index('<link '):body.rindex('</robot>')]
    if prefix:
        body = re.sub(r'(name|link)="(?!grey|orange)([^"]+)"', rf'\1="{prefix}\2"', body)
    return body


def big_robot_urdf(joints: int = JOINTS) -> str:
    """URDF text of the big robot, ``joints`` movable joints in all (at least 30)."""
    parts = [_link('world'), _link('mobile_base', 0.5), _link('torso', 0.3), _link('head'),
             _link('neck'), _joint('base_mount', 'fixed', 'world', 'mobile_base'),
             _joint('torso_lift', 'prismatic', 'mobile_base', 'torso', '0 0 0.3'),
             _joint('head_pan', 'revolute', 'torso', 'neck', '0 0 0.4'),
             _joint('head_tilt', 'revolute', 'neck', 'head', '0 0 0.05', '0 1 0'),
             _arm(''), _joint('arm_mount', 'fixed', 'torso', 'base_link', '0.1 -0.2 0.3'),
             _arm('left_'), _joint('left_arm_mount', 'fixed', 'torso', 'left_base_link',
                                   '0.1 0.2 0.3')]
    movable = 1 + 2 + 7 + 7
    for side, parent in (('', 'tool0'), ('left_', 'left_tool0')):
        for finger, y in (('l', 0.02), ('r', -0.02)):
            name = f'{side}finger_{finger}'
            parts += [_link(name, 0.02), _joint(name + '_joint', 'prismatic', parent, name,
                                                f'0 {y} 0.05', f'0 {y / abs(y):g} 0')]
            movable += 1
    for wheel in range(4):
        parts += [_link(f'wheel_{wheel}', 0.2), _joint(
            f'wheel_{wheel}_joint', 'continuous', 'mobile_base', f'wheel_{wheel}',
            f'{0.2 * (-1) ** wheel} {0.2 * (-1) ** (wheel // 2)} 0', '0 1 0')]
        movable += 1
    mast = 0
    while movable < joints:   # sensor masts of five joints each, on the base
        parent = 'mobile_base'
        for k in range(min(5, joints - movable)):
            name = f'mast_{mast}_{k}'
            parts += [_link(name, 0.03), _joint(name + '_joint', 'revolute', parent, name,
                                                '0.05 0 0.1', ['0 0 1', '0 1 0'][k % 2])]
            parent = name
            movable += 1
        mast += 1
    return f'<robot name="big_robot">{"".join(parts)}</robot>'


def _ticks(controller, q, count: int, clock=time.perf_counter) -> list:
    """Per-tick times [µs] of ``count`` ticks of a controller tracking its circle."""
    times = []
    t = controller.time
    for _ in range(count):
        t += 0.001
        started = clock()
        result = controller.tick(t, q)
        times.append((clock() - started) * 1e6)
        q += result.command * 0.001
    return times


def bench_big_robot(bench, quick: bool) -> dict:
    """Model load times and tick times, the arm alone vs. inside the big robot.

    ``bench`` is the run_all module (its statistics helpers).
    """
    arm_xml = open(bundled.urdf_path('arm7')).read()
    big_xml = big_robot_urdf()
    arm_joints = [f'joint_a{i}' for i in range(1, 8)]
    kinds = {'arm_alone': (arm_xml, {}),
             'in_big_robot': (big_xml, {'base_frame': 'world', 'tip_frame': 'tool0',
                                        'joints': arm_joints})}
    loads = {name: [] for name in kinds}
    for _ in range(2 if quick else 10):
        for name, (xml, kwargs) in kinds.items():
            started = time.perf_counter()
            RobotModel(xml, **kwargs)
            loads[name].append(time.perf_counter() - started)
    big = RobotModel(big_xml, **kinds['in_big_robot'][1])
    big.set_uncontrolled_positions({'torso_lift': 0.2})
    models = {'arm_alone': RobotModel(arm_xml), 'in_big_robot': big}
    controllers, poses = {}, {}
    for name, model in models.items():
        q = bundled.ready_pose('arm7', 7).copy()
        controller = TrackingController(model, 0.001, ControllerSettings())
        controller.tick(0.0, q)
        times, positions, velocities = paths.circle(model.forward_kinematics(q).translation,
                                                    radius=0.1, speed=0.2, turns=100)
        controller.set_trajectory(0.001, times, positions, linear_velocities=velocities)
        controllers[name], poses[name] = controller, q
    rounds, count = (3, 50) if quick else (40, 500)
    ticks = {name: [] for name in models}
    for k in range(rounds):   # interleaved, each taking the lead in turn
        for name in list(models)[k % 2:] + list(models)[:k % 2]:
            ticks[name].append(float(np.median(_ticks(controllers[name], poses[name], count))))
    return {'joints_of_big_robot': big_xml.count('type="') - big_xml.count('type="fixed"'),
            'links_of_big_robot': big_xml.count('<link '),
            'model_joints': {name: int(m.model.njoints - 1) for name, m in models.items()},
            'model_load_s': {name: bench.summary(v) for name, v in loads.items()},
            'tick_us': {name: bench.summary(v) for name, v in ticks.items()},
            'tick_ratio_big_over_alone': bench.paired_ratio(ticks['in_big_robot'],
                                                            ticks['arm_alone'])}


def table_rows(bench, results: dict, add) -> None:
    """The rows of section 9 in the results table (``add(item, figure, ...)``)."""
    big = results.get('big_robot')
    if not big:
        return
    tick, load = big['tick_us'], big['model_load_s']
    add('9. tick, arm inside a big robot', 'median µs (arm alone / in the robot)',
        f"{bench.fmt(tick['arm_alone']['median'])} / {bench.fmt(tick['in_big_robot']['median'])}",
        f"ratio {bench.fmt(big['tick_ratio_big_over_alone'])}×; {big['joints_of_big_robot']} "
        f"joints, {big['links_of_big_robot']} links; the model has "
        f"{big['model_joints']['in_big_robot']} joints", 'within noise')
    add('9. loading the big robot', 'model load s (arm alone / in the robot)',
        f"{bench.fmt(load['arm_alone']['median'])} / {bench.fmt(load['in_big_robot']['median'])}",
        '', 'seconds at most')
