"""The settings of collision avoidance, each declared once (a run-time ROS parameter each).

:class:`CollisionSettings` is what :class:`~trajectory_ik.core.collision.avoidance.
CollisionAvoidance` runs with; ik_controller declares its parameters from these fields, as it
does those of :class:`~trajectory_ik.core.controller_settings.ControllerSettings`.

Units: metres, seconds.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from trajectory_ik.core.collision.pairs import parse_link_pairs
from trajectory_ik.core.declarations import declarations
from trajectory_ik.core.declarations import setting
from trajectory_ik.core.declarations import UNSET
from trajectory_ik.core.errors import ParameterError


@dataclass
class CollisionSettings:
    """Collision avoidance settings; every field is a run-time ROS parameter of ik_controller.

    Defaults, and why: d_s = 2 cm covers the tracking error (< 1 mm), the differences of convex
    hulls and of PyBullet's shape margins (~1–2 mm) and leaves room for what is not modelled;
    d_i = 10 cm and ξ = 0.5 m/s make a pair brake over its last 8 cm at most at
    ξ²/(d_i − d_s) ≈ 3 m/s², well within the arm's acceleration, and leave pairs farther than
    10 cm costing nothing.

    Raises:
        ParameterError: when the influence distance is not beyond the safety distance, or a
            pair entry is not two names.
    """

    collision_avoidance: bool = setting(
        True, 'keep the arm off itself and the obstacles (self-collision from the URDF '
        '<collision> geometry, obstacles from ~/obstacles and the obstacles.* parameters)')
    safety_distance: float = setting(
        0.02, 'd_s [m]: no commanded step brings two checked bodies closer than this',
        low=0.0, high=1.0)
    influence_distance: float = setting(
        0.10, 'd_i [m], > safety_distance: pairs closer than this constrain the step (velocity '
        'damper); farther ones cost nothing', low=0.0, strict_low=True, high=2.0)
    approach_speed: float = setting(
        0.5, 'ξ [m/s]: how fast a pair may approach at the influence distance (to 0 at the '
        'safety distance)', low=0.0, strict_low=True, high=10.0)
    disabled_collision_pairs: Optional[list] = setting(
        UNSET, "link pairs 'link_a link_b' not to check, beyond the automatic list (adjacent "
        'links, links always in contact)', kind='string[]', default_text='[] (none)')
    enabled_collision_pairs: Optional[list] = setting(
        UNSET, "link pairs 'link_a link_b' to check although the automatic list leaves them "
        'out', kind='string[]', default_text='[] (none)')

    def __post_init__(self):
        for name in ('safety_distance', 'influence_distance', 'approach_speed'):
            declaration = declarations(CollisionSettings)[name]
            error = declaration.check(declaration.coerce(getattr(self, name)))
            if error:
                raise ParameterError(f'{name}: {error}')
        if not self.influence_distance > self.safety_distance:
            raise ParameterError(f'influence_distance ({self.influence_distance:g} m) must be '
                                 f'larger than safety_distance ({self.safety_distance:g} m)')
        self.disabled = parse_link_pairs(self.disabled_collision_pairs or [],
                                         'disabled_collision_pairs')
        self.enabled = parse_link_pairs(self.enabled_collision_pairs or [],
                                        'enabled_collision_pairs')
