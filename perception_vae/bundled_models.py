"""VAEs that ship with the package (``perception_vae/models/<name>/``, each with ``card.md``): the
action-regularised VAE of each world, made by ``kuka-cell train-vae`` and ``export-vae``."""
from __future__ import annotations

from pathlib import Path

MODELS = Path(__file__).resolve().parent / "models"
BUNDLED_VAE = {"kuka": MODELS / "kuka-action" / "model.pt", "reacher": MODELS / "reacher-action" / "model.pt"}
"""The bundled VAE checkpoint of each world."""
