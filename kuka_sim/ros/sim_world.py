"""What differs between the worlds at sim_node's interfaces, and the step's CellState and Features.

``WORLDS`` holds, per world, its shift command (``gripper_shift`` or ``joint_shift``), whether it takes a real
arm's standard commands (twist, joint trajectory), its own CellState fields (the Kuka's gripper pose and
blocks, the Reacher's fingertip) and its feature space: sim_node picks its entry once, from its
``world`` parameter, and asks no other question about the world. The CellState values are plain values,
one source for both encodings: the step topics get them serialized by ``cell_base.cdr``, the step
service as message objects.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from kuka_cell_msgs.msg import CellState, Features, GripperShift, JointShift

from cell_base import convert
from cell_base.ros import contract
from kuka_sim.reacher import fingertip


@dataclass
class StateValues:
    """The fields of a CellState as plain values; poses as arrays [x, y, z, qx, qy, qz, qw]."""

    frame_id: str
    step: int
    episode_id: int
    seed: int
    world: str
    task: str
    layout: str
    tower_height: int
    goal: np.ndarray
    joint_positions: np.ndarray
    status: int
    status_reason: str
    reward: float
    rejected_commands: int
    gripper_pose: np.ndarray = dataclasses.field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]))
    gripper_yaw: float = 0.0
    block_poses: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 7)))
    goal_block: int = -1
    grasped: bool = False
    block_displacement: float = 0.0


def _kuka_state(cell, v: StateValues) -> None:
    """The gripper's pose and yaw, the blocks, the grasp and the tower's displacement."""
    info = cell.last.info
    grip, quat, yaw = cell.gripper_pose()
    v.gripper_pose, v.gripper_yaw = np.concatenate([grip, quat]), float(yaw)
    bpos, bquat = cell.block_poses()
    v.block_poses = np.hstack([bpos, bquat]) if len(bpos) else np.zeros((0, 7))
    v.goal_block, v.grasped = int(cell.goal_block), bool(info.get("grasped", False))
    v.block_displacement = float(info.get("block_displacement", 0.0))


def _reacher_state(cell, v: StateValues) -> None:
    """The fingertip as the gripper's position (the Reacher has no orientation of its own)."""
    v.gripper_pose = np.array([*fingertip(cell.q), 0.01, 0.0, 0.0, 0.0, 1.0])


def _kuka_features(cell) -> tuple[str, np.ndarray]:
    space = cell.config.observation_space
    if space == "images":  # an image policy's cell still publishes the sensing sphere's features
        return "sens", cell.features("sens")
    return space, cell.features(None)


def _reacher_features(cell) -> tuple[str, np.ndarray]:
    return "none", cell.features(None)


def _gripper_shift(msg) -> tuple[np.ndarray, str | None]:
    return np.array([msg.dx, msg.dy, msg.dz, msg.dyaw]), None


def gripper_command(step: int, s) -> GripperShift:
    return GripperShift(step=int(step), dx=float(s[0]), dy=float(s[1]), dz=float(s[2]), dyaw=float(s[3]))


def joint_command(step: int, s) -> JointShift:
    return JointShift(step=int(step), shifts=[float(s[0]), float(s[1])])


def _joint_shift(msg) -> tuple[np.ndarray, str | None]:
    n = len(msg.shifts)
    return np.asarray(msg.shifts, dtype=np.float64), (None if n == 2 else f"joint_shift needs 2 shifts, got {n}")


@dataclass(frozen=True)
class World:
    """One world's side of sim_node's interfaces."""

    shift_topic: str
    """The shift command it takes (the other world's is refused)."""
    shift_of: Callable
    """A shift message -> (shift vector, why it is malformed or None)."""
    command: Callable
    """(step, shift vector) -> the shift message a client sends (graph clients, agent_node)."""
    step_command: Callable
    """A StepCell request -> its shift message (``gripper`` or ``joints``)."""
    standard_commands: bool
    """Whether it takes a real arm's standard commands (``servo_node/delta_twist_cmds``, ``joint_trajectory``)."""
    fill: Callable
    """(cell, StateValues) -> None: the world's own CellState fields."""
    features: Callable
    """cell -> (space name, feature vector) of the step's Features."""
    describe: Callable
    """CellConfig -> what its ready line says of the scene beyond task and layout."""


WORLDS = {
    "kuka": World(contract.GRIPPER_SHIFT, _gripper_shift, gripper_command, lambda request: request.gripper, True, _kuka_state,
                  _kuka_features, lambda c: f", tower of {c.tower_height}"),
    "reacher": World(contract.JOINT_SHIFT, _joint_shift, joint_command, lambda request: request.joints, False, _reacher_state,
                     _reacher_features, lambda c: ""),
}
SHIFT_TYPES = {contract.GRIPPER_SHIFT: GripperShift, contract.JOINT_SHIFT: JointShift}
"""The message type of each world's shift command."""


def state_values(cell, world: World, frame_id: str, episode_id: int, rejected: int) -> StateValues:
    """This step's CellState fields as plain values and arrays."""
    c, last = cell.config, cell.last
    v = StateValues(frame_id=frame_id, step=cell.step_index, episode_id=episode_id, seed=cell.seed, world=c.world,
                    task=c.task, layout=c.layout, tower_height=c.tower_height,
                    goal=np.asarray(cell.goal_position(), dtype=float), joint_positions=cell.joint_state()[1],
                    status=contract.STATUS[last.status], status_reason=last.reason, reward=float(last.reward),
                    rejected_commands=rejected)
    world.fill(cell, v)
    return v


def cell_state_msg(v: StateValues, stamp) -> CellState:
    """The CellState message of ``v`` (for the step service; the topic gets ``cdr.cell_state``)."""
    msg = CellState(step=v.step, episode_id=v.episode_id, seed=v.seed, world=v.world, task=v.task,
                    layout=v.layout, tower_height=v.tower_height, status=v.status, status_reason=v.status_reason,
                    reward=v.reward, rejected_commands=v.rejected_commands, gripper_yaw=v.gripper_yaw,
                    goal_block=v.goal_block, grasped=v.grasped, block_displacement=v.block_displacement)
    msg.header.stamp, msg.header.frame_id = stamp, v.frame_id
    msg.goal = convert.point(v.goal)
    msg.joint_positions = convert.float64s(v.joint_positions)
    msg.gripper_pose = convert.pose(v.gripper_pose[:3], v.gripper_pose[3:])
    msg.block_poses = [convert.pose(p[:3], p[3:]) for p in v.block_poses]
    return msg


def features_msg(space: str, data: np.ndarray, step: int, episode_id: int, stamp, frame_id: str) -> Features:
    """The Features message of one step (for the step service; the topic gets ``cdr.features``)."""
    msg = Features(step=step, episode_id=episode_id, space=space)
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.data = convert.float32s(data)
    return msg
