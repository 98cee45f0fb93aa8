"""The arm_sim node's parameters, each declared once (see core.declarations)."""
from __future__ import annotations

from dataclasses import dataclass

from trajectory_ik.core.declarations import PerJoint
from trajectory_ik.core.declarations import setting
from trajectory_ik.sim.arm_simulation import SOLVERS
from trajectory_ik.sim.pliant_drive import OFFSET_SOURCES

#: The largest pliant gain accepted [N·m/rad, N·m·s/rad].
MAX_GAIN = 1e6
CONTROL_MODES = ('velocity', 'pliant')


@dataclass
class ArmSimOptions:
    """Physics, pacing, the drive and pliant tracking of the simulated arm."""

    time_step: float = setting(
        0.001, 'physics time step [s]', read_only=True, low=1e-5, high=0.1)
    real_time_factor: float = setting(
        1.0, 'simulated seconds per wall second; 0: as fast as possible', low=0.0, high=1000.0)
    lockstep: bool = setting(
        False, 'step once per received command (deterministic closed loops)', read_only=True)
    solver_iterations: int = setting(
        50, 'constraint solver iterations per step', low=1, high=10000)
    solver: str = setting(
        'iterative', "iterative (PyBullet's default, solver_iterations apply) | direct (exact "
        'MLCP solve per step)', read_only=True, choices=tuple(SOLVERS))
    gravity: list = setting(
        [0.0, 0.0, -9.81], 'gravity [m/s²], world frame', kind='double[]', length=3)
    gui: bool = setting(False, 'open a PyBullet window', read_only=True)
    publish_clock: bool = setting(
        True, 'publish simulation time on /clock', read_only=True)
    initial_positions: list = setting(
        PerJoint(0.0), 'joint positions at start and after ~/reset [rad], within the joint '
        'limits', kind='double[]', per_joint=True,
        default_text='ready pose of a bundled arm, else mid-range')
    command_timeout: float = setting(
        0.1, 'hold still when no command (pliant mode: no joint reference) came for this long '
        '(wall time) [s]', low=0.0, strict_low=True, high=3600.0)
    control_mode: str = setting(
        'velocity', 'velocity (stiff servos take the commands) | pliant (soft joints follow '
        'ik_controller/joint_reference plus an offset torque)', choices=CONTROL_MODES)
    stiffness: float = setting(
        50.0, 'pliant mode: joint spring [N·m/rad], one number or one per joint',
        kind='double or double[]', per_joint=True, low=0.0, high=MAX_GAIN)
    damping_gain: float = setting(
        20.0, 'pliant mode: joint damper [N·m·s/rad], one number or one per joint',
        kind='double or double[]', per_joint=True, low=0.0, high=MAX_GAIN)
    test_solver_iterations: int = setting(
        100, 'pliant mode: solver iterations of the test simulation', low=1, high=10000)
    test_warm_start: bool = setting(
        True, 'pliant mode: start the test solver from the previous offset (false: from '
        'zero, as the note)')
    offset_source: str = setting(
        'test_simulation', 'pliant mode: test_simulation | inverse_dynamics (Pinocchio RNEA)',
        choices=tuple(s for s in OFFSET_SOURCES if s != 'none'))
