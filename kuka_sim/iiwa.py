"""The Kuka cell's robot: an IIWA with a 2-finger gripper (``kuka_with_gripper2.sdf``), always pointing down.

Its seven joints follow inverse kinematics of a grasp-point target under position motors; the gripper
turns about its own (continuous) joint; the fingers open to ``FINGER_OPEN`` or close. A grasp is a
fixed constraint between the last link and a block. The robot knows nothing of blocks, tasks or
rewards (those are ``kuka_sim.tasks`` and ``kuka_sim.kuka``); every measurement here reads PyBullet
directly (the cell caches them per physics state).
"""
from __future__ import annotations

import os

import numpy as np

from kuka_sim.bullet import pb
from kuka_sim.cell import InvalidCommand
from kuka_sim.kinematics import (
    ARM_JOINTS,
    BASE_POS,
    COMMANDED_JOINTS,
    FINGERS,
    HOME,
    JOINT_INDICES,
    JOINT_LIMIT,
    JOINT_NAMES,
    TIPS,
    YAW_JOINT,
    grasp_point_of,
    inverse_kinematics,
)
from kuka_sim.lowpoly import lowpoly_sdf

FINGER_OPEN = 0.3


class Iiwa:
    """The arm in one PyBullet client: its motor targets (grasp point, yaw, finger opening) and its grasp."""

    def __init__(self, client):
        self.client = client
        self.body = -1
        self.grasp_mode = "fingers"  # X_grip: "link" or "fingers" (the cell sets it from its config)
        self.target = np.zeros(3)
        self.target_yaw = 0.0
        self.finger = FINGER_OPEN
        self.grasp_cid = -1

    def load(self, data: str, render_mesh: str) -> None:
        """Load the arm's SDF (``lowpoly``: the decimated visual meshes) at its base pose."""
        sdf = str(lowpoly_sdf(data)) if render_mesh == "lowpoly" else os.path.join(data, "kuka_iiwa/kuka_with_gripper2.sdf")
        self.body = self.client.loadSDF(sdf)[0]
        self.client.resetBasePositionAndOrientation(self.body, BASE_POS, (0, 0, 0, 1))

    def ik(self, grasp_target: np.ndarray, yaw_joint: float) -> list[float]:
        return inverse_kinematics(self.client, self.body, self.grasp_mode, grasp_target, yaw_joint)

    def place(self, grasp_target, yaw: float, finger: float) -> None:
        """Put the arm at a pose instantly: only at reset (and for goal images), never mid-episode."""
        c, arm = self.client, self.body
        for i, qi in zip(ARM_JOINTS, HOME):  # IK from the folded home pose finds the elbow-up branch
            c.resetJointState(arm, i, qi)
        for _ in range(4):  # and converges in a few rounds
            q = self.ik(grasp_target, yaw)
            for i, qi in zip(ARM_JOINTS, q):
                c.resetJointState(arm, i, qi)
        c.resetJointState(arm, YAW_JOINT, yaw)
        c.resetJointState(arm, FINGERS[0], -finger)
        c.resetJointState(arm, FINGERS[1], finger)
        for tip in TIPS:
            c.resetJointState(arm, tip, 0.0)

    def drive(self, q: list[float] | None = None) -> None:
        """Send motor targets for ``target`` / ``target_yaw`` / ``finger`` (the arm's joints: ``q``, or by
        inverse kinematics of the target)."""
        c, arm = self.client, self.body
        q = self.ik(self.target, self.target_yaw) if q is None else q
        c.setJointMotorControlArray(arm, ARM_JOINTS, pb.POSITION_CONTROL, targetPositions=q,
                                    targetVelocities=[0.0] * 7, forces=[200.0] * 7,
                                    positionGains=[0.3] * 7, velocityGains=[1.0] * 7)
        c.setJointMotorControl2(arm, YAW_JOINT, pb.POSITION_CONTROL, targetPosition=self.target_yaw, force=200.0)
        c.setJointMotorControl2(arm, FINGERS[0], pb.POSITION_CONTROL, targetPosition=-self.finger, force=10.0)
        c.setJointMotorControl2(arm, FINGERS[1], pb.POSITION_CONTROL, targetPosition=self.finger, force=10.0)
        for tip in TIPS:
            c.setJointMotorControl2(arm, tip, pb.POSITION_CONTROL, targetPosition=0.0, force=2.0)

    def speed(self) -> float:
        """The fastest joint speed of the arm and the gripper's yaw joint (rad/s)."""
        return max(abs(j[1]) for j in self.client.getJointStates(self.body, ARM_JOINTS + (YAW_JOINT,)))

    def attach(self, uid: int) -> None:
        """Grasp body ``uid`` where it is: a fixed constraint to the last link, no collisions with the gripper."""
        c = self.client
        link = c.getLinkState(self.body, YAW_JOINT, computeForwardKinematics=True)
        lpos, lorn = link[4], link[5]
        bpos, born = c.getBasePositionAndOrientation(uid)
        inv_pos, inv_orn = c.invertTransform(lpos, lorn)
        rel_pos, rel_orn = c.multiplyTransforms(inv_pos, inv_orn, bpos, born)
        for link_index in range(YAW_JOINT, c.getNumJoints(self.body)):
            c.setCollisionFilterPair(self.body, uid, link_index, -1, 0)
        self.grasp_cid = c.createConstraint(self.body, YAW_JOINT, uid, -1, pb.JOINT_FIXED, (0, 0, 0),
                                            rel_pos, (0, 0, 0), rel_orn)
        c.changeConstraint(self.grasp_cid, maxForce=500.0)

    def detach(self) -> None:
        if self.grasp_cid >= 0:
            self.client.removeConstraint(self.grasp_cid)
            self.grasp_cid = -1

    @property
    def grasping(self) -> bool:
        return self.grasp_cid >= 0

    # -- measuring (uncached) -------------------------------------------------------------------
    def grasp_point(self) -> np.ndarray:
        """X_grip, world frame: below the last arm link, or midway between the finger tips (``grasp_mode``)."""
        return grasp_point_of(self.client, self.body, self.grasp_mode)

    def orientation(self) -> tuple[np.ndarray, float]:
        """The gripper's orientation quaternion (xyzw) and its yaw in the world x-y plane."""
        link = self.client.getLinkState(self.body, YAW_JOINT, computeForwardKinematics=True)
        rot = np.array(self.client.getMatrixFromQuaternion(link[5])).reshape(3, 3)
        return np.array(link[5]), float(np.arctan2(rot[1, 0], rot[0, 0]))

    def yaw_joint(self) -> float:
        return self.client.getJointState(self.body, YAW_JOINT)[0]

    def joint_state(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        states = self.client.getJointStates(self.body, JOINT_INDICES)
        return list(JOINT_NAMES), np.array([s[0] for s in states]), np.array([s[1] for s in states])

    # -- joint commands -------------------------------------------------------------------------
    @staticmethod
    def joint_targets(names: list[str], positions) -> dict[str, float]:
        """The arm's joints (``J0``..``J6``, within their limits) and the gripper's yaw joint (continuous) may be
        commanded; the fingers belong to the task's scripts. InvalidCommand names what is wrong."""
        try:
            values = np.asarray(positions, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidCommand(f"joint positions are not numbers: {exc}") from None
        if len(names) != values.size or not names:
            raise InvalidCommand(f"{len(names)} joint names for {values.size} positions")
        unknown = [n for n in names if n not in COMMANDED_JOINTS]
        if unknown or len(set(names)) != len(names):
            raise InvalidCommand(f"joints {unknown or names} are not the arm's {', '.join(COMMANDED_JOINTS)} (each "
                                 "once)")
        if not np.all(np.isfinite(values)):
            raise InvalidCommand(f"non-finite joint positions {values.tolist()}; nothing was changed")
        for name, v in zip(names, values):
            i = COMMANDED_JOINTS.index(name)
            if i < len(ARM_JOINTS) and abs(v) > JOINT_LIMIT[i] + 1e-9:
                raise InvalidCommand(f"joint {name} position {v:.4f} is past its limit +-{JOINT_LIMIT[i]:.4f} rad")
        return dict(zip(names, map(float, values)))

    def drive_joints(self, targets: dict[str, float]) -> None:
        """Motor targets for the named joints (checked by :meth:`joint_targets`); the others keep theirs."""
        now = [s[0] for s in self.client.getJointStates(self.body, ARM_JOINTS)]
        q = [targets.get(JOINT_NAMES[i], now[i]) for i in ARM_JOINTS]
        self.target_yaw = targets.get(JOINT_NAMES[YAW_JOINT], self.target_yaw)
        self.drive(q)
