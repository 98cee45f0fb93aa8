"""Which link pairs self-collision checks: the disabled-pair list, found automatically.

As MoveIt's setup assistant builds its disabled-collision list, a pair of links is left out
when checking it would only ever get in the way:

* ``rigid``: both ride on the same joint (links joined by fixed joints, or both on the base),
  so their distance never changes and no motion could mend it;
* ``adjacent``: one is the other's parent in the link tree (links without collision geometry
  skipped over), so they touch at their joint by construction;
* ``always``: they are within the margin of each other (touching or overlapping, for margin 0)
  in at least :data:`ALWAYS_FRACTION` of random configurations within the joint limits;
* ``default``: they are within the margin of each other in the default pose (every joint at
  zero, or the nearest limit), as MoveIt's assistant leaves out pairs "in collision by
  default";
* ``start``: they are within the margin of each other in the pose the arm starts from (the
  first measured one, :meth:`SelfCollisionPairs.set_start_pose`): a cover that overlaps the
  wrist as the robot ships would otherwise hold the arm from its first tick.

Every other pair is checked, links fixed to a moving link (a flange, a tool, a gripper, a
camera) included: they ride with that link, rigid with it, and meet everything else. The
margin is the safety distance: a pair closer than that where the arm starts, or in almost
every configuration, could never satisfy the constraint, and would only stop the arm. Per
pair, the distances that decide are kept (the quantile of the samples, the distance in each
pose), so a new safety distance re-derives the list without sampling again. Users can disable
more pairs, or force pairs back on, by link name (:meth:`SelfCollisionPairs.pairs`).

Sampling is deterministic (a fixed seed). Units: metres.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import re
from typing import Dict, Iterable, List, Optional, Set, Tuple

import numpy as np

from trajectory_ik.core.collision.model import CollisionModel
from trajectory_ik.core.errors import ParameterError

#: A pair within the margin in at least this share of the samples is "always" close.
ALWAYS_FRACTION = 0.95
#: Random configurations sampled (MoveIt's assistant samples 10 000 by default; 95 % of 1000
#: is already a sharp estimate of "nearly always").
DEFAULT_SAMPLES = 1000
#: Distances are only resolved up to this [m]: margins (safety distances) above it would be
#: meaningless, and pairs whose bounding spheres are farther apart skip the exact query.
DISTANCE_CAP = 0.25

LinkPair = Tuple[str, str]


@dataclass
class PairSample:
    """What the sampling found for one link pair.

    Attributes:
        links: the two link names, in the model's link order.
        reason: 'rigid' or 'adjacent' (never checked), or None (depends on the margin).
        always_within: the distance [m] (at most :data:`DISTANCE_CAP`) within which the pair
            stays in :data:`ALWAYS_FRACTION` of the samples; the pair is 'always' close for
            any margin at least this.
        farthest: the sampled configuration where the pair was farthest apart (command
            order) [rad], and ``farthest_distance`` [m] its distance there.
        default_distance: its distance in the default pose [m] (at most the cap).
        start_distance: its distance in the start pose [m] (NaN until that is given).
    """

    links: LinkPair
    reason: Optional[str]
    always_within: float = math.nan
    farthest: Optional[np.ndarray] = None
    farthest_distance: float = math.nan
    default_distance: float = math.nan
    start_distance: float = math.nan


def random_configurations(model, count: int, seed: int = 0) -> np.ndarray:
    """``count`` joint configurations drawn uniformly within the limits (continuous: ±π)."""
    lower = np.where(np.isfinite(model.limits.lower), model.limits.lower, -math.pi)
    upper = np.where(np.isfinite(model.limits.upper), model.limits.upper, math.pi)
    return np.random.default_rng(seed).uniform(lower, upper, size=(count, model.dof))


class SelfCollisionPairs:
    """The robot's link pairs, classified once by sampling (see the module docstring).

    Args:
        collision: the :class:`CollisionModel` (only its robot bodies are used).
        samples: how many random configurations to sample.
        seed: the sampling's seed.

    Attributes:
        links: the links that have collision geometry, in the model's order.
        samples: a :class:`PairSample` per link pair, keyed by the pair.
    """

    def __init__(self, collision: CollisionModel, *, samples: int = DEFAULT_SAMPLES,
                 seed: int = 0):
        self._collision = collision
        robot = collision.bodies[:collision.robot_body_count]
        order = {name: k for k, name in enumerate(collision.link_names)}
        self.links = sorted({b.link for b in robot}, key=order.get)
        self.bodies_of: Dict[str, List[int]] = {link: [] for link in self.links}
        joint_of = {}
        for index, body in enumerate(robot):
            self.bodies_of[body.link].append(index)
            joint_of[body.link] = body.joint
        with_geometry = set(self.links)
        tree = collision.model.tree
        parents = {link: tree.parent_joint(link).parent for link in tree.links
                   if tree.parent_joint(link) is not None}
        adjacent = set()
        for link in self.links:
            parent = parents.get(link)
            while parent is not None and parent not in with_geometry:
                parent = parents.get(parent)
            if parent is not None:
                adjacent.add(frozenset((link, parent)))
        self.samples: Dict[LinkPair, PairSample] = {}
        for i, a in enumerate(self.links):
            for b in self.links[i + 1:]:
                reason = ('rigid' if joint_of[a] == joint_of[b] else
                          'adjacent' if frozenset((a, b)) in adjacent else None)
                self.samples[(a, b)] = PairSample((a, b), reason)
        self._open = [s for s in self.samples.values() if s.reason is None]
        self._sample(random_configurations(collision.model, samples, seed))
        default = collision.model.limits.clip(np.zeros(collision.model.dof))
        for sample, distance in zip(self._open, self._distances(default[None])[0]):
            sample.default_distance = float(distance)

    def _distances(self, configurations: np.ndarray) -> np.ndarray:
        """The undecided pairs' distances [m] (capped) at each of ``configurations``."""
        open_pairs = self._open
        distances = np.full((configurations.shape[0], len(open_pairs)), DISTANCE_CAP)
        if not open_pairs:
            return distances
        body_pairs = [(a, b) for s in open_pairs for a in self.bodies_of[s.links[0]]
                      for b in self.bodies_of[s.links[1]]]
        owner = [k for k, s in enumerate(open_pairs) for _ in self.bodies_of[s.links[0]]
                 for _ in self.bodies_of[s.links[1]]]
        body_pairs = np.array(body_pairs, dtype=np.int64).reshape(-1, 2)
        for row, q in enumerate(configurations):
            for index, found in self._collision.close_pairs(q, body_pairs, DISTANCE_CAP):
                distances[row, owner[index]] = min(distances[row, owner[index]], found.distance)
        return distances

    def _sample(self, configurations: np.ndarray) -> None:
        """Distances of the undecided pairs over ``configurations``: their quantiles."""
        open_pairs = self._open
        if not open_pairs or configurations.shape[0] == 0:
            return
        distances = self._distances(configurations)
        rank = max(0, math.ceil(ALWAYS_FRACTION * configurations.shape[0]) - 1)
        for k, sample in enumerate(open_pairs):
            column = distances[:, k]
            sample.always_within = float(np.partition(column, rank)[rank])
            best = int(np.argmax(column))
            sample.farthest = configurations[best].copy()
            sample.farthest_distance = float(column[best])

    def set_start_pose(self, q: np.ndarray) -> None:
        """Leave out, from now on, the pairs within the margin in the start pose ``q`` [rad].

        ``q``: the pose the arm starts from, in command order (the reason is ``start``).
        """
        for sample, distance in zip(self._open, self._distances(np.asarray(q)[None])[0]):
            sample.start_distance = float(distance)

    def disabled(self, margin: float) -> Dict[LinkPair, str]:
        """The automatically disabled pairs for ``margin`` [m], with their reasons."""
        out = {}
        for pair, sample in self.samples.items():
            if sample.reason is not None:
                out[pair] = sample.reason
            elif sample.always_within <= margin:
                out[pair] = 'always'
            elif sample.default_distance <= margin:
                out[pair] = 'default'
            elif sample.start_distance <= margin:
                out[pair] = 'start'
        return out

    def _pair(self, pair, what: str) -> LinkPair:
        try:
            a, b = pair
        except (TypeError, ValueError):
            raise ParameterError(f'{what}: {pair!r} is not a pair of link names') from None
        for link in (a, b):
            if link not in self.bodies_of:
                raise ParameterError(f"{what}: '{link}' is not a link with collision geometry "
                                     f"(those are {', '.join(self.links)})")
        if a == b:
            raise ParameterError(f"{what}: a link is never checked against itself ('{a}')")
        return (a, b) if (a, b) in self.samples else (b, a)

    def pairs(self, margin: float, disable: Iterable = (),
              enable: Iterable = ()) -> Set[LinkPair]:
        """The link pairs to check: all but the disabled ones, plus ``enable``.

        Args:
            margin: the margin [m] (the safety distance).
            disable: more link pairs (name, name) to leave out.
            enable: link pairs to check even though they were disabled (automatically or in
                ``disable``).

        Raises:
            ParameterError: on a name that is not a link with collision geometry.
        """
        off = set(self.disabled(margin))
        off.update(self._pair(p, 'disabled collision pair') for p in disable)
        on = {self._pair(p, 'enabled collision pair') for p in enable}
        return {pair for pair in self.samples if pair not in off or pair in on}

    def body_pairs(self, link_pairs: Iterable[LinkPair]) -> List[Tuple[int, int]]:
        """The body index pairs of ``link_pairs`` (every geometry of one against the other's)."""
        return [(a, b) for pair in sorted(link_pairs, key=list(self.samples).index)
                for a in self.bodies_of[pair[0]] for b in self.bodies_of[pair[1]]]


def parse_link_pairs(values: Iterable[str], what: str) -> List[LinkPair]:
    """Link pairs from strings 'link_a link_b' (space or comma between), as a parameter holds.

    Raises:
        ParameterError: on an entry that is not two names.
    """
    out = []
    for value in values:
        names = [n for n in re.split(r'[\s,]+', str(value).strip()) if n]
        if len(names) != 2:
            raise ParameterError(f"{what}: '{value}' must be two link names, as 'link_a link_b'")
        out.append((names[0], names[1]))
    return out
