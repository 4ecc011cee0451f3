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

import argparse
import json
import signal
import sys
import time
from pathlib import Path

HELDOUT_LIMIT = 256
"""Held-out triples the held-out reconstruction error is measured on (the first ones, in file order)."""


def heldout_mse(model, held: dict, device, limit: int = HELDOUT_LIMIT) -> float:
    import torch

    from kuka_cell.perception.model import StateVAE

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


def train_vae(data: list[Path], out: Path, kind: str = "action", steps: int = 2000, action_steps: int = 1000,
              batch_size: int = 32, lr: float = 1e-3, seed: int = 0, heldout: float = 0.1, checkpoint_every: int = 500,
              resume: bool = False, device: str = "auto", progress: bool = True, command: str = "",
              model_overrides: dict | None = None) -> dict:
    import torch
    from torch.utils.tensorboard import SummaryWriter

    from kuka_cell.agent.train import git_revision
    from kuka_cell.perception.data import TripleShards, dataset_files, split_episodes
    from kuka_cell.perception.model import (
        ActionVAE,
        StateVAE,
        VAEConfig,
        action_state_loss,
        action_vae_loss,
        load_checkpoint,
        parameter_count,
        save_checkpoint,
        vanilla_loss,
    )

    dev = torch.device("cuda" if device == "auto" and torch.cuda.is_available() else
                       ("cpu" if device == "auto" else device))
    files = [f for d in data for f in dataset_files(d)]
    held_eps = split_episodes(files, heldout, seed)
    train_set = TripleShards(files, batch_size, seed, held_eps, exclude=True)
    n_train = train_set.count()
    if n_train < batch_size:
        raise ValueError(f"the training split holds {n_train} triple(s), fewer than one batch ({batch_size}); "
                         "collect more episodes, lower --batch-size or --heldout")
    # the held-out error is measured on the first HELDOUT_LIMIT held-out triples: bounded memory for any dataset
    held = (TripleShards(files, batch_size, seed, held_eps, exclude=False).head(HELDOUT_LIMIT) if held_eps
            else {"obs": []})
    (h, w, ch), n_act = train_set.shapes()
    out.mkdir(parents=True, exist_ok=True)
    (out / "checkpoints").mkdir(exist_ok=True)
    torch.manual_seed(seed)
    state = {"step": 0, "action_step": 0, "train_seconds": 0.0, "images": 0}
    if resume:
        model, g, extra = load_checkpoint(out / "model.pt", device=str(dev))
        config = model.config
        state.update({k: extra[k] for k in state if k in extra})
        action_steps = int(extra.get("action_steps_target", action_steps))  # the run's own phase-1 length
        if g is None:
            g = ActionVAE(config).to(dev)
    else:
        config = VAEConfig(kind=kind, image_size=h, in_channels=ch, action_dim=n_act, **(model_overrides or {}))
        model, g, extra = StateVAE(config).to(dev), ActionVAE(config).to(dev), {}
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    opt_g = torch.optim.Adam(g.parameters(), lr=lr)
    if resume and "optimizer" in extra:
        opt.load_state_dict(extra["optimizer"])
    if resume and "optimizer_action" in extra:
        opt_g.load_state_dict(extra["optimizer_action"])
    writer = SummaryWriter(str(out / "tb"))
    interrupted = False

    def save(final: bool = False):
        meta = {**state, "optimizer": opt.state_dict(), "optimizer_action": opt_g.state_dict(), "seed": seed,
                "action_steps_target": action_steps}
        target = out / "checkpoints" / f"step_{state['step']}.pt"
        save_checkpoint(target, model, g if config.kind == "action" else None, meta)
        save_checkpoint(out / "model.pt", model, g if config.kind == "action" else None, meta)

    def on_term(signum, frame):
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_term)
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    bar = None
    t0 = time.monotonic()
    try:
        from tqdm import tqdm

        if config.kind == "action" and state["action_step"] < action_steps:  # phase 1: eq. 4.5
            g.train()
            bar = tqdm(total=action_steps, initial=state["action_step"], desc="action VAE", disable=not progress)
            while state["action_step"] < action_steps:
                for _, acts, _ in train_set:
                    if state["action_step"] >= action_steps:
                        break
                    a = torch.from_numpy(acts).float().to(dev)
                    opt_g.zero_grad()
                    loss = action_vae_loss(g, a)
                    loss["loss"].backward()
                    opt_g.step()
                    state["action_step"] += 1
                    for k, v in loss.items():
                        writer.add_scalar(f"action_vae/{k}", v.item(), state["action_step"])
                    bar.update(1)
                    bar.set_postfix(loss=f"{loss['loss'].item():.4f}", angle=f"{loss['angle'].item():.4f}")
            bar.close()
            g.eval()
            acts = []
            for _, a, _ in train_set:  # 64 batches of the training actions
                acts.append(torch.from_numpy(a).float())
                if len(acts) >= 64:
                    break
            scale = g.calibrate(torch.cat(acts).to(dev))
            writer.add_scalar("action_vae/h_scale", scale, state["action_step"])
            print(f"train-vae: action VAE calibrated: h scaled by {scale:.4g} (mean ||h|| = 1 over the data)",
                  flush=True)
        g.eval()
        desc = "state VAE (action-regularised)" if config.kind == "action" else "state VAE (vanilla)"
        bar = tqdm(total=steps, initial=state["step"], desc=desc, disable=not progress, unit="step")
        last_t, last_images = time.monotonic(), state["images"]
        while state["step"] < steps:
            for obs, acts, nxt in train_set:
                if state["step"] >= steps:
                    break
                o = torch.from_numpy(obs).to(dev)
                opt.zero_grad()
                if config.kind == "vanilla":
                    loss = vanilla_loss(model, o)
                    state["images"] += len(o)
                else:
                    loss = action_state_loss(model, g, o, torch.from_numpy(acts).float().to(dev),
                                             torch.from_numpy(nxt).to(dev))
                    state["images"] += 2 * len(o)
                loss["loss"].backward()
                opt.step()
                state["step"] += 1
                for k, v in loss.items():
                    writer.add_scalar(f"train/{k}", v.item(), state["step"])
                now = time.monotonic()
                rate = (state["images"] - last_images) / max(now - last_t, 1e-9)
                if now - last_t > 5:
                    last_t, last_images = now, state["images"]
                    writer.add_scalar("train/images_per_s", rate, state["step"])
                bar.update(1)
                bar.set_postfix({k: f"{v.item():.3g}" for k, v in loss.items()} | {"img/s": f"{rate:.0f}"})
                if state["step"] % checkpoint_every == 0:
                    writer.add_scalar("heldout/mse_per_pixel", heldout_mse(model, held, dev), state["step"])
                    state["train_seconds"] += time.monotonic() - t0
                    t0 = time.monotonic()
                    save()
        bar.close()
    except KeyboardInterrupt:
        interrupted = True
        if bar is not None:
            bar.close()
        print("\ntrain-vae: interrupted; saving ...", flush=True)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
    state["train_seconds"] += time.monotonic() - t0
    mse = heldout_mse(model, held, dev)
    writer.add_scalar("heldout/mse_per_pixel", mse, state["step"])
    writer.close()
    save(final=True)
    card = {"kind": "vae", "vae_kind": config.kind, "command": command or " ".join(sys.argv), "seed": seed,
            "revision": git_revision(), "config": config.as_dict(), "parameters": parameter_count(model),
            "data": [str(d) for d in data], "triples_train_files": len(files), "heldout_episodes": len(held_eps),
            "steps": state["step"], "action_steps": state["action_step"], "images_seen": state["images"],
            "train_seconds": round(state["train_seconds"], 1), "device": str(dev), "interrupted": interrupted,
            "finished": state["step"] >= steps and not interrupted, "heldout_mse_per_pixel": mse,
            "batch_size": batch_size, "lr": lr}
    (out / "card.json").write_text(json.dumps(card, indent=2) + "\n")
    (out / "card.md").write_text("\n".join([f"# VAE card: {out.name}", "", f"- command: `{card['command']}`",
                                            f"- kind: {config.kind}, seed {seed}, revision {card['revision']}",
                                            f"- data: {', '.join(card['data'])}",
                                            f"- {card['parameters']} parameters, {card['steps']} steps "
                                            f"(+{card['action_steps']} action-VAE steps), {card['images_seen']} images, "
                                            f"{card['train_seconds']} s on {dev}",
                                            f"- held-out reconstruction MSE per pixel: {mse:.5f}",
                                            f"- finished: {card['finished']}"]) + "\n")
    return card


def train_args_problem(o) -> str | None:
    """What is wrong with train-vae's numeric options, or None."""
    import math

    if o.steps < 1 or o.action_steps < 1:
        return f"--steps and --action-steps must be >= 1, got {o.steps} and {o.action_steps}"
    if o.batch_size < 1 or o.checkpoint_every < 1:
        return f"--batch-size and --checkpoint-every must be >= 1, got {o.batch_size} and {o.checkpoint_every}"
    if not (math.isfinite(o.lr) and o.lr > 0):
        return f"--lr must be a finite number > 0, got {o.lr}"
    if not 0 <= o.heldout < 1:
        return f"--heldout must be a fraction in [0, 1), got {o.heldout}"
    return None


def main(args=None, prog="kuka-cell train-vae") -> int:
    from kuka_cell.apps.cli import DefaultsHelpFormatter

    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0],
                                formatter_class=DefaultsHelpFormatter)
    p.add_argument("data", nargs="+", type=Path, help="datasets: collect folders or from-bag npz files")
    p.add_argument("--out", type=Path, required=True, help="run directory")
    p.add_argument("--kind", choices=("vanilla", "action"), default="action")
    p.add_argument("--steps", type=int, default=2000, help="state-VAE optimiser steps")
    p.add_argument("--action-steps", type=int, default=1000, help="action-VAE optimiser steps (action kind)")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--heldout", type=float, default=0.1, help="fraction of episodes held out")
    p.add_argument("--checkpoint-every", type=int, default=500)
    p.add_argument("--latent-dim", type=int, default=256)
    p.add_argument("--channels", type=int, nargs="+", default=None, help="conv channels (default 8 16 32 64 128)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its model.pt")
    p.add_argument("--device", default="auto")
    p.add_argument("--no-progress", action="store_true")
    o = p.parse_args(args)
    overrides = {"latent_dim": o.latent_dim}
    if o.channels:
        overrides["channels"] = tuple(o.channels)
    problem = train_args_problem(o)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if not o.resume and (o.out / "model.pt").exists():
        print(f"error: {o.out} already holds a model; use --resume or another --out", file=sys.stderr)
        return 2
    from kuka_cell.base.outputs import output_dir_problem

    problem = output_dir_problem(o.out)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    from kuka_cell.perception.model import CheckpointError

    try:
        card = train_vae(o.data, o.out, o.kind, o.steps, o.action_steps, o.batch_size, o.lr, o.seed, o.heldout,
                         o.checkpoint_every, o.resume, o.device, not o.no_progress,
                         " ".join(["kuka-cell train-vae"] + list(sys.argv[2:] if args is None else args)), overrides)
    except (FileNotFoundError, ValueError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"train-vae: {'interrupted at' if card['interrupted'] else 'done,'} step {card['steps']}; held-out MSE "
          f"{card['heldout_mse_per_pixel']:.5f}; saved {o.out / 'model.pt'}")
    return 0
