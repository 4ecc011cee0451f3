"""A scripted baseline policy on ``none`` features (the demo driver's rule, as a policy object).

Pick: move the grasp point toward X_goal, staying at or above the current height until it
is within 5 mm over the goal in x-y. It knows nothing about the tower, so it is the
reference a learned policy is compared with, and the known answer of the evaluation tests.
"""
from __future__ import annotations

import numpy as np

from kuka_sim.envs import DEFAULT_SCALE


class ScriptedPolicy:
    """Same interface as :class:`rl_agent.policy.Policy` (``act``, ``shift``, sizes, card)."""

    obs_size = 10
    action_size = 4

    def __init__(self, task: str = "pick"):
        self.card = {"algo": "scripted", "env_kwargs": {"world": "kuka", "task": task, "layout": "tower",
                                                         "tower_height": 3, "observation_space": "none"},
                     "config": {"all_max_blocks": 19}}
        self.env_kwargs = self.card["env_kwargs"]
        self.action_scale = np.asarray(DEFAULT_SCALE["kuka"], dtype=np.float64)

    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        d = obs[0:3] - obs[3:6]
        if np.linalg.norm(d[:2]) > 0.005:
            d[2] = max(d[2], 0.0)
        return np.clip(np.concatenate([d, [0.0]]) / self.action_scale, -1.0, 1.0)

    def shift(self, obs, deterministic: bool = True) -> np.ndarray:
        return self.act(obs, deterministic) * self.action_scale
