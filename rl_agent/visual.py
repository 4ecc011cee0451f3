"""Learning from pictures (Chapter 4, sections 4.4-4.5): the agent sees VAE latents, the reward compares them.

Pure core (gymnasium, SB3's VecEnv API, torch; no rclpy). Two layers:

- :class:`GoalStack` (in each worker): the cell's ``images`` observation with the goal's
  images stacked behind it by channel, (H, W, 2C) uint8, so the goal travels with every
  observation (also through SubprocVecEnv's automatic resets and ``terminal_observation``).
- :class:`LatentVecEnv` (in the learner): splits each stacked observation, encodes the
  current images of all parallel environments in **one batched forward pass** (the goal's
  only when it changed: one encode per episode), and returns

  * the observation: the encoder mean z_t (``latent_dim``), or [z_t, z_goal] for a
    goal-conditioned policy (``goal_conditioned``);
  * the reward: ``state-similarity`` -||z_t - z_goal||^2 (eq. 4.2, on the observation the
    action produced), or ``hand-crafted``: the cell's own (eq. 4.1, a state-space distance:
    Kuka reach -||u_t - X_goal||, Reacher with ``reacher_reward=distance``);
  * ``info["latent_distance"]`` = ||z_t - z_goal|| every step (Table 4.2's distances).

Learning uses only images: the training cells run with ``reach_terminate=False`` (an episode
never ends because the *state* says the goal was reached; it ends at ``max_steps``), and the
state-space success (``info["at_goal"]`` on the last observation) is used for evaluation only.
"""
from __future__ import annotations

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from perception_vae.core import Encoder
from rl_agent.latent import policy_input

REWARDS = ("state-similarity", "hand-crafted")


class LatentVecEnv(VecEnvWrapper):
    """A VecEnv of :class:`GoalStack` cells seen through a VAE encoder (see the module docstring)."""

    def __init__(self, venv, checkpoint, reward: str = "state-similarity", goal_conditioned: bool = False,
                 device: str = "cpu", goal_input: str = "stack", her: bool = False, engine: str = "auto"):

        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        h, w, c2 = venv.observation_space.shape
        self.encoder = Encoder(checkpoint, in_channels=c2 // 2, device=device, engine=engine)
        if self.encoder.config.image_size != h:
            raise ValueError(f"{checkpoint} takes {self.encoder.config.image_size}x{self.encoder.config.image_size} "
                             f"images; the cells render {h}x{w}")
        if her and (reward != "state-similarity" or not goal_conditioned):
            raise ValueError("her relabels latent goals: it needs goal_conditioned and reward=state-similarity")
        self.reward_kind, self.goal_conditioned, self.goal_input, self.her = reward, goal_conditioned, goal_input, her
        d = self.encoder.config.latent_dim
        space = spaces.Box(-np.inf, np.inf, ((2 if goal_conditioned else 1) * d,), dtype=np.float32)
        if her:  # the GoalEnv layout SB3's HerReplayBuffer relabels
            box = spaces.Box(-np.inf, np.inf, (d,), dtype=np.float32)
            space = spaces.Dict({"observation": box, "achieved_goal": box, "desired_goal": box})
        super().__init__(venv, observation_space=space)
        self.channels = c2 // 2
        self._goal_img = [None] * self.num_envs
        self._goal_z = np.zeros((self.num_envs, d), np.float32)

    # -- encoding -------------------------------------------------------------------------
    def _goal_latents(self, stacked: np.ndarray, which: list[int]) -> np.ndarray:
        """z_goal of each env in ``which`` (encoding only goals not seen before)."""
        c = self.channels
        fresh = [k for k, i in enumerate(which)
                 if self._goal_img[i] is None or not np.array_equal(self._goal_img[i], stacked[k, ..., c:])]
        if fresh:
            z = self.encoder.encode_batch(stacked[fresh, ..., c:])
            for k, zk in zip(fresh, z):
                self._goal_img[which[k]] = stacked[k, ..., c:].copy()
                self._goal_z[which[k]] = zk
        return self._goal_z[which]

    def latents(self, stacked: np.ndarray, which: list[int]) -> tuple[np.ndarray, np.ndarray]:
        return self.encoder.encode_batch(stacked[..., :self.channels]), self._goal_latents(stacked, which)

    def _obs(self, z, zg):
        if self.her:
            z = np.asarray(z, np.float32)
            return {"observation": z, "achieved_goal": z.copy(), "desired_goal": np.asarray(zg, np.float32)}
        return policy_input(z, zg, self.goal_conditioned, self.goal_input)

    def compute_reward(self, achieved_goal, desired_goal, infos=None) -> np.ndarray:
        """The state-similarity reward -||z - z_goal||^2 of (a batch of) latent goals (HER's relabelling)."""
        diff = np.asarray(achieved_goal, np.float64) - np.asarray(desired_goal, np.float64)
        return (-np.sum(diff ** 2, axis=-1)).astype(np.float32)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        if method_name == "compute_reward":  # the latent reward is ours, not the image workers'
            n = len(self._get_indices(indices))
            return [self.compute_reward(*method_args, **method_kwargs) for _ in range(n)]
        return self.venv.env_method(method_name, *method_args, indices=indices, **method_kwargs)

    # -- VecEnv ---------------------------------------------------------------------------
    def reset(self):
        stacked = self.venv.reset()
        z, zg = self.latents(stacked, list(range(self.num_envs)))
        return self._obs(z, zg)

    def step_wait(self):
        stacked, rewards, dones, infos = self.venv.step_wait()
        everyone = list(range(self.num_envs))
        ended = [i for i in everyone if dones[i] and "terminal_observation" in infos[i]]
        # the reward and distance belong to the observation the action produced: for an env whose episode
        # ended that is the terminal observation, not the next episode's first (which SB3 returns in its place)
        produced = stacked.copy() if ended else stacked  # (a copy of all images only when one must change)
        for i in ended:
            produced[i] = infos[i]["terminal_observation"]
        z_prod = self.encoder.encode_batch(produced[..., :self.channels])
        zg_prod = np.stack([self._goal_z_of(produced[i, ..., self.channels:], i) for i in everyone])
        dist = np.linalg.norm(z_prod.astype(np.float64) - zg_prod, axis=1)
        if self.reward_kind == "state-similarity":
            rewards = self.compute_reward(z_prod, zg_prod)
        for i in everyone:
            infos[i]["latent_distance"] = float(dist[i])
        for i in ended:
            term = self._obs(z_prod[i:i + 1], zg_prod[i:i + 1])
            infos[i]["terminal_observation"] = ({k: v[0].copy() for k, v in term.items()} if self.her
                                                else term[0].copy())  # not a view
        if ended:  # the new episodes' first observations (and their new goals)
            z_new, zg_new = self.latents(stacked[ended], ended)
            z_prod[ended], zg_prod[ended] = z_new, zg_new
        return self._obs(z_prod, zg_prod), rewards, dones, infos

    def _goal_z_of(self, goal_img: np.ndarray, i: int) -> np.ndarray:
        if self._goal_img[i] is not None and np.array_equal(self._goal_img[i], goal_img):
            return self._goal_z[i]
        return self.encoder.encode_batch(goal_img[None])[0]  # a goal seen once (an ended episode's)
