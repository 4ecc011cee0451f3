"""A scripted baseline policy on ``none`` features (the demo driver's rule, as a policy object).

Pick: turn the fingers to open across a diagonal (DIAGONAL_YAW) and move the grasp point
toward X_goal, staying at or above the current height until it is within 5 mm over the goal
in x-y and turned. Place: the same, without the turn (the held block sits at the grasp
point), free to descend to PLACE_CLEAR over the goal. It knows nothing about the tower, so it is the reference a learned policy
is compared with, and the known answer of the evaluation tests. ``approach`` is the rule;
``kuka-cell demo-features --driver scripted`` drives sim_node with the same one.
"""
from __future__ import annotations

import numpy as np

from kuka_sim.config import TASK_RULES
from kuka_sim.envs import DEFAULT_SCALE

DIAGONAL_YAW = 3 * np.pi / 4
"""The gripper yaw a scripted Pick turns to first (``gripper_yaw`` is pi at reset). With the grasp point between
the fingers (``grasp_point=fingers``) the fingers straddle the goal block, and if they open across x or y one of
them comes down on a tower beside it; across a diagonal they reach the goal block with a tower on any of the four
sides, though a finger base still lands on an adjacent (4 mm) tower and topples it (test_cell) (a one-off
probe, 16 seeds at tower heights 2 and 3: 16/16 turned, 5/16 and 7/16 at the reset yaw, 0/8 with the tower on +x;
test_cell asserts the turned and the +x cases)."""


PLACE_CLEAR = 0.15
"""Place: the height above the goal (metres, three blocks) down to which the held block may descend before it is
within 5 mm of the goal in x-y. Near the top of the workspace the arm cannot keep the gripper pointing straight
down, and the tilted fingers (where ``grasp_point=fingers`` measures) stay 2.5-3.5 cm off the point inverse
kinematics aims at, so a rule that waits for x-y alignment up there waits forever. A one-off probe, 12 seeds each
(Place, towers of 2/4/8, absolute and relative starts): fingers 12/12/10 and 12/12/10 with 0.15, against 10/10/10
and 12/12/10 waiting at any height; link 12/12/12 and 12/12/6 either way."""


def approach(goal, here, yaw: float | None = None, clear: float | None = None) -> np.ndarray:
    """(dx, dy, dz, dyaw) toward ``goal`` from ``here``, from above: no descent below ``clear`` over the goal
    (None: at any height) until within 5 mm in x-y and, when ``yaw`` (the gripper's) is given, turned to
    DIAGONAL_YAW (either end: the fingers are symmetric)."""
    d = np.asarray(goal, dtype=np.float64) - np.asarray(here, dtype=np.float64)
    dyaw = 0.0 if yaw is None else float(np.mod(DIAGONAL_YAW - yaw + np.pi / 2, np.pi) - np.pi / 2)
    if (np.linalg.norm(d[:2]) > 0.005 or abs(dyaw) > 0.05) and (clear is None or -d[2] <= clear):
        d[2] = max(d[2], 0.0)
    return np.concatenate([d, [dyaw]])


def quaternion_yaw(q) -> float:
    """Yaw (about world z) of an xyzw quaternion, as kuka_sim reports ``gripper_yaw``: atan2(R[1,0], R[0,0])."""
    x, y, z, w = (float(v) for v in q)
    return float(np.arctan2(2.0 * (x * y + z * w), 1.0 - 2.0 * (y * y + z * z)))


class ScriptedPolicy:
    """Same interface as :class:`rl_agent.policy.Policy` (``act``, ``shift``, sizes, card)."""

    obs_size = 10
    action_size = 4

    def __init__(self, task: str = "pick"):
        rules = TASK_RULES[task]
        if not rules.headline_height:
            raise ValueError(f"the scripted baseline is for Pick and Place, got task {task!r}")
        layout, height = rules.headline_layout, rules.headline_height  # Table 3.4's and 3.2's cells
        self.card = {"algo": "scripted", "env_kwargs": {"world": "kuka", "task": task, "layout": layout,
                                                         "tower_height": height, "observation_space": "none"},
                     "config": {"all_max_blocks": 19}}
        self.env_kwargs = self.card["env_kwargs"]
        self.carries_block = rules.holds_goal_block
        self.action_scale = np.asarray(DEFAULT_SCALE["kuka"], dtype=np.float64)

    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)  # none: X_goal (3), gripper position (3), quaternion
        if self.carries_block:
            return np.clip(approach(obs[0:3], obs[3:6], clear=PLACE_CLEAR) / self.action_scale, -1.0, 1.0)
        return np.clip(approach(obs[0:3], obs[3:6], yaw=quaternion_yaw(obs[6:10])) / self.action_scale, -1, 1)

    def shift(self, obs, deterministic: bool = True) -> np.ndarray:
        return self.act(obs, deterministic) * self.action_scale
