"""The arm bridge's settings: one dataclass, a docstring per field, each limit declared once in its type; the
bridge node's ROS parameters come from it (``cell_base.params.config_specs``)."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator
from pydantic.dataclasses import dataclass

from cell_base.params import SETTINGS, one_line_errors
from kuka_sim.config import GraspPoint
from kuka_sim.kuka import WORKSPACE

Output = Literal["twist", "trajectory"]
Metres = Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)]
Rate = Annotated[float, Field(gt=0.0, le=100.0, allow_inf_nan=False)]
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
    max_speed: Rate = 0.25
    """The grasp point's speed limit, m/s (0.25: the reduced speed usual beside people): a faster shift is scaled
    down along its own direction."""
    max_yaw_rate: Rate = 3.0
    """The gripper's turn-rate limit, rad/s."""
    max_joint_speed: Rate = 1.5
    """``trajectory``: every arm joint's speed limit, rad/s (the whole step is slowed to keep it)."""
    command_timeout: Seconds = 0.25
    """No fresh gripper shift for this long (s): the bridge sends zero motion (a zero twist, or the arm's
    current joints), once, and again after each later silence."""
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
