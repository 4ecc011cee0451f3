"""The robot's visual model from its URDF (``robot_description``; no rclpy): each link's meshes and boxes with
their origins in the link frame, for the view to draw at the link poses that ``tf`` gives (kuka_sim.frames
publishes every link in the world frame under its URDF name)."""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlparse


@dataclass(frozen=True)
class Visual:
    """One ``<visual>`` of a link: a mesh file or a box, placed by ``position`` and ``quaternion`` (x, y, z, w) in
    the link frame."""

    link: str
    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    rgba: tuple[float, float, float, float]
    mesh: Path | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    box: tuple[float, float, float] | None = None
    """A box's full edge lengths, metres."""


def _floats(text: str | None, default: tuple) -> tuple:
    return tuple(float(v) for v in text.split()) if text else default


def rpy_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """URDF's ``rpy`` (about the fixed x, then y, then z axes) as a quaternion (x, y, z, w)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def _mesh_path(uri: str) -> Path:
    """A mesh ``filename``: a ``file://`` URI or a plain path (``package://`` has no meaning without ROS's
    package index, so it is taken as a path and then found missing)."""
    parsed = urlparse(uri)
    return Path(unquote(parsed.path)) if parsed.scheme == "file" else Path(uri)


def _visual(link: str, element) -> Visual | None:
    origin = element.find("origin")
    xyz = _floats(origin.get("xyz") if origin is not None else None, (0.0, 0.0, 0.0))
    rpy = _floats(origin.get("rpy") if origin is not None else None, (0.0, 0.0, 0.0))
    colour = element.find("material/color")
    rgba = _floats(colour.get("rgba") if colour is not None else None, (0.7, 0.7, 0.7, 1.0))
    quat = rpy_quaternion(*rpy)
    mesh, box = element.find("geometry/mesh"), element.find("geometry/box")
    if mesh is not None and mesh.get("filename"):
        return Visual(link, xyz, quat, rgba, mesh=_mesh_path(mesh.get("filename")),
                      scale=_floats(mesh.get("scale"), (1.0, 1.0, 1.0)))
    if box is not None and box.get("size"):
        return Visual(link, xyz, quat, rgba, box=_floats(box.get("size"), (0.0, 0.0, 0.0)))
    return None  # a cylinder or sphere: the view draws the link's frame only


def visuals(urdf: str) -> list[Visual]:
    """Every mesh and box visual of the URDF ``urdf`` (raises ValueError on text that is not XML)."""
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise ValueError(f"robot_description is not a URDF: {exc}") from None
    found = (_visual(link.get("name", ""), v) for link in root.iter("link") for v in link.findall("visual"))
    return [v for v in found if v is not None]
