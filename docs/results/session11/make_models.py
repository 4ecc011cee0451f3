"""Session 11: the tiny Reacher VAE and latent policy of test_visual_loop (its fixture), for demo_loop.sh.

    PYTHONPATH=/work/repro /work/main/.venv/bin/python make_models.py   # writes /tmp/rep/models
"""
import sys
from pathlib import Path

sys.path.insert(0, "/work/repro/test")
from conftest import save_tiny_reacher_vae  # noqa: E402
from rl_agent.config import TrainConfig  # noqa: E402
from rl_agent.train import train  # noqa: E402

out = Path("/tmp/rep/models")
out.mkdir(parents=True, exist_ok=True)
save_tiny_reacher_vae(out / "vae.pt")
tc = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(out / "vae.pt"), reward="state-similarity",
                 max_steps=5, total_steps=64, n_envs=1, n_steps=32, batch_size=32, n_epochs=1, eval_episodes=0)
train(tc, out / "policy", progress=False, subprocess_envs=False)
