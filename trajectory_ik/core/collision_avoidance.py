"""Collision avoidance: the IK step constrained so that no two bodies come closer than d_s.

Each tick, every checked pair (self-collision pairs of :mod:`.collision_pairs`, and every link
against every obstacle) whose distance d is below the influence distance d_i gets a velocity
damper (Faverjon & Tournassoud 1987; Kanehiro, Lamiraux, Kanoun, Yoshida & Laumond 2008):

    d' ≥ −ξ (d − d_s) / (d_i − d_s),   on the step:   J_d Δθ ≥ −ξ Δt (d − d_s) / (d_i − d_s),

with J_d = nᵀ (J_b(p_b) − J_a(p_a)) from the witness points (:mod:`.collision_model`) and ξ the
approach speed allowed at d_i. A pair at d_i may approach at ξ, one at d_s not at all; one
already inside d_s must move apart (at most at that rate). Since ξ Δt < d_i − d_s, every step
that meets its rows keeps d − d_s > 0 to first order: the distance decays towards d_s. Every
step is then checked on the true distances (:func:`constrained_step.safe_step`), which is what
makes the promise hold where first order does not (curved surfaces, a witness point jumping
along a flat contact): no pair ends closer than its row allowed, less :data:`SAFETY_SLACK`.

The step:

* no pair within d_i (or avoidance off): today's step, the very object
  :func:`differential_ik.solve_step` returned (bit-identical);
* pairs within d_i, and today's step meets every row: today's step, unchanged;
* otherwise the step minimising the same weighted, damped least-squares objective,

      ½ (Δθ − Δθ*)ᵀ (Jᵀ J + λ² W) (Δθ − Δθ*),

  whose unconstrained minimum Δθ* is today's step (without the clamp-and-resolve of the joint
  limits, which join as bounds instead), subject to the damper rows and to per-joint bounds:
  the joint limits as the tick approaches them, the velocity limits and the acceleration limit
  (from the last target velocity). Solved exactly (:mod:`.kernels.least_distance`). The hand
  slides along an obstacle where the task allows, slows where it cannot, stops at d_s.

If the rows and bounds cannot all hold (an obstacle appeared in front of a fast arm, a pair
inside d_s that cannot separate), safety wins over smoothness, in this order: the damper's rows
are relaxed to the safety distance itself (inside it: "no closer"); then the acceleration bound
is widened, then dropped (:attr:`releases_acceleration` tells the controller to skip its
acceleration limit for that tick); then the step is zero.

Units: metres, radians, seconds.

Why this module is a little over 400 lines: it is one concept, the constrained step and its
fallbacks in order; the geometry, the pairs, the distances, the settings and the constrained
solve are in their own modules.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, List, Optional, Tuple

import numpy as np

from trajectory_ik.core.collision_model import CollisionModel
from trajectory_ik.core.collision_model import PairDistance
from trajectory_ik.core.collision_model import PairMemory
from trajectory_ik.core.collision_pairs import DEFAULT_SAMPLES
from trajectory_ik.core.collision_pairs import SelfCollisionPairs
from trajectory_ik.core.collision_settings import CollisionSettings
from trajectory_ik.core.constrained_step import safe_step
from trajectory_ik.core.constrained_step import StepBounds
from trajectory_ik.core.differential_ik import IKSettings
from trajectory_ik.core.differential_ik import IKStep
from trajectory_ik.core.differential_ik import solve_step
from trajectory_ik.core.errors import ObstacleError
from trajectory_ik.core.obstacles import Obstacle
from trajectory_ik.core.robot_model import RobotModel

# The smallest λ of the QP's metric: with λ = 0 (adaptive damping far from singularities) JᵀJ
# alone is singular in the null space; this keeps the metric definite there [m/rad].
MIN_METRIC_DAMPING = 1e-3
# A row met to within this [m] counts as met (rounding of Δθ* and of the rows).
ROW_TOLERANCE = 1e-12
# A true distance this close to its allowed value counts as meeting it [m]: above the noise of
# coal's distances apart (GJK to 1e-9), far below anything physical. Overlapping shapes get
# their depth from EPA, whose answer for a deep, degenerate overlap (a link inside a coaxial
# cylinder) depends on its starting guess by up to ~1e-5 m.
DISTANCE_TOLERANCE = 1e-8
OVERLAP_TOLERANCE = 1e-4
# A step may end a pair this much closer than its damper row asked [m] (checked on the true
# distances): what one linearised step misses while sliding along a surface is a few
# micrometres, and correcting that would cost a QP round most ticks of a slide.
SAFETY_SLACK = 5e-6
# The rows ask at most this much more than first order, for what the last step lost to
# curvature [m] (more, as when a witness point jumps along a flat contact, is the check's job).
MAX_CURVATURE_MARGIN = 2e-5
# A row added after the check aims this many times the shortfall beyond where first order fell
# short: the next linearisation falls short too, and aiming beyond settles it in one round.
AIM = 2.0
# The acceleration bound is kept this much inside the controller's own limit, so that limit
# finds nothing left to scale.
ACCELERATION_MARGIN = 1.0 - 1e-9


@dataclass(frozen=True)
class ClosestPair:
    """The closest checked pair of a tick, when one is within the influence distance.

    Attributes:
        body_a, body_b: the two bodies: link names, or obstacle labels ('namespace/id').
        distance: their signed distance [m] (negative: overlapping).
    """

    body_a: str
    body_b: str
    distance: float


class CollisionAvoidance:
    """The velocity-damper constraints and the constrained step (see the module docstring).

    Args:
        model: the robot.
        settings: the initial :class:`CollisionSettings`.
        obstacles: the initial obstacles.
        urdf_directory: where relative collision-mesh filenames start.
        samples: random configurations for the disabled-pair list.

    Attributes:
        collision: the :class:`CollisionModel`.
        self_pairs: the :class:`SelfCollisionPairs` (the disabled-pair list).
        closest: the closest pair within the influence distance at the last step, or None.
        active_pairs: how many pairs were within the influence distance at the last step.
        constrained: whether the last step had to be changed.
        releases_acceleration: whether the last step needs the controller's acceleration limit
            skipped (safety before smoothness).
        rejected: obstacles of the last :meth:`set_obstacles` left out, with the reason.

    Raises:
        RobotModelError, MeshError: on collision geometry that cannot be used.
        ParameterError: on pair lists that name unknown links.
    """

    def __init__(self, model: RobotModel, settings: Optional[CollisionSettings] = None,
                 obstacles: Iterable[Obstacle] = (), *, urdf_directory: Optional[str] = None,
                 samples: int = DEFAULT_SAMPLES):
        self.model = model
        self.collision = CollisionModel(model, urdf_directory=urdf_directory)
        self.self_pairs = SelfCollisionPairs(self.collision, samples=samples)
        self.settings = settings or CollisionSettings()
        self._link_pairs = self.link_pairs(self.settings)
        self.closest: Optional[ClosestPair] = None
        self.active_pairs = 0
        self.constrained = False
        self.releases_acceleration = False
        self.rejected: List[Tuple[Obstacle, str]] = []
        self._pending = None
        self._cache_key = None
        self._tick_theta = None
        self._previous = None
        self.set_obstacles(obstacles)
        self._apply_obstacles()

    # -- configuration --------------------------------------------------------------------------

    def link_pairs(self, settings: CollisionSettings) -> set:
        """The link pairs ``settings`` check. Raises ParameterError on unknown link names."""
        return self.self_pairs.pairs(settings.safety_distance, settings.disabled,
                                     settings.enabled)

    def update_settings(self, settings: CollisionSettings) -> None:
        """Apply new settings (between ticks). Raises ParameterError on unknown link names."""
        link_pairs = self.link_pairs(settings)
        self.settings = settings
        if link_pairs != self._link_pairs:
            self._link_pairs = link_pairs
            self._rebuild_pairs()

    def set_obstacles(self, obstacles: Iterable[Obstacle]) -> None:
        """Replace the obstacles; they take effect at the next step (safe from any thread)."""
        self._pending = tuple(obstacles)

    def check_obstacle(self, obstacle: Obstacle) -> None:
        """Raise :class:`ObstacleError` if ``obstacle``'s frame is not a link of the robot."""
        self.collision.frame_placement(obstacle.frame_id)

    def _apply_obstacles(self) -> None:
        pending, self._pending = self._pending, None
        if pending is None:
            return
        usable, self.rejected = [], []
        for obstacle in pending:
            try:
                self.check_obstacle(obstacle)
                usable.append(obstacle)
            except ObstacleError as exc:
                self.rejected.append((obstacle, str(exc)))
        self.collision.set_obstacles(usable)
        self._rebuild_pairs()

    def _rebuild_pairs(self) -> None:
        """The body pairs to check: self pairs, then obstacles against what they can meet."""
        collision = self.collision
        pairs = self.self_pairs.body_pairs(self._link_pairs)
        robot = range(collision.robot_body_count)
        obstacles = range(collision.robot_body_count, len(collision.bodies))
        checked = {frozenset(p) for p in self._link_pairs}
        for k in obstacles:
            body = collision.bodies[k]
            for r in robot:
                link = collision.bodies[r].link
                # An obstacle fixed in a moving link is part of that link: it meets what the
                # link meets. One fixed in the base (or a link rigid with it) meets every link.
                if collision.bodies[r].joint == body.joint:
                    continue
                if body.joint != 0 and body.link != link and \
                        frozenset((body.link, link)) not in checked:
                    continue
                pairs.append((r, k))
            pairs += [(j, k) for j in obstacles
                      if j < k and collision.bodies[j].joint != body.joint]
        self._pairs = pairs
        self._pair_a, self._pair_b = collision.pair_index_arrays(pairs)
        levers = collision.pair_levers(pairs)
        self._memory = PairMemory(len(pairs), self.model.dof, levers)
        self._levers = dict(zip(pairs, levers))
        self._cache_key = None

    @property
    def checked_pairs(self) -> List[Tuple[str, str]]:
        """The body pairs checked, by name (link names, obstacle labels)."""
        bodies = self.collision.bodies
        return [(bodies[a].name, bodies[b].name) for a, b in self._pairs]

    # -- distances ------------------------------------------------------------------------------

    def close_pairs(self, theta: np.ndarray, reach: float) -> List[Tuple[Tuple[int, int],
                                                                         PairDistance]]:
        """Every checked body pair closer than ``reach`` [m] at ``theta``, with its distance."""
        collision = self.collision
        collision.update(theta)
        found, _ = collision.candidates(self._pair_a, self._pair_b, reach, self._memory)
        close = []
        for index in found.tolist():
            pair = self._pairs[index]
            distance = collision.distance(*pair)
            self._memory.remember(index, theta, distance.distance)
            if distance.distance < reach:
                close.append((pair, distance))
        return close

    def _rows(self, theta: np.ndarray) -> tuple:
        """``(pairs, J_d rows, distances)`` of the pairs within d_i at ``theta`` (cached per θ).

        Also sets :attr:`closest`.
        """
        key = (theta.tobytes(), self.settings.influence_distance)
        if key != self._cache_key:
            if self._cache_key is not None:
                self._previous = (theta.copy(),) + self._cached[:3]
            close = self.close_pairs(theta, self.settings.influence_distance)
            pairs = [c[0] for c in close]
            rows = self.collision.distance_rows(pairs, [c[1] for c in close])
            distances = np.array([c[1].distance for c in close])
            closest = None
            if close:
                pair, nearest = min(close, key=lambda c: c[1].distance)
                bodies = self.collision.bodies
                closest = ClosestPair(bodies[pair[0]].name, bodies[pair[1]].name,
                                      nearest.distance)
            self._cached = (pairs, rows, distances, closest)
            self._cache_key = key
        self.closest = self._cached[3]
        return self._cached[:3]

    def _curvature(self, theta: np.ndarray, pairs: list, distances: np.ndarray) -> np.ndarray:
        """How much closer each pair came in the last step than its row predicted [m] (≥ 0).

        While a hand slides along a surface this is nearly the same from tick to tick (the
        surface's, and the joints', curvature): asking that much more of the rows this tick
        saves re-solving after the check.
        """
        previous = self._previous
        extra = np.zeros(len(pairs))
        if previous is None:
            return extra
        theta_before, pairs_before, rows_before, distances_before = previous
        index = {pair: k for k, pair in enumerate(pairs_before)}
        moved = theta - theta_before
        for k, pair in enumerate(pairs):
            j = index.get(pair)
            if j is not None:
                predicted = distances_before[j] + rows_before[j] @ moved
                extra[k] = min(max(predicted - distances[k], 0.0), MAX_CURVATURE_MARGIN)
        return extra

    def _missed(self, theta: np.ndarray, pairs: list, rows: np.ndarray, distances: np.ndarray):
        """The check of :func:`constrained_step.safe_step`: true distances at θ + Δθ.

        Each pair must end the step where its row put it, d + b, to within
        :data:`SAFETY_SLACK`; a pair already inside d_s must come no closer at all. A pair that
        cannot miss that in this step is not queried: its distance changes by at most
        m = Σ_k lever_k·|Δθ_k| (:meth:`CollisionModel.pair_levers`), and by its row's J_d·Δθ
        to within 2m.
        """
        collision = self.collision
        inside = distances < self.settings.safety_distance
        levers = np.array([self._levers[pair] for pair in pairs])

        def missed(step: np.ndarray, change: np.ndarray) -> tuple:
            wanted = np.where(inside, np.minimum(distances, distances + change),
                              distances + change - SAFETY_SLACK)
            most = levers @ np.abs(step)
            lowest = np.maximum(distances - most, distances + rows @ step - 2.0 * most)
            near = np.flatnonzero(lowest < wanted)
            if not len(near):
                return np.empty((0, theta.shape[0])), np.empty(0)
            collision.update(theta + step, bounds=False)
            short, found = [], []
            for k in near.tolist():
                distance = collision.distance(*pairs[k])
                tolerance = DISTANCE_TOLERANCE if distance.distance > 0.0 else OVERLAP_TOLERANCE
                if distance.distance < wanted[k] - tolerance:
                    short.append(k)
                    found.append(distance)
            if not short:
                return np.empty((0, theta.shape[0])), np.empty(0)
            # d(θ + x) ≈ d(θ + step) + J'(x − step) ≥ wanted + (AIM − 1)·shortfall, J' at
            # θ + step.
            there = collision.distance_rows([pairs[k] for k in short], found)
            reached = np.array([f.distance for f in found])
            return there, AIM * wanted[short] - AIM * reached + there @ step
        return missed

    # -- the step -------------------------------------------------------------------------------

    def _step_bounds(self, theta, dt, lower, upper, omega, max_acceleration) -> StepBounds:
        """The per-joint bounds of the step: position and velocity limits, acceleration."""
        reach = self.model.limits.velocity * dt
        low = np.maximum(lower - theta, -reach)
        high = np.minimum(upper - theta, reach)
        return StepBounds(low, high, omega * dt,
                          max_acceleration * dt * dt * ACCELERATION_MARGIN)

    def _allowed_change(self, rows: np.ndarray, distances: np.ndarray, last_step: np.ndarray,
                        dt: float, bounds: StepBounds) -> np.ndarray:
        """Each pair's lowest allowed distance change this step [m]: the damper's.

        A pair inside d_s is asked to separate at the damper's rate, but no faster than its
        separation speed can grow from the last step at the damper's own deceleration scale
        ξ²/(d_i − d_s) (no jump in the command), nor than half of what the acceleration bounds
        reach alone (a pair its joints can hardly separate is only kept from closing).
        """
        s = self.settings
        span = s.influence_distance - s.safety_distance
        change = -s.approach_speed * dt * (distances - s.safety_distance) / span
        inside = change > 0.0
        if np.any(inside):
            near = rows[inside]
            ramp = near @ last_step + s.approach_speed ** 2 / span * dt * dt
            low, high = bounds.accelerating()
            with np.errstate(invalid='ignore'):
                reachable = np.sum(np.maximum(near * low, near * high), axis=1)
            reachable = np.where(np.isfinite(reachable), reachable, 0.0)
            change[inside] = np.maximum(np.minimum(np.minimum(change[inside], ramp),
                                                   0.5 * reachable), 0.0)
        return change

    def constrain(self, ik: IKStep, jacobian: np.ndarray, delta_r: np.ndarray,
                  theta: np.ndarray, dt: float, ik_settings: IKSettings, lower: np.ndarray,
                  upper: np.ndarray, omega: np.ndarray, max_acceleration: float) -> IKStep:
        """Today's step ``ik`` made safe (see the module docstring); returns the same object.

        Args:
            ik: the step :func:`differential_ik.solve_step` made (its Δθ may be replaced).
            jacobian: the task Jacobian that step used (m×n, rows weighted as it weighted).
            delta_r: the wanted hand displacement Δr it used (m,).
            theta: θ_n [rad].
            dt: Δt [s].
            ik_settings: the :class:`IKSettings` it used.
            lower: how far down each joint may go this tick (positions) [rad].
            upper: how far up, likewise.
            omega: the last target joint velocities ω_n [rad/s].
            max_acceleration: the controller's joint acceleration limit [rad/s²].
        """
        key = theta.tobytes()
        if key != self._tick_theta:
            # A new tick (a settings cross-fade asks twice per tick, with the same θ_n).
            self._tick_theta = key
            self.releases_acceleration = False
            self.constrained = False
        if self._pending is not None:
            self._apply_obstacles()
        if not self.settings.collision_avoidance:
            self.closest, self.active_pairs = None, 0
            return ik
        pairs, rows, distances = self._rows(theta)
        self.active_pairs = len(pairs)
        step = ik.delta_theta
        if not pairs or not np.all(np.isfinite(step)):
            return ik
        bounds = self._step_bounds(theta, dt, lower, upper, omega, max_acceleration)
        change = self._allowed_change(rows, distances, omega * dt, dt, bounds)
        change += self._curvature(theta, pairs, distances)
        missed = self._missed(theta, pairs, rows, distances)
        if np.all(rows @ step >= change - ROW_TOLERANCE) and not len(missed(step, change)[1]):
            return ik
        self.constrained = True
        if ik.locked_joints:
            # The unconstrained optimum: the joint limits join the QP as bounds instead.
            step = solve_step(jacobian, delta_r, theta, dt, ik_settings).delta_theta
        n = theta.shape[0]
        weights = ik_settings.joint_weights if ik_settings.joint_weights is not None \
            else np.ones(n)
        damping = max(ik.damping, MIN_METRIC_DAMPING)
        metric = jacobian.T @ jacobian + damping * damping * np.diag(weights)
        # The least a pair may be asked: not to come closer than d_s (inside it: not closer).
        floor = np.minimum(self.settings.safety_distance - distances, 0.0)
        found = safe_step(metric, step, rows, change,
                          floor, bounds, missed)
        self.releases_acceleration = self.releases_acceleration or found.releases_acceleration
        ik.delta_theta = found.delta_theta
        return ik
