"""Gymnasium environments over the cells, registered as ``kuka_cell/<Task>-<space>-v0``.

Ids: ``kuka_cell/Pick-{all,none,sens,sens_no_gr,images}-v0``,
``kuka_cell/Place-...-v0``, ``kuka_cell/Reach-...-v0`` (Kuka, goal pose as images) and
``kuka_cell/Reacher-{images,none}-v0``. Keyword arguments
of ``gymnasium.make`` are CellConfig fields (``tower_height=4``, ``layout="relative"``...)
plus ``action_scale``.

Actions are normalised to [-1, 1] per component and multiplied by ``action_scale``
(default 0.1 m for dx, dy, dz and 0.5 rad for dyaw; 0.5 rad per Reacher joint) before
they reach the cell, whose own interface is unbounded. ``spec.max_episode_steps`` is the cell's own limit at the
default ``max_steps`` (50 observations, so 49 actions), so gymnasium's TimeLimit and the cell truncate on the same
step; with ``max_steps=N`` above the default pass ``max_episode_steps=N - 1`` to ``gymnasium.make`` too (the
environment cannot see its wrapper's limit). ``truncated`` (max_steps) is kept
apart from ``terminated`` (success or failure). On the last step ``info["is_success"]`` says whether the
episode succeeded (SB3's and the rl-zoo's success logging read it) and ``info["episode_metrics"]``
holds the section 3.5 indicators: success, trace (steps), displacement,
displacement_success (None when not successful), and what ended the episode: the cell
``seed``, ``outcome`` (success / failure / truncated) and the cell's ``reason``.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from kuka_sim.config import CellConfig, episode_success
from kuka_sim.worlds import make_cell

DEFAULT_SCALE = {"kuka": (0.1, 0.1, 0.1, 0.5), "reacher": (0.5, 0.5)}


class CellEnv(gym.Env):
    """A cell as a gymnasium environment (one BulletClient per environment)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, action_scale=None, **config):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r} is not offered: use 'rgb_array' (the camera images side by "
                             "side; kuka-cell evaluate --video writes them as a GIF), or watch a running graph with "
                             "kuka-cell view")
        self.config = CellConfig(**config)
        self.cell = make_cell(self.config)
        self.render_mode = render_mode
        self.action_scale = np.asarray(action_scale or DEFAULT_SCALE[self.config.world], dtype=np.float64)
        n = self.cell.action_size
        if self.action_scale.shape != (n,) or not np.all(self.action_scale > 0):
            raise ValueError(f"action_scale must be {n} positive numbers")
        self.action_space = spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)
        self.observation_space = self._space(self.config)

    def _space(self, cfg: CellConfig) -> spaces.Box:
        if cfg.observation_space == "images":
            channels = 3 * len(self.cell.cameras)
            return spaces.Box(0, 255, (cfg.image_size, cfg.image_size, channels), dtype=np.uint8)
        return spaces.Box(-np.inf, np.inf, (self.cell.feature_size(cfg),), dtype=np.float32)

    def _obs(self):
        if self.config.observation_space == "images":
            return self.cell.stacked_images()
        return self.cell.features()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is None:
            seed = int(self.np_random.integers(0, 2**63 - 1))
        options = dict(options or {})
        if options:
            # options may change the episode (task, layout, height, ...) but never the observation space
            # a learner was built for: refuse, and change nothing, rather than return observations of another shape
            new = self.config.replace(**options)
            if new.world != self.config.world or self._space(new) != self.observation_space:
                raise ValueError(f"reset options {sorted(options)} would change the observation space from "
                                 f"{self.observation_space.shape} to {self._space(new).shape}; make a new environment")
        result = self.cell.reset(seed=seed, **options)
        self.config = self.cell.config
        return self._obs(), dict(result.info)

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        result = self.cell.step(np.clip(action, -1.0, 1.0) * self.action_scale)
        info = dict(result.info)
        info["status"], info["reason"] = result.status, result.reason
        if result.terminated or result.truncated:
            success = episode_success(result.status, info.get("at_goal"))
            disp = float(info.get("block_displacement", 0.0))
            info["episode_metrics"] = {"success": success, "trace": result.step - 1, "displacement": disp,
                                       "displacement_success": disp if success else None,
                                       "seed": self.cell.seed, "outcome": result.status, "reason": result.reason}
            info["is_success"] = success  # what SB3 and the rl-zoo log as the success rate
        return self._obs(), float(result.reward), bool(result.terminated), bool(result.truncated), info

    def set_lam(self, lam: float) -> None:
        """Set eq. 3.8's lambda from the next step on, mid-episode too (a training curriculum:
        rl_agent's ``lam_delay``/``lam_warmup``); validated like any CellConfig field."""
        self.cell.config = self.cell.config.replace(lam=float(lam))
        self.config = self.cell.config

    def render(self):
        if self.render_mode == "rgb_array":
            return np.concatenate([img for img in self.cell.images().values()], axis=1)
        return None

    def goal_observation(self) -> np.ndarray:
        """The goal as the observation the images space would show (uint8)."""
        return self.cell.stacked_images(goal=True)

    def close(self):
        self.cell.close()


KUKA_SPACES = ("all", "none", "sens", "sens_no_gr", "images")
REGISTERED = {  # the Gymnasium ids' names: (cell settings, observation spaces)
    "Pick": ({"world": "kuka", "task": "pick", "layout": "tower"}, KUKA_SPACES),
    "Place": ({"world": "kuka", "task": "place", "layout": "relative"}, KUKA_SPACES),
    "Reach": ({"world": "kuka", "task": "reach", "layout": "free"}, KUKA_SPACES),
    "Reacher": ({"world": "reacher", "task": "reach", "layout": "free"}, ("images", "none")),
}


def env_ids() -> list[str]:
    return [f"kuka_cell/{name}-{space}-v0" for name, (_, spaces_) in REGISTERED.items() for space in spaces_]


def register_all() -> None:
    for name, (settings, spaces_) in REGISTERED.items():
        for space in spaces_:
            env_id = f"kuka_cell/{name}-{space}-v0"
            if env_id in gym.registry:
                continue
            # the cell truncates after max_steps - 1 actions; gymnasium's TimeLimit says so too
            # (spec.max_episode_steps)
            gym.register(id=env_id, entry_point="kuka_sim.envs:CellEnv", kwargs={**settings, "observation_space": space},
                         max_episode_steps=CellConfig().max_steps - 1)


register_all()
