"""Collision avoidance built when it is first wanted, on a thread of its own.

Building a robot's collision avoidance (its meshes loaded and hulled, the self pairs to leave
out found by sampling) takes milliseconds for primitive shapes and up to seconds for fine
meshes. Nothing of it is built while ``collision_avoidance`` is false; when it is wanted, at
start or switched on at run time, :class:`AvoidanceBuild` builds it on a daemon thread while
the controller holds the arm and answers its parameters, and hands it over between two ticks
(:meth:`AvoidanceBuild.poll`). Once built it stays: switching avoidance off and on again is
instant.

It stands where the :class:`~.avoidance.CollisionAvoidance` will be: it takes the
settings and the obstacles at any time, keeps the latest, and gives them to the avoidance when
that is ready.

Units: metres.
"""
from __future__ import annotations

from dataclasses import replace
import threading
import time
from typing import Callable, Iterable, List, Optional, Tuple

import numpy as np

from trajectory_ik.core.collision.avoidance import CollisionAvoidance
from trajectory_ik.core.collision.obstacles import Obstacle
from trajectory_ik.core.collision.settings import CollisionSettings
from trajectory_ik.core.errors import ParameterError
from trajectory_ik.core.errors import TrajectoryIKError
from trajectory_ik.core.robot_model import RobotModel

#: The reasons a self pair is left out that a user should hear of (the others, adjacent links
#: and links on one joint, are left out by construction).
TOLD_REASONS = ('always', 'default', 'start')


class AvoidanceBuild:
    """A robot's collision avoidance, built in the background when first wanted.

    Args:
        model: the robot.
        settings: the initial settings (avoidance wanted or not).
        obstacles: the initial obstacles.
        urdf_directory: where relative collision-mesh filenames start.
        background: build on a thread (False: at once, in the caller's thread).
        factory: what builds it, called as :class:`CollisionAvoidance` is (the default).

    Attributes:
        settings: the settings in use (the avoidance's, once built).
        avoidance: the :class:`CollisionAvoidance`, once handed over (None before).
        error: why the build failed (one sentence), or None.
        build_time: how long the last build took [s] (None before one ended).
    """

    def __init__(self, model: RobotModel, settings: Optional[CollisionSettings] = None,
                 obstacles: Iterable[Obstacle] = (), *, urdf_directory: Optional[str] = None,
                 background: bool = True, factory: Callable = CollisionAvoidance):
        self._model = model
        self._factory = factory
        self._urdf_directory = urdf_directory
        self._background = background
        self.settings = settings or CollisionSettings()
        self._obstacles: Tuple[Obstacle, ...] = tuple(obstacles)
        self.avoidance: Optional[CollisionAvoidance] = None
        self.error: Optional[str] = None
        self.build_time: Optional[float] = None
        self._built: Optional[CollisionAvoidance] = None
        self._thread: Optional[threading.Thread] = None
        self._links = set(model.tree.subtree_links(model.base_frame))
        if self.settings.collision_avoidance:
            self.start()

    # -- state ----------------------------------------------------------------------------------

    @property
    def wanted(self) -> bool:
        """Whether avoidance is switched on."""
        return bool(self.settings.collision_avoidance)

    @property
    def ready(self) -> bool:
        """Whether the avoidance is built and handed over."""
        return self.avoidance is not None

    @property
    def building(self) -> bool:
        """Whether a build is under way (started, not yet handed over, not failed)."""
        return self._thread is not None and self.avoidance is None and self.error is None

    @property
    def holding(self) -> bool:
        """Whether the controller must hold the arm: avoidance wanted, not yet usable."""
        return self.wanted and not self.ready

    def start(self) -> None:
        """Start building, unless built, building or failed."""
        if self.avoidance is not None or self._thread is not None or self.error is not None:
            return
        self._thread = threading.Thread(target=self._build, name='collision-model',
                                        daemon=True)
        self._started = time.monotonic()
        if self._background:
            self._thread.start()
        else:
            self._build()

    def _build(self) -> None:
        started = time.monotonic()
        try:
            self._built = self._factory(self._model, self.settings, self._obstacles,
                                        urdf_directory=self._urdf_directory)
        except TrajectoryIKError as exc:
            self.error = str(exc)
        self.build_time = time.monotonic() - started

    def wait(self, timeout: Optional[float] = None) -> bool:
        """Wait until the build under way has ended (built or failed); False on timeout."""
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout)
            return not self._thread.is_alive()
        return True

    def building_for(self) -> float:
        """How long the build under way has taken so far [s] (0 when none is)."""
        return time.monotonic() - self._started if self.building else 0.0

    def poll(self) -> bool:
        """Hand the built avoidance over, with the latest settings and obstacles.

        Call between ticks, from the thread that ticks. Returns True on the call that hands it
        over. Settings naming pairs of links without collision geometry (checked only now)
        become :attr:`error`'s sentence and are dropped from the pair lists.
        """
        built = self._built
        if built is None or self.avoidance is not None:
            return False
        try:
            built.update_settings(self.settings)
        except ParameterError as exc:
            self.error = f'{exc}: the pair lists are ignored'
            self.settings = replace(self.settings, disabled_collision_pairs=None,
                                    enabled_collision_pairs=None)
            built.update_settings(self.settings)
        built.set_obstacles(self._obstacles)
        self.avoidance = built
        return True

    # -- what the avoidance takes ---------------------------------------------------------------

    def link_pairs_error(self, settings: CollisionSettings) -> Optional[str]:
        """Why the pair lists of ``settings`` cannot be used, or None.

        Before the avoidance is built, only that they name links of the robot (below
        ``base_frame``); after, that they name links with collision geometry.
        """
        if self.avoidance is not None:
            try:
                self.avoidance.link_pairs(settings)
            except ParameterError as exc:
                return str(exc)
            return None
        for what, pairs in (('disabled collision pair', settings.disabled),
                            ('enabled collision pair', settings.enabled)):
            for pair in pairs:
                unknown = [link for link in pair if link not in self._links]
                if unknown:
                    return f"{what}: '{unknown[0]}' is not a link of the robot below " \
                           f"'{self._model.base_frame}'"
        return None

    def update_settings(self, settings: CollisionSettings) -> None:
        """New settings (between ticks); switched on, the build starts if it has not."""
        self.settings = settings
        if self.avoidance is not None:
            self.avoidance.update_settings(settings)
        elif settings.collision_avoidance:
            self.start()

    def set_obstacles(self, obstacles: Iterable[Obstacle]) -> None:
        """Replace the obstacles (safe from any thread)."""
        self._obstacles = tuple(obstacles)
        if self.avoidance is not None:
            self.avoidance.set_obstacles(self._obstacles)

    def leave_out_pairs_at(self, q: np.ndarray) -> List[Tuple[str, str, str]]:
        """Leave out the self pairs within the safety distance at the start pose ``q``.

        Returns the pairs left out that a user should hear of (:data:`TOLD_REASONS`), as
        ``(link_a, link_b, reason)``.
        """
        avoidance = self.avoidance
        avoidance.self_pairs.set_start_pose(q)
        avoidance.update_settings(avoidance.settings)
        disabled = avoidance.self_pairs.disabled(avoidance.settings.safety_distance)
        return [(a, b, reason) for (a, b), reason in disabled.items()
                if reason in TOLD_REASONS]

    # -- what the avoidance reports -------------------------------------------------------------

    @property
    def closest(self):
        """The avoidance's closest pair at the last step (None when there is none)."""
        return self.avoidance.closest if self.avoidance is not None else None

    @property
    def constrained(self) -> bool:
        """Whether the last step had to be changed."""
        return self.avoidance is not None and self.avoidance.constrained

    @property
    def active_pairs(self) -> int:
        """How many pairs were within the influence distance at the last step."""
        return self.avoidance.active_pairs if self.avoidance is not None else 0
