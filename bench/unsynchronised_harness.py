"""Controller and simulator on two unsynchronised clocks, in one process, without ROS.

Real time over ROS is two processes ticking on their own timers: the controller every
millisecond of *its* clock, the simulator on *its* wall-clock schedule (:mod:`.pacing`), each
late now and then by some jitter and, on a busy machine, by stalls; messages take a while. A
ROS timer keeps its grid (a late call does not move the next one, missed periods are skipped),
so the phase between the two grids stays what it was at start: :attr:`ClockModel.phase_s` plays
that; without it each period's jitter carries over, and the phase wanders. Runs
like that are not repeatable, so tests and the bench model them: :func:`run_unsynchronised`
plays both timers as a discrete-event simulation on a pretend wall clock, with seeded jitter,
stalls and latency, and the simulator side made of the parts the arm_sim node is made of
(:class:`.pacing.Pacing`, :class:`.command_groups.CommandIntake` in velocity mode,
:class:`.pliant_reference.PliantFollower` and :func:`.pliant_reference.pliant_step` in pliant
mode). Deterministic for a seed.
"""
from __future__ import annotations

from dataclasses import dataclass
import heapq
from typing import Callable, Optional

import numpy as np

from trajectory_ik.core import TrackingController
from trajectory_ik.sim import ArmSimulation
from trajectory_ik.sim import command_groups
from trajectory_ik.sim import PliantDrive
from trajectory_ik.sim import PliantFollower
from trajectory_ik.sim.command_groups import CommandIntake
from trajectory_ik.sim.pacing import Pacing
from trajectory_ik.sim.pliant.reference import pliant_step

#: The pretend wall clock starts here [s] (far from simulated time, as a real one is).
WALL_START_S = 1.0e6


@dataclass(frozen=True)
class ClockModel:
    """How two real-time processes' timers and messages behave.

    Attributes:
        latency_s: a message's transport time [s].
        jitter_s: each timer period is off by up to this, either way [s].
        stall_probability: the chance a timer period is late by a stall.
        stall_s: how late a stall makes it [s].
        step_cost_s: the wall time one physics step takes [s].
        command_timeout_s: the simulator's staleness timeout [s].
        phase_s: None, or both timers on fixed grids (as ROS timers are), the controller's
            this much after the simulator's; their jitter then only makes a call late [s].
    """

    latency_s: float = 0.0005
    jitter_s: float = 0.0003
    stall_probability: float = 0.002
    stall_s: float = 0.02
    step_cost_s: float = 0.0002
    command_timeout_s: float = 0.1
    phase_s: Optional[float] = None


def run_unsynchronised(controller: TrackingController, sim: ArmSimulation, duration: float, *,
                       drive: Optional[PliantDrive] = None, clocks: ClockModel = ClockModel(),
                       seed: int = 0, on_tick: Optional[Callable] = None) -> np.ndarray:
    """Both sides in real time on two jittery clocks for ``duration`` seconds of wall time.

    Args:
        controller: the controller (its time is the wall clock, from :data:`WALL_START_S`).
        sim: the simulation (velocity mode: it takes the latest command).
        duration: wall time to run [s].
        drive: a pliant drive of ``sim``: pliant mode, following the joint references.
        clocks: the timers' and messages' behaviour.
        seed: of the jitter and stalls.
        on_tick: ``on_tick(t, q)`` before each controller tick at wall time ``t`` with the
            joints it measures (to send trajectories).

    Returns:
        The controller's tracking error |r_n − f(q_n)| at each of its ticks [m].
    """
    # Why one function of 77 lines:
    # one discrete-event loop: its events' handlers share the state it keeps, each a few lines.
    rng = np.random.default_rng(seed)
    dt = controller.dt
    groups = command_groups([('arm', sim.joint_names)])
    intake = CommandIntake(groups)
    follower = PliantFollower(groups, sim.limits.velocity, sim.joint_positions(), dt)
    pacing = Pacing(sim.time_step, 1.0)
    pacing.restart(sim.steps, now=WALL_START_S)
    events: list = []
    order = iter(range(1 << 62))

    def at(time: float, kind: str, payload=None) -> None:
        heapq.heappush(events, (time, next(order), kind, payload))

    grids = {'tick': WALL_START_S + (clocks.phase_s or 0.0), 'timer': WALL_START_S}

    def after(kind: str, nominal: float, now: float) -> float:
        """When the timer ``kind`` of period ``nominal`` calls next, called at ``now``."""
        late = clocks.stall_s if rng.random() < clocks.stall_probability else 0.0
        if clocks.phase_s is None:
            return now + max(nominal + rng.uniform(-clocks.jitter_s, clocks.jitter_s) + late,
                             0.1 * nominal)
        grids[kind] += nominal * max(1, np.ceil((now - grids[kind]) / nominal))
        return grids[kind] + rng.uniform(0.0, clocks.jitter_s) + late
    measured = sim.joint_positions()
    controller.seed(measured, WALL_START_S)
    errors = []
    at(WALL_START_S + (0.5 * dt if clocks.phase_s is None else clocks.phase_s), 'tick')
    at(WALL_START_S + sim.time_step, 'timer')
    while events and events[0][0] < WALL_START_S + duration:
        now, _, kind, payload = heapq.heappop(events)
        if kind == 'state':
            measured = payload
        elif kind == 'command':
            intake.take(0, payload, now=now)
        elif kind == 'reference':
            follower.take(0, payload[0], payload[1], payload[2], sim_time=sim.time,
                          wall_time=now, now=now)
        elif kind == 'tick':
            if on_tick is not None:
                on_tick(now, measured)
            result = controller.tick(now, measured)
            errors.append(result.tracking_error)
            at(now + clocks.latency_s, 'command', result.command.copy())
            at(now + clocks.latency_s, 'reference',
               (now + dt, result.theta.copy(), result.omega.copy()))
            at(after('tick', dt, now), 'tick')
        else:   # the simulator's timer: the steps due now, each published
            busy = now
            for _ in range(pacing.due(sim.steps, now=now)):
                if drive is None:
                    sim.step(intake.command(clocks.command_timeout_s, now=busy))
                else:
                    pliant_step(drive, follower, wall_time=busy, now=busy,
                                timeout=clocks.command_timeout_s)
                    follower.stepped(busy, busy + clocks.step_cost_s)
                busy += clocks.step_cost_s
                at(busy + clocks.latency_s, 'state', sim.joint_positions())
            at(max(busy, after('timer', sim.time_step, now)), 'timer')
    return np.array(errors)
