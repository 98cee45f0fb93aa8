"""Controller and simulator in one process, in lock-step, without ROS.

Used by the tests and benchmarks to measure tracking exactly and quickly: each tick the
controller reads the simulated joints, and the simulator applies the command (velocity mode)
or follows the virtual trajectory pliantly (:class:`~.pliant_drive.PliantDrive`) for one step.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from trajectory_ik.core import TrackingController
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import PliantDrive


@dataclass
class TrackingRecord:
    """What a closed-loop run recorded, one row per control tick.

    Attributes:
        times: simulated time after each step [s].
        reference: hand reference positions r(t) (N,3) [m].
        actual: hand positions measured in PyBullet (N,3) [m].
        commands: joint velocity commands (N,n) [rad/s].
        positions: joint positions after each step (N,n) [rad].
    """

    times: np.ndarray
    reference: np.ndarray
    actual: np.ndarray
    commands: np.ndarray
    positions: np.ndarray

    @property
    def errors(self) -> np.ndarray:
        """Hand position error |r(t) − p(t)| per tick [m]."""
        return np.linalg.norm(self.reference - self.actual, axis=1)

    def rms_error(self) -> float:
        """Root-mean-square hand position error [m]."""
        return float(np.sqrt(np.mean(self.errors ** 2)))

    def max_error(self) -> float:
        """Largest hand position error [m]."""
        return float(np.max(self.errors))


@dataclass
class PliantRecord(TrackingRecord):
    """A :class:`TrackingRecord` of a pliant run, with the torques.

    Attributes:
        theta: the virtual trajectory θ_{n+1} per tick (N,n) [rad].
        wanted: torques asked for before the clip to the effort limits (N,n) [N·m].
        torques: torques applied (N,n) [N·m]; ``commands`` holds ω_{n+1}.
        offsets: offset torques (N,n) [N·m].
    """

    theta: np.ndarray = None
    wanted: np.ndarray = None
    torques: np.ndarray = None
    offsets: np.ndarray = None


def _steps(controller: TrackingController, sim: ArmSimulation, duration: float) -> int:
    state_period = sim.time_step * (sim.drive.steps_per_state if sim.drive else 1)
    if abs(controller.dt - state_period) > 1e-12 and abs(controller.dt - sim.time_step) > 1e-12:
        raise ValueError('the controller period is neither the time step nor the drives\' '
                         'state period')
    return int(round(duration / sim.time_step))


def run_lockstep(controller: TrackingController, sim: ArmSimulation, duration: float,
                 *, on_tick: Optional[Callable] = None) -> TrackingRecord:
    """Run controller and simulator in lock-step for ``duration`` simulated seconds.

    The controller ticks on every state the simulator's drives send (ideal drives: every
    step), at the state's stamp, as ``ik_controller`` does in lock-step; its command holds
    until the next. ``on_tick(k, t)``, if given, is called before the tick at step ``k`` with
    the controller's time ``t`` (to send trajectories, change settings, push the arm; not to
    move the simulated joints themselves). The record holds the truth: the hand and joints after
    each step, and the reference at that step's end.
    """
    steps = _steps(controller, sim, duration)
    n = controller.model.dof
    record = TrackingRecord(times=np.empty(steps), reference=np.empty((steps, 3)),
                            actual=np.empty((steps, 3)), commands=np.empty((steps, n)),
                            positions=np.empty((steps, n)))
    command = np.zeros(n)
    for k in range(steps):
        if sim.sends_state():
            reading = sim.reading
            if on_tick is not None:
                on_tick(k, sim.time)
            command = controller.tick(sim.time, reading.positions,
                                      stamp=reading.stamp).command
        sim.step(command)
        record.times[k] = sim.time
        record.actual[k] = sim.tip_pose()[0]
        # (Before the drive's first state the controller has not started: no error then.)
        record.reference[k] = (controller.hand_state_now(sim.time).position
                               if controller.seeded else record.actual[k])
        record.commands[k] = command
        record.positions[k] = sim.joint_positions()
    return record


def run_lockstep_pliant(controller: TrackingController, drive: PliantDrive, duration: float,
                        *, on_tick: Optional[Callable] = None) -> PliantRecord:
    """Controller and a pliant arm in lock-step for ``duration`` simulated seconds.

    As :func:`run_lockstep`, but each tick the arm follows the controller's virtual trajectory
    (θ_{n+1}, ω_{n+1}) with :meth:`PliantDrive.step` instead of taking its velocity command.
    """
    sim = drive.sim
    steps = _steps(controller, sim, duration)
    n = sim.dof
    record = PliantRecord(times=np.empty(steps), reference=np.empty((steps, 3)),
                          actual=np.empty((steps, 3)), commands=np.empty((steps, n)),
                          positions=np.empty((steps, n)), theta=np.empty((steps, n)),
                          wanted=np.empty((steps, n)), torques=np.empty((steps, n)),
                          offsets=np.empty((steps, n)))
    for k in range(steps):
        t = sim.time
        if on_tick is not None:
            on_tick(k, t)
        result = controller.tick(t, sim.joint_positions())
        applied = drive.step(result.theta, result.omega)
        record.times[k] = sim.time
        record.reference[k] = result.reference.position
        record.actual[k] = sim.tip_pose()[0]
        record.commands[k] = result.omega
        record.positions[k] = sim.joint_positions()
        record.theta[k] = result.theta
        record.wanted[k] = applied.wanted
        record.torques[k] = applied.torque
        record.offsets[k] = applied.offset
    return record
