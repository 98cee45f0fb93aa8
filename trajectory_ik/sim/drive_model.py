"""How a real arm's drives answer a velocity command: late, softly, at their own rate.

The simulator's default arm is a perfect velocity source: a command is applied at the next
step, the joint velocity equals it at once, and the state comes back exact. Real drives do
not, and :class:`DriveModel` puts their answer between the commands and the joint motors, and
between the joints and the states a node publishes:

* the drive samples the latest command at its own rate, ``drive_rate`` (500 Hz for a UR, 1 kHz
  for a Franka), and holds it until the next sample;
* a sampled command takes effect ``command_delay`` later (transport, the drive's own cycle);
* the joint velocity follows it through a first-order lag, ``velocity_time_constant``
  (v' = (u − v)/τ, exact over each step: the motors are given the lag's mean velocity over the
  step, so the joint moves each step as far as the continuous lag would);
* states are sent at the drive rate too, measured ``state_delay`` before (stamped with the time
  they were measured), positions rounded to ``encoder_resolution``, velocities the difference
  of two such positions over the drive period, as a drive's differentiator gives them.

Delays are whole simulator steps (rounded), so lock-step runs stay exact and repeatable. A
command delay, a time constant and a resolution may be given per joint; the state delay and
the rate are the drive's (a JointState has one stamp). :data:`DRIVE_PRESETS` are the makers'
public figures (docs/real_robots.md). With everything off (:attr:`DriveSettings.ideal`) the model
does nothing at all.

Units: seconds, hertz, radians (metres for prismatic joints).
"""
from __future__ import annotations

from dataclasses import astuple
from dataclasses import dataclass
from dataclasses import fields
from dataclasses import replace
from typing import Optional, Sequence, Union

import numpy as np

from trajectory_ik.core.errors import SimulationError

#: One number for every joint, or one per joint (a figure, a gain).
Value = Union[float, Sequence[float]]


@dataclass(frozen=True)
class DriveSettings:
    """What the drives do (see the module docstring); every value ≥ 0, 0 = off.

    Attributes:
        command_delay: from a command's sample to its effect [s], one or one per joint.
        state_delay: from a state's measurement to its sending [s].
        velocity_time_constant: the joint velocity's lag behind its command [s], one or per
            joint.
        encoder_resolution: the step of the measured positions [rad or m], one or per joint.
        drive_rate: commands sampled and states sent per second [Hz]; 0: every step.
    """

    command_delay: Value = 0.0
    state_delay: float = 0.0
    velocity_time_constant: Value = 0.0
    encoder_resolution: Value = 0.0
    drive_rate: float = 0.0

    @property
    def ideal(self) -> bool:
        """Whether the drives answer perfectly (nothing to model)."""
        return not any(np.any(np.asarray(value, dtype=float) != 0.0)
                       for value in astuple(self))


#: The makers' public figures, and the ideal arm (docs/real_robots.md, "Drives").
DRIVE_PRESETS = {
    'ideal': DriveSettings(),
    # UR e-Series: RTDE at 500 Hz; a command acts at the controller's next 2 ms cycle, a
    # state is read at the start of one; speedj's acceleration-limited response.
    'ur_like': DriveSettings(command_delay=0.002, state_delay=0.002,
                             velocity_time_constant=0.010, encoder_resolution=1e-5,
                             drive_rate=500.0),
    # Franka (FCI): 1 kHz; a command acts in the next 1 ms cycle, the state is that cycle's.
    'franka_like': DriveSettings(command_delay=0.001, state_delay=0.0,
                                 velocity_time_constant=0.002, encoder_resolution=1e-6,
                                 drive_rate=1000.0),
}
#: The figures a drive is made of, by name (arm_sim's parameters).
FIGURES = tuple(figure.name for figure in fields(DriveSettings))


def with_preset(preset: str, **figures: Value) -> DriveSettings:
    """The drive of ``preset`` (one of :data:`DRIVE_PRESETS`), with the figures given.

    Each figure given and not 0 replaces the preset's.

    Raises:
        SimulationError: for an unknown preset or figure.
    """
    if preset not in DRIVE_PRESETS:
        raise SimulationError(f'unknown drive_preset {preset!r} '
                              f'(one of {", ".join(DRIVE_PRESETS)})')
    unknown = set(figures) - set(FIGURES)
    if unknown:
        raise SimulationError(f'unknown drive figures {sorted(unknown)}')
    given = {name: value for name, value in figures.items()
             if np.any(np.asarray(value, dtype=float) != 0.0)}
    return replace(DRIVE_PRESETS[preset], **given)


@dataclass
class DriveReading:
    """A state as the drive sends it.

    Attributes:
        stamp: when it was measured [s] (simulated time).
        positions: the joint positions [rad or m], rounded to the encoder resolution.
        velocities: the joint velocities [rad/s or m/s].
    """

    stamp: float
    positions: np.ndarray
    velocities: np.ndarray


def per_joint(value: Value, dof: int, what: str) -> np.ndarray:
    """One value per joint from a number or a list of ``dof`` numbers, each finite and ≥ 0.

    (Drive figures, pliant gains.)

    Raises:
        SimulationError: on anything else (one sentence naming ``what``).
    """
    if isinstance(value, (bool, str)):
        raise SimulationError(f'{what} must be a number or {dof} numbers, got {value!r}')
    try:
        result = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SimulationError(f'{what} must be a number or {dof} numbers, got {value!r}') from None
    if result.size == 1:
        result = np.full(dof, result.item())
    if result.shape != (dof,):
        raise SimulationError(f'{what} needs one number or {dof} (one per joint), '
                              f'got {result.size}')
    if not np.all(np.isfinite(result)) or np.any(result < 0.0):
        raise SimulationError(f'{what} must be finite and >= 0, got {result.tolist()}')
    return result


class DriveModel:
    """The drives of the controlled joints, stepped with the simulator (module docstring).

    Args:
        settings: the :class:`DriveSettings`.
        dof: how many controlled joints.
        time_step: the simulator's step [s].

    Attributes:
        steps_per_state: simulator steps per sample of the drive.
        latest: the :class:`DriveReading` sent last (after the last sending step).
    """

    def __init__(self, settings: DriveSettings, dof: int, time_step: float):
        self.dof = dof
        self._dt = time_step
        rate = float(per_joint(settings.drive_rate, 1, 'drive_rate')[0])
        state_delay = float(per_joint(settings.state_delay, 1, 'state_delay')[0])
        self.steps_per_state = max(1, int(round(1.0 / (rate * time_step)))) if rate > 0 else 1
        self._command_delay = np.round(per_joint(settings.command_delay, dof, 'command_delay')
                                       / time_step).astype(int)
        self._state_delay = int(round(state_delay / time_step))
        tau = per_joint(settings.velocity_time_constant, dof, 'velocity_time_constant')
        with np.errstate(divide='ignore'):
            # Over a step the lag closes this share of the gap at its end, and on average:
            self._alpha = np.where(tau > 0.0, -np.expm1(-time_step / np.maximum(tau, 1e-300)),
                                   1.0)
            self._mean_alpha = np.where(tau > 0.0, 1.0 - self._alpha * tau / time_step, 1.0)
        self._resolution = per_joint(settings.encoder_resolution, dof, 'encoder_resolution')
        self._commands = np.zeros((int(self._command_delay.max()) + 1, dof))
        self._states = [(0.0, np.zeros(dof), np.zeros(dof))] * (self._state_delay + 1)
        self._held = np.zeros(dof)       # the command the drive sampled last
        self._velocity = np.zeros(dof)   # the lagged velocity the motors follow
        self._last_sent: Optional[np.ndarray] = None
        self._steps = 0                  # steps since the reset
        self.latest = self._send()

    def reset(self, time: float, positions: np.ndarray) -> None:
        """Start afresh at rest at ``positions`` [rad or m] at ``time`` [s]."""
        self._commands[:] = 0.0
        self._states = [(time, np.array(positions, dtype=float), np.zeros(self.dof))] * (
            self._state_delay + 1)
        self._held[:] = 0.0
        self._velocity[:] = 0.0
        self._last_sent = None
        self._steps = 0
        self.latest = self._send()

    def applied(self, command: np.ndarray) -> np.ndarray:
        """The velocity the joint motors follow in the step about to be taken.

        Args:
            command: the latest velocity command received [rad/s or m/s].
        """
        if self._steps % self.steps_per_state == 0:
            self._held = np.array(command, dtype=float)
        commands = self._commands
        commands[1:] = commands[:-1]
        commands[0] = self._held
        delayed = commands[self._command_delay, np.arange(self.dof)]
        mean = self._velocity + self._mean_alpha * (delayed - self._velocity)
        self._velocity += self._alpha * (delayed - self._velocity)
        return mean

    def measured(self, time: float, positions: np.ndarray, velocities: np.ndarray) -> None:
        """Note the true state at the end of a step (and send a state when :meth:`sends`).

        Args:
            time: the simulated time at its end [s].
            positions: the true joint positions then [rad or m].
            velocities: the true joint velocities then [rad/s or m/s].
        """
        self._states = self._states[1:] + [(time, np.array(positions, dtype=float),
                                            np.array(velocities, dtype=float))]
        self._steps += 1
        if self.sends():
            self.latest = self._send()

    def sends(self) -> bool:
        """Whether the drive sent a state after the last step.

        At its rate, from the one measured at its reset on (sent ``state_delay`` after it).
        """
        return self._steps % self.steps_per_state == 0 and self._steps >= self._state_delay

    def _send(self) -> DriveReading:
        """The state sent now: measured ``state_delay`` ago, as the encoders read it."""
        stamp, positions, velocities = self._states[0]
        resolution = self._resolution
        quantised = np.where(resolution > 0.0, np.round(positions / np.where(
            resolution > 0.0, resolution, 1.0)) * resolution, positions)
        if np.any(resolution > 0.0):
            if self._last_sent is None:
                differenced = np.zeros(self.dof)
            else:
                differenced = (quantised - self._last_sent) / (self.steps_per_state * self._dt)
            velocities = np.where(resolution > 0.0, differenced, velocities)
        self._last_sent = quantised
        return DriveReading(stamp, quantised, np.array(velocities))
