"""The stable-baselines3 side of ``kuka-cell train-agent``: environments, model factory, resume, callbacks and the
fit itself. SB3 (and torch) load with this module, so ``rl_agent.train`` imports it only when it trains."""
from __future__ import annotations

import json
import signal
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium
import numpy as np
import sb3_contrib
import stable_baselines3
import torch
from stable_baselines3 import DDPG, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.utils import FloatSchedule, LinearSchedule
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor, VecNormalize

from perception_vae.model import load_checkpoint
from rl_agent import replay
from rl_agent.checkpoints import TIMELINE, newest_checkpoint, read_timeline
from rl_agent.config import TrainConfig
from rl_agent.envs import env_factory
from rl_agent.latent import resolve_vae, vae_env_kwargs, visual_factory
from rl_agent.overlapped_ppo import OverlappedPPO
from rl_agent.policy import algo_class, save_normalization
from rl_agent.ros.graph_vec_env import graph_vec_env
from rl_agent.selection import select
from rl_agent.visual import LatentVecEnv
from rl_agent.workers import preload_workers, worker_factories


def library_versions() -> dict:
    """The versions a policy card records."""
    return {"stable_baselines3": stable_baselines3.__version__, "sb3_contrib": sb3_contrib.__version__,
            "torch": torch.__version__,
            "gymnasium": gymnasium.__version__, "python": sys.version.split()[0]}


def device_of(c: TrainConfig) -> str:
    """The torch device of the learner: ``auto`` is a GPU when torch sees one."""
    if c.device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return c.device


# -- environments ----------------------------------------------------------------------------------
def in_process_env(c: TrainConfig, n_envs: int, seed: int, subprocess_envs: bool = True):
    """``n_envs`` cells in this machine's processes (SubprocVecEnv workers, or in this process), seeded, under a
    VecMonitor; latent policies get the images in the workers and one batched encode here (LatentVecEnv)."""
    if c.obs == "latent":
        kwargs = vae_env_kwargs(c.env_kwargs(), resolve_vae(c.vae))
        fns = [visual_factory(kwargs) for _ in range(n_envs)]
    else:
        fns = [env_factory(c.env_kwargs(), c.all_max_blocks) for _ in range(n_envs)]
    if subprocess_envs and n_envs > 1:
        preload_workers()
        venv = SubprocVecEnv(worker_factories(fns, c.cpu_affinity))
    else:
        venv = DummyVecEnv(fns)
    venv.seed(seed)
    if c.obs == "latent":
        venv = LatentVecEnv(venv, resolve_vae(c.vae), c.reward, c.goal_conditioned, goal_input=c.goal_input, her=c.her,
                            engine=c.encoder_engine)
    return VecMonitor(venv)


def graph_cell_kwargs(c: TrainConfig) -> tuple[dict, dict | None]:
    """(the cells' settings, the latent description for ``graph_vec_env`` or None) of training over graph cells:
    a latent policy's cells render the VAE's images and a perception_node beside each encodes them."""
    kwargs = c.env_kwargs()
    if c.obs != "latent":
        return kwargs, None
    if c.goal_conditioned:
        raise ValueError("goal_conditioned policies train in-process only (perception_node publishes no goal latent)")
    latent = {"dim": load_checkpoint(resolve_vae(c.vae))[0].config.latent_dim, "reward": c.reward}
    return vae_env_kwargs(kwargs, resolve_vae(c.vae)), latent


def graph_env(c: TrainConfig, names: list[str], kwargs: dict, latent: dict | None):
    """The cells ``names`` of the ROS graph as a seeded, monitored VecEnv."""
    venv = graph_vec_env(names, kwargs, c.all_max_blocks, latent=latent, busy_wait=c.busy_wait_us * 1e-6)
    venv.seed(c.seed)
    return VecMonitor(venv)


def close_vec_env(venv, interrupted: bool = False) -> None:
    """``venv.close()``, also after a Ctrl-C in the middle of a step.

    SubprocVecEnv.step_wait reads one reply per worker; a KeyboardInterrupt between two reads leaves
    it ``waiting`` with some replies taken, and its close() then waits for those again, forever
    (seen: a ``kuka-cell reproduce`` hung after "saving the policy"). Every worker answers each
    command it got and then reads the next one, so the wait can be dropped: close() sends "close"
    behind the unread replies and joins the workers."""
    v = venv
    while interrupted and v is not None:
        if isinstance(v, SubprocVecEnv):
            v.waiting = False
            break
        v = getattr(v, "venv", None)
    venv.close()


# -- callbacks ---------------------------------------------------------------------------------------
class EpisodeMetrics(BaseCallback):
    """Logs the section 3.5 indicators of every finished episode to TensorBoard."""

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            m = info.get("episode_metrics")
            if m is not None:
                self.logger.record_mean("episode/success_rate", float(m["success"]))
                self.logger.record_mean("episode/trace", float(m["trace"]))
                self.logger.record_mean("episode/displacement", float(m["displacement"]))
                if "latent_distance" in info:
                    self.logger.record_mean("episode/final_latent_distance", float(info["latent_distance"]))
        return True


class LamSchedule(BaseCallback):
    """Sets eq. 3.8's lambda of ``config.lam_at(num_timesteps)`` in every environment before each rollout."""

    def __init__(self, config: TrainConfig):
        super().__init__()
        self.config, self.lam = config, None

    def _set(self) -> None:
        lam = self.config.lam_at(self.num_timesteps)
        if lam != self.lam:
            self.training_env.env_method("set_lam", lam)
            self.lam = lam
        self.logger.record("train/lam", lam)

    def _on_training_start(self) -> None:
        self._set()

    def _on_rollout_start(self) -> None:
        self._set()

    def _on_step(self) -> bool:
        return True


class SelectCheckpoint(BaseCallback):
    """After each checkpoint: score it (rl_agent.selection, deterministic episodes on the training cell) and
    log the score; RUN/best is written at the end of training, when the run has its card."""

    def __init__(self, run: Path, freq: int, episodes: int):
        super().__init__()
        self.run, self.freq, self.episodes = run, freq, episodes

    def _on_step(self) -> bool:
        if self.n_calls % self.freq or not (self.run / "checkpoints" / f"ckpt_{self.num_timesteps}_steps.zip").exists():
            return True
        sel = select(self.run, self.episodes, write_best=False, log=lambda m: None)
        new = next(e for e in sel["entries"] if e["env_steps"] == self.num_timesteps)
        self.logger.record("select/success_rate", new["success_rate"])
        self.logger.record("select/trace", new["trace"])
        self.logger.record("select/best_success_rate", sel["best"]["success_rate"])
        return True


class Timeline(BaseCallback):
    """Appends the env steps and training seconds of each checkpoint to ``RUN/timeline.jsonl`` (time to result:
    a checkpoint's score against the wall time it cost). A resumed run goes on from its last line at or before
    the step it resumed from, its time counted on from there."""

    def __init__(self, run: Path, freq: int):
        super().__init__()
        self.path, self.freq = run / TIMELINE, freq
        self.t0, self.offset = 0.0, 0.0

    def _on_training_start(self) -> None:
        kept = [e for e in read_timeline(self.path.parent) if e["env_steps"] <= self.num_timesteps]
        self.offset = kept[-1]["train_seconds"] if kept else 0.0
        self.path.write_text("".join(json.dumps(e) + "\n" for e in kept))
        self.t0 = time.monotonic()

    def _on_step(self) -> bool:
        if self.n_calls % self.freq == 0:
            entry = {"env_steps": int(self.num_timesteps),
                     "train_seconds": round(self.offset + time.monotonic() - self.t0, 1)}
            with self.path.open("a") as f:
                f.write(json.dumps(entry) + "\n")
        return True


class Interrupts:
    """Ctrl-C and SIGTERM as a KeyboardInterrupt, held back while a callback writes files: an interrupt in the
    middle of a checkpoint's zip would tear it (and raise from torch's writer instead), so it is raised once the
    callbacks of that step are done."""

    def __init__(self):
        self.holding = False
        self.pending = False

    def handle(self, signum, frame):
        if self.holding:
            self.pending = True
            return
        raise KeyboardInterrupt

    @contextmanager
    def held(self):
        self.holding = True
        try:
            yield
        finally:
            self.holding = False
        if self.pending:
            self.pending = False
            raise KeyboardInterrupt

    @contextmanager
    def installed(self):
        """The handler on SIGINT and SIGTERM (SIGINT even where the parent started us with it ignored, as a
        background job of a non-interactive shell: the save depends on it), the old ones back after."""
        old = {sig: signal.signal(sig, self.handle) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)


class HeldCallbackList(CallbackList):
    """A CallbackList whose step (checkpoints, replay buffer, scoring) runs with interrupts held back."""

    def __init__(self, callbacks: list, interrupts: Interrupts):
        super().__init__(callbacks)
        self.interrupts = interrupts

    def _on_step(self) -> bool:
        with self.interrupts.held():
            return super()._on_step()


def callbacks(c: TrainConfig, run: Path, n_envs: int, interrupts: Interrupts | None = None) -> CallbackList:
    """Checkpoints (with the normalisation, and for sac/ddpg the replay buffer), the episode indicators, the
    lambda schedule and the checkpoint scoring that ``c`` asks for; with ``interrupts``, an interrupt waits
    for the files of a step to be written."""
    freq = max(1, c.checkpoint_every // n_envs)
    out = [CheckpointCallback(save_freq=freq, save_path=str(run / "checkpoints"), name_prefix="ckpt",
                              save_vecnormalize=True), EpisodeMetrics(), Timeline(run, freq)]
    if c.lam_scheduled:
        out.append(LamSchedule(c))
    if c.select_episodes:  # after the checkpoint in the list: the checkpoint of this step is saved first
        out.append(SelectCheckpoint(run, freq, c.select_episodes))
    if c.algo != "ppo":  # the filled part of the replay buffer, beside each checkpoint (rl_agent.replay)
        out.append(replay.checkpoint_callback(freq, run / "checkpoints"))
    return HeldCallbackList(out, interrupts) if interrupts else CallbackList(out)


# -- the model ------------------------------------------------------------------------------------------
def learning_rate(c: TrainConfig):
    """A constant rate, or (``linear``) one falling to 0 at ``total_steps``; SB3 computes the progress as
    1 - num_timesteps / total, and a resumed learn() counts the steps already done."""
    return LinearSchedule(c.learning_rate, 0.0, 1.0) if c.lr_schedule == "linear" else c.learning_rate


def new_model(c: TrainConfig, venv, run: Path, device: str):
    """A fresh learner of ``c.algo`` on ``venv`` (normalised when ``c`` asks for it); returns (model, venv)."""
    if c.normalized:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=c.gamma)
    policy_kwargs = {"net_arch": list(c.net)}
    common = {"learning_rate": learning_rate(c), "gamma": c.gamma, "seed": c.seed, "device": device,
              "tensorboard_log": str(run / "tb"), "verbose": 0, "policy_kwargs": policy_kwargs}
    if c.algo == "ppo":
        policy_kwargs["log_std_init"] = c.log_std_init
        algo = OverlappedPPO if c.rollout_loop == "overlapped" else algo_class("ppo")
        model = algo("MlpPolicy", venv, n_steps=c.n_steps, batch_size=c.batch_size, n_epochs=c.n_epochs,
                     ent_coef=c.ent_coef, **common)
        return model, venv
    off_policy = {"buffer_size": c.buffer_size, "learning_starts": c.learning_starts, "batch_size": c.batch_size,
                  "train_freq": c.train_freq, "gradient_steps": c.gradient_steps, "tau": c.tau, **common}
    if c.her:
        off_policy.update(replay_buffer_class=HerReplayBuffer,
                          replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"})
    mlp = "MultiInputPolicy" if c.her else "MlpPolicy"
    if c.algo == "ddpg":
        n = venv.action_space.shape[0]
        return DDPG(mlp, venv, action_noise=NormalActionNoise(np.zeros(n), 0.2 * np.ones(n)), **off_policy), venv
    if c.algo == "tqc":
        off_policy["top_quantiles_to_drop_per_net"] = c.top_quantiles_to_drop
    return algo_class(c.algo)(mlp, venv, **off_policy), venv


def resumed_model(c: TrainConfig, venv, run: Path, device: str, resume: Path):
    """The learner of the newest save in ``resume``, with its normalisation and (sac/ddpg) replay buffer;
    a linear rate runs over the (possibly new) ``total_steps``. Returns (model, venv)."""
    model_path, stats_path = newest_checkpoint(resume)
    if c.normalized:
        if stats_path is None:
            raise FileNotFoundError(f"{model_path} has no normalisation statistics beside it")
        venv = VecNormalize.load(str(stats_path), venv)
        venv.training = True
    algo = OverlappedPPO if c.algo == "ppo" and c.rollout_loop == "overlapped" else algo_class(c.algo)
    model = algo.load(str(model_path), env=venv, device=device, tensorboard_log=str(run / "tb"))
    if c.algo != "ppo":
        _restore_replay(model, model_path)
    if c.lr_schedule == "linear":  # the loaded schedule, over the new total_steps
        model.learning_rate = learning_rate(c)
        model.lr_schedule = FloatSchedule(model.learning_rate)
    print(f"train-agent: resuming from {model_path} at {model.num_timesteps} env steps", flush=True)
    return model, venv


def _restore_replay(model, model_path: Path) -> None:
    saved = replay.beside(model_path)
    if not replay.saveable(model) or saved is None:
        why = "HER buffers are not saved" if not replay.saveable(model) else f"no saved buffer beside {model_path}"
        print(f"train-agent: an off-policy run resumes with an empty replay buffer ({why})", flush=True)
    else:
        print(f"train-agent: {replay.load(model, saved)} replay transitions restored from {saved}", flush=True)


# -- the fit ------------------------------------------------------------------------------------------------
@dataclass
class Fit:
    """What a fit did: the model, how long it ran, and whether Ctrl-C (or SIGTERM) ended it."""

    model: object
    start_steps: int
    seconds: float = 0.0
    interrupted: bool = False
    extra: dict = field(default_factory=dict)


def fit(c: TrainConfig, model, run: Path, n_envs: int, progress: bool, fresh: bool) -> Fit:
    """Learn until ``c.total_steps``. Ctrl-C and SIGTERM stop learning (not the process): the caller saves."""
    done = Fit(model, model.num_timesteps)
    t0 = time.monotonic()
    with Interrupts().installed() as interrupts:
        try:
            remaining = c.total_steps - model.num_timesteps
            if remaining > 0:
                model.learn(total_timesteps=remaining, callback=callbacks(c, run, n_envs, interrupts),
                            progress_bar=progress, reset_num_timesteps=fresh, tb_log_name="run")
        except KeyboardInterrupt:
            done.interrupted = True
            print("\ntrain-agent: interrupted; saving the policy ...", flush=True)
    done.seconds = time.monotonic() - t0
    return done


def save(c: TrainConfig, model, venv, run: Path) -> None:
    """``model.zip``, the replay buffer (sac/ddpg without HER) and the normalisation, into ``run``."""
    model.save(str(run / "model.zip"))
    if replay.saveable(model):
        replay.save(model, run / replay.FINAL)
    if c.normalized:
        venv.save(str(run / "vecnormalize.pkl"))
        save_normalization(venv, run / "normalization.npz")
