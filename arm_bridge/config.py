"""The arm bridge's settings: one dataclass, a docstring per field, each limit declared once in its type; the
bridge node's ROS parameters come from it (``cell_base.params.config_specs``)."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator
from pydantic.dataclasses import dataclass

from cell_base.params import SETTINGS, one_line_errors
from kuka_sim.arm_limits import GRASP_SPEED_LIMIT, GRIPPER_TURN_RATE, JOINT_SPEED_LIMIT
from kuka_sim.config import GraspPoint
from kuka_sim.kuka import WORKSPACE

Output = Literal["twist", "trajectory"]
Metres = Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)]
Speed = Annotated[float, Field(gt=0.0, le=GRASP_SPEED_LIMIT, allow_inf_nan=False)]
TurnRate = Annotated[float, Field(gt=0.0, le=GRIPPER_TURN_RATE, allow_inf_nan=False)]
JointSpeed = Annotated[float, Field(gt=0.0, le=float(JOINT_SPEED_LIMIT.max()), allow_inf_nan=False)]
Seconds = Annotated[float, Field(gt=0.0, le=3600.0, allow_inf_nan=False)]


@one_line_errors
@dataclass(frozen=True, config=SETTINGS)
class BridgeConfig:
    """The arm bridge: what it sends, over which period, and the limits it keeps the arm within."""

    output: Output = "twist"
    """``twist``: geometry_msgs/TwistStamped for a Cartesian servo (MoveIt Servo); ``trajectory``:
    trajectory_msgs/JointTrajectory, through the arm's inverse kinematics, for a joint trajectory controller."""
    period: Seconds = 0.1
    """The time one gripper shift is spread over, s (the cell's step period, 1 / rate_hz): a twist is the shift
    divided by it, a trajectory point is reached after it."""
    frame: str = "world"
    """Frame of the published commands, and the one accepted from the agent (empty: the same)."""
    grasp_point: GraspPoint = "fingers"
    """Where X_grip is on the arm, as the policy was trained (its card): the point the workspace box bounds and
    the shifts move."""
    max_speed: Speed = 0.25
    """The grasp point's speed limit, m/s (0.25: the reduced speed usual beside people; at most the arm's, in
    ``kuka_sim.arm_limits``): a faster shift is scaled down along its own direction."""
    max_yaw_rate: TurnRate = 3.0
    """The gripper's turn-rate limit, rad/s (at most the arm's). The gripper's yaw joint also stays within the
    arm's range: a turn past it stops at its end."""
    max_joint_speed: JointSpeed = 1.5
    """``trajectory``: every arm joint's speed limit, rad/s, and each joint's own from the arm's data sheet where
    that is lower (the whole step is slowed to keep them)."""
    command_timeout: Seconds = 0.25
    """No fresh gripper shift for this long (s): the bridge sends zero motion (a zero twist, or the arm's
    current joints), once, and again after each later silence."""
    state_timeout: Seconds = 0.5
    """No ``joint_states`` for this long (s, by arrival): the arm's state is unknown, so the bridge holds it (zero
    motion, once) and refuses shifts until fresh state comes."""
    max_state_age: Seconds = 0.5
    """A ``joint_states`` stamped more than this (s) before the node's clock, or ahead of it, is stale: the same
    hold. (With the simulator, run the bridge with ``use_sim_time`` so that its clock is the simulator's.)"""
    workspace_x_min: Metres = float(WORKSPACE[0][0])
    """The workspace box of the grasp point, world frame, m: a target outside it is moved onto it."""
    workspace_x_max: Metres = float(WORKSPACE[1][0])
    """See ``workspace_x_min``."""
    workspace_y_min: Metres = float(WORKSPACE[0][1])
    """See ``workspace_x_min``."""
    workspace_y_max: Metres = float(WORKSPACE[1][1])
    """See ``workspace_x_min``."""
    workspace_z_min: Metres = float(WORKSPACE[0][2])
    """See ``workspace_x_min``."""
    workspace_z_max: Metres = float(WORKSPACE[1][2])
    """See ``workspace_x_min``."""

    @model_validator(mode="after")
    def _box(self):
        for axis in "xyz":
            lo, hi = getattr(self, f"workspace_{axis}_min"), getattr(self, f"workspace_{axis}_max")
            if not lo < hi:
                raise ValueError(f"workspace_{axis}_min ({lo}) must be below workspace_{axis}_max ({hi})")
        return self

    @property
    def box(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return ((self.workspace_x_min, self.workspace_y_min, self.workspace_z_min),
                (self.workspace_x_max, self.workspace_y_max, self.workspace_z_max))
