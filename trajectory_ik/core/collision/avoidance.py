"""Collision avoidance: the IK step constrained so that no two bodies come closer than d_s.

Each tick, every checked pair (self-collision pairs of :mod:`.pairs`, and every link
against every obstacle) whose distance d is below the influence distance d_i gets a velocity
damper (Faverjon & Tournassoud 1987; Kanehiro, Lamiraux, Kanoun, Yoshida & Laumond 2008):

    d' ≥ −ξ (d − d_s) / (d_i − d_s),   on the step:   J_d Δθ ≥ −ξ Δt (d − d_s) / (d_i − d_s),

with ξ the approach speed allowed at d_i. A pair at d_i may approach at ξ, one at d_s not at
all; one already inside d_s must move apart (at most at that rate). Since ξ Δt < d_i − d_s,
every step that meets its rows keeps d − d_s > 0 to first order: the distance decays towards
d_s.

The d of a tick is a lower bound of the true distance, not a query (:mod:`.kernels.pair_bounds`):
the gap of the two shapes along the normal the pair's last exact query (coal) found, evaluated
exactly at the present poses, and J_d its exact derivative (support points, not witness
points). Where the bound holds, the distance does. So most ticks query nothing: one compiled
call poses the bodies, bounds every pair (bounding capsules first), builds the rows and checks
today's step, on the rows and on the bound itself at θ + Δθ. A pair is queried exactly (and
its bound is then the distance, to GJK's tolerance) when it first comes within reach, when its
bound puts it inside d_s (so "no closer" is measured from where it is), when its bound has
fallen well behind its bounding capsule's, and, on a tick whose step must change, when its
bound may have grown loose (its bodies moved more than its budget since its query, the budget
learnt from how loose it was found). Every step is checked on the bounds
(:func:`.kernels.safe_step.safe_step`), which is what makes the promise hold where first order
does not (curved surfaces, a support point jumping along a flat contact): no pair's bound ends
lower than its row allowed, less :data:`SAFETY_SLACK`, and the true distance is above it.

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
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, List, Optional, Tuple

import numpy as np

from trajectory_ik.core.collision.model import CollisionModel
from trajectory_ik.core.collision.model import PairDistance
from trajectory_ik.core.collision.obstacles import Obstacle
from trajectory_ik.core.collision.pairs import DEFAULT_SAMPLES
from trajectory_ik.core.collision.pairs import SelfCollisionPairs
from trajectory_ik.core.collision.settings import CollisionSettings
from trajectory_ik.core.differential_ik import IKSettings
from trajectory_ik.core.differential_ik import IKStep
from trajectory_ik.core.differential_ik import solve_step
from trajectory_ik.core.errors import ObstacleError
from trajectory_ik.core.kernels import pair_bounds
from trajectory_ik.core.kernels import safe_step as safe_step_kernel
from trajectory_ik.core.kernels.chain import FRAME_WIDTH
# What a step may end a pair short of its damper row [m] (the guarantee's 5 µm).
from trajectory_ik.core.kernels.pair_bounds import SAFETY_SLACK  # noqa: F401
from trajectory_ik.core.robot_model import RobotModel

# The smallest λ of the QP's metric: with λ = 0 (adaptive damping far from singularities) JᵀJ
# alone is singular in the null space; this keeps the metric definite there [m/rad].
MIN_METRIC_DAMPING = 1e-3
# Coal's distances of overlapping shapes come from EPA, whose answer for a deep, degenerate
# overlap (a link inside a coaxial cylinder) depends on its starting guess by up to ~1e-5 m:
# what "no closer" is judged to, on coal's distances, for overlapping pairs [m].
OVERLAP_TOLERANCE = 1e-4
# The acceleration bound is kept this much inside the controller's own limit, so that limit
# finds nothing left to scale.
ACCELERATION_MARGIN = 1.0 - 1e-9
# Scans of one tick at most (a scan, its queries, and again: two rounds of queries suffice).
MAX_SCANS = 4


@dataclass(frozen=True)
class ClosestPair:
    """The closest checked pair of a tick, when one is within the influence distance.

    Attributes:
        body_a, body_b: the two bodies: link names, or obstacle labels ('namespace/id').
        distance: the lower bound of their signed distance the tick used [m] (negative:
            overlapping): their exact distance where the pair was queried that tick, else at
            most it (by the pair's looseness, kept small where it constrains the step).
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
        active_pairs: how many pairs were within the influence distance (by their bounds) at
            the last step.
        constrained: whether the last step had to be changed.
        releases_acceleration: whether the last step needs the controller's acceleration limit
            skipped (safety before smoothness).
        rejected: obstacles of the last :meth:`set_obstacles` left out, with the reason.
        queries: how many exact distance queries (coal) the steps have made so far.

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
        self.constrained = False
        self.releases_acceleration = False
        self.rejected: List[Tuple[Obstacle, str]] = []
        self.queries = 0
        self._closest = None
        self._reported = False
        self._pending = None
        self._tick_theta = None
        self._pairs: List[Tuple[int, int]] = []
        self._chain = model.kinematic_chain
        self._settings = np.zeros(pair_bounds.G_FIXED)
        self._apply_settings()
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
        self._apply_settings()
        if link_pairs != self._link_pairs:
            self._link_pairs = link_pairs
            self._rebuild_pairs()

    def _apply_settings(self) -> None:
        s, values = self.settings, self._settings
        values[pair_bounds.G_SAFETY] = s.safety_distance
        values[pair_bounds.G_INFLUENCE] = s.influence_distance
        values[pair_bounds.G_SPEED] = s.approach_speed
        if self._pairs:   # how long a pair may be skipped depends on the influence distance
            self._state[:, pair_bounds.S_DEADLINE] = -np.inf

    def set_obstacles(self, obstacles: Iterable[Obstacle]) -> None:
        """Replace the obstacles; they take effect at the next step (safe from any thread)."""
        self._pending = tuple(obstacles)

    def _apply_obstacles(self) -> None:
        pending, self._pending = self._pending, None
        if pending is None:
            return
        usable, self.rejected = [], []
        for obstacle in pending:
            try:
                self.collision.frame_placement(obstacle.frame_id)   # a link of the robot?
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
        self._set_pairs(pairs)

    def _set_pairs(self, pairs: List[Tuple[int, int]]) -> None:
        """The tables :mod:`.kernels.pair_bounds` works on, for ``pairs``.

        What was known of a pair of two robot bodies (they do not change) is kept.
        """
        old = {pair: k for k, pair in enumerate(self._pairs)
               if max(pair) < self.collision.robot_body_count}
        count, n = len(pairs), self.model.dof
        chain = self.model.kinematic_chain
        state = np.zeros((count, pair_bounds.state_width(n)))
        for k, pair in enumerate(pairs):
            if pair in old:
                state[k] = self._state[old[pair]]
        state[:, pair_bounds.S_DEADLINE] = -np.inf
        history = pair_bounds.S_FIXED + 2 * n
        state[:, history] = state[:, history + n + 2] = -np.inf
        levers = pair_bounds.S_FIXED
        state[:, levers:levers + n] = self.collision.pair_levers(pairs)
        settings = np.zeros(pair_bounds.settings_size(n, chain.shape[0]))
        settings[:pair_bounds.G_FIXED] = self._settings[:pair_bounds.G_FIXED]
        settings[pair_bounds.G_POSED] = 0.0
        velocity = pair_bounds.G_FIXED + 3 * n
        settings[velocity:velocity + n] = self.model.limits.velocity
        settings[velocity + n:] = chain[:, pair_bounds.HELD]
        self._settings = settings
        self._pairs, self._state = pairs, state
        self._ints = np.zeros((count, 4), dtype=np.int64)
        self._ints[:, :2] = np.array(pairs, dtype=np.int64).reshape(count, 2)
        self._bodies = self.collision.body_table
        self._vertices = self.collision.vertex_table
        self._frames = np.zeros((2, chain.shape[0], FRAME_WIDTH))
        self._poses = np.zeros((2, len(self.collision.bodies), pair_bounds.POSE_WIDTH))
        self._out = np.zeros((count, pair_bounds.VALUES + n))
        self._counts = np.zeros(pair_bounds.COUNTS, dtype=np.int64)
        self._counts[pair_bounds.C_CLOSEST] = -1
        self._step = np.zeros(n)
        self._reported = False
        self._closest = None

    @property
    def checked_pairs(self) -> List[Tuple[str, str]]:
        """The body pairs checked, by name (link names, obstacle labels)."""
        bodies = self.collision.bodies
        return [(bodies[a].name, bodies[b].name) for a, b in self._pairs]

    @property
    def closest(self) -> Optional[ClosestPair]:
        """The closest pair within the influence distance at the last step, or None.

        Its distance is the bound the step used (see :class:`ClosestPair`).
        """
        closest = self._counts[pair_bounds.C_CLOSEST]
        if not self._reported or closest < 0:
            return None
        k, distance = self._ints[closest, pair_bounds.I_ACTIVE], self._out[closest, 0]
        if self._closest is None or self._closest[:2] != (k, distance):
            (a, b), bodies = self._pairs[k], self.collision.bodies
            self._closest = (k, distance, ClosestPair(bodies[a].name, bodies[b].name,
                                                      float(distance)))
        return self._closest[2]

    @property
    def active_pairs(self) -> int:
        """How many pairs were within the influence distance (by their bounds) at the last step."""
        return int(self._counts[pair_bounds.C_ACTIVE]) if self._reported else 0

    # -- distances ------------------------------------------------------------------------------

    def close_pairs(self, theta: np.ndarray, reach: float) -> List[Tuple[Tuple[int, int],
                                                                         PairDistance]]:
        """Every checked body pair closer than ``reach`` [m] at ``theta``: coal's distances.

        Exact queries (bounding capsules first); what the steps know of the pairs is untouched.
        """
        return [(self._pairs[index], distance) for index, distance
                in self.collision.close_pairs(theta, self._ints[:, :2], reach)]

    def _scan(self, theta, step, lower, upper, omega) -> int:
        """:func:`pair_bounds.scan` of this tick, querying what it asks for, until it answers."""
        status = pair_bounds.QUERY
        for _ in range(MAX_SCANS):
            status = pair_bounds.scan(theta, step, lower, upper, omega, self._chain,
                                      self._settings, self._bodies, self._vertices, self._ints,
                                      self._state, self._frames, self._poses, self._out,
                                      self._counts)
            if status != pair_bounds.QUERY:
                break
            self._query(theta)
        return status

    def _query(self, theta: np.ndarray) -> None:
        """Query the pairs the last scan listed (coal), and remember what they are."""
        collision = self.collision
        collision.update(theta)
        need = self._ints[:self._counts[pair_bounds.C_NEED], pair_bounds.I_NEED].tolist()
        self.queries += len(need)
        for k in need:
            distance, point_a, point_b, normal = collision.exact(*self._pairs[k])
            pair_bounds.remember(theta, k, distance, point_a, point_b, normal, self._settings,
                                 self._bodies, self._vertices, self._ints, self._state,
                                 self._frames, self._poses)

    # -- the step -------------------------------------------------------------------------------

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
        settings = self._settings
        if key != self._tick_theta:
            # A new tick (a settings cross-fade asks twice per tick, with the same θ_n).
            self._tick_theta = key
            settings[pair_bounds.G_TICK] += 1.0
            self.releases_acceleration = False
            self.constrained = False
        if self._pending is not None:
            self._apply_obstacles()
        if not self.settings.collision_avoidance:
            self._reported = False
            return ik
        settings[pair_bounds.G_DT] = dt
        settings[pair_bounds.G_ACCELERATION] = max_acceleration * dt * dt * ACCELERATION_MARGIN
        today = ik.delta_theta
        self._reported = True
        status = self._scan(theta, today, lower, upper, omega)
        if status == pair_bounds.NOTHING or status == pair_bounds.UNCHANGED:
            return ik
        self.constrained = True
        step = np.zeros_like(today)   # a scan that never settles (none does): stand still
        if status == pair_bounds.CONSTRAINED:
            x_star = today
            if ik.locked_joints:
                # The unconstrained optimum: the joint limits join the QP as bounds instead.
                x_star = solve_step(jacobian, delta_r, theta, dt, ik_settings).delta_theta
            weights = np.ones(theta.shape[0]) if ik_settings.joint_weights is None else \
                np.asarray(ik_settings.joint_weights, dtype=float)
            damping = max(ik.damping, MIN_METRIC_DAMPING)
            for _ in range(len(self._pairs) + 1):
                answer = safe_step_kernel.safe_step(
                    theta, x_star, jacobian, weights, damping, lower, upper, omega,
                    self._chain, settings, self._bodies, self._vertices, self._ints,
                    self._state, self._frames, self._poses, self._out, self._counts,
                    self._step)
                if answer != pair_bounds.QUERY:
                    break
                # A pair that binds the step had a loose bound: query it, and look again.
                self._query(theta)
                status = self._scan(theta, today, lower, upper, omega)
                if status == pair_bounds.NOTHING or status == pair_bounds.UNCHANGED:
                    self.constrained = False
                    return ik
            step = self._step.copy()
            self.releases_acceleration = self.releases_acceleration or bool(
                self._counts[pair_bounds.C_RELEASED])
        ik.delta_theta = step
        return ik
