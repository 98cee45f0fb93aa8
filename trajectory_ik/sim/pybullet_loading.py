"""A URDF loaded into a PyBullet client of its own: quietly, with the fix-ups physics needs.

:func:`load_robot` connects a physics client (never PyBullet's global default one), sets the
time step and the solver, loads the URDF with a fixed base at the origin (the world frame is
the URDF root link's frame) and returns a :class:`LoadedRobot`: the client, the body, the
name ↔ index tables and the link poses.

Link poses are expressed in the model's ``base_frame`` in double precision. PyBullet reports
link frames in the world (the URDF root link's frame, where the robot is loaded) in single
precision, about 1e-7 m and rad; the frame algebra here is Pinocchio's SE3 in double precision
(PyBullet's own ``multiplyTransforms`` and ``invertTransform`` would add single-precision
rounding on top). Quaternions are (x, y, z, w), as ROS and PyBullet write them.

Fix-ups, and why:

* Links without ``<inertial>`` (or with mass 0) get PyBullet's default of 1 kg with unit
  inertia; here they get none (links on fixed joints: they are frames) or a negligible one
  (links on movable joints, so that the articulated inertia stays invertible), as the URDF
  means and as Pinocchio models them.
* Linear and angular damping are 0 (PyBullet's default 0.04 is not physics); joint damping and
  the joint-limit constraints from the URDF stay as PyBullet reads them.
* PyBullet clamps joint speeds at ``maxJointVelocity`` (100 rad/s by default); it is raised well
  above every URDF velocity limit so that the URDF limits, not the clamp, decide.
* PyBullet's default ``solverResidualThreshold`` (1e-7) stops the solver early and leaves a
  velocity error of about 1e-4 rad/s under gravity; it is 0 here, so that
  ``solver_iterations`` alone decides the accuracy (the note's §7.2 is about that number).

PyBullet's C++ importer prints to the process's standard output and error ("No inertial data
for link, using mass=1..." for every massless link), which a newcomer reads as an error. The
load runs with the C-level file descriptors redirected (:func:`captured_c_output`); what the
importer said is kept for the error sentence if the load fails, and what the fix-ups changed is
told in :attr:`LoadedRobot.notes`, once each, in this package's words.
"""
from __future__ import annotations

import os
import re
import tempfile
from typing import List, Sequence, Tuple

import numpy as np
import pinocchio as pin
import pybullet as p

from trajectory_ik.core.c_output import captured_c_output
from trajectory_ik.core.errors import SimulationError

#: Mass [kg] and principal inertia [kg·m²] given to massless links on movable joints.
NEGLIGIBLE_MASS = 1e-6
NEGLIGIBLE_INERTIA = 1e-9
#: Smallest joint speed clamp [rad/s or m/s] handed to PyBullet's ``maxJointVelocity``.
MIN_JOINT_VELOCITY_CLAMP = 1000.0
#: The ``solver`` choices and the PyBullet constraint solvers behind them.
SOLVERS = {'iterative': p.CONSTRAINT_SOLVER_LCP_SI, 'direct': p.CONSTRAINT_SOLVER_LCP_DANTZIG}
_BETWEEN_ELEMENTS = re.compile(r'>\s*<')
#: ``(position (3,) [m], unit quaternion (x, y, z, w))``.
Pose = Tuple[np.ndarray, np.ndarray]


def se3_of(position: Sequence[float], quaternion: Sequence[float]) -> pin.SE3:
    """The SE3 of a position and a quaternion (x, y, z, w), normalised in double precision."""
    q = np.asarray(quaternion, dtype=float)
    return pin.XYZQUATToSE3(np.concatenate([np.asarray(position, dtype=float),
                                            q / np.linalg.norm(q)]))


def pose_of(placement: pin.SE3) -> Pose:
    """``(position, quaternion (x, y, z, w))`` of an SE3, as numpy arrays."""
    xyzquat = pin.SE3ToXYZQUAT(placement)
    return xyzquat[:3].copy(), xyzquat[3:].copy()


def _last_words(text: str) -> str:
    """The importer's last non-empty line, for an error sentence ('' if it said nothing)."""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    lines = [line for line in lines if not line.startswith(('b3Warning', 'pybullet build'))]
    return lines[-1] if lines else ''


class LoadedRobot:
    """A robot body in a physics client of its own: its name ↔ index tables, its link poses.

    Args:
        client, body: the PyBullet client and body.
        base_frame: the link poses are expressed in.

    Attributes:
        client, body: as given.
        link_index: PyBullet link index by link name (the root link is −1; link i is the
            child of joint i).
        link_names: every link, root first.
        joint_index: PyBullet joint index by joint name (joint i moves link i).
        notes: what the fix-ups changed, one sentence each (for a node to log once).

    Raises:
        SimulationError: if ``base_frame`` is not a link of the body.
    """

    def __init__(self, client: int, body: int, base_frame: str):
        self.client, self.body = client, body
        root_name = p.getBodyInfo(body, physicsClientId=client)[0].decode()
        self.link_index, self.link_names = {root_name: -1}, [root_name]
        self.joint_index = {}
        self.notes: List[str] = []
        for i in range(p.getNumJoints(body, physicsClientId=client)):
            info = p.getJointInfo(body, i, physicsClientId=client)
            name, link = info[1].decode(), info[12].decode()
            self.joint_index[name] = i
            self.link_index[link] = i
            self.link_names.append(link)
        if base_frame not in self.link_index:
            raise SimulationError(f"base_frame '{base_frame}' is not a link PyBullet loaded")
        self._base_index = self.link_index[base_frame]
        # PyBullet reports the base's inertial frame; the root link frame is that times the
        # inverse of the inertial frame's placement in the link.
        com_position, com_orientation = p.getBasePositionAndOrientation(
            body, physicsClientId=client)
        info = p.getDynamicsInfo(body, -1, physicsClientId=client)
        self._root = (se3_of(com_position, com_orientation)
                      * se3_of(info[3], info[4]).inverse())
        # Poses in the root frame, which is the world's (to rounding): PyBullet's, as they are.
        self._in_world = self._base_index < 0 and self._root.isIdentity(1e-15)

    def joint_info(self, name: str) -> tuple:
        """Return ``getJointInfo`` of a joint (limits at 8, 9; effort 10; velocity 11)."""
        return p.getJointInfo(self.body, self.joint_index[name], physicsClientId=self.client)

    def world(self, index: int) -> pin.SE3:
        """The URDF frame of link ``index`` in the world."""
        if index < 0:
            return self._root
        state = p.getLinkState(self.body, index, computeForwardKinematics=True,
                               physicsClientId=self.client)
        return se3_of(state[4], state[5])

    def pose(self, link_name: str) -> Pose:
        """A link's URDF frame in ``base_frame``.

        Raises:
            SimulationError: if there is no such link.
        """
        index = self.link_index.get(link_name)
        if index is None:
            raise SimulationError(f"the robot has no link '{link_name}'")
        if self._in_world and index >= 0:
            state = p.getLinkState(self.body, index, computeForwardKinematics=True,
                                   physicsClientId=self.client)
            return np.array(state[4]), np.array(state[5])
        return pose_of(self.world(self._base_index).actInv(self.world(index)))


def connect(gui: bool = False) -> int:
    """Connect a new physics client (GUI or headless), or raise a :class:`SimulationError`."""
    try:
        with captured_c_output():
            client = p.connect(p.GUI if gui else p.DIRECT)
    except p.error:
        client = -1
    if client < 0:
        raise SimulationError('cannot connect to a PyBullet '
                              + ('GUI (is a display available?)' if gui else 'server'))
    return client


def release(client: int, files: List[str]) -> None:
    """Disconnect a physics client and delete its temporary URDF files, ignoring failures."""
    try:
        p.disconnect(physicsClientId=client)
    except p.error:  # already disconnected (e.g. the GUI window was closed)
        pass
    for urdf_file in files:
        try:
            os.remove(urdf_file)
        except OSError:
            pass


def configure_physics(client: int, time_step: float, solver_iterations: int,
                      solver: str) -> None:
    """Fixed time step, no sub-steps, exactly ``solver_iterations`` iterations (see above)."""
    p.setTimeStep(time_step, physicsClientId=client)
    with captured_c_output():   # ("switched solver": PyBullet's, on stdout)
        p.setPhysicsEngineParameter(fixedTimeStep=time_step, numSubSteps=0,
                                    numSolverIterations=solver_iterations,
                                    solverResidualThreshold=0.0,
                                    constraintSolverType=SOLVERS[solver],
                                    physicsClientId=client)


def load_robot(client: int, urdf_xml: str, files: List[str], *, robot_name: str,
               base_frame: str, massless_links: set,
               velocity_limits: List[float]) -> LoadedRobot:
    """Load ``urdf_xml`` (meshes already resolved) into ``client`` with the fix-ups above.

    Args:
        client: a connected physics client, configured (:func:`configure_physics`).
        urdf_xml: the URDF text, every mesh filename an absolute path PyBullet reads.
        files: where the temporary file PyBullet reads it from is noted (for :func:`release`).
        robot_name: for error sentences.
        base_frame: the link poses are expressed in.
        massless_links: links the URDF gives no mass.
        velocity_limits: the finite URDF velocity limits [rad/s, m/s] (for the speed clamp).

    Raises:
        SimulationError: if ``base_frame`` is not a link of it, or PyBullet cannot load the
            URDF (one sentence, with the last thing its importer said).
    """
    handle, urdf_file = tempfile.mkstemp(prefix='trajectory_ik_', suffix='.urdf')
    files.append(urdf_file)
    with os.fdopen(handle, 'w', encoding='utf-8') as stream:
        # One element per line: PyBullet's importer refuses some descriptions written on one
        # long line ("XML_ERROR_PARSING_ATTRIBUTE") that it reads broken into lines.
        stream.write(_BETWEEN_ELEMENTS.sub('>\n<', urdf_xml))
    try:
        with captured_c_output() as said:
            body = p.loadURDF(urdf_file, basePosition=(0.0, 0.0, 0.0),
                              baseOrientation=(0.0, 0.0, 0.0, 1.0), useFixedBase=True,
                              flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=client)
    except p.error as exc:
        words = _last_words(said[0] if said else '')
        raise SimulationError(f"PyBullet cannot load the URDF of '{robot_name}': {exc}"
                              + (f' (its importer said: {words})' if words else '')) from None
    robot = LoadedRobot(client, body, base_frame)
    clamp = max([MIN_JOINT_VELOCITY_CLAMP] + [10.0 * v for v in velocity_limits])
    fixed_frames, light_links = [], []
    for name, index in robot.link_index.items():
        p.changeDynamics(body, index, linearDamping=0.0, angularDamping=0.0,
                         maxJointVelocity=clamp, physicsClientId=client)
        if index < 0 or name not in massless_links:
            continue
        if p.getJointInfo(body, index, physicsClientId=client)[2] == p.JOINT_FIXED:
            p.changeDynamics(body, index, mass=0.0, localInertiaDiagonal=(0.0, 0.0, 0.0),
                             physicsClientId=client)
            fixed_frames.append(name)
        else:
            p.changeDynamics(body, index, mass=NEGLIGIBLE_MASS,
                             localInertiaDiagonal=(NEGLIGIBLE_INERTIA,) * 3,
                             physicsClientId=client)
            light_links.append(name)
    if fixed_frames:
        robot.notes.append(f'links without mass on fixed joints are massless frames (PyBullet '
                           f"would give each 1 kg): {', '.join(fixed_frames)}")
    if light_links:
        robot.notes.append(f'links without mass on movable joints get {NEGLIGIBLE_MASS:g} kg '
                           f"(PyBullet would give each 1 kg): {', '.join(light_links)}")
    return robot


def joint_limit_notes(robot: LoadedRobot, movable: List[str], controlled: List[str],
                      velocity_limits, default_effort: float) -> List[str]:
    """What is assumed for movable joints whose URDF gives no effort or velocity limit.

    Args:
        robot: the loaded robot.
        movable: its movable joints.
        controlled: the controlled joints, in the order of ``velocity_limits``.
        velocity_limits: the speed limits the controlled joints are clipped to.
        default_effort: the effort used where the URDF gives none.

    Returns:
        One sentence per kind of missing limit (none if every limit is given).
    """
    no_effort = [name for name in movable if not robot.joint_info(name)[10] > 0.0]
    no_velocity = [f'{name} ({limit:g})' for name, limit in zip(controlled, velocity_limits)
                   if not robot.joint_info(name)[11] > 0.0]
    notes = []
    if no_effort:
        notes.append(f'joints without an effort limit in the URDF get {default_effort:g} N·m '
                     f"(or N): {', '.join(no_effort)}")
    if no_velocity:
        notes.append('controlled joints without a velocity limit in the URDF are commanded at '
                     f"most (rad/s or m/s): {', '.join(no_velocity)}")
    return notes
