"""``kuka-cell select-policy``: the best checkpoint of a run by a deterministic evaluation on its training cell.

PPO's deterministic policy can swing from checkpoint to checkpoint while its stochastic
training success rises (measured: place 4 on 4 at 1.000 after 240k env steps of a run, 0.571 at
its end, 300k). The last save of a run need not be its best. This scores every checkpoint of a run
(``RUN/checkpoints/ckpt_<steps>_steps.zip``, and the final ``model.zip``) by the success rate of
``episodes`` deterministic episodes on the cell the run trained on, then by the shorter mean
trace, then by the earlier checkpoint, and keeps the best as a policy directory::

    RUN/best/model.zip          a copy of the chosen checkpoint
    RUN/best/normalization.npz  its observation statistics
    RUN/best/card.json, card.md the run's card, ``selected`` saying from which checkpoint, how chosen
    RUN/best/config.json        the run's settings
    RUN/selection.json          every checkpoint's score (a later call scores new checkpoints only)

so ``kuka-cell evaluate RUN/best`` and ``kuka-cell agent -p policy:=RUN/best`` use it as any run.

Selection episodes use cell seeds ``7_000_000 + i`` (``SELECT_SEED``), never the seeds of
``kuka-cell evaluate`` (default seed 0: cells 0 .. episodes-1), and only the training cell, so the
test rows (other tower heights, layouts) stay unseen by the choice. ``train-agent
--select-episodes N`` runs the same selection after each checkpoint while it trains.

    .venv/bin/kuka-cell select-policy RUN [--episodes 100] [--workers 0]
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np

from rl_agent.cards import write_card
from rl_agent.evaluate import run_episodes, summarise_row
from rl_agent.policy import Policy, read_card

SELECT_SEED = 7
"""Seed set of the selection's episodes: cells ``SELECT_SEED * 1_000_000 + i`` (evaluate's default is 0)."""
SELECTION_FILE = "selection.json"


def candidates(run: Path) -> list[tuple[int, Path]]:
    """(env steps, zip) of every checkpoint of ``run`` and its final model, by steps (the final model's steps from
    its card; it is left out while the run has no card, i.e. still trains)."""
    out = []
    for z in (run / "checkpoints").glob("ckpt_*_steps.zip"):
        m = re.fullmatch(r"ckpt_(\d+)_steps\.zip", z.name)
        if m:
            out.append((int(m.group(1)), z))
    card = run / "card.json"
    if (run / "model.zip").exists() and card.exists():
        steps = int(json.loads(card.read_text()).get("env_steps", -1))
        if steps >= 0 and all(s != steps for s, _ in out):  # the final save of a checkpoint's step: the same policy
            out.append((steps, run / "model.zip"))
    return sorted(out, key=lambda e: e[0])


def rank(entry: dict) -> tuple:
    """Higher is better: success rate, then the shorter trace, then the earlier checkpoint."""
    return entry["success_rate"], -entry["trace"], -entry["env_steps"]


def score(model_zip: Path, env_kwargs: dict, episodes: int, workers: int = 0) -> dict:

    metrics = run_episodes(model_zip, env_kwargs, episodes, seeds=(SELECT_SEED,), workers=workers)
    row = summarise_row("selection", metrics)
    return {"success_rate": row.success_rate, "trace": row.trace, "displacement": row.displacement}


def read_selection(run: Path) -> dict:
    path = run / SELECTION_FILE
    return json.loads(path.read_text()) if path.exists() else {}


def select(run: Path, episodes: int, workers: int = 0, log=print, write_best: bool = True) -> dict:
    """Score the checkpoints of ``run`` not scored before with this many episodes, write ``selection.json`` and
    (``write_best``, once the run has its card) ``RUN/best``. Returns the selection (``best``: the chosen entry)."""

    run = Path(run)
    card = read_card(run)
    env_kwargs = card.get("env_kwargs")
    if not env_kwargs:
        raise ValueError(f"{run} has no card.json or config.json saying which cell it trained on")
    if (card.get("config") or {}).get("obs") == "latent":
        raise ValueError("select-policy scores feature policies; a latent policy's evaluation needs its VAE "
                         "(kuka-cell evaluate --vae)")
    found = candidates(run)
    if not found:
        raise FileNotFoundError(f"nothing to select in {run}: no checkpoints/ckpt_*_steps.zip and no model.zip")
    sel = read_selection(run)
    if sel and (sel.get("episodes") != episodes or sel.get("env_kwargs") != env_kwargs):
        log(f"select-policy: {run / SELECTION_FILE} scored with other settings; scoring again")
        sel = {}
    scored = {e["checkpoint"]: e for e in sel.get("entries", [])}
    for steps, z in found:
        name = str(z.relative_to(run))
        if name in scored and scored[name]["env_steps"] == steps:
            continue
        entry = {"checkpoint": name, "env_steps": steps, **score(z, env_kwargs, episodes, workers)}
        scored[name] = entry
        log(f"select-policy: {name} ({steps} env steps): success {entry['success_rate']:.3f}, "
            f"trace {entry['trace']:.2f} over {episodes} episodes")
    entries = sorted(scored.values(), key=lambda e: e["env_steps"])
    best = max(entries, key=rank)
    sel = {"episodes": episodes, "seed": SELECT_SEED, "env_kwargs": env_kwargs, "entries": entries, "best": best}
    (run / SELECTION_FILE).write_text(json.dumps(sel, indent=2) + "\n")
    if write_best and (run / "card.json").exists():
        _write_best(run, best, sel)
    return sel


def _write_best(run: Path, best: dict, sel: dict) -> None:
    """RUN/best: the chosen checkpoint as a policy directory, written to a temporary folder and renamed."""


    src = run / best["checkpoint"]
    policy = Policy(src)  # its statistics: the checkpoint's own pickle, or the final normalization.npz
    tmp = run / "best.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    shutil.copyfile(src, tmp / "model.zip")
    if policy.norm is not None:
        np.savez(tmp / "normalization.npz", **policy.norm)
    if (run / "config.json").exists():  # the run's settings, as in any run directory
        shutil.copyfile(run / "config.json", tmp / "config.json")
    card = json.loads((run / "card.json").read_text())
    card.pop("evaluation", None)  # the final model's rows; this is another policy
    card["env_steps"] = best["env_steps"]
    card["selected"] = {"from": f"{run.name}/{best['checkpoint']}", "env_steps": best["env_steps"],
                        "episodes": sel["episodes"], "seed": sel["seed"], "success_rate": best["success_rate"],
                        "trace": best["trace"], "rule": "success rate, then shorter trace, then earlier checkpoint",
                        "candidates": len(sel["entries"])}
    card["note"] = (f"Chosen from {len(sel['entries'])} checkpoints of {run.name} by kuka-cell select-policy: "
                    f"success {best['success_rate']:.3f} over {sel['episodes']} deterministic episodes on the "
                    f"training cell (seeds {sel['seed']}_000_000+i).")
    final = run / "best"
    write_card(tmp, card, name=final.name)
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)


def main(args=None, prog="kuka-cell select-policy") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="a train-agent run directory")
    p.add_argument("--episodes", type=int, default=100, help="deterministic episodes per checkpoint (default: 100)")
    p.add_argument("--workers", type=int, default=0, help="worker processes (0: one per core)")
    o = p.parse_args(args)
    if o.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    if not o.run.is_dir():
        print(f"error: no run directory at {o.run}", file=sys.stderr)
        return 2
    try:
        sel = select(o.run, o.episodes, o.workers)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    b = sel["best"]
    where = o.run / "best" if (o.run / "best").exists() else o.run / SELECTION_FILE
    print(f"select-policy: best {b['checkpoint']} ({b['env_steps']} env steps): success {b['success_rate']:.3f}, "
          f"trace {b['trace']:.2f}; {where}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
