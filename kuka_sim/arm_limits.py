"""The arm's limits, declared once (no rclpy): what the simulated Kuka takes through a real arm's interfaces,
and the ceiling of every limit the arm bridge keeps.

The simulated arm refuses a command past any of them, the way a real arm's controller faults rather than
follows it: a joint past its position limit or faster than its speed limit, the gripper's yaw joint past its
range or faster than its turn rate, a twist faster than the grasp point's speed or the gripper's turn rate, and
joint positions that put the grasp point outside the workspace box. :class:`ArmGuard` says why a command is
refused; sim_node applies it to ``joint_trajectory`` and ``servo_node/delta_twist_cmds`` always, and to
``gripper_shift`` in the real-cell profile (in the thesis's cell the gripper joint is continuous).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kuka_sim.kinematics import COMMANDED_JOINTS, YAW_JOINT, ArmModel
from kuka_sim.tasks import WORKSPACE

JOINT_SPEED_LIMIT = np.radians([85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0])
"""Each arm joint's speed limit, rad/s: the LBR iiwa 14 R820's data sheet (A1..A7)."""
GRIPPER_RANGE = 2.0 * math.pi
"""The gripper's yaw joint (``gripper_to_arm``) stays within +-this, rad: one turn either way from its zero."""
GRIPPER_TURN_RATE = 2.0 * math.pi
"""The gripper's turn-rate limit, rad/s (one turn a second; the agent's largest turn, 0.5 rad a step at 10 Hz, is
5 rad/s)."""
GRASP_SPEED_LIMIT = 2.0
"""The grasp point's speed limit for a twist, m/s (the agent's largest shift, 0.1 m on each axis at 10 Hz, is
1.7 m/s)."""
WORKSPACE_TOLERANCE = 0.01
"""How far (m) the grasp point of commanded joint positions may lie outside the workspace box: the inverse
kinematics' error at the box's faces, and an arm slowed to its joint speeds on the way to a face."""


@dataclass(frozen=True)
class Now:
    """The arm as it is: the seven arm joints and the yaw joint (rad), and one command's period (s)."""

    joints: np.ndarray
    period: float


class ArmGuard:
    """Why a command is past the arm's limits, or None. ``grasp_point`` is the cell's (its card's)."""

    def __init__(self, grasp_point: str = "fingers"):
        self.model = ArmModel(grasp_point)

    def close(self) -> None:
        self.model.close()

    @staticmethod
    def twist(linear, yaw_rate: float) -> str | None:
        """A Cartesian velocity (m/s) and turn rate (rad/s about world z)."""
        speed = float(np.linalg.norm(np.asarray(linear, dtype=np.float64)))
        if not speed <= GRASP_SPEED_LIMIT:
            return f"twist of {speed:.4g} m/s is past the grasp point's speed limit {GRASP_SPEED_LIMIT:g} m/s"
        if not abs(yaw_rate) <= GRIPPER_TURN_RATE:
            return f"twist turns at {yaw_rate:.4g} rad/s, past the gripper's turn rate {GRIPPER_TURN_RATE:.4g} rad/s"
        return None

    @staticmethod
    def turn(dyaw: float, now: Now) -> str | None:
        """A shift's turn (rad about world z, wrapped the short way as the cell applies it)."""
        dyaw = float(np.mod(dyaw + math.pi, 2.0 * math.pi) - math.pi)
        if abs(dyaw) > GRIPPER_TURN_RATE * now.period + 1e-9:
            return (f"a turn of {dyaw:.4g} rad in {now.period:g} s is past the gripper's turn rate "
                    f"{GRIPPER_TURN_RATE:.4g} rad/s")
        return _gripper_range(now.joints[YAW_JOINT], now.joints[YAW_JOINT] - dyaw)  # +dyaw about z: -dyaw here

    def joints(self, targets: dict[str, float], now: Now, duration: float) -> str | None:
        """Joint positions (checked by the cell's own rules already: known names, finite, arm joints within
        their position limits) to be reached after ``duration`` s (0: one period)."""
        duration = duration if duration > 0 else now.period
        q = np.array([targets.get(name, now.joints[i]) for i, name in enumerate(COMMANDED_JOINTS)])
        if why := _gripper_range(now.joints[YAW_JOINT], q[YAW_JOINT]):
            return why
        speed = np.abs(q - now.joints) / duration
        limit = np.append(JOINT_SPEED_LIMIT, GRIPPER_TURN_RATE)
        over = np.flatnonzero(speed > limit + 1e-9)
        if over.size:
            i = int(over[0])
            return (f"joint {COMMANDED_JOINTS[i]} would move at {speed[i]:.4g} rad/s, past its speed limit "
                    f"{limit[i]:.4g} rad/s")
        self.model.set_joints(COMMANDED_JOINTS, q)
        grasp = self.model.grasp()
        lo, hi = WORKSPACE[0] - WORKSPACE_TOLERANCE, WORKSPACE[1] + WORKSPACE_TOLERANCE
        if not (np.all(grasp >= lo) and np.all(grasp <= hi)):
            return (f"these joints put the grasp point at {np.round(grasp, 3).tolist()}, outside the workspace box "
                    f"{WORKSPACE.tolist()}")
        return None


def gripper_bound(now: float) -> float:
    """How far (±rad) the gripper's joint may turn from ``now``: its range, or where it stands when past it (a turn
    back toward the range is taken, one further is not)."""
    return max(GRIPPER_RANGE, abs(now))


def _gripper_range(now: float, yaw_joint: float) -> str | None:
    """Why turning the gripper's joint from ``now`` to ``yaw_joint`` is refused: it leaves :func:`gripper_bound`."""
    if not abs(yaw_joint) <= gripper_bound(now):
        return f"the gripper's yaw joint would reach {yaw_joint:.4g} rad, past its range +-{GRIPPER_RANGE:.4g} rad"
    return None


