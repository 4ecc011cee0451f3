"""A trained policy as a plain function: features -> shift (no rclpy; used by evaluate and agent_node).

A policy is a run directory (or its ``model.zip``) with ``normalization.npz`` beside it:
the running observation mean/variance that VecNormalize learned, applied here in numpy,
so evaluating or deploying a policy needs neither the training environments nor pickle.
"""
from __future__ import annotations

import json
import pickle
import re
from pathlib import Path

import numpy as np
from gymnasium import spaces

from kuka_sim.envs import DEFAULT_SCALE
from rl_agent.config import TrainConfig, card_env_kwargs
from rl_agent.scripted import ScriptedPolicy


class PolicyError(ValueError):
    """A policy that cannot be loaded or an observation it cannot act on (the reason says which)."""


def save_normalization(venv, path: Path) -> None:
    """Write VecNormalize's observation statistics as npz (no pickle needed to load them)."""
    rms = venv.obs_rms
    np.savez(path, mean=rms.mean, var=rms.var, clip_obs=np.float64(venv.clip_obs), epsilon=np.float64(venv.epsilon))


def algo_class(name: str):
    """The SB3 class of a card's ``algo``."""
    if name == "tqc":
        from sb3_contrib import TQC

        return TQC
    from stable_baselines3 import DDPG, PPO, SAC

    return {"ppo": PPO, "ddpg": DDPG, "sac": SAC}[name]


def run_dir(path) -> Path:
    """The run directory of a policy path: a run dir, its model.zip, or a checkpoint zip (one level further up)."""
    path = Path(path)
    run = path if path.is_dir() else path.parent
    return run.parent if run.name == "checkpoints" else run


def read_card(run: Path) -> dict:
    """The card of a run directory; for a run still training, what its config.json says ({} when neither
    exists). A card older than a cell setting gets that setting as the cell had it then (``card_env_kwargs``:
    a Kuka card without ``grasp_point`` is a ``link`` cell)."""

    card_path = run / "card.json"
    card = json.loads(card_path.read_text()) if card_path.exists() else {}
    if not card and (run / "config.json").exists():  # a run still training: its settings only
        c = TrainConfig.from_dict(json.loads((run / "config.json").read_text()))
        card = {"algo": c.algo, "config": c.as_dict(), "env_kwargs": c.env_kwargs()}
    if "env_kwargs" in card:
        card["env_kwargs"] = card_env_kwargs(card["env_kwargs"])
    return card


def trained_cell(path) -> dict:
    """The CellConfig fields a policy (run dir, model.zip or checkpoint) was trained on ({} if unknown): what a
    simulator driven by it must be set to (cell_apps.graph, cell_apps.demo_features)."""
    return dict(read_card(run_dir(path)).get("env_kwargs", {}))


def sim_parameters(path) -> dict:
    """The sim_node parameters a policy needs beyond its task and features: the grasp point it was trained with
    (Kuka; {} when its card does not say, e.g. Reacher) and a Pick policy's tower gap."""
    kw = trained_cell(path)
    return {k: kw[k] for k in ("grasp_point", "tower_gap") if k in kw}


class Policy:
    """Deterministic (by default) actions of an SB3 policy, with its normalisation."""

    def __init__(self, path: str | Path, device: str = "cpu"):
        path = Path(path)
        run = run_dir(path)
        model_path = path / "model.zip" if path.is_dir() else path
        if not model_path.exists():
            raise PolicyError(f"no policy at {model_path}")
        self.run = run
        self.card = read_card(run)
        algo = self.card.get("algo", "ppo")

        her = bool(self.card.get("config", {}).get("her", False))
        # acting needs no replay buffer: a HER model would otherwise insist on its training env at load time
        custom = ({"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1}
                  if algo != "ppo" else None)
        try:
            self.model = algo_class(algo).load(str(model_path), device=device, custom_objects=custom)
        except Exception as exc:  # SB3 raises many kinds for a damaged or foreign zip
            raise PolicyError(f"cannot load the policy {model_path}: {exc}") from exc
        space = self.model.observation_space
        self.goal_dict = isinstance(space, spaces.Dict)
        if self.goal_dict != her or (her and set(space.spaces) != {"observation", "achieved_goal", "desired_goal"}):
            raise PolicyError(f"{model_path} observes {space}, which its card (her={her}) does not describe")
        # a HER policy takes [z_t, z_goal] like a stacked goal-conditioned one; act() builds its dict
        self._z_size = int(space["observation"].shape[0]) if self.goal_dict else 0  # [z_t | z_goal] split
        self.obs_size = self._z_size + int(space["desired_goal"].shape[0]) if self.goal_dict else int(space.shape[0])
        self.action_size = int(self.model.action_space.shape[0])
        norm = run / "normalization.npz"
        self.norm = None
        ckpt = re.search(r"ckpt_(\d+)_steps\.zip$", model_path.name)
        if ckpt:  # checkpoints keep SB3's own pickle of the statistics beside them
            pkl = model_path.with_name(f"ckpt_vecnormalize_{ckpt.group(1)}_steps.pkl")
            if pkl.exists():

                with open(pkl, "rb") as f:  # written by this project's training (never load a foreign pickle)
                    vn = pickle.load(f)
                self.norm = {"mean": vn.obs_rms.mean, "var": vn.obs_rms.var, "clip_obs": np.float64(vn.clip_obs),
                             "epsilon": np.float64(vn.epsilon)}
        if self.norm is None and norm.exists():
            with np.load(norm) as z:
                self.norm = {k: z[k] for k in ("mean", "var", "clip_obs", "epsilon")}
            if self.norm["mean"].shape != (self.obs_size,):
                raise PolicyError(f"{norm} has {self.norm['mean'].shape} statistics for a {self.obs_size}-d policy")
        elif self.norm is None and self.card.get("config", {}).get("normalize", False) and not her:
            raise PolicyError(f"{model_path} was trained with normalisation but {norm} is missing")
        self.env_kwargs = dict(self.card.get("env_kwargs", {}))
        world = self.env_kwargs.get("world", "kuka")
        self.action_scale = np.asarray(DEFAULT_SCALE[world], dtype=np.float64)

    def normalise(self, obs: np.ndarray) -> np.ndarray:
        if self.norm is None:
            return obs.astype(np.float32)
        n = self.norm
        out = (obs - n["mean"]) / np.sqrt(n["var"] + n["epsilon"])
        return np.clip(out, -n["clip_obs"], n["clip_obs"]).astype(np.float32)

    def check(self, obs) -> np.ndarray:
        arr = np.asarray(obs, dtype=np.float64).reshape(-1)
        if arr.shape != (self.obs_size,):
            raise PolicyError(f"observation has {arr.size} values; this policy takes {self.obs_size}")
        if not np.all(np.isfinite(arr)):
            raise PolicyError("observation has non-finite values")
        return arr

    def act(self, obs, deterministic: bool = True) -> np.ndarray:
        """Normalised action in [-1, 1] for one observation (PolicyError for a bad observation)."""
        arr = self.normalise(self.check(obs))
        if self.goal_dict:
            d = self._z_size
            x = {"observation": arr[None, :d], "achieved_goal": arr[None, :d], "desired_goal": arr[None, d:]}
        else:
            x = arr[None, :]
        action, _ = self.model.predict(x, deterministic=deterministic)
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (self.action_size,) or not np.all(np.isfinite(action)):
            raise PolicyError(f"policy produced an unusable action {action.tolist()}")
        return np.clip(action, -1.0, 1.0)

    def shift(self, obs, deterministic: bool = True) -> np.ndarray:
        """The cell command: action times the environment's action scale (metres, radians)."""
        return self.act(obs, deterministic) * self.action_scale


SCRIPTED = {"scripted": "pick", "scripted-place": "place"}
"""The scripted baselines by the name ``evaluate`` takes, and their task."""


def load_policy(policy_path):
    """A trained policy (run directory or zip), or a scripted baseline (:data:`SCRIPTED`)."""
    if str(policy_path) in SCRIPTED:
        return ScriptedPolicy(SCRIPTED[str(policy_path)])
    return Policy(policy_path)
