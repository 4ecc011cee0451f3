"""Environments the agent trains and is evaluated on (pure core: gymnasium + kuka_sim, no rclpy).

``all`` has a size that depends on the number of blocks (section 3.3.1). To train one
policy and evaluate it on any cell, :class:`PadBlocks` pads it to a fixed number of
blocks (default 19, the largest cell: a row of two 9-block towers plus the goal block):
X_goal (3) + chi_gr (7) + 7 per block, missing blocks as zeros. The thesis could not
test ``all`` on other heights for this reason; with padding it can be, and the tables
mark such rows as ours.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cell_base.processes import sigint_ignorer
from kuka_sim.envs import CellEnv


class PadBlocks(gym.ObservationWrapper):
    """Pads the ``all`` feature vector to ``max_blocks`` blocks with zeros (a fixed size)."""

    def __init__(self, env: gym.Env, max_blocks: int = 19):
        super().__init__(env)
        self.size = 10 + 7 * max_blocks
        if env.observation_space.shape[0] > self.size:
            raise ValueError(f"cell has more blocks than max_blocks={max_blocks}")
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.size,), dtype=np.float32)

    def observation(self, observation):
        out = np.zeros(self.size, dtype=np.float32)
        out[: observation.shape[0]] = observation
        return out


def make_env(env_kwargs: dict, all_max_blocks: int = 19) -> gym.Env:
    """One in-process cell as a gymnasium env (``all`` padded to a fixed size)."""
    env = CellEnv(**env_kwargs)
    if env_kwargs.get("observation_space") == "all":
        env = PadBlocks(env, all_max_blocks)
    return env


def env_factory(env_kwargs: dict, all_max_blocks: int = 19, ignore_sigint: bool = True):
    """A picklable thunk for SubprocVecEnv. Workers ignore SIGINT (``cell_base.processes.sigint_ignorer``):
    Ctrl-C reaches the learner only."""
    ignore = sigint_ignorer(ignore_sigint)

    def thunk():
        ignore()
        return make_env(env_kwargs, all_max_blocks)

    return thunk


def observation_size(env_kwargs: dict, all_max_blocks: int = 19) -> int:
    env = make_env(env_kwargs, all_max_blocks)
    try:
        return int(env.observation_space.shape[0])
    finally:
        env.close()
