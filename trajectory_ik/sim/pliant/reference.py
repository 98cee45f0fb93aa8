"""The joint references pliant tracking follows: stamped θ and ω, evaluated at the step's time.

The controller publishes its virtual trajectory θ_{n+1}, ω_{n+1}, stamped with the time they
are for. In lock-step each physics step has its reference, stamped for the end of the step.
In real time the simulator and the controller tick on two unsynchronised clocks: a step may
see no new reference, or two. So the simulator does not use "the last one received": each step
evaluates the reference at its own end time τ from the stamped samples. Stamps are read in the
clock they are closest to:

* simulated time (lock-step, or a controller on ``use_sim_time``): τ is the step's end, and
  the reference there is the sample itself, or the cubic Hermite curve through the last two (θ
  and ω at both ends) when τ lies between their stamps, or the latest extrapolated with its ω
  and the acceleration between the last two (fed forward too, bounded);
* the wall clock (a controller in real time): its ticks come irregularly, and ω and the
  acceleration between two samples a fraction of a millisecond apart are noise that soft joints
  would follow (the offset carries M·a). The samples' positions are exact, though: θ, ω and the
  acceleration at τ come from a least-squares parabola through the θ of the samples within
  :data:`FIT_HALF_WINDOW_S` of τ (:meth:`ReferenceTrack.fitted`); past the latest sample (the
  controller is late) the latest θ goes on along its ω, as the controller's own virtual
  trajectory does while its tick is late.

On the wall clock, τ is the wall time at the step's end. The drive does not follow the
reference there itself but a target that re-joins it by a stiff second-order law whose
acceleration it feeds forward (:class:`RejoinFilter`, below): after a stall of either process (a
loaded machine) the reference resumes somewhere else than where it was extrapolated to, or the
simulator finds it well ahead, and soft joints left to correct that jump would take the best
part of a second; the target takes it up in about 30 ms with the arm on it.

In simulated time (lock-step) the drive is given θ and ω of the reference at the step's end
and the change of that ω per step as the acceleration: exactly the controller's virtual
trajectory.

:class:`PliantFollower` keeps that per command group and decides, each step, whether a group
follows its reference or holds still where its target last was: a group holds when its
reference is stale (none for ``command_timeout``, wall time), and does not follow a reference
further than :data:`REFERENCE_JUMP_RAD` from the arm (a controller that has not yet noticed a
reset). ROS-free.

The re-join (:class:`RejoinFilter`): the wall-clock target, re-joined smoothly
------------------------------------------------------------------------------
Soft joints correct a deviation from their target only at the gains' own pace (K = 50 N·m/rad
and D = 20 N·m·s/rad take about D/K = 0.4 s): what makes them track like stiff ones is the
offset torque, which feeds the target's acceleration forward. So the target must be a motion
the arm can follow, with the acceleration that gets it there. On the wall clock the reference
is not one: after a stall of either process it resumes somewhere else than where it was
extrapolated to, and fed as it is, that jump either kicks the arm (its "acceleration" spikes)
or stays in the arm for the best part of a second (not fed).

:class:`RejoinFilter` gives the drive a target x that follows the reference r by a stiff,
critically damped second-order law with the reference's own acceleration fed forward,

    ẍ = a_r + ω_n² (θ_r − x) + 2 ω_n (ω_r − ẋ),

integrated once per step (semi-implicit Euler, the errors taken after a_r's own step). When r
is smooth and x is on it, x = r exactly; a jump is taken up in a few 1/ω_n, by a motion whose
acceleration the offset feeds forward, so the arm stays on x.
(Pushes still meet the soft joints: x does not depend on where the arm is.)

The read delay (:class:`ReadDelay`): a wall-clock lead, when the controller reads a state
-----------------------------------------------------------------------------------------
In real time a pliant arm is driven to the reference at the time the controller will *read*
the state of the step, not at the step's own time: the controller's tracking error compares
its reference at its tick with the newest state it has then, which is that much older. Stiff
velocity servos get the same for free, from their feedback on the measured joints (the arm
ends up leading by the measurement's age, so what the controller measures is on its
reference). The age is not one period: the simulator's and the controller's timers each keep
their own grid, so it is the phase between the two grids plus the transport time, anywhere
between about zero and a period and a half, and fixed for as long as both run. A lead of
the wrong size is a constant error of the hand's speed times the difference.

:class:`ReadDelay` measures it from what the simulator has anyway: when it started and
published each step, and the controller's references, stamped for its tick time plus its
period. From the stamps: the controller's period and tick times; so, for each reference, the
newest step whose state the controller had at its tick, and how long before the tick that
step started. The lead is the median of those ages over the recent references. A state is
taken to reach the controller :data:`STATE_TRANSIT_S` after its publication: the simulator
cannot see when it does, and a reference's transport is no measure of it (it includes the
controller's own tick before it publishes). ROS-free; times are wall-clock (system) seconds.

Units: radians, seconds.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from trajectory_ik.sim.command_groups import CommandGroup
from trajectory_ik.sim.pliant.drive import PliantDrive

#: A reference further than this from the arm is not followed [rad].
REFERENCE_JUMP_RAD = 0.5
#: The acceleration fed forward is at most this many times each joint's velocity limit per
#: second: a jump in ω is not a real acceleration.
MAX_ACCELERATION_PER_VELOCITY_LIMIT = 50.0
#: Consecutive references further apart than this are not interpolated or differentiated [s].
MAX_REFERENCE_GAP_S = 0.1
#: Where the URDF gives no velocity limit, the bound of the acceleration uses this [rad/s].
UNLIMITED_VELOCITY = 1e3
#: Further past the latest reference than this, the extrapolation is linear [s].
QUADRATIC_HORIZON_S = 0.01
#: The wall-clock fit uses the samples within this of τ [s], three at least over
#: FIT_MIN_SPAN_S; FIT_SAMPLES are kept (at 1 kHz: 64 ms).
FIT_HALF_WINDOW_S = 0.01
FIT_MIN_SPAN_S = 0.002
FIT_SAMPLES = 64


@dataclass(frozen=True)
class Sample:
    """One reference: the target θ [rad] and ω [rad/s] for the time ``stamp`` [s]."""

    stamp: float
    theta: np.ndarray
    omega: np.ndarray


class ReferenceTrack:
    """The recent references of one group, evaluated at any time.

    Args:
        acceleration_bound: the largest acceleration fed forward per joint [rad/s²].
    """

    def __init__(self, acceleration_bound: np.ndarray):
        self._bound = acceleration_bound
        self.previous: Optional[Sample] = None
        self.latest: Optional[Sample] = None
        self._acceleration = np.zeros_like(acceleration_bound)
        # The recent samples for the fit, in a ring (stamps −inf: empty).
        self._stamps = np.full(FIT_SAMPLES, -math.inf)
        self._thetas = np.zeros((FIT_SAMPLES, len(acceleration_bound)))
        self._next = 0

    def clear(self) -> None:
        """Forget the references."""
        self.previous = self.latest = None
        self._stamps[:] = -math.inf

    def add(self, sample: Sample) -> None:
        """Take a new reference; one that goes back in time replaces the others."""
        latest = self.latest
        if latest is not None and 0.0 < sample.stamp - latest.stamp <= MAX_REFERENCE_GAP_S \
                and np.abs(sample.theta - latest.theta).max() < REFERENCE_JUMP_RAD:
            self.previous = latest
            gap = sample.stamp - latest.stamp
            self._acceleration = np.clip((sample.omega - latest.omega) / gap, -self._bound,
                                         self._bound)
        else:   # a fresh start: the earlier samples are of another motion
            self.clear()
            self._acceleration = np.zeros_like(self._bound)
        self.latest = sample
        self._stamps[self._next] = sample.stamp
        self._thetas[self._next] = sample.theta
        self._next = (self._next + 1) % FIT_SAMPLES

    def fitted(self, tau: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ, ω and the acceleration at ``tau`` [s] of a parabola fitted to the θ near it.

        The samples within :data:`FIT_HALF_WINDOW_S` of τ (before and after it: a simulator
        catching up evaluates times already past). Past the latest sample by more than
        :data:`FIT_MIN_SPAN_S` (the controller is late), the latest θ continued along its ω:
        what the controller's own virtual trajectory does while its tick is late, so the two
        agree when it resumes. Falls back to :meth:`at` while there are fewer than three
        samples over :data:`FIT_MIN_SPAN_S`.
        """
        latest = self.latest
        if latest is None:
            return self.at(tau)
        ahead = tau - latest.stamp
        if ahead > FIT_MIN_SPAN_S:
            return latest.theta + ahead * latest.omega, latest.omega, np.zeros_like(latest.omega)
        x = self._stamps - tau
        used = np.flatnonzero(np.abs(x) <= FIT_HALF_WINDOW_S)
        x = x[used]
        if used.size < 3 or x.max() - x.min() < FIT_MIN_SPAN_S:
            return self.at(tau)
        powers = np.vander(x, 3, increasing=True)                 # 1, x, x² per sample
        c0, c1, c2 = _solve3(powers.T @ powers, powers.T @ self._thetas[used])
        return c0, c1, np.minimum(np.maximum(2.0 * c2, -self._bound), self._bound)

    def at(self, tau: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θ, ω and the acceleration of the reference at time ``tau`` [s].

        Raises:
            ValueError: if there is no reference.
        """
        latest, previous = self.latest, self.previous
        if latest is None:
            raise ValueError('no reference to evaluate')
        a = self._acceleration
        if previous is not None and previous.stamp <= tau < latest.stamp:
            return (*_hermite(previous, latest, tau), a)
        start = latest if previous is None or tau >= latest.stamp else previous
        h = tau - start.stamp
        near = min(h, QUADRATIC_HORIZON_S)
        return (start.theta + h * start.omega + (h - 0.5 * near) * near * a,
                start.omega + near * a, a)


def _solve3(m: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve the symmetric positive-definite 3×3 system ``m x = rhs`` by its adjugate.

    (What numpy's solve does, without its overhead on so small a matrix: this runs every
    pliant step.)
    """
    (a, b, c), (_, d, e), (_, _, f) = m.tolist()
    adjugate = np.array([[d * f - e * e, c * e - b * f, b * e - c * d],
                         [c * e - b * f, a * f - c * c, b * c - a * e],
                         [b * e - c * d, b * c - a * e, a * d - b * b]])
    return adjugate @ rhs / (a * adjugate[0, 0] + b * adjugate[0, 1] + c * adjugate[0, 2])


def _hermite(first: Sample, second: Sample, tau: float) -> Tuple[np.ndarray, np.ndarray]:
    """The cubic through (θ, ω) at both stamps, and its derivative, at ``tau``."""
    span = second.stamp - first.stamp
    s = (tau - first.stamp) / span
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    theta = (h00 * first.theta + h10 * span * first.omega + h01 * second.theta
             + h11 * span * second.omega)
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    omega = ((d00 * first.theta + d01 * second.theta) / span + d10 * first.omega
             + d11 * second.omega)
    return theta, omega


#: ω_n of the re-join [rad/s]: a jump is 80 % taken up in 3/ω_n (30 ms), 95 % in 60 ms.
REJOIN_FREQUENCY = 100.0


class RejoinFilter:
    """Second-order tracking of a reference by the target (see the module docstring).

    Args:
        time_step: the simulator's Δt [s].
    """

    def __init__(self, time_step: float):
        self._dt = time_step
        self._kp = REJOIN_FREQUENCY * REJOIN_FREQUENCY
        self._kd = 2.0 * REJOIN_FREQUENCY
        self.theta: Optional[np.ndarray] = None
        self.omega: Optional[np.ndarray] = None

    def reset(self) -> None:
        """Forget the target: the next :meth:`step` starts on the reference."""
        self.theta = self.omega = None

    def step(self, theta: np.ndarray, omega: np.ndarray,
             acceleration: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The target at the end of this step, for the reference (θ_r, ω_r, a_r) there.

        Returns:
            ``(theta, omega, acceleration)`` of the target: where it is, how fast it moves and
            the acceleration that took it there this step (the drive's feedforward).
        """
        if self.theta is None:
            self.theta, self.omega = np.array(theta, dtype=float), np.array(omega, dtype=float)
            return self.theta.copy(), self.omega.copy(), np.zeros_like(self.theta)
        dt = self._dt
        # Where the reference's own acceleration alone takes the target this step; the
        # correction acts on what is left, so a target on a smooth reference stays on it.
        omega_fed = self.omega + dt * acceleration
        theta_fed = self.theta + dt * omega_fed
        correction = self._kp * (theta - theta_fed) + self._kd * (omega - omega_fed)
        self.omega = omega_fed + dt * correction
        self.theta = theta_fed + dt * dt * correction
        return self.theta.copy(), self.omega.copy(), acceleration + correction


#: References further apart than this are not consecutive ticks [s].
MAX_TICK_GAP_S = 0.1
#: How many recent steps, references and ages are kept.
STEPS_KEPT = 64
AGES_KEPT = 256
#: The lead is re-estimated after this many new ages (a median costs; the phase drifts slowly).
REESTIMATE_EVERY = 32
#: How long a state takes from the simulator to a waiting controller on one machine [s].
STATE_TRANSIT_S = 0.0001


class ReadDelay:
    """How long after a step starts the controller reads the state it makes.

    Args:
        default: the lead until there is an estimate [s] (one period of the simulator).

    Attributes:
        lead: the current estimate [s].
    """

    def __init__(self, default: float):
        self.lead = float(default)
        self._step_starts = np.full(STEPS_KEPT, -math.inf)
        self._published = np.full(STEPS_KEPT, math.inf)
        self._next_step = 0
        self._periods = np.full(AGES_KEPT, np.nan)
        self._ages = np.full(AGES_KEPT, np.nan)
        self._next = 0
        self._period: Optional[float] = None
        self._last_stamp: Optional[float] = None

    def stepped(self, started: float, published: float) -> None:
        """A step started at ``started`` and its state was published at ``published`` [s]."""
        self._step_starts[self._next_step] = started
        self._published[self._next_step] = published
        self._next_step = (self._next_step + 1) % STEPS_KEPT

    def reference(self, stamp: float) -> None:
        """A reference stamped ``stamp`` arrived [s].

        The stamp is the controller's tick time plus its period (what the reference is for).
        """
        last, self._last_stamp = self._last_stamp, stamp
        if last is None or not 0.0 < stamp - last <= MAX_TICK_GAP_S:
            return
        k = self._next
        self._next = (k + 1) % AGES_KEPT
        self._periods[k] = stamp - last
        if self._period is None:
            self._period = stamp - last
        tick = stamp - self._period
        had = self._published <= tick - STATE_TRANSIT_S   # the states the controller had then
        self._ages[k] = tick - float(self._step_starts[had].max()) if had.any() else np.nan
        if self._next % REESTIMATE_EVERY == 0:
            self._period = float(np.nanmedian(self._periods))
            if not np.all(np.isnan(self._ages)):
                self.lead = float(np.nanmedian(self._ages))


class PliantFollower:
    """Per command group: follow the reference, or hold still (see the module docstring).

    Args:
        groups: the command groups, in command order.
        velocity_limits: every controlled joint's speed limit [rad/s], command order.
        positions: where each group holds until it follows a reference [rad].
        time_step: the simulator's Δt [s].

    Attributes:
        following: per group, whether it follows its reference (not holding).
    """

    def __init__(self, groups: Sequence[CommandGroup], velocity_limits: np.ndarray,
                 positions: np.ndarray, time_step: float = 0.001):
        self.groups = list(groups)
        limits = np.where(np.isfinite(velocity_limits), velocity_limits, UNLIMITED_VELOCITY)
        bound = MAX_ACCELERATION_PER_VELOCITY_LIMIT * limits
        self._tracks = [ReferenceTrack(bound[g.start:g.stop]) for g in self.groups]
        self._dt = time_step
        self._in_sim_time = [True] * len(self.groups)
        self._rejoin = [RejoinFilter(time_step) for _ in self.groups]
        # On the wall clock, when each group's controller reads the state a step makes.
        self.read_delays = [ReadDelay(time_step) for _ in self.groups]
        self.hold(positions)

    def take(self, group: int, stamp: float, theta: np.ndarray, omega: np.ndarray, *,
             sim_time: float, wall_time: float, now: float) -> None:
        """Take a reference for one group.

        Args:
            group: the group's index.
            stamp: the time the reference is for [s].
            theta: the target positions [rad], in the group's joint order.
            omega: the target velocities [rad/s], in the group's joint order.
            sim_time: the simulation's time now [s].
            wall_time: the wall clock's (system) time now [s].
            now: the monotonic time of receipt [s].
        """
        self._in_sim_time[group] = abs(stamp - sim_time) <= abs(stamp - wall_time)
        if not self._in_sim_time[group]:
            self.read_delays[group].reference(stamp)
        self._tracks[group].add(Sample(stamp, np.array(theta, dtype=float),
                                       np.array(omega, dtype=float)))
        self._received[group] = now

    def stepped(self, started: float, published: float) -> None:
        """A step started at ``started`` and published its state at ``published`` [s, wall]."""
        for delay in self.read_delays:
            delay.stepped(started, published)

    def hold(self, positions: np.ndarray) -> None:
        """Every group holds at ``positions`` and forgets its references (reset, mode switch)."""
        self._hold = np.array(positions, dtype=float)
        self._omega = np.zeros_like(self._hold)      # the last targets' ω
        for track in self._tracks:
            track.clear()
        self._received = [-math.inf] * len(self.groups)      # monotonic time [s]
        self.following = [False] * len(self.groups)

    def targets(self, *, sim_time: float, wall_time: float, positions: np.ndarray,
                now: float, timeout: Optional[float]) -> tuple:
        """θ, ω and the acceleration for the coming step.

        Args:
            sim_time: the end of the coming step, in simulated time [s].
            wall_time: its start, in wall-clock (system) time [s]: a wall-clock reference is
                taken when the controller will read the step's state, :attr:`read_delays`
                later.
            positions: the arm's joint positions now (for the jump check) [rad].
            now: monotonic time [s].
            timeout: a reference older than this (wall time) is stale [s]; None: never
                (lock-step).

        Returns:
            ``(theta, omega, acceleration, notes)``, command order (holding groups: their hold
            position, at rest). Notes: what changed, as ``(kind, sentence)``: ``'following'``
            (a group took up its reference), ``'stale'`` (it went stale: holding) and
            ``'far'`` (a reference too far from the arm: not taken).
        """
        theta, omega = self._hold.copy(), np.zeros_like(self._hold)
        acceleration = np.zeros_like(self._hold)
        notes: List[Tuple[str, str]] = []
        for g, group in enumerate(self.groups):
            part = slice(group.start, group.stop)
            was_following, self.following[g] = self.following[g], False
            target = self._target(g, sim_time, wall_time, now, timeout)
            if target is None:
                if was_following:
                    notes.append(('stale', 'pliant: no fresh joint reference for '
                                  f"'{group.name}'; holding still"))
                continue
            jump = float(np.abs(target[0] - positions[part]).max())
            if jump > REFERENCE_JUMP_RAD:
                notes.append(('far', f"joint reference of '{group.name}' ignored: {jump:.2f} "
                              'rad from the arm (a controller not yet resynchronised?); '
                              'holding still'))
                self._tracks[g].clear()
                continue
            self.following[g] = True
            if self._in_sim_time[g]:
                theta[part], omega[part] = target[0], target[1]
                if was_following:   # the change of the targets' ω: what the drive feeds forward
                    acceleration[part] = (target[1] - self._omega[part]) / self._dt
            else:                   # on the wall clock: re-joined smoothly after a stall
                if not was_following:
                    self._rejoin[g].reset()
                theta[part], omega[part], acceleration[part] = self._rejoin[g].step(*target)
            if not was_following:
                notes.append(('following', f"pliant: '{group.name}' follows its joint reference"))
            self._hold[part] = theta[part]
        self._omega = omega
        return theta, omega, acceleration, notes

    def _target(self, g: int, sim_time: float, wall_time: float, now: float,
                timeout: Optional[float]) -> Optional[tuple]:
        """Group g's reference (θ, ω, acceleration) at its τ, or None when it is stale."""
        track = self._tracks[g]
        if track.latest is None or (timeout is not None and now - self._received[g] > timeout):
            return None
        if self._in_sim_time[g]:
            if track.latest.stamp - sim_time > MAX_REFERENCE_GAP_S:
                # For a time well ahead of the step: stamped before the simulation's clock
                # went back (a reset), by a controller that has not yet noticed. Hold.
                return None
            return track.at(sim_time)
        return track.fitted(wall_time + self.read_delays[g].lead)


def pliant_step(drive: PliantDrive, follower: PliantFollower, *, wall_time: float, now: float,
                timeout: Optional[float]) -> List[Tuple[str, str]]:
    """One pliant step of ``drive``'s simulation toward ``follower``'s targets.

    Args:
        drive: the pliant drive.
        follower: the references of its command groups.
        wall_time: the wall-clock (system) time the step starts at [s].
        now: the monotonic time now [s].
        timeout: references older than this are stale [s]; None: never (lock-step).

    Returns:
        The follower's notes (see :meth:`PliantFollower.targets`).
    """
    sim = drive.sim
    theta, omega, acceleration, notes = follower.targets(
        sim_time=sim.time + sim.time_step, wall_time=wall_time,
        positions=sim.joint_positions(), now=now, timeout=timeout)
    drive.step(theta, omega, acceleration=acceleration)
    return notes
