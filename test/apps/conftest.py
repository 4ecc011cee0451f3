"""Fixtures of the application tests: tiny models trained by the project's own code."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def tiny_models(tmp_path_factory):
    """A tiny Reacher VAE (32x32) and a PPO policy trained on its latents for a few steps, by the project's code."""
    from helpers import save_tiny_reacher_vae

    from kuka_cell.agent.config import TrainConfig
    from kuka_cell.agent.train import train

    out = tmp_path_factory.mktemp("loop")
    save_tiny_reacher_vae(out / "vae.pt")
    tc = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(out / "vae.pt"), reward="state-similarity",
                     max_steps=5, total_steps=64, n_envs=1, n_steps=32, batch_size=32, n_epochs=1, eval_episodes=0)
    train(tc, out / "policy", progress=False, subprocess_envs=False)
    return out
