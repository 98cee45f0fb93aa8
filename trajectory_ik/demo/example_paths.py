"""Test paths for the hand: circle, figure-eight, square and line, as timed waypoints.

Each function returns ``(times [s], positions (N,3) [m], velocities (N,3) [m/s])`` sampled
every ``sample_period`` along a path that starts at ``start`` (the hand's position), speeds up
smoothly over ``ramp`` seconds, runs at ``speed`` and slows down again to stop where it began.
The plane of the path is spanned by the unit vectors ``axes[0]`` and ``axes[1]``.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

DEFAULT_AXES = ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0))   # the y-z plane, in front of the arm


def _arc_length_profile(length: float, speed: float, ramp: float, sample_period: float):
    """s(t) and ds/dt along a path of ``length``: cosine speed ramps, then cruise."""
    if speed <= 0 or sample_period <= 0:
        raise ValueError('speed and sample_period must be positive')
    ramp = min(ramp, length / speed)  # short paths: ramp up and straight down
    cruise = max(0.0, (length - speed * ramp) / speed)  # each ramp covers speed·ramp/2
    duration = 2.0 * ramp + cruise
    times = np.arange(1, int(math.ceil(duration / sample_period)) + 1) * sample_period
    times[-1] = duration

    def profile(t):
        if t < ramp:   # v = speed (1 − cos(πt/ramp))/2
            return (speed * (t - ramp / math.pi * math.sin(math.pi * t / ramp)) / 2,
                    speed * (1 - math.cos(math.pi * t / ramp)) / 2)
        if t < ramp + cruise:
            return speed * ramp / 2 + speed * (t - ramp), speed
        tau = duration - t
        s, v = profile(tau) if tau < ramp else (speed * ramp / 2, speed)
        return length - s, v

    s_and_v = np.array([profile(t) for t in times])
    scale = length / (speed * ramp + speed * cruise) if ramp + cruise > 0 else 1.0
    return times, s_and_v[:, 0] * scale, s_and_v[:, 1] * scale


def _sample(shape: Callable, length: float, start, axes, speed, ramp, sample_period):
    """Sample a unit-speed-parametrised closed shape (s in [0, length]) in the plane."""
    e1, e2 = (np.asarray(a, dtype=float) / np.linalg.norm(a) for a in axes)
    times, s, v = _arc_length_profile(length, speed, ramp, sample_period)
    uv, duv = shape(s)
    origin = np.asarray(start, dtype=float) - (shape(np.zeros(1))[0][0, 0] * e1
                                               + shape(np.zeros(1))[0][0, 1] * e2)
    positions = origin + uv[:, :1] * e1 + uv[:, 1:] * e2
    velocities = (duv[:, :1] * e1 + duv[:, 1:] * e2) * v[:, None]
    return times, positions, velocities


def circle(start: Sequence[float], *, radius: float = 0.1, speed: float = 0.2,
           turns: float = 1.0, ramp: float = 0.5, axes=DEFAULT_AXES,
           sample_period: float = 0.02):
    """A circle through ``start``, ``turns`` times round (see the module docstring)."""
    def shape(s):
        phi = s / radius
        uv = np.stack([radius * (np.cos(phi) - 1.0), radius * np.sin(phi)], axis=1)
        duv = np.stack([-np.sin(phi), np.cos(phi)], axis=1)
        return uv, duv
    return _sample(shape, 2 * math.pi * radius * turns, start, axes, speed, ramp,
                   sample_period)


def figure_eight(start: Sequence[float], *, size: float = 0.1, speed: float = 0.2,
                 ramp: float = 0.5, axes=DEFAULT_AXES, sample_period: float = 0.02):
    """A figure-eight (lemniscate of Gerono, ``size`` across each lobe) through ``start``."""
    def curve(phi):
        return np.stack([size * np.sin(phi), size * np.sin(phi) * np.cos(phi)], axis=1)

    fine = np.linspace(0.0, 2 * math.pi, 20001)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve(fine), axis=0), axis=1))])

    def shape(s):
        phi = np.interp(s, arc, fine)
        d = np.stack([size * np.cos(phi), size * np.cos(2 * phi)], axis=1)
        return curve(phi), d / np.linalg.norm(d, axis=1, keepdims=True)
    return _sample(shape, arc[-1], start, axes, speed, ramp, sample_period)


def square(start: Sequence[float], *, side: float = 0.1, speed: float = 0.2,
           axes=DEFAULT_AXES, sample_period: float = 0.02):
    """A square with sharp corners through ``start``, at constant ``speed`` (no ramps).

    Velocities are omitted at the corners' sharpness: the returned velocities are the
    segment directions times ``speed`` (discontinuous at the corners, as a square is).
    """
    corners = np.array([[0, 0], [side, 0], [side, side], [0, side], [0, 0]], dtype=float)
    e1, e2 = (np.asarray(a, dtype=float) / np.linalg.norm(a) for a in axes)
    start = np.asarray(start, dtype=float)
    times, s, _ = _arc_length_profile(4 * side, speed, 0.0, sample_period)   # no ramps
    segment = np.minimum((s // side).astype(int), 3)
    frac = (s - segment * side) / side
    uv = corners[segment] + (corners[segment + 1] - corners[segment]) * frac[:, None]
    direction = (corners[segment + 1] - corners[segment]) / side
    positions = start + uv[:, :1] * e1 + uv[:, 1:] * e2
    velocities = (direction[:, :1] * e1 + direction[:, 1:] * e2) * speed
    velocities[-1] = 0.0
    return times, positions, velocities


def line(start: Sequence[float], end: Sequence[float], *, speed: float = 0.2,
         ramp: float = 0.5, sample_period: float = 0.02):
    """A straight line from ``start`` to ``end`` (unlike the others, it does not come back)."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    length = float(np.linalg.norm(end - start))
    direction = (end - start) / length if length > 0 else np.zeros(3)
    times, s, v = _arc_length_profile(length, speed, ramp, sample_period)
    return times, start + s[:, None] * direction, v[:, None] * direction
