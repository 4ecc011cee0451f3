"""Policies that ship with the package (``rl_agent/models/<name>/``, each with ``card.md``).

Each was produced by ``kuka-cell train-agent`` (the card holds the command, seed,
revision, training time and evaluation). ``bundled_policy(task, space)`` picks the one
for a task and feature space, so ``kuka-cell agent`` works with no parameters.
"""
from __future__ import annotations

from pathlib import Path

MODELS = Path(__file__).resolve().parent / "models"
BUNDLED = {
    ("pick", "sens"): "pick3-sens",
    ("pick", "none"): "pick3-none",
    ("place", "sens_no_gr"): "place4-rel-sens_no_gr",
    ("place", "none"): "place4-abs-none",
}
BUNDLED_LATENT = {"reacher": "reacher-reach-latent", "kuka": "kuka-reach-latent"}
"""The visual loop's policies (obs = the bundled action-regularised VAE's latent), by world."""


def bundled_policy(task: str, space: str, world: str = "kuka") -> Path | None:
    name = BUNDLED_LATENT.get(world) if space == "latent" else BUNDLED.get((task, space))
    if name is None:
        return None
    path = MODELS / name
    return path if (path / "model.zip").exists() else None
