"""Latent observations without the learner (gymnasium only, no SB3 and no rclpy): the goal images stacked behind
each observation, what a latent policy observes, and the cell settings a VAE needs. ``rl_agent.visual``
(the learner's batched encoder) and the evaluation and the agent node share them."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from cell_base.images import stack_channels
from cell_base.paths import package_relative
from cell_base.processes import sigint_ignorer
from kuka_sim.config import WORLD_RULES, CellConfig
from kuka_sim.envs import CellEnv


class GoalStack(gym.ObservationWrapper):
    """images -> [images | goal images] by channel (uint8)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        h, w, c = env.observation_space.shape
        if env.observation_space.dtype != np.uint8:
            raise ValueError("GoalStack needs the images observation space")
        self.observation_space = spaces.Box(0, 255, (h, w, 2 * c), dtype=np.uint8)

    def observation(self, observation):
        return stack_channels([observation, self.env.unwrapped.goal_observation()])


def policy_input(z: np.ndarray, zg: np.ndarray, goal_conditioned: bool, goal_input: str = "stack") -> np.ndarray:
    """What a latent policy observes (the last axis): z_t; or, goal-conditioned, [z_t, z_goal] (``stack``) or
    [z_t, z_goal - z_t] (``difference``). Training (LatentVecEnv) and evaluation (visual_eval) both use it."""
    if not goal_conditioned:
        return z
    return np.concatenate([z, zg if goal_input == "stack" else zg - z], axis=-1)


def resolve_vae(path) -> str:
    """A policy card's VAE path: as given when it exists, else relative to the package's folder (bundled models)."""
    return str(package_relative(path))


def vae_env_kwargs(env_kwargs: dict, checkpoint) -> dict:
    """``env_kwargs`` with the images the VAE takes: the ``images`` space at the checkpoint's image size."""
    from perception_vae.model import load_checkpoint
    model, _, _ = load_checkpoint(checkpoint)
    world = env_kwargs.get("world", CellConfig.world)
    want = 3 * WORLD_RULES[world].cameras
    if model.config.in_channels != want:
        raise ValueError(f"{checkpoint} takes {model.config.in_channels} channels; the {world} cameras give {want}")
    return {**env_kwargs, "observation_space": "images", "image_size": model.config.image_size}


def visual_factory(env_kwargs: dict, ignore_sigint: bool = True):
    """A picklable thunk: one cell with the images space, wrapped in :class:`GoalStack`; a worker process ignores
    SIGINT (``cell_base.processes.sigint_ignorer``)."""
    ignore = sigint_ignorer(ignore_sigint)

    def thunk():
        ignore()
        return GoalStack(CellEnv(**env_kwargs))

    return thunk
