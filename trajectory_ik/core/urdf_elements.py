"""The elements of a URDF robot description, as :mod:`.urdf` reads them (plain data).

Poses (``origin``) are 4×4 homogeneous matrices, ``None`` where the element has no
``<origin>``. Units as in URDF: metres, radians, kilograms, kg·m², newtons (N·m), m/s (rad/s).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np


@dataclass(frozen=True)
class Box:
    """Box geometry. Attributes: size: edge lengths (3,) [m]."""

    size: np.ndarray


@dataclass(frozen=True)
class Cylinder:
    """Cylinder geometry about z. Attributes: radius [m]; length [m]."""

    radius: float
    length: float


@dataclass(frozen=True)
class Sphere:
    """Sphere geometry. Attributes: radius [m]."""

    radius: float


@dataclass(frozen=True)
class Mesh:
    """Mesh geometry. Attributes: filename (as written); scale (3,), None where not given."""

    filename: str
    scale: Optional[np.ndarray] = None


@dataclass(frozen=True)
class Geometry:
    """One shape: exactly one of box, cylinder, sphere and mesh is set."""

    box: Optional[Box] = None
    cylinder: Optional[Cylinder] = None
    sphere: Optional[Sphere] = None
    mesh: Optional[Mesh] = None


@dataclass(frozen=True)
class Material:
    """A material. Attributes: name; color: RGBA (4,) or None; texture: filename or None."""

    name: str
    color: Optional[np.ndarray] = None
    texture: Optional[str] = None


@dataclass(frozen=True)
class Visual:
    """A visual element. Attributes: name (or None); origin; geometry; material (or None)."""

    name: Optional[str]
    origin: Optional[np.ndarray]
    geometry: Geometry
    material: Optional[Material] = None


@dataclass(frozen=True)
class Collision:
    """A collision element. Attributes: name (or None); origin; geometry."""

    name: Optional[str]
    origin: Optional[np.ndarray]
    geometry: Geometry


@dataclass(frozen=True)
class Inertial:
    """Mass [kg], centre-of-mass frame (4×4; None: identity), inertia there (3×3) [kg·m²]."""

    mass: float
    origin: Optional[np.ndarray]
    inertia: np.ndarray


@dataclass(frozen=True)
class Link:
    """A link. Attributes: name; inertial (or None); visuals; collisions."""

    name: str
    inertial: Optional[Inertial]
    visuals: Tuple[Visual, ...]
    collisions: Tuple[Collision, ...]


@dataclass(frozen=True)
class Limit:
    """Joint limits, None where omitted: lower, upper [rad or m], velocity, effort."""

    effort: Optional[float]
    velocity: Optional[float]
    lower: Optional[float]
    upper: Optional[float]


@dataclass(frozen=True)
class Dynamics:
    """Joint dynamics, None where omitted: damping [N·m·s/rad or N·s/m], friction."""

    damping: Optional[float]
    friction: Optional[float]


@dataclass(frozen=True)
class Mimic:
    """A mimicking joint: position = multiplier · (joint's position) + offset."""

    joint: str
    multiplier: float
    offset: float


@dataclass(frozen=True)
class Joint:
    """A joint.

    Attributes:
        name, type, parent, child: as in the URDF (``type`` one of :data:`JOINT_TYPES`).
        origin: the child link frame in the parent link frame at position 0 (4×4), or None.
        axis: the unit axis (3,) in the joint frame, or None where the URDF gives none (x).
        limit, dynamics, mimic: or None.
    """

    name: str
    type: str
    parent: str
    child: str
    origin: Optional[np.ndarray]
    axis: Optional[np.ndarray]
    limit: Optional[Limit]
    dynamics: Optional[Dynamics]
    mimic: Optional[Mimic]


@dataclass(frozen=True)
class Robot:
    """The ``<robot>`` element. Attributes: name; links; joints; materials (named, top level)."""

    name: str
    links: Tuple[Link, ...]
    joints: Tuple[Joint, ...]
    materials: Tuple[Material, ...]
