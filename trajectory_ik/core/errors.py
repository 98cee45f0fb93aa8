"""The package's exceptions: one base, so a caller (a node's ``main``) catches one type.

Each carries one sentence that says what is wrong, fit to show a user as it is.
"""
from __future__ import annotations


class TrajectoryIKError(Exception):
    """Base of every error this package raises on purpose (bad input, unusable robots)."""


class RobotModelError(TrajectoryIKError, ValueError):
    """A robot description that cannot be used."""


class TrajectoryError(TrajectoryIKError, ValueError):
    """A trajectory, target or limit that cannot be used."""


class ParameterError(TrajectoryIKError, ValueError):
    """A parameter value that cannot be used (named, with what was expected)."""


class SimulationError(TrajectoryIKError, RuntimeError):
    """The simulation cannot do what was asked."""


class MeshError(SimulationError):
    """A mesh of the robot description that cannot be used."""


class RecordingError(TrajectoryIKError):
    """A recording that cannot be written or read."""


class ObstacleError(TrajectoryIKError, ValueError):
    """An obstacle that cannot be used (its shape, size, pose or frame)."""
