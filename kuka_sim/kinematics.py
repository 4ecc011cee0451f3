"""The Kuka IIWA's kinematics, shared by the simulated cell and by what commands a real arm (no rclpy).

The grasp point X_grip and inverse kinematics are one definition: :class:`kuka_sim.kuka.KukaCell` moves its
arm with them, and :class:`ArmModel` (the same model in a PyBullet client of its own, set from an arm's joint
states) gives an arm bridge the same grasp point and the same joint positions for a target, so a joint trajectory
it sends drives the simulated arm exactly where a gripper shift would.
"""
from __future__ import annotations

import math
import os

import numpy as np

from kuka_sim.bullet import direct_client, pybullet_data

BASE_POS = (-0.1, 0.0, 0.0)
GRASP_OFFSET = 0.25  # grasp point below the last arm link's frame, metres
# where the finger tips' midpoint lies from the last arm link's axis, in the gripper base's frame (x-y): measured
# from the model (tips' link origins at yaw joint 0, test_cell); in the world it turns by minus the yaw joint angle
FINGER_CENTRE = np.array([0.0, 0.024])
ARM_JOINTS = tuple(range(7))
YAW_JOINT = 7
FINGERS = (8, 11)
TIPS = (10, 13)
JOINT_NAMES = ("J0", "J1", "J2", "J3", "J4", "J5", "J6", "gripper_to_arm", "base_left_finger_joint",
               "left_base_tip_joint", "base_right_finger_joint", "right_base_tip_joint")
JOINT_INDICES = (0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 13)
COMMANDED_JOINTS = JOINT_NAMES[:8]
"""The joints a joint command may name: the arm's seven and the gripper's yaw joint."""
IK_LOWER = [-0.967, -2.0, -2.96, 0.19, -2.96, -2.09, -3.05]
IK_UPPER = [0.967, 2.0, 2.96, 2.29, 2.96, 2.09, 3.05]
IK_RANGE = [5.8, 4.0, 5.8, 4.0, 5.8, 4.0, 6.0]
IK_REST = [0.0, 0.0, 0.0, 0.5 * math.pi, 0.0, -math.pi * 0.5 * 0.66, 0.0]
JOINT_LIMIT = np.array([2.96706, 2.0944, 2.96706, 2.0944, 2.96706, 2.0944, 3.05433])
DOWN = (0.0, -math.pi, 0.0)
HOME = [0.006418, 0.413184, -0.011401, -1.589317, 0.005379, 1.137684, -0.006539]
"""The folded pose from which inverse kinematics finds the elbow-up branch."""
ARM_SDF = "kuka_iiwa/kuka_with_gripper2.sdf"


def finger_offset(grasp_point: str, yaw_joint: float) -> np.ndarray:
    """World x-y vector from the last arm link's axis to the grasp point at this yaw joint angle."""
    if grasp_point == "link":
        return np.zeros(2)
    c, s = math.cos(-yaw_joint), math.sin(-yaw_joint)
    return np.array([[c, -s], [s, c]]) @ FINGER_CENTRE


def inverse_kinematics(client, arm: int, grasp_point: str, grasp_target, yaw_joint: float) -> list[float]:
    """The seven arm joints that put X_grip on ``grasp_target`` with the gripper pointing down (from the arm's
    current joints in ``client``), clipped to the joint limits."""
    link_target = np.asarray(grasp_target, dtype=np.float64) + (0.0, 0.0, GRASP_OFFSET)
    link_target[:2] -= finger_offset(grasp_point, yaw_joint)
    q = client.calculateInverseKinematics(
        arm, 6, link_target.tolist(), client.getQuaternionFromEuler(DOWN),
        IK_LOWER, IK_UPPER, IK_RANGE, IK_REST, maxNumIterations=100, residualThreshold=1e-5)
    return np.clip(q[:7], -JOINT_LIMIT, JOINT_LIMIT).tolist()


def grasp_point_of(client, arm: int, grasp_point: str) -> np.ndarray:
    """X_grip in the world frame: below the last arm link, or midway between the finger tips (``fingers``)."""
    point = np.array(client.getLinkState(arm, 6, computeForwardKinematics=True)[4]) - (0.0, 0.0, GRASP_OFFSET)
    if grasp_point == "fingers":  # midway between the finger tips (x-y), at the same height
        tips = [client.getLinkState(arm, t, computeForwardKinematics=True)[4] for t in TIPS]
        point[:2] = np.mean(np.array(tips)[:, :2], axis=0)
    return point


class ArmModel:
    """The arm alone, in its own PyBullet client: set it from joint states, read X_grip, ask for the joints of a
    target (what an arm bridge needs, for a real arm as for the simulated one)."""

    def __init__(self, grasp_point: str = "fingers"):
        self.grasp_point = grasp_point
        self.client = direct_client()
        self.arm = self.client.loadSDF(os.path.join(pybullet_data.getDataPath(), ARM_SDF))[0]
        self.client.resetBasePositionAndOrientation(self.arm, BASE_POS, (0, 0, 0, 1))
        self.index = {name: i for name, i in zip(JOINT_NAMES, JOINT_INDICES)}

    def set_joints(self, names, positions) -> None:
        """Joint positions by name (a ``sensor_msgs/JointState``'s); unknown names are ignored."""
        for name, q in zip(names, positions):
            if name in self.index:
                self.client.resetJointState(self.arm, self.index[name], float(q))

    def joints(self) -> np.ndarray:
        """The seven arm joints and the yaw joint, as set."""
        return np.array([s[0] for s in self.client.getJointStates(self.arm, ARM_JOINTS + (YAW_JOINT,))])

    def grasp(self) -> np.ndarray:
        return grasp_point_of(self.client, self.arm, self.grasp_point)

    def ik(self, grasp_target, yaw_joint: float) -> list[float]:
        return inverse_kinematics(self.client, self.arm, self.grasp_point, grasp_target, yaw_joint)

    def close(self) -> None:
        if self.client is not None:
            self.client.disconnect()
            self.client = None
