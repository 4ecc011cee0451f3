"""Two perpendicular cameras (x-z and y-z planes) rendered with PyBullet's tiny renderer."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as pb


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking at ``target`` from ``eye``."""

    name: str
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = 50.0
    near: float = 0.05
    far: float = 5.0

    def intrinsics(self, size: int) -> np.ndarray:
        """3x3 K of this camera at ``size`` x ``size`` pixels (for sensor_msgs/CameraInfo)."""
        f = 0.5 * size / np.tan(np.radians(self.fov_deg) / 2.0)
        c = size / 2.0
        return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])


# The workspace centre the Kuka cameras look at.
_CENTRE = (0.4, 0.0, 0.35)
KUKA_CAMERAS = (
    Camera("camera_xz", eye=(_CENTRE[0], -1.7, _CENTRE[2] + 0.1), target=_CENTRE, fov_deg=45.0),
    Camera("camera_yz", eye=(_CENTRE[0] + 1.7, 0.0, _CENTRE[2] + 0.1), target=_CENTRE, fov_deg=45.0),
)
REACHER_CAMERAS = (Camera("camera", eye=(0.0, 0.0, 0.75), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov_deg=40.0),)


def render(client, camera: Camera, size: int) -> np.ndarray:
    """RGB image (size, size, 3) uint8 of ``camera`` in the ``client``'s world."""
    view = client.computeViewMatrix(camera.eye, camera.target, camera.up)
    proj = client.computeProjectionMatrixFOV(camera.fov_deg, 1.0, camera.near, camera.far)
    _, _, rgba, _, _ = client.getCameraImage(
        size, size, viewMatrix=view, projectionMatrix=proj, renderer=pb.ER_TINY_RENDERER,
        flags=pb.ER_NO_SEGMENTATION_MASK,
    )
    return np.ascontiguousarray(np.reshape(np.asarray(rgba, dtype=np.uint8), (size, size, 4))[:, :, :3])
