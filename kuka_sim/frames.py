"""The cell's coordinate frames and robot model for ROS tools (no rclpy): what sim_node publishes on ``tf``,
``tf_static`` and ``robot_description``, so that RViz and Foxglove draw the arm, the blocks and the goal.

Every frame is given in the world frame (a flat tree, parent ``world_frame``): the robot's links under their
URDF names (the URDF is the one PyBullet holds of the loaded arm, written back by ``pybullet_utils.urdfEditor``,
so its link frames are the ones published here), ``gripper`` (the grasp point, in the gripper's orientation),
``block_<i>`` (Kuka), ``goal``, and each camera's optical frame ``<camera>_optical`` (z forward, x right,
y down: the frame its images carry).
"""
from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import numpy as np
from pybullet_utils.urdfEditor import UrdfEditor

from kuka_sim.bullet import pb

IDENTITY = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Frame:
    """A frame's pose in the world frame: position (m) and orientation quaternion (x, y, z, w)."""

    name: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = IDENTITY


def base_frame(client, body: int) -> Frame:
    """The URDF frame of ``body``'s base link: PyBullet places a base by its centre of mass, the URDF by the
    link frame, which lies at the inverse of the base's local inertial offset from it."""
    com_pos, com_orn = client.getBasePositionAndOrientation(body)
    local_pos, local_orn = client.getDynamicsInfo(body, -1)[3:5]
    inv_pos, inv_orn = pb.invertTransform(local_pos, local_orn)
    pos, orn = pb.multiplyTransforms(com_pos, com_orn, inv_pos, inv_orn)
    return Frame(client.getBodyInfo(body)[0].decode(), tuple(pos), tuple(orn))


def link_frames(client, body: int) -> list[Frame]:
    """The base and every link of ``body`` under their URDF names, in the world frame."""
    frames = [base_frame(client, body)]
    for j in range(client.getNumJoints(body)):
        state = client.getLinkState(body, j, computeForwardKinematics=True)
        frames.append(Frame(client.getJointInfo(body, j)[12].decode(), tuple(state[4]), tuple(state[5])))
    return frames


def body_urdf(client, body: int) -> str:
    """The URDF of ``body`` as PyBullet holds it (links, joints, visuals with their meshes as ``file://`` URIs)."""
    editor = UrdfEditor()
    editor.initializeFromBulletBody(body, client._client)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "robot.urdf")
        editor.saveUrdf(path)
        text = open(path).read()
    return text.replace('<?xml version="0.0" ?>', '<?xml version="1.0" ?>').replace('filename="/', 'filename="file:///')


def optical_frame(camera) -> Frame:
    """``<camera>_optical`` of a :class:`kuka_sim.cameras.Camera`: z along its view, x to the image's right,
    y down the image (REP 103's optical convention)."""
    from scipy.spatial.transform import Rotation

    z = np.subtract(camera.target, camera.eye)
    z = z / np.linalg.norm(z)
    x = np.cross(z, camera.up)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    quat = Rotation.from_matrix(np.column_stack([x, y, z])).as_quat()
    return Frame(f"{camera.name}_optical", tuple(map(float, camera.eye)), tuple(map(float, quat)))
