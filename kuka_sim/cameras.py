"""Two perpendicular cameras (x-z and y-z planes) rendered with PyBullet's tiny renderer."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kuka_sim.bullet import direct_client, pb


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


def _camera_image(client, camera: Camera, size: int):
    view = client.computeViewMatrix(camera.eye, camera.target, camera.up)
    proj = client.computeProjectionMatrixFOV(camera.fov_deg, 1.0, camera.near, camera.far)
    _, _, rgba, depth, _ = client.getCameraImage(
        size, size, viewMatrix=view, projectionMatrix=proj, renderer=pb.ER_TINY_RENDERER,
        flags=pb.ER_NO_SEGMENTATION_MASK,
    )
    return np.reshape(np.asarray(rgba, dtype=np.uint8), (size, size, 4)), np.reshape(np.asarray(depth), (size, size))


def render(client, camera: Camera, size: int) -> np.ndarray:
    """RGB image (size, size, 3) uint8 of ``camera`` in the ``client``'s world."""
    return np.ascontiguousarray(_camera_image(client, camera, size)[0][:, :, :3])


class Backdrop:
    """Render a world's static bodies once per camera and image size, and only the moving ones each frame.

    PyBullet's tiny renderer rasterises every visible triangle on every frame. The Kuka table fills
    most of both views, the Reacher's floor and walls all of its view, and neither ever moves. So a
    world hides its static bodies from its own client's cameras (alpha 0, which the tiny renderer
    skips; their collision shapes are unchanged), and a Backdrop renders them alone, once per camera
    and size, in a client of its own, keeping colour and depth. Each frame then renders the moving
    bodies with their depth and takes, pixel by pixel, the backdrop's colour where the backdrop is
    nearer or as near: the depth test the renderer would have done with the static bodies in the scene,
    drawn first. The result is the image of rendering everything, byte for byte (test_cell compares them
    over episodes, with blocks the table hides wholly or in part and the goal images), but for a rare
    pixel where a moving surface and a static one lie within a float32 step of each other in depth: the
    renderer decides those by values its depth buffer does not return exactly. In a 100-episode
    collection one pixel of one image in 3962 differed (the same ``kuka-cell collect`` with and without it). Only
    the cost changes otherwise (``bench/render_views.py`` and ``bench/sim_speed.py`` measure it).

    ``build(client)`` loads the static bodies, and nothing else, into an empty client.
    """

    def __init__(self, build: Callable[[object], None]):
        self.build = build
        self._layers: dict[tuple[Camera, int], tuple[np.ndarray, np.ndarray]] = {}

    def layer(self, camera: Camera, size: int) -> tuple[np.ndarray, np.ndarray]:
        """(RGBA pixels as uint32 (size, size), depth float32 (size, size)) of the static bodies alone."""
        key = (camera, size)
        if key not in self._layers:

            client = direct_client()
            try:
                self.build(client)
                rgba, depth = _camera_image(client, camera, size)
            finally:
                client.disconnect()
            self._layers[key] = (_pixels(rgba).copy(), depth.copy())
        return self._layers[key]

    def render(self, client, camera: Camera, size: int) -> np.ndarray:
        """RGB image (size, size, 3) uint8 of ``camera`` in ``client``'s world (whose static bodies are
        hidden) with the static bodies in front of or behind what it shows, as the renderer would draw them."""
        rgba, depth = _camera_image(client, camera, size)
        back, back_depth = self.layer(camera, size)
        # a tie goes to the backdrop: the renderer draws bodies in order and kept the first of equal depths
        # where we looked, and the static bodies come first (the Kuka table is body 0; the Reacher's target,
        # loaded after its arm, is inside the root cylinder, out of sight). With '<' one pixel of one image in
        # 800 of a collection differed (test_cell). Whole 4-byte pixels: cheaper than a boolean-indexed copy
        px = np.where(back_depth <= depth, back, _pixels(rgba))
        return np.ascontiguousarray(px.view(np.uint8).reshape(size, size, 4)[:, :, :3])


def _pixels(rgba: np.ndarray) -> np.ndarray:
    """(H, W, 4) uint8 RGBA as (H, W) uint32, one element per pixel (a view)."""
    return np.ascontiguousarray(rgba).view(np.uint32)[..., 0]


def hide(client, bodies) -> None:
    """Make ``bodies`` (every link) invisible to ``client``'s cameras; their physics is unchanged."""
    for body in bodies:
        for link in range(-1, client.getNumJoints(body)):
            client.changeVisualShape(body, link, rgbaColor=(1.0, 1.0, 1.0, 0.0))
