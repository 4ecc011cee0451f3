"""``kuka-cell train-agent``: train a PPO, DDPG, SAC or TQC policy on the cell's features or VAE latents.

A run directory holds everything a policy needs and everything that says how it was made::

    RUN/model.zip            the final policy (SB3), beside
    RUN/vecnormalize.pkl     its observation/reward normalisation
    RUN/card.json, card.md   command, seed, revision, training time, env steps, evaluation
    RUN/checkpoints/         ckpt_<steps>_steps.zip + ckpt_vecnormalize_<steps>_steps.pkl
                             (off-policy: + the newest ckpt_replay_buffer_<steps>_steps.npz, rl_agent.replay)
    RUN/replay_buffer.npz    off-policy: the filled part of the final replay buffer (resume continues with it)
    RUN/timeline.jsonl       env steps and training seconds at each checkpoint (time to result)
    RUN/tb/                  TensorBoard logs (losses, episode reward, success rate, trace, displacement)

Ctrl-C (or SIGTERM) stops learning, saves ``model.zip`` and a card marked ``interrupted``,
and exits 0; ``--resume RUN`` (or a checkpoint zip) continues from the newest save with
the same settings until ``total_steps``. Environments run in parallel in-process (SubprocVecEnv,
one per core by default; each worker ignores SIGINT so the learner can save first) or, with ``--cells N`` /
``--attach``, as cells of the ROS graph. This module is the command and its bookkeeping (settings, environments,
card); the stable-baselines3 side is :mod:`rl_agent.learner`.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import sys
from pathlib import Path
from typing import Annotated

import tyro

from cell_base.cards import RESUMED, git_revision
from cell_base.params import ParamSpec, attribute_docs, config_specs, flag_help, parse_command, problem
from kuka_sim.config import TASK_RULES
from perception_vae.core import resolve_engine
from rl_agent import grid
from rl_agent.cards import CARD_VERSION, write_card
from rl_agent.config import HELP_GROUPS, TrainConfig
from rl_agent.evaluate import evaluate_into_card
from rl_agent.hyperparams import with_hyperparams
from rl_agent.latent import resolve_vae
from rl_agent.ros.cells import launch_cells, stop_cells, with_cell_logs
from rl_agent.ros.graph_env import GraphError, namespace_problem
from rl_agent.selection import select
from rl_agent.workers import pinned


def default_run_dir(c: TrainConfig) -> Path:
    if TASK_RULES[c.task].goal_images:
        return Path("runs") / f"{c.algo}-{c.world}-reach-{c.goal}-{c.obs}-{c.reward}-s{c.seed}"
    return Path("runs") / f"{c.algo}-{c.task}-{c.resolved_layout}{c.tower_height}-{c.obs}-lam{c.lam:g}-s{c.seed}"




def learner_threads() -> int:
    """Torch threads of the learner process: 1. PPO's MLP is small (a forward pass per step, updates of
    a few ms), and with more threads torch's idle workers spin on the cores that the environment
    workers or the sim_node processes need (bench/agent_speed.py --torch-threads measures it: through
    the graph at 1 cell, 102.7 steps/s with 1 thread against 66.1 with 2). ``kuka-cell train-agent``
    sets it; :func:`train` called as a library leaves the caller's torch settings alone."""
    return 1


@dataclasses.dataclass
class Environments:
    """Where a run's environments are: the VecEnv, how many, and what the card says of them; the processes this
    run started (graph cells) and the learner's CPU pinning, both ended by :meth:`close`."""

    venv: object
    n_envs: int
    source: dict
    procs: list = dataclasses.field(default_factory=list)
    placement: contextlib.ExitStack = dataclasses.field(default_factory=contextlib.ExitStack)

    def close(self, interrupted: bool = False) -> None:
        from rl_agent.learner import close_vec_env
        close_vec_env(self.venv, interrupted)
        self.close_processes()

    def close_processes(self) -> None:
        if self.procs:
            stop_cells(self.procs)
        self.placement.close()  # what runs after training (the card's evaluation) gets every CPU back


def environments(c: TrainConfig, cells: int, attach: list[str] | None, subprocess_envs: bool) -> Environments:
    """In-process cells, or (``cells`` > 0 / ``attach``) cells of the ROS graph: ``cells`` sim_node processes
    started here (namespaces /cell1..) and the ``attach`` namespaces, which already run anywhere in the domain."""
    from rl_agent import learner
    if not (cells or attach):
        n = grid.cpus_for(c.n_envs)
        return Environments(learner.in_process_env(c, n, c.seed, subprocess_envs), n,
                            {"through": "in-process", "cells": []})
    kwargs, latent = learner.graph_cell_kwargs(c)
    envs = Environments(None, 0, {})
    names = list(attach or [])
    try:
        if cells:
            cpus = envs.placement.enter_context(pinned(cells, c.cpu_affinity, perception=latent is not None))
            launched, envs.procs = launch_cells(cells, kwargs, vae=resolve_vae(c.vae) if latent else None,
                                                busy_wait_us=c.busy_wait_us, cpus=cpus, engine=c.encoder_engine)
            names += launched
        envs.venv = learner.graph_env(c, names, kwargs, latent)
    except Exception as exc:
        logged = with_cell_logs(exc, envs.procs) if isinstance(exc, GraphError) and envs.procs else None
        envs.close_processes()
        if logged is not None:
            raise logged from None
        raise
    envs.n_envs, envs.source = len(names), {"through": "ros graph", "cells": names, "attached": list(attach or [])}
    return envs


def train(c: TrainConfig, run: Path, resume: Path | None = None, progress: bool = True, command: str = "",
          subprocess_envs: bool = True, cells: int = 0, attach: list[str] | None = None,
          hyperparams: dict | None = None) -> dict:
    """Train, save into ``run``, return the card. Ctrl-C saves and returns a card with ``interrupted``.
    ``hyperparams``: which entry of rl_agent/hyperparams gave settings of ``c`` (rl_agent.hyperparams), for the
    card.

    ``cells`` > 0 trains through the ROS graph over that many sim_node processes started here
    (namespaces /cell1..); ``attach`` names cells that already run anywhere in the ROS domain."""
    from rl_agent import learner
    if why := schedule_problem(c, cells, attach):
        raise ValueError(why)
    run.mkdir(parents=True, exist_ok=True)
    (run / "config.json").write_text(json.dumps(c.as_dict(), indent=2) + "\n")
    revision = git_revision()  # of the code that trains, taken before training starts
    envs = environments(c, cells, attach, subprocess_envs)
    device, model, done = learner.device_of(c), None, None
    try:
        if resume is None:
            model, envs.venv = learner.new_model(c, envs.venv, run, device)
        else:
            model, envs.venv = learner.resumed_model(c, envs.venv, run, device, resume)
        done = learner.fit(c, model, run, envs.n_envs, progress, fresh=resume is None)
    except GraphError as exc:  # a cell stopped answering mid-run: say what the launched cells logged
        if envs.procs:
            raise with_cell_logs(exc, envs.procs) from None
        raise
    finally:
        if model is not None:  # also when learning failed: what it learned so far is kept
            learner.save(c, model, envs.venv, run)
        envs.close(interrupted=bool(done and done.interrupted))
    card = policy_card(c, run, done, envs, revision, command, resumed=resume is not None, device=device)
    if hyperparams:
        card["hyperparams"] = hyperparams
    write_card(run, card)
    return card


def policy_card(c: TrainConfig, run: Path, done, envs: Environments, revision: str, command: str, resumed: bool,
                device: str) -> dict:
    """The card of a run that has just trained (a resumed run's card goes on from the one it had)."""
    from perception_vae.model import digest
    from rl_agent.learner import library_versions
    previous = _previous_card(run) if resumed else {}
    command = command or " ".join(sys.argv)
    model = done.model
    card = {
        "card_version": CARD_VERSION, "kind": "policy", "algo": c.algo,
        "command": f"{previous['command']}{RESUMED}{command}" if previous.get("command") else command,
        "seed": c.seed,
        "revision": f"{previous.get('revision', 'unknown')}, resumed at {revision}" if resumed else revision,
        "config": c.as_dict(), "env_kwargs": c.env_kwargs(), "n_envs": envs.n_envs, "environments": envs.source,
        "device": device, "torch_threads": _threads(previous, resumed), "env_steps": int(model.num_timesteps),
        "train_seconds": round(float(previous.get("train_seconds", 0.0)) + done.seconds, 1),
        "interrupted": done.interrupted,
        "finished": (not done.interrupted) and model.num_timesteps >= c.total_steps,
        "steps_per_second": round((model.num_timesteps - done.start_steps) / max(done.seconds, 1e-9), 1),
        "versions": library_versions(), "evaluation": previous.get("evaluation"),
    }
    if previous.get("hyperparams"):
        card["hyperparams"] = previous["hyperparams"]
    if c.obs == "latent":  # the latent space the policy acts in: agent_node refuses latents of another VAE
        card["vae_model_id"] = digest(resolve_vae(c.vae))
        card["encoder_engine"] = _resumed_with(previous, resumed, "encoder_engine", encoder_engine(c, envs))
    return card


def _threads(previous: dict, resumed: bool) -> int | str:
    """The learner's torch threads: a run's weights depend on them (torch splits its sums by thread), so the same
    command and seed give the same policy bit for bit only at the same count (``learner_threads``)."""
    import torch

    return _resumed_with(previous, resumed, "torch_threads", torch.get_num_threads())


def _resumed_with(previous: dict, resumed: bool, key: str, now):
    """A setting that the weights depend on, as the card records it: ``now``, or where a resumed run's earlier
    part had another, both (``"2, resumed with 1"``)."""
    before = previous.get(key, "unknown") if resumed else now
    return now if before == now else f"{before}, resumed with {now}"


def _previous_card(run: Path) -> dict:
    try:
        return json.loads((run / "card.json").read_text())
    except (OSError, ValueError):
        return {}


def graph_options_problem(cells: int, attach: list[str] | None) -> str | None:
    """What is wrong with --cells / --attach, or None: checked before anything starts."""
    if cells < 0:
        return f"--cells must be >= 0 (0: in-process), got {cells}"
    return next((f"--attach {ns!r} {why}" for ns in attach or () if (why := namespace_problem(ns))), None)


def schedule_problem(c: TrainConfig, cells: int, attach: list[str] | None) -> str | None:
    """Why ``c`` cannot train over these graph cells, or None (checked before anything starts): a lambda schedule
    or an encoder engine that would not reach them."""
    if (cells or attach) and c.lam_scheduled:
        return ("--lam-delay/--lam-warmup change lambda in in-process environments only (a graph cell's lam is its "
                "sim_node's parameter)")
    if attach and c.encoder_engine != "auto":
        return (f"--encoder-engine reaches the perception_nodes of cells started here, not attached ones; start "
                f"those with -p engine:={c.encoder_engine}")
    return None


ATTACHED_ENGINE = "the attached perception_nodes' own engine parameter"
"""What a card says ran the encoder of attached cells: their nodes were started elsewhere, with their own settings."""


def encoder_engine(c: TrainConfig, envs: Environments) -> str:
    """Which engine encoded the latents the policy learned from: the learner's LatentVecEnv in-process, the
    perception_nodes started here (CPU, the same rule), and for attached cells what their own nodes run."""
    here = resolve_engine(c.encoder_engine)
    attached = envs.source.get("attached", [])
    if not attached:
        return here
    if len(attached) == len(envs.source["cells"]):
        return ATTACHED_ENGINE
    return f"{here} on the cells started here, {ATTACHED_ENGINE} on {', '.join(attached)}"


@dataclasses.dataclass
class TrainCommand:
    """``kuka-cell train-agent``: train a policy (every TrainConfig field is a flag of its own)."""

    config: Annotated[TrainConfig, tyro.conf.arg(name=""), tyro.conf.FlagConversionOff]
    out: Annotated[Path | None, tyro.conf.arg(metavar="PATH", help_behavior_hint="(default: runs/<algo>-<task>-...)")] = None
    """run directory"""
    resume: Annotated[Path | None, tyro.conf.arg(metavar="PATH", help_behavior_hint="")] = None
    """continue a run directory (newest checkpoint) or a checkpoint zip, with its settings"""
    no_progress: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False
    """no progress bar (e.g. logs to a file)"""
    cells: int = 0
    """train through the ROS graph over N sim_node processes started here (/cell1 .. /cellN)"""
    attach: Annotated[tuple[str, ...] | None, tyro.conf.arg(metavar="NS [NS ...]", help_behavior_hint="")] = None
    """train through the ROS graph over cells already running in these namespaces (any process or machine of the
    ROS domain; lockstep, auto_reset:=false)"""
    seeds: Annotated[tuple[int, ...] | None, tyro.conf.arg(metavar="SEED [SEED ...]", help_behavior_hint="")] = None
    """a seed sweep: one run per seed (instead of --seed), in OUT-s<seed> (default: the default run directory of
    each seed), one after the other, or as Ray tasks with --ray"""
    ray: Annotated[str | None, tyro.conf.arg(metavar="auto|ADDRESS", help_behavior_hint="")] = None
    """--seeds: train the runs as Ray tasks, each with the CPUs of its environments: auto starts a Ray of this
    machine on the loopback address, ADDRESS joins a cluster (rl_agent.grid)"""


def given_config_fields(argv: list[str]) -> set[str]:
    """The TrainConfig fields named on the command line ``argv``, whatever their value (a value that happens to
    equal the default counts as given)."""
    flags = {"--" + f.name.replace("_", "-"): f.name for f in dataclasses.fields(TrainConfig)}
    return {flags[a.split("=", 1)[0]] for a in argv if a.split("=", 1)[0] in flags}


RUN_METAVARS = {"out": "PATH", "resume": "PATH", "no_progress": "", "cells": "N", "attach": "NS [NS ...]",
                "seeds": "SEED [SEED ...]", "ray": "auto|ADDRESS"}


def help_text(argv: list[str], prog: str) -> str:
    """``--help``: the run's options, then TrainConfig's by group (rl_agent.config.HELP_GROUPS), the common ones
    first; with ``--algo``, ``--obs`` or ``--task`` given, only the groups that matter then."""
    run_docs = attribute_docs(TrainCommand)
    run = [ParamSpec(f.name, f.default if f.default is not None else "", run_docs[f.name], group="the run")
           for f in dataclasses.fields(TrainCommand) if f.name != "config"]
    specs = run + config_specs(TrainConfig, groups=HELP_GROUPS)
    given = {}
    for i, arg in enumerate(argv):
        name, _, value = arg.partition("=")
        if name in ("--algo", "--obs", "--task"):
            given[name[2:]] = value or (argv[i + 1] if i + 1 < len(argv) else "")
    return (f"usage: {prog} [OPTIONS]\n\n{__doc__.split(chr(10) * 2)[0]}\n\nEvery option with its full text: "
            f"rl_agent/config.py (TrainConfig) and docs/training.md.\n" + flag_help(specs, given, metavars=RUN_METAVARS))


def parse(argv: list[str], prog: str) -> TrainCommand:
    """The command line as a TrainCommand (tyro; a bad setting exits 2 with the reason in one line)."""
    return parse_command(TrainCommand, argv, prog, __doc__.split("\n\n")[0])


def run_settings(cmd: TrainCommand, argv: list[str]) -> tuple[TrainConfig, Path, dict | None]:
    """(the settings, the run directory, the hyperparameter entry used): a new run's from the command line and
    its algorithm's entry in rl_agent/hyperparams; a resumed run's from its ``config.json``, where only
    ``--total-steps`` may change. Raises ValueError with the reason."""
    if cmd.resume is None:
        c, origin = with_hyperparams(cmd.config, given_config_fields(argv))
        run = cmd.out or default_run_dir(c)
        if (run / "model.zip").exists():
            raise ValueError(f"{run} already holds a policy; use --resume {run} or another --out")
        return c, run, origin
    if not cmd.resume.exists():
        raise ValueError(f"cannot resume: no run directory or checkpoint at {cmd.resume}")
    home = cmd.resume if cmd.resume.is_dir() else cmd.resume.parent.parent
    if not (home / "config.json").exists():
        raise ValueError(f"cannot resume: {home / 'config.json'} not found")
    c = TrainConfig.from_dict(json.loads((home / "config.json").read_text()))
    given = given_config_fields(argv)
    if other := sorted(given - {"total_steps"}):
        raise ValueError(f"a resumed run keeps its settings ({home / 'config.json'}); only --total-steps may change, "
                         "got " + ", ".join("--" + n.replace("_", "-") for n in other))
    if "total_steps" in given:
        c = c.replace(total_steps=cmd.config.total_steps)
    return c, cmd.out or home, None


SWEEP_FLAGS = {"--seeds": -1, "--ray": 1, "--seed": 1, "--out": 1}
"""The flags a seed sweep sets per run (and how many values each takes; -1: every value up to the next flag)."""


def sweep_argv(argv: list[str], seed: int, out: Path | None) -> list[str]:
    """One run's command line of a seed sweep: ``argv`` without the sweep's flags, with ``--seed`` (and
    ``--out OUT-s<seed>``)."""
    kept, i = [], 0
    while i < len(argv):
        name = argv[i].split("=", 1)[0]
        if name not in SWEEP_FLAGS:
            kept.append(argv[i])
            i += 1
            continue
        i += 1
        if "=" not in argv[i - 1]:
            n = SWEEP_FLAGS[name]
            while i < len(argv) and not argv[i].startswith("--") and n != 0:
                i, n = i + 1, n - 1
    kept += ["--seed", str(seed)]
    return kept + (["--out", f"{out}-s{seed}"] if out is not None else [])


def sweep(cmd: TrainCommand, argv: list[str], prog: str) -> int:
    """``--seeds``: one run per seed, here one after the other, or (``--ray``) as Ray tasks (rl_agent.grid)."""
    runs = [sweep_argv(argv, seed, cmd.out) for seed in dict.fromkeys(cmd.seeds)]
    if cmd.ray is None:
        codes = [main(run, prog) for run in runs]
        return max(codes)
    tasks = []
    for run in runs:
        c, _, _ = run_settings(parse(run, prog), run)
        tasks.append(grid.Task(name=f"seed {c.seed}", function="rl_agent.train:main", kwargs={"args": run},
                               cpus=grid.cpus_for(c.n_envs)))
    codes = grid.run(tasks, cmd.ray)
    return max((1 if code is None else code) for code in codes)


def sweep_problem(cmd: TrainCommand) -> str | None:
    """What is wrong with --seeds / --ray, or None."""
    if cmd.ray is not None and not cmd.seeds:
        return "--ray runs the runs of a seed sweep: give --seeds"
    if cmd.seeds and (cmd.resume is not None or cmd.cells or cmd.attach):
        return "--seeds starts new in-process runs: resume each run with --resume, and sweep graph cells by hand"
    if cmd.seeds and min(cmd.seeds) < 0:
        return f"--seeds takes seeds >= 0, got {list(cmd.seeds)}"
    return None


def main(args=None, prog="kuka-cell train-agent") -> int:
    argv = sys.argv[1:] if args is None else list(args)
    if any(a in ("-h", "--help") for a in argv):
        print(help_text(argv, prog))
        return 0
    try:
        cmd = parse(argv, prog)
        if why := sweep_problem(cmd):
            raise ValueError(why)
        if cmd.seeds:
            return sweep(cmd, argv, prog)
        attach = list(cmd.attach) if cmd.attach else None
        if why := graph_options_problem(cmd.cells, attach):
            raise ValueError(why)
        c, run, origin = run_settings(cmd, argv)
        if why := schedule_problem(c, cmd.cells, attach):
            raise ValueError(why)
    except (ValueError, OSError) as exc:
        print(f"error: {problem(exc)}", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(learner_threads())
    command = " ".join(["kuka-cell train-agent"] + argv)
    try:
        card = train(c, run, resume=cmd.resume, progress=not cmd.no_progress, command=command, cells=cmd.cells,
                     attach=attach, hyperparams=origin)
    except (FileNotFoundError, GraphError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    after_training(c, run, card)
    return 0


def after_training(c: TrainConfig, run: Path, card: dict) -> None:
    """The card's evaluation and the best checkpoint (when asked for), and the closing line."""
    if c.eval_episodes and not card["interrupted"]:
        evaluate_into_card(run, c.eval_episodes)
    if c.select_episodes and not card["interrupted"]:  # the final model too, then RUN/best
        b = select(run, c.select_episodes)["best"]
        print(f"train-agent: best of {run.name}: {b['checkpoint']} ({b['env_steps']} env steps), success "
              f"{b['success_rate']:.3f} on the training cell; saved {run / 'best'}", flush=True)
    print(f"train-agent: {'interrupted at' if card['interrupted'] else 'done,'} {card['env_steps']} env steps in "
          f"{card['train_seconds']} s; saved {run / 'model.zip'}", flush=True)
