"""``kuka-cell train-vae DATA...``: train the vanilla or the action-regularised VAE on triples (pure torch).

A run directory holds ``model.pt`` (the last save: ``{model_state, config, version}`` plus the
action VAE for the action kind), ``checkpoints/step_<k>.pt``, ``tb/`` (TensorBoard: every
loss term, images/s, held-out reconstruction error) and ``card.json``/``card.md`` (command,
seed, revision, data, metrics). The action kind first trains the action VAE g for
``--action-steps`` (eq. 4.5), then the state VAE with g frozen (eq. 4.6). A fraction of the
episodes (``--heldout``) never trains and measures the held-out error. Ctrl-C (or SIGTERM)
saves and exits 0; ``--resume RUN`` continues from ``model.pt`` with its optimiser state.
Uses a GPU when torch sees one (``--device auto``).
"""
from __future__ import annotations

import json
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro
from pydantic import Field
from pydantic.dataclasses import dataclass as settings_dataclass
from tqdm import tqdm

from cell_base.cards import git_revision
from cell_base.outputs import output_dir_problem
from cell_base.params import SETTINGS, one_line_errors, parse_command, problem
from perception_vae.data import TripleShards, dataset_files, split_episodes

HELDOUT_LIMIT = 256
"""Held-out triples the held-out reconstruction error is measured on (the first ones, in file order)."""
ACTION_BATCHES = 64
"""Batches of training actions the action VAE's h is calibrated on after its training."""


@one_line_errors
@settings_dataclass(frozen=True, config=SETTINGS)
class VAETrainConfig:
    """How a VAE is trained (``kuka-cell train-vae``; each field is a flag)."""

    kind: Literal["vanilla", "action"] = "action"
    """``vanilla`` (the ELBO) or ``action`` (the action VAE of eq. 4.5 first, then the state VAE of eq. 4.6)."""
    steps: Annotated[int, Field(ge=1)] = 2000
    """State-VAE optimiser steps."""
    action_steps: Annotated[int, Field(ge=1)] = 1000
    """Action-VAE optimiser steps (action kind)."""
    batch_size: Annotated[int, Field(ge=1)] = 32
    """Triples per batch."""
    lr: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] = 1e-3
    """Adam learning rate of both VAEs."""
    seed: Annotated[int, Field(ge=0)] = 0
    """Seed of the weights, the batches and the held-out split."""
    heldout: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.1
    """Fraction of the episodes held out (never trained on; the held-out reconstruction error)."""
    checkpoint_every: Annotated[int, Field(ge=1)] = 500
    """Save ``checkpoints/step_<k>.pt`` (and ``model.pt``) every this many state-VAE steps."""
    latent_dim: Annotated[int, Field(ge=1)] = 256
    """Size of the latent z."""
    channels: tuple[Annotated[int, Field(ge=1)], ...] = ()
    """Convolution channels of the encoder (empty: the model's default, 8 16 32 64 128)."""
    device: str = "auto"
    """torch device: ``auto`` (a GPU when torch sees one), ``cpu``, ``cuda``."""

    def model_overrides(self) -> dict:
        return {"latent_dim": self.latent_dim, **({"channels": self.channels} if self.channels else {})}


def heldout_mse(model, held: dict, device, limit: int = HELDOUT_LIMIT) -> float:
    import torch

    from perception_vae.model import StateVAE
    if not len(held["obs"]):
        return float("nan")
    model.eval()
    with torch.no_grad():
        x = torch.from_numpy(held["obs"][:limit]).to(device)
        err = []
        for i in range(0, len(x), 64):
            part = x[i:i + 64]
            err.append(((model.decode(model.encode(part)[0]) - StateVAE.to_input(part)) ** 2).mean().item() * len(part))
    model.train()
    return sum(err) / min(len(x), limit)


@dataclass
class VAERun:
    """A VAE run directory while it trains: the models, their optimisers, the data, TensorBoard, the counters."""

    out: Path
    settings: VAETrainConfig
    files: list
    held_eps: set
    train_set: object
    held: dict
    dev: object
    model: object = None
    g: object = None
    opt: object = None
    opt_g: object = None
    writer: object = None
    state: dict = field(default_factory=lambda: {"step": 0, "action_step": 0, "train_seconds": 0.0, "images": 0})
    action_steps: int = 0

    @property
    def config(self):
        return self.model.config

    def save(self) -> None:
        """``checkpoints/step_<k>.pt`` and ``model.pt``: the models, the optimisers, the counters."""
        from perception_vae.model import save_checkpoint
        meta = {**self.state, "optimizer": self.opt.state_dict(), "optimizer_action": self.opt_g.state_dict(),
                "seed": self.settings.seed, "action_steps_target": self.action_steps}
        g = self.g if self.config.kind == "action" else None
        save_checkpoint(self.out / "checkpoints" / f"step_{self.state['step']}.pt", self.model, g, meta)
        save_checkpoint(self.out / "model.pt", self.model, g, meta)


def open_run(data: list[Path], out: Path, s: VAETrainConfig, resume: bool) -> VAERun:
    """The data split (episodes held out by seed), and the models: new, or (``resume``) those of ``out/model.pt``
    with their optimiser state and counters."""
    import torch

    dev = torch.device("cuda" if s.device == "auto" and torch.cuda.is_available() else
                       ("cpu" if s.device == "auto" else s.device))
    files = [f for d in data for f in dataset_files(d)]
    held_eps = split_episodes(files, s.heldout, s.seed)
    train_set = TripleShards(files, s.batch_size, s.seed, held_eps, exclude=True)
    if (n_train := train_set.count()) < s.batch_size:
        raise ValueError(f"the training split holds {n_train} triple(s), fewer than one batch ({s.batch_size}); "
                         "collect more episodes, lower --batch-size or --heldout")
    # the held-out error is measured on the first HELDOUT_LIMIT held-out triples: bounded memory for any dataset
    held = (TripleShards(files, s.batch_size, s.seed, held_eps, exclude=False).head(HELDOUT_LIMIT) if held_eps
            else {"obs": []})
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    torch.manual_seed(s.seed)
    run = VAERun(out, s, files, held_eps, train_set, held, dev, action_steps=s.action_steps)
    _models(run, resume)
    return run


def _models(run: VAERun, resume: bool) -> None:
    import torch
    from torch.utils.tensorboard import SummaryWriter

    from perception_vae.model import ActionVAE, StateVAE, VAEConfig, load_checkpoint
    extra = {}
    if resume:
        run.model, run.g, extra = load_checkpoint(run.out / "model.pt", device=str(run.dev))
        run.state.update({k: extra[k] for k in run.state if k in extra})
        run.action_steps = int(extra.get("action_steps_target", run.action_steps))  # the run's own phase-1 length
        run.g = run.g if run.g is not None else ActionVAE(run.model.config).to(run.dev)
    else:
        (h, w, ch), n_act = run.train_set.shapes()
        config = VAEConfig(kind=run.settings.kind, image_size=h, in_channels=ch, action_dim=n_act,
                           **run.settings.model_overrides())
        run.model, run.g = StateVAE(config).to(run.dev), ActionVAE(config).to(run.dev)
    run.model.train()
    run.opt = torch.optim.Adam(run.model.parameters(), lr=run.settings.lr)
    run.opt_g = torch.optim.Adam(run.g.parameters(), lr=run.settings.lr)
    if "optimizer" in extra:
        run.opt.load_state_dict(extra["optimizer"])
    if "optimizer_action" in extra:
        run.opt_g.load_state_dict(extra["optimizer_action"])
    run.writer = SummaryWriter(str(run.out / "tb"))


def train_action_vae(run: VAERun, progress: bool) -> None:
    """Phase 1 of the action kind (eq. 4.5): the action VAE g alone, then h calibrated on the training actions."""
    import torch

    from perception_vae.model import action_vae_loss
    g, st = run.g, run.state
    g.train()
    with tqdm(total=run.action_steps, initial=st["action_step"], desc="action VAE", disable=not progress) as bar:
        while st["action_step"] < run.action_steps:
            for _, acts, _ in run.train_set:
                if st["action_step"] >= run.action_steps:
                    break
                run.opt_g.zero_grad()
                loss = action_vae_loss(g, torch.from_numpy(acts).float().to(run.dev))
                loss["loss"].backward()
                run.opt_g.step()
                st["action_step"] += 1
                for k, v in loss.items():
                    run.writer.add_scalar(f"action_vae/{k}", v.item(), st["action_step"])
                bar.update(1)
                bar.set_postfix(loss=f"{loss['loss'].item():.4f}", angle=f"{loss['angle'].item():.4f}")
    g.eval()
    acts = []
    for _, a, _ in run.train_set:
        acts.append(torch.from_numpy(a).float())
        if len(acts) >= ACTION_BATCHES:
            break
    scale = g.calibrate(torch.cat(acts).to(run.dev))
    run.writer.add_scalar("action_vae/h_scale", scale, st["action_step"])
    print(f"train-vae: action VAE calibrated: h scaled by {scale:.4g} (mean ||h|| = 1 over the data)", flush=True)


def state_vae_step(run: VAERun, obs, acts, nxt) -> dict:
    """One optimiser step of the state VAE on a batch (vanilla: the ELBO; action: eq. 4.6 with g frozen)."""
    import torch

    from perception_vae.model import action_state_loss, vanilla_loss
    o = torch.from_numpy(obs).to(run.dev)
    run.opt.zero_grad()
    if run.config.kind == "vanilla":
        loss = vanilla_loss(run.model, o)
        run.state["images"] += len(o)
    else:
        loss = action_state_loss(run.model, run.g, o, torch.from_numpy(acts).float().to(run.dev),
                                 torch.from_numpy(nxt).to(run.dev))
        run.state["images"] += 2 * len(o)
    loss["loss"].backward()
    run.opt.step()
    run.state["step"] += 1
    for k, v in loss.items():
        run.writer.add_scalar(f"train/{k}", v.item(), run.state["step"])
    return loss


def train_state_vae(run: VAERun, progress: bool, clock: dict) -> None:
    """Phase 2 (or the vanilla kind): the state VAE until ``steps``, with the held-out error and a save at each
    checkpoint. ``clock["t0"]`` is when the time not yet counted in ``train_seconds`` began."""
    run.g.eval()
    st, steps = run.state, run.settings.steps
    desc = "state VAE (action-regularised)" if run.config.kind == "action" else "state VAE (vanilla)"
    last_t, last_images = time.monotonic(), st["images"]
    with tqdm(total=steps, initial=st["step"], desc=desc, disable=not progress, unit="step") as bar:
        while st["step"] < steps:
            for obs, acts, nxt in run.train_set:
                if st["step"] >= steps:
                    break
                loss = state_vae_step(run, obs, acts, nxt)
                now = time.monotonic()
                rate = (st["images"] - last_images) / max(now - last_t, 1e-9)
                if now - last_t > 5:
                    last_t, last_images = now, st["images"]
                    run.writer.add_scalar("train/images_per_s", rate, st["step"])
                bar.update(1)
                bar.set_postfix({k: f"{v.item():.3g}" for k, v in loss.items()} | {"img/s": f"{rate:.0f}"})
                if st["step"] % run.settings.checkpoint_every == 0:
                    run.writer.add_scalar("heldout/mse_per_pixel", heldout_mse(run.model, run.held, run.dev), st["step"])
                    st["train_seconds"] += time.monotonic() - clock["t0"]
                    clock["t0"] = time.monotonic()
                    run.save()


def fit(run: VAERun, progress: bool) -> bool:
    """Both phases; Ctrl-C (or SIGTERM) stops them. Returns whether it was interrupted."""
    def on_term(signum, frame):
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_term)
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    clock, interrupted = {"t0": time.monotonic()}, False
    try:
        if run.config.kind == "action" and run.state["action_step"] < run.action_steps:
            train_action_vae(run, progress)
        train_state_vae(run, progress, clock)
    except KeyboardInterrupt:
        interrupted = True
        print("\ntrain-vae: interrupted; saving ...", flush=True)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
    run.state["train_seconds"] += time.monotonic() - clock["t0"]
    return interrupted


def train_vae(data: list[Path], out: Path, settings: VAETrainConfig | None = None, resume: bool = False,
              progress: bool = True, command: str = "") -> dict:
    """Train (or, ``resume``, continue) the VAE of ``settings`` on the datasets ``data``; save into ``out`` and
    return its card. Ctrl-C saves and returns a card with ``interrupted``."""
    run = open_run(data, out, settings or VAETrainConfig(), resume)
    interrupted = fit(run, progress)
    mse = heldout_mse(run.model, run.held, run.dev)
    run.writer.add_scalar("heldout/mse_per_pixel", mse, run.state["step"])
    run.writer.close()
    run.save()
    card = vae_card(run, data, command, interrupted, mse)
    write_vae_card(out, card)
    return card


def vae_card(run: VAERun, data: list[Path], command: str, interrupted: bool, mse: float) -> dict:
    from perception_vae.model import parameter_count
    s, st = run.settings, run.state
    return {"kind": "vae", "vae_kind": run.config.kind, "command": command or " ".join(sys.argv), "seed": s.seed,
            "revision": git_revision(), "config": run.config.as_dict(), "parameters": parameter_count(run.model),
            "data": [str(d) for d in data], "triples_train_files": len(run.files),
            "heldout_episodes": len(run.held_eps), "steps": st["step"], "action_steps": st["action_step"],
            "images_seen": st["images"], "train_seconds": round(st["train_seconds"], 1), "device": str(run.dev),
            "interrupted": interrupted, "finished": st["step"] >= s.steps and not interrupted,
            "heldout_mse_per_pixel": mse, "batch_size": s.batch_size, "lr": s.lr}


def write_vae_card(out: Path, card: dict) -> None:
    (out / "card.json").write_text(json.dumps(card, indent=2) + "\n")
    (out / "card.md").write_text("\n".join([
        f"# VAE card: {out.name}", "", f"- command: `{card['command']}`",
        f"- kind: {card['vae_kind']}, seed {card['seed']}, revision {card['revision']}",
        f"- data: {', '.join(card['data'])}",
        f"- {card['parameters']} parameters, {card['steps']} steps (+{card['action_steps']} action-VAE steps), "
        f"{card['images_seen']} images, {card['train_seconds']} s on {card['device']}",
        f"- held-out reconstruction MSE per pixel: {card['heldout_mse_per_pixel']:.5f}",
        f"- finished: {card['finished']}"]) + "\n")


@dataclass
class TrainVAECommand:
    """``kuka-cell train-vae DATA... --out RUN``: train a VAE (every VAETrainConfig field is a flag)."""

    data: Annotated[tuple[Path, ...], tyro.conf.Positional,
                    tyro.conf.arg(metavar="DATA...", help_behavior_hint="(one or more)")]
    """datasets: collect folders or from-bag npz files"""
    out: Annotated[Path, tyro.conf.arg(metavar="PATH")]
    """run directory"""
    config: Annotated[VAETrainConfig, tyro.conf.arg(name=""), tyro.conf.FlagConversionOff]
    resume: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False
    """continue the run in --out from its model.pt"""
    no_progress: Annotated[bool, tyro.conf.FlagCreatePairsOff] = False
    """no progress bar (e.g. logs to a file)"""


def main(args=None, prog="kuka-cell train-vae") -> int:
    from perception_vae.model import CheckpointError
    argv = sys.argv[1:] if args is None else list(args)
    try:
        o = parse_command(TrainVAECommand, argv, prog, __doc__.split("\n\n")[0])
        if not o.data:
            raise ValueError("no datasets: give one or more DATA (collect folders or from-bag npz files)")
        if not o.resume and (o.out / "model.pt").exists():
            raise ValueError(f"{o.out} already holds a model; use --resume or another --out")
        if why := output_dir_problem(o.out):
            raise ValueError(why)
        card = train_vae(list(o.data), o.out, o.config, o.resume, not o.no_progress,
                         " ".join(["kuka-cell train-vae"] + argv))
    except (FileNotFoundError, ValueError, CheckpointError) as exc:
        print(f"error: {problem(exc)}", file=sys.stderr)
        return 2
    print(f"train-vae: {'interrupted at' if card['interrupted'] else 'done,'} step {card['steps']}; held-out MSE "
          f"{card['heldout_mse_per_pixel']:.5f}; saved {o.out / 'model.pt'}")
    return 0
