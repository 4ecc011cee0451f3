"""N cells of the ROS graph as one SB3 ``VecEnv`` (``kuka-cell train-agent --cells N`` / ``--attach``): every
command goes out at once and the env waits for all answers, so N simulator processes step in parallel. SB3 loads
with this module; the single-cell ``gymnasium`` side is ``rl_agent.ros.graph_env``."""
from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from kuka_sim.envs import DEFAULT_SCALE
from rl_agent.ros.graph_env import GraphCells, _obs_size, _outcome


class GraphVecEnv(VecEnv):
    """N cells stepped in parallel: every command goes out, then all answers are awaited."""

    def __init__(self, namespaces: list[str], env_kwargs: dict, all_max_blocks: int = 19, timeout: float = 20.0,
                 latent: dict | None = None, busy_wait: float = 0.0):
        world = env_kwargs.get("world", "kuka")
        self.graph = GraphCells(namespaces, timeout, latent=latent is not None, world=world, busy_wait=busy_wait)
        self.env_kwargs = dict(env_kwargs)
        self.size = int(latent["dim"]) if latent else _obs_size(self.env_kwargs, all_max_blocks)
        self.latent_reward = bool(latent) and latent.get("reward") == "state-similarity"
        n_act = len(DEFAULT_SCALE[world])
        super().__init__(len(namespaces), spaces.Box(-np.inf, np.inf, (self.size,), dtype=np.float32),
                         spaces.Box(-1.0, 1.0, (n_act,), dtype=np.float32))
        self.graph.wait_for_cells()
        self.action_scale = np.asarray(DEFAULT_SCALE[world], dtype=np.float64)
        self._keys = None  # the step keys of the commands step_async sent
        self._rng = np.random.default_rng()

    def _seed_for(self, i):
        s = self._seeds[i]
        if s is not None:
            self._seeds[i] = None
            return s
        return int(self._rng.integers(0, 2**63 - 1))

    def reset(self):
        if self._seeds and self._seeds[0] is not None:
            self._rng = np.random.default_rng(self._seeds[0])
        obs = np.zeros((self.num_envs, self.size), dtype=np.float32)
        for i in range(self.num_envs):
            (features, state, _), _ = self.graph.reset(i, self._seed_for(i), self.env_kwargs)
            obs[i] = _outcome(state, features, self.size)[0]
        self._reset_seeds()
        return obs

    def step_async(self, actions):
        # sent at once: the cells step while the learner files the previous step (rl_agent.overlapped_ppo)
        actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0) * self.action_scale
        self._keys = [c.send(a) for c, a in zip(self.graph.cells, actions)]

    def step_wait(self):
        keys, self._keys = self._keys, None
        self.graph.spin_until(lambda: all(c.ready(k) for c, k in zip(self.graph.cells, keys)),
                              "answers of " + ", ".join(c.namespace for c, k in zip(self.graph.cells, keys)
                                                        if not c.ready(k)))
        obs = np.zeros((self.num_envs, self.size), dtype=np.float32)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos = []
        for i, (c, k) in enumerate(zip(self.graph.cells, keys)):
            features, state, lr = c.take(k)
            o, r, term, trunc, info = _outcome(state, features, self.size, lr if self.latent_reward else None)
            rewards[i], dones[i] = r, term or trunc
            if dones[i]:
                info["terminal_observation"] = o
                info["TimeLimit.truncated"] = trunc and not term
                (features, state, _), _ = self.graph.reset(i, self._seed_for(i), self.env_kwargs)
                o = _outcome(state, features, self.size)[0]
            obs[i] = o
            infos.append(info)
        return obs, rewards, dones, infos

    def close(self):
        self.graph.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name, None) for _ in self._indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._indices(indices)]

    def _indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else indices


def graph_vec_env(namespaces: list[str], env_kwargs: dict, all_max_blocks: int = 19, timeout: float = 20.0,
                  latent: dict | None = None, busy_wait: float = 0.0) -> GraphVecEnv:
    """The cells ``namespaces`` as a VecEnv. ``latent`` = ``{"dim": latent_dim, "reward": "state-similarity" |
    "hand-crafted"}`` observes the cells' perception_node latents instead of their features
    (``rl_agent.ros.graph_env``'s module docstring)."""
    return GraphVecEnv(namespaces, env_kwargs, all_max_blocks, timeout, latent, busy_wait)
