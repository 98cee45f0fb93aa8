"""Pictures of a robot posed by joint name, from PyBullet's own software renderer, headless.

PyBullet's TinyRenderer (``getCameraImage`` in a DIRECT client) draws the URDF's visual
shapes in their materials' colours on any machine: no display, no GPU. The floor (z = 0, with
a 10 cm grid) is painted behind the robot from the camera's rays once per camera, as a floor
body in the scene would cost TinyRenderer several times the robot's own drawing time.
:class:`ArmRenderer` loads the robot once (meshes resolved and converted as for the
simulation), poses it from joint positions by name (every joint of the URDF, not only a
chain's) and returns the colour image with its depth, and projects world points into the
same image, so what is drawn over it (paths) can be hidden where the arm is in front; it gives
the posed links' frames, for what is drawn in a link's frame.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence, Tuple

import numpy as np
import pybullet as p

from trajectory_ik.core.robot_model import RobotModel
from trajectory_ik.sim.arm_simulation import ArmSimulation

SKY_RGB = (255, 255, 255)
FLOOR_RGB = (232, 232, 228)
GRID_RGB = (200, 200, 196)
GRID_SPACING_M = 0.1
GRID_LINE_M = 0.004
FLOOR_FADE_M = 4.0           # the floor fades into the sky over this distance from the camera
LIGHT_DIRECTION = (0.6, -1.0, 2.0)


@dataclass(frozen=True)
class CameraView:
    """A camera orbiting a target point (PyBullet's yaw/pitch convention), z up.

    Attributes:
        target: the point looked at [m], world frame.
        distance: from the target [m].
        yaw: about the world z axis [deg]; 0 looks along +y.
        pitch: elevation [deg]; negative looks down.
        fov: vertical field of view [deg].
        width, height: image size [px].
        near, far: clipping distances [m].
    """

    target: Tuple[float, float, float] = (0.3, 0.0, 0.5)
    distance: float = 1.8
    yaw: float = 50.0
    pitch: float = -20.0
    fov: float = 40.0
    width: int = 400
    height: int = 300
    near: float = 0.05
    far: float = 10.0


class ArmRenderer:
    """A robot in a headless PyBullet client, posed by joint name and photographed.

    Args:
        model: the robot (its URDF is what is drawn).
        camera: where the pictures are taken from.

    Attributes:
        camera: as given.
        joint_names: every movable joint the renderer can pose.
        tip_frame: the model's hand link.

    Raises:
        SimulationError: if PyBullet cannot load the robot.
    """

    def __init__(self, model: RobotModel, camera: CameraView):
        self.camera = camera
        self.tip_frame = model.tip_frame
        # No gravity and never stepped: the simulation is only a posable, drawable body.
        self._sim = ArmSimulation(model, gravity=(0.0, 0.0, 0.0))
        self.joint_names = self._sim.joint_names + self._sim.held_joint_names
        # PyBullet's view and projection matrices (16 floats each, column-major).
        self._view = p.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=list(camera.target), distance=camera.distance, yaw=camera.yaw,
            pitch=camera.pitch, roll=0.0, upAxisIndex=2)
        self._projection = p.computeProjectionMatrixFOV(
            fov=camera.fov, aspect=camera.width / camera.height, nearVal=camera.near,
            farVal=camera.far)
        view = np.array(self._view, dtype=float).reshape(4, 4).T
        self._world_to_clip = np.array(self._projection, dtype=float).reshape(4, 4).T @ view
        self._world_to_eye = view
        self._background = self._floor()

    def _floor(self) -> np.ndarray:
        """What the camera sees of the plane z = 0 (gridded) and, above the horizon, the sky."""
        camera = self.camera
        u, v = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
        ndc = np.stack([2.0 * u / camera.width - 1.0, 1.0 - 2.0 * v / camera.height,
                        np.ones_like(u), np.ones_like(u)], axis=-1)
        far = ndc @ np.linalg.inv(self._world_to_clip).T
        far = far[..., :3] / far[..., 3:]
        eye = np.linalg.inv(self._world_to_eye)[:3, 3]
        ray = far - eye
        with np.errstate(divide='ignore', invalid='ignore'):
            reach = -eye[2] / ray[..., 2]          # along the ray to z = 0
        hit = eye + reach[..., None] * ray
        on_floor = (ray[..., 2] < 0.0) & np.isfinite(reach)
        cell = np.abs((hit[..., :2] + 0.5 * GRID_SPACING_M) % GRID_SPACING_M
                      - 0.5 * GRID_SPACING_M)
        grid = np.any(cell < GRID_LINE_M, axis=-1)
        image = np.where(grid[..., None], GRID_RGB, FLOOR_RGB).astype(float)
        distance = np.linalg.norm(hit - eye, axis=-1)
        fade = np.clip(distance / FLOOR_FADE_M, 0.0, 1.0)[..., None]
        image = (1.0 - fade) * image + fade * np.array(SKY_RGB, dtype=float)
        image[~on_floor] = SKY_RGB
        return image.astype(np.uint8)

    def pose(self, positions: Mapping[str, float]) -> None:
        """Set joints by name [rad or m]; names the robot does not have are ignored."""
        now = self._sim.movable_state()[0]   # in the order of joint_names
        posed = [float(positions.get(name, value)) for name, value in zip(self.joint_names, now)]
        self._sim.set_movable_state((posed, [0.0] * len(posed)))

    def link_pose(self, link_name: str) -> Tuple[np.ndarray, np.ndarray]:
        """A link's frame in the world as posed: position [m], quaternion (x, y, z, w).

        Raises:
            SimulationError: if the robot has no such link.
        """
        return self._sim.link_pose(link_name)

    def render(self) -> Tuple[np.ndarray, np.ndarray]:
        """The picture of the robot as posed: RGB (H, W, 3) uint8 and eye depth (H, W) [m]."""
        camera = self.camera
        _, _, rgba, depth, _ = p.getCameraImage(
            camera.width, camera.height, self._view, self._projection, shadow=0,
            lightDirection=list(LIGHT_DIRECTION), renderer=p.ER_TINY_RENDERER,
            physicsClientId=self._sim.client)
        rgb = np.reshape(np.asarray(rgba, dtype=np.uint8), (camera.height, camera.width, 4))
        buffer = np.reshape(np.asarray(depth, dtype=float), (camera.height, camera.width))
        empty = buffer >= 0.9999   # nothing drawn there (TinyRenderer clears to ~1): floor or sky
        picture = np.where(empty[..., None], self._background, rgb[:, :, :3])
        # The depth buffer is non-linear in [0, 1]; this is its distance along the view axis.
        near, far = camera.near, camera.far
        return picture, far * near / (far - (far - near) * buffer)

    def project(self, points: Sequence[Sequence[float]]) -> Tuple[np.ndarray, np.ndarray]:
        """World points (N, 3) [m] as pixel coordinates (N, 2) and eye depths (N,) [m]."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        homogeneous = np.hstack([points, np.ones((len(points), 1))])
        clip = homogeneous @ self._world_to_clip.T
        ndc = clip[:, :3] / clip[:, 3:4]
        pixels = np.column_stack([(ndc[:, 0] + 1.0) * 0.5 * self.camera.width,
                                  (1.0 - ndc[:, 1]) * 0.5 * self.camera.height])
        return pixels, -(homogeneous @ self._world_to_eye.T)[:, 2]

    def close(self) -> None:
        """Release the PyBullet client."""
        self._sim.close()

    def __enter__(self) -> 'ArmRenderer':
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
