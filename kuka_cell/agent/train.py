"""``kuka-cell train-agent``: PPO (or DDPG) on the cell's feature spaces, in-process (no rclpy).

A run directory holds everything a policy needs and everything that says how it was made::

    RUN/model.zip            the final policy (SB3), beside
    RUN/vecnormalize.pkl     its observation/reward normalisation
    RUN/card.json, card.md   command, seed, revision, training time, env steps, evaluation
    RUN/checkpoints/         ckpt_<steps>_steps.zip + ckpt_vecnormalize_<steps>_steps.pkl
                             (sac/ddpg: + the newest ckpt_replay_buffer_<steps>_steps.npz, kuka_cell.agent.replay)
    RUN/replay_buffer.npz    sac/ddpg: the filled part of the final replay buffer (resume continues with it)
    RUN/tb/                  TensorBoard logs (losses, episode reward, success rate, trace, displacement)

Ctrl-C (or SIGTERM) stops learning, saves ``model.zip`` and a card marked ``interrupted``,
and exits 0; ``--resume RUN`` (or a checkpoint zip) continues from the newest save with
the same settings until ``total_steps``. Environments run in parallel (SubprocVecEnv,
one per core by default); each worker ignores SIGINT so the learner can save first.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from kuka_cell.agent.config import TrainConfig, field_docs
from kuka_cell.agent.policy import save_normalization
from kuka_cell.base.paths import PACKAGE_PARENT

CARD_VERSION = 1


def default_run_dir(c: TrainConfig) -> Path:
    if c.task == "reach":
        return Path("runs") / f"{c.algo}-{c.world}-reach-{c.goal}-{c.obs}-{c.reward}-s{c.seed}"
    return Path("runs") / f"{c.algo}-{c.task}-{c.resolved_layout}{c.tower_height}-{c.obs}-lam{c.lam:g}-s{c.seed}"


def git_revision() -> str:
    root = PACKAGE_PARENT
    try:
        rev = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (rev + ("+dirty" if dirty else "")) if rev else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def learner_threads() -> int:
    """Torch threads of the learner process: 1. PPO's MLP is small (a forward pass per step, updates of
    a few ms), and with more threads torch's idle workers spin on the cores that the environment
    workers or the sim_node processes need (bench/agent_speed.py --torch-threads measures it: through
    the graph at 1 cell, 102.7 steps/s with 1 thread against 66.1 with 2). ``kuka-cell train-agent``
    sets it; :func:`train` called as a library leaves the caller's torch settings alone."""
    return 1


def build_vec_env(c: TrainConfig, n_envs: int, seed: int, subprocess_envs: bool = True):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from kuka_cell.agent.envs import env_factory

    if c.obs == "latent":  # images in the workers, one batched encode in the learner (kuka_cell.agent.visual)
        from kuka_cell.agent.visual import LatentVecEnv, vae_env_kwargs, visual_factory

        kwargs = vae_env_kwargs(c.env_kwargs(), c.vae)
        fns = [visual_factory(kwargs) for _ in range(n_envs)]
    else:
        fns = [env_factory(c.env_kwargs(), c.all_max_blocks) for _ in range(n_envs)]
    if subprocess_envs and n_envs > 1:
        from kuka_cell.agent.placement import worker_factories

        venv = SubprocVecEnv(worker_factories(fns, c.cpu_affinity))
    else:
        venv = DummyVecEnv(fns)
    venv.seed(seed)
    if c.obs == "latent":
        venv = LatentVecEnv(venv, c.vae, c.reward, c.goal_conditioned, goal_input=c.goal_input, her=c.her)
    return VecMonitor(venv)


def close_vec_env(venv, interrupted: bool = False) -> None:
    """``venv.close()``, also after a Ctrl-C in the middle of a step.

    SubprocVecEnv.step_wait reads one reply per worker; a KeyboardInterrupt between two reads leaves
    it ``waiting`` with some replies taken, and its close() then waits for those again, forever
    (seen: a ``kuka-cell reproduce`` hung after "saving the policy"). Every worker answers each
    command it got and then reads the next one, so the wait can be dropped: close() sends "close"
    behind the unread replies and joins the workers."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    v = venv
    while interrupted and v is not None:
        if isinstance(v, SubprocVecEnv):
            v.waiting = False
            break
        v = getattr(v, "venv", None)
    venv.close()


def _make_callbacks(c: TrainConfig, run: Path, n_envs: int):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback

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
        """Sets eq. 3.8's lambda of ``c.lam_at(num_timesteps)`` in every environment before each rollout."""

        def __init__(self):
            super().__init__()
            self.lam = None

        def _set(self) -> None:
            lam = c.lam_at(self.num_timesteps)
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

    freq = max(1, c.checkpoint_every // n_envs)
    ckpt = CheckpointCallback(save_freq=freq, save_path=str(run / "checkpoints"), name_prefix="ckpt",
                              save_vecnormalize=True)
    class SelectCheckpoint(BaseCallback):
        """After each checkpoint: score it (kuka_cell.agent.selection, deterministic episodes on the training cell) and
        log the score; RUN/best is written at the end of training, when the run has its card."""

        def _on_step(self) -> bool:
            if self.n_calls % freq == 0 and (run / "checkpoints" / f"ckpt_{self.num_timesteps}_steps.zip").exists():
                from kuka_cell.agent.selection import select

                sel = select(run, c.select_episodes, write_best=False, log=lambda m: None)
                new = next(e for e in sel["entries"] if e["env_steps"] == self.num_timesteps)
                self.logger.record("select/success_rate", new["success_rate"])
                self.logger.record("select/trace", new["trace"])
                self.logger.record("select/best_success_rate", sel["best"]["success_rate"])
            return True

    callbacks = [ckpt, EpisodeMetrics()] + ([LamSchedule()] if c.lam_scheduled else [])
    if c.select_episodes:  # after ckpt in the list: the checkpoint of this step is saved first
        callbacks.append(SelectCheckpoint())
    if c.algo != "ppo":  # the filled part of the replay buffer, beside each checkpoint (kuka_cell.agent.replay)
        from kuka_cell.agent import replay

        callbacks.append(replay.checkpoint_callback(freq, run / "checkpoints"))
    return CallbackList(callbacks)


def saved_beside(model_zip: Path, kind: str, final: str) -> Path:
    """The file saved with the model ``model_zip``: ``ckpt_<kind>_<steps>_steps.<ext>`` beside a checkpoint
    ``ckpt_<steps>_steps.zip`` (CheckpointCallback's names), else ``final`` beside a final ``model.zip``."""
    m = re.search(r"_(\d+)_steps\.zip$", model_zip.name)
    return model_zip.with_name(f"ckpt_{kind}_{m.group(1)}_steps{Path(final).suffix}" if m else final)


def newest_checkpoint(path: Path) -> tuple[Path, Path | None]:
    """(model zip, normalisation pkl or None) of the newest save in a run dir, or of a given zip."""
    if path.is_file():
        stats = saved_beside(path, "vecnormalize", "vecnormalize.pkl")
        return path, stats if stats.exists() else None
    if not path.is_dir():
        raise FileNotFoundError(f"nothing to resume at {path}: no such run directory or checkpoint")
    candidates = []
    for z in list((path / "checkpoints").glob("ckpt_*_steps.zip")) + [path / "model.zip"]:
        if z.exists():
            candidates.append((z.stat().st_mtime, z))
    if not candidates:
        raise FileNotFoundError(f"nothing to resume in {path}: no model.zip and no checkpoints/ckpt_*_steps.zip")
    newest = max(candidates)[1]
    return newest_checkpoint(newest)


def train(c: TrainConfig, run: Path, resume: Path | None = None, progress: bool = True, command: str = "",
          subprocess_envs: bool = True, cells: int = 0, attach: list[str] | None = None) -> dict:
    """Train, save into ``run``, return the card. Ctrl-C saves and returns a card with ``interrupted``.

    ``cells`` > 0 trains through the ROS graph over that many sim_node processes started here
    (namespaces /cell1..); ``attach`` names cells that already run anywhere in the ROS domain."""
    import torch
    from stable_baselines3 import DDPG, SAC
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.utils import FloatSchedule, LinearSchedule
    from stable_baselines3.common.vec_env import VecNormalize

    if problem := schedule_problem(c, cells, attach):
        raise ValueError(problem)
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.json").write_text(json.dumps(c.as_dict(), indent=2) + "\n")
    revision = git_revision()  # of the code that trains, taken before training starts
    procs = []
    placement = contextlib.ExitStack()  # the learner's CPU pinning while it trains through launched cells
    if cells or attach:
        from stable_baselines3.common.vec_env import VecMonitor

        from kuka_cell.agent.graph_env import graph_vec_env, launch_cells
        from kuka_cell.agent.placement import pinned

        names = list(attach or [])
        kwargs, latent = c.env_kwargs(), None
        if c.obs == "latent":  # each cell's perception_node encodes its images (kuka_cell.agent.graph_env)
            if c.goal_conditioned:
                raise ValueError("goal_conditioned policies train in-process only (perception_node publishes no "
                                 "goal latent)")
            from kuka_cell.agent.visual import vae_env_kwargs
            from kuka_cell.perception.model import load_checkpoint

            kwargs = vae_env_kwargs(kwargs, c.vae)
            latent = {"dim": load_checkpoint(c.vae)[0].config.latent_dim, "reward": c.reward}
        if cells:
            cpus = placement.enter_context(pinned(cells, c.cpu_affinity, perception=latent is not None))
            launched, procs = launch_cells(cells, kwargs, vae=c.vae if latent else None, busy_wait_us=c.busy_wait_us,
                                           cpus=cpus)
            names += launched
        n_envs = len(names)
        try:
            venv = graph_vec_env(names, kwargs, c.all_max_blocks, latent=latent, busy_wait=c.busy_wait_us * 1e-6)
        except Exception as exc:
            from kuka_cell.agent.graph_env import GraphError, stop_cells, with_cell_logs

            logged = with_cell_logs(exc, procs) if isinstance(exc, GraphError) and procs else None
            stop_cells(procs)
            placement.close()
            if logged is not None:
                raise logged from None
            raise
        venv.seed(c.seed)
        venv = VecMonitor(venv)
        source = {"through": "ros graph", "cells": names}
    else:
        n_envs = c.n_envs or max(1, os.cpu_count() or 1)
        venv = build_vec_env(c, n_envs, c.seed, subprocess_envs)
        source = {"through": "in-process", "cells": []}
    from kuka_cell.agent.policy import algo_class

    algo_cls = algo_class(c.algo)
    if c.algo == "ppo" and c.rollout_loop == "overlapped":  # files a step while the environments compute the next
        from kuka_cell.agent.overlap import OverlappedPPO as algo_cls
    # SB3 computes progress as 1 - num_timesteps / total, and a resumed learn() counts the steps done
    learning_rate = LinearSchedule(c.learning_rate, 0.0, 1.0) if c.lr_schedule == "linear" else c.learning_rate
    device = "cuda" if c.device == "auto" and torch.cuda.is_available() else ("cpu" if c.device == "auto" else c.device)
    if resume is not None:
        model_path, stats_path = newest_checkpoint(resume)
        if c.normalized:
            if stats_path is None:
                raise FileNotFoundError(f"{model_path} has no normalisation statistics beside it")
            venv = VecNormalize.load(str(stats_path), venv)
            venv.training = True
        model = algo_cls.load(str(model_path), env=venv, device=device, tensorboard_log=str(run / "tb"))
        if c.algo != "ppo":
            from kuka_cell.agent import replay

            saved = replay.beside(model_path)
            if not replay.saveable(model) or saved is None:
                why = "HER buffers are not saved" if not replay.saveable(model) else f"no saved buffer beside {model_path}"
                print(f"train-agent: an off-policy run resumes with an empty replay buffer ({why})", flush=True)
            else:
                print(f"train-agent: {replay.load(model, saved)} replay transitions restored from {saved}", flush=True)
        print(f"train-agent: resuming from {model_path} at {model.num_timesteps} env steps", flush=True)
    else:
        if c.normalized:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=c.gamma)
        policy_kwargs = {"net_arch": list(c.net)}
        off_policy = {"buffer_size": c.buffer_size, "learning_starts": c.learning_starts, "batch_size": c.batch_size,
                      "learning_rate": learning_rate, "gamma": c.gamma, "seed": c.seed, "device": device,
                      "policy_kwargs": policy_kwargs, "tensorboard_log": str(run / "tb"), "verbose": 0}
        if c.her:
            from stable_baselines3 import HerReplayBuffer

            off_policy.update(replay_buffer_class=HerReplayBuffer,
                              replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"})
        mlp = "MultiInputPolicy" if c.her else "MlpPolicy"
        if c.algo == "ppo":
            policy_kwargs["log_std_init"] = c.log_std_init
            model = algo_cls("MlpPolicy", venv, n_steps=c.n_steps, batch_size=c.batch_size, n_epochs=c.n_epochs,
                             learning_rate=learning_rate, gamma=c.gamma, ent_coef=c.ent_coef, seed=c.seed,
                             policy_kwargs=policy_kwargs, tensorboard_log=str(run / "tb"), device=device, verbose=0)
        else:
            import numpy as np

            n = venv.action_space.shape[0]
            if c.algo == "ddpg":
                model = DDPG(mlp, venv, action_noise=NormalActionNoise(np.zeros(n), 0.2 * np.ones(n)), **off_policy)
            else:
                model = SAC(mlp, venv, **off_policy)
    if resume is not None and c.lr_schedule == "linear":  # the loaded schedule, over the new total_steps
        model.learning_rate = learning_rate
        model.lr_schedule = FloatSchedule(learning_rate)
    start_steps = model.num_timesteps
    interrupted = False
    t0 = time.monotonic()

    def on_term(signum, frame):
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_term)
    # Ctrl-C raises KeyboardInterrupt even where the parent started us with SIGINT ignored (a
    # background job of a non-interactive shell): the save below depends on it
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        remaining = c.total_steps - model.num_timesteps
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=_make_callbacks(c, run, n_envs), progress_bar=progress,
                        reset_num_timesteps=resume is None, tb_log_name="run")
    except KeyboardInterrupt:
        interrupted = True
        print("\ntrain-agent: interrupted; saving the policy ...", flush=True)
    except RuntimeError as exc:  # a cell stopped answering mid-run: say what the launched cells logged
        from kuka_cell.agent.graph_env import GraphError, with_cell_logs

        if isinstance(exc, GraphError) and procs:
            raise with_cell_logs(exc, procs) from None
        raise
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        train_s = time.monotonic() - t0
        model.save(str(run / "model.zip"))
        from kuka_cell.agent import replay

        if replay.saveable(model):  # sac/ddpg without HER (PPO has no replay buffer)
            replay.save(model, run / replay.FINAL)
        if c.normalized:
            venv.save(str(run / "vecnormalize.pkl"))
            save_normalization(venv, run / "normalization.npz")
        close_vec_env(venv, interrupted)
        if procs:
            from kuka_cell.agent.graph_env import stop_cells

            stop_cells(procs)
        placement.close()  # what runs after training (the card's evaluation in main) gets every CPU back
    previous = {}
    if (run / "card.json").exists():
        try:
            previous = json.loads((run / "card.json").read_text())
        except (OSError, ValueError):
            previous = {}
    card = {
        "card_version": CARD_VERSION,
        "kind": "policy",
        "algo": c.algo,
        "command": (command or " ".join(sys.argv)) if resume is None or not previous.get("command")
        else f"{previous['command']} ; resumed by: {command or ' '.join(sys.argv)}",
        "seed": c.seed,
        "revision": revision if resume is None else f"{previous.get('revision', 'unknown')}, resumed at {revision}",
        "config": c.as_dict(),
        "env_kwargs": c.env_kwargs(),
        "n_envs": n_envs,
        "environments": source,
        "device": device,
        "env_steps": int(model.num_timesteps),
        "train_seconds": round(float(previous.get("train_seconds", 0.0)) + train_s, 1),
        "interrupted": interrupted,
        "finished": (not interrupted) and model.num_timesteps >= c.total_steps,
        "steps_per_second": round((model.num_timesteps - start_steps) / max(train_s, 1e-9), 1),
        "versions": _versions(),
        "evaluation": previous.get("evaluation"),
    }
    if c.obs == "latent":  # the latent space the policy acts in: agent_node refuses latents of another VAE
        from kuka_cell.perception.model import digest

        card["vae_model_id"] = digest(c.vae)
    write_card(run, card)
    return card


def _versions() -> dict:
    import gymnasium
    import stable_baselines3
    import torch

    return {"stable_baselines3": stable_baselines3.__version__, "torch": torch.__version__,
            "gymnasium": gymnasium.__version__, "python": sys.version.split()[0]}


def write_card(run: Path, card: dict) -> None:
    (run / "card.json").write_text(json.dumps(card, indent=2) + "\n")
    lines = [f"# Policy card: {run.name}", "",
             f"- command: `{card['command']}`", f"- algorithm: {card['algo']}, seed {card['seed']}",
             f"- revision: {card['revision']}",
             f"- env: {json.dumps(card['env_kwargs'])}",
             f"- env steps: {card['env_steps']} ({card['n_envs']} envs), training time {card['train_seconds']} s "
             f"({card['steps_per_second']} steps/s), device {card['device']}",
             f"- finished: {card['finished']}" + (" (interrupted)" if card["interrupted"] else ""),
             f"- versions: {json.dumps(card['versions'])}"]
    if card.get("note"):
        lines += ["", f"> {card['note']}"]
    ev = card.get("evaluation")
    if ev:
        lines += ["", "## Evaluation (deterministic policy)", "", ev.get("command", ""), "",
                  "| test | episodes | success rate | trace | displacement | displ. in successful runs |",
                  "|---|---|---|---|---|---|"]
        for row in ev["rows"]:
            lines.append(f"| {row['name']} | {row['episodes']} | {row['success_rate']:.4f} | {row['trace']:.2f} | "
                         f"{row['displacement']:.4f} | {row['displacement_success']:.4f} |")
    (run / "card.md").write_text("\n".join(lines) + "\n")


def add_config_args(parser: argparse.ArgumentParser, skip: tuple[str, ...] = (), suppress: bool = False) -> None:
    """One --flag per TrainConfig field, defaulting to the field's default (``suppress``: absent unless given).
    Each help ends with the default as ``repr`` shows it (so an empty string reads ``''``); the ``%(default)``
    in it also keeps ArgumentDefaultsHelpFormatter from appending the default a second time."""
    docs = field_docs()
    defaults = TrainConfig()
    for name, doc in docs.items():
        if name in skip:
            continue
        value = getattr(defaults, name)
        flag = "--" + name.replace("_", "-")
        default = argparse.SUPPRESS if suppress else value
        help_ = f"{doc} (default: %(default)r)"
        if isinstance(value, bool):
            parser.add_argument(flag, type=lambda s: s.lower() in ("1", "true", "yes"), default=default, metavar="BOOL",
                                help=help_)
        elif isinstance(value, tuple):
            parser.add_argument(flag, type=int, nargs="+", default=argparse.SUPPRESS if suppress else list(value),
                                help=help_)
        else:
            parser.add_argument(flag, type=type(value), default=default, help=help_)


def given_config_fields(argv: list[str]) -> set[str]:
    """The TrainConfig fields named on the command line ``argv``, whatever their value (a value that happens to
    equal the default counts as given)."""
    probe = argparse.ArgumentParser(add_help=False)
    add_config_args(probe, suppress=True)
    known, _ = probe.parse_known_args(argv)
    return set(vars(known))


def config_from_args(opts, names) -> TrainConfig:
    values = {n: getattr(opts, n) for n in names if hasattr(opts, n)}
    if "net" in values:
        values["net"] = tuple(values["net"])
    return TrainConfig(**values)


def graph_options_problem(cells: int, attach: list[str] | None) -> str | None:
    """What is wrong with --cells / --attach, or None: checked before anything starts."""
    if cells < 0:
        return f"--cells must be >= 0 (0: in-process), got {cells}"
    if not attach:
        return None
    from rclpy.exceptions import InvalidNamespaceException  # the graph needs rclpy anyway; in-process does not
    from rclpy.validate_namespace import validate_namespace

    for ns in attach:
        try:
            validate_namespace(ns if ns.startswith("/") else "/" + ns)
        except InvalidNamespaceException as exc:
            return f"--attach {ns!r} is not a valid ROS namespace: {str(exc).splitlines()[0]}"
    return None


def schedule_problem(c: TrainConfig, cells: int, attach: list[str] | None) -> str | None:
    """Why ``c``'s lambda schedule cannot train over these graph cells, or None (checked before anything starts)."""
    if (cells or attach) and c.lam_scheduled:
        return ("--lam-delay/--lam-warmup change lambda in in-process environments only (a graph cell's lam is its "
                "sim_node's parameter)")
    return None


def main(args=None, prog="kuka-cell train-agent") -> int:
    from kuka_cell.apps.cli import DefaultsHelpFormatter

    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0],
                                     formatter_class=DefaultsHelpFormatter)
    add_config_args(parser)
    parser.add_argument("--out", type=Path, default=None, help="run directory (default runs/<algo>-<task>-...)")
    parser.add_argument("--resume", type=Path, default=None,
                        help="continue a run directory (newest checkpoint) or a checkpoint zip, with its settings")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (e.g. logs to a file)")
    parser.add_argument("--cells", type=int, default=0,
                        help="train through the ROS graph over N sim_node processes started here (/cell1 .. /cellN)")
    parser.add_argument("--attach", nargs="+", default=None, metavar="NS",
                        help="train through the ROS graph over cells already running in these namespaces "
                             "(any process or machine of the ROS domain; lockstep, auto_reset:=false)")
    opts = parser.parse_args(args)
    if problem := graph_options_problem(opts.cells, opts.attach):
        print(f"error: {problem}", file=sys.stderr)
        return 2
    command = " ".join(["kuka-cell train-agent"] + list(sys.argv[2:] if args is None else args))
    try:
        if opts.resume is not None:
            if not opts.resume.exists():
                print(f"error: cannot resume: no run directory or checkpoint at {opts.resume}", file=sys.stderr)
                return 2
            cfg_path = (opts.resume if opts.resume.is_dir() else opts.resume.parent.parent) / "config.json"
            if not cfg_path.exists():
                print(f"error: cannot resume: {cfg_path} not found", file=sys.stderr)
                return 2
            c = TrainConfig.from_dict(json.loads(cfg_path.read_text()))
            # only the budget may change on resume: --total-steps if given (even when it equals the default)
            given = given_config_fields(sys.argv[1:] if args is None else list(args))
            other = sorted(given - {"total_steps"})
            if other:
                print(f"error: a resumed run keeps its settings ({cfg_path}); only --total-steps may change, got "
                      + ", ".join("--" + n.replace("_", "-") for n in other), file=sys.stderr)
                return 2
            if "total_steps" in given:
                c = c.replace(total_steps=opts.total_steps)
            run = opts.out or (opts.resume if opts.resume.is_dir() else opts.resume.parent.parent)
        else:
            c = config_from_args(opts, field_docs())
            run = opts.out or default_run_dir(c)
            if (run / "model.zip").exists():
                print(f"error: {run} already holds a policy; use --resume {run} or another --out", file=sys.stderr)
                return 2
    except (ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if problem := schedule_problem(c, opts.cells, opts.attach):
        print(f"error: {problem}", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(learner_threads())
    try:
        card = train(c, run, resume=opts.resume, progress=not opts.no_progress, command=command, cells=opts.cells,
                     attach=opts.attach)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        from kuka_cell.agent.graph_env import GraphError

        if not isinstance(exc, GraphError):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if c.eval_episodes and not card["interrupted"]:
        from kuka_cell.agent.evaluate import evaluate_into_card

        evaluate_into_card(run, c.eval_episodes)
    if c.select_episodes and not card["interrupted"]:  # the final model too, then RUN/best
        from kuka_cell.agent.selection import select

        b = select(run, c.select_episodes)["best"]
        print(f"train-agent: best of {run.name}: {b['checkpoint']} ({b['env_steps']} env steps), success "
              f"{b['success_rate']:.3f} on the training cell; saved {run / 'best'}", flush=True)
    print(f"train-agent: {'interrupted at' if card['interrupted'] else 'done,'} {card['env_steps']} env steps in "
          f"{card['train_seconds']} s; saved {run / 'model.zip'}", flush=True)
    return 0
