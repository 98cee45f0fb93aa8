"""Checked conversions of user-given numbers: finite arrays, unit quaternions, times, limits.

Each returns a new float value or raises :class:`~.errors.TrajectoryError` with one sentence
naming the value.
"""
from __future__ import annotations

import math

import numpy as np

from trajectory_ik.core.errors import TrajectoryError


def finite_array(value, name: str, shape: tuple) -> np.ndarray:
    """Return ``value`` as a new finite float array of ``shape``, or raise TrajectoryError.

    A ``None`` in ``shape`` accepts any length along that axis.
    """
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise TrajectoryError(f'{name} must be numeric, got {value!r} ({error}).') from None
    if len(array.shape) != len(shape) or any(
            size is not None and size != actual for size, actual in zip(shape, array.shape)):
        wanted = '(' + ', '.join('N' if size is None else str(size) for size in shape) + (
            ',)' if len(shape) == 1 else ')')
        raise TrajectoryError(f'{name} must have shape {wanted}, got shape {array.shape}.')
    if not np.all(np.isfinite(array)):
        raise TrajectoryError(f'{name} must be finite, got {array.tolist()}.')
    return array


def unit_quaternions(value, name: str, shape: tuple) -> np.ndarray:
    """Return quaternion(s) ``value`` (xyzw, last axis) normalised, or raise TrajectoryError."""
    array = finite_array(value, name, shape)
    norms = np.linalg.norm(array, axis=-1, keepdims=True)
    if np.any(norms < 1e-12):
        raise TrajectoryError(f'{name} contains a zero quaternion, which is no rotation.')
    return array / norms


def finite_time(value, name: str) -> float:
    """Return ``value`` as a finite float, or raise TrajectoryError."""
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise TrajectoryError(f'{name} must be a number of seconds, got {value!r}.') from None
    if not math.isfinite(result):
        raise TrajectoryError(f'{name} must be finite, got {result}.')
    return result


def positive_number(value, name: str, error: type = TrajectoryError) -> float:
    """Return ``value`` as a finite float > 0, or raise ``error`` saying why not."""
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise error(f'{name} must be a number, got {value!r}.') from None
    if not (math.isfinite(result) and result > 0.0):
        raise error(f'{name} must be a finite number > 0, got {result}.')
    return result
