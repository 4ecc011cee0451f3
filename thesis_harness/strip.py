"""Policy-execution strips and videos: one episode of a policy as its cameras see it, step by step (PNG strip,
animated GIF)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from rl_agent.envs import make_env
from rl_agent.policy import load_policy


def episode_frames(policy, env_kwargs: dict, seed: int = 0):
    """(frames, outcome): per step a dict camera -> RGB image, and the episode's status and metrics."""

    env = make_env({**env_kwargs, "image_size": 128})
    cell = env.unwrapped.cell
    try:
        obs, _ = env.reset(seed=seed)
        frames = [dict(cell.images())]
        while True:
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            frames.append(dict(cell.images()))
            if terminated or truncated:
                return frames, {"status": info["status"], **info["episode_metrics"]}
    finally:
        env.close()


def execution_strip(policy_path, out: Path, seed: int = 0, max_frames: int = 12, env_kwargs: dict | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    policy = load_policy(policy_path)
    kw = env_kwargs or policy.card["env_kwargs"]
    frames, outcome = episode_frames(policy, kw, seed)
    if len(frames) > max_frames:  # keep the first and last, evenly between
        idx = np.unique(np.linspace(0, len(frames) - 1, max_frames).round().astype(int))
        frames = [(i, frames[i]) for i in idx]
    else:
        frames = list(enumerate(frames))
    cams = list(frames[0][1])
    fig, axes = plt.subplots(len(cams), len(frames), figsize=(1.6 * len(frames), 1.7 * len(cams)), squeeze=False)
    for col, (step, imgs) in enumerate(frames):
        for row, cam in enumerate(cams):
            ax = axes[row][col]
            ax.imshow(imgs[cam])
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(f"step {step + 1}", fontsize=8)
            if col == 0:
                ax.set_ylabel(cam, fontsize=8)
    fig.suptitle(f"{Path(str(policy_path)).name}: {kw['task']} on {kw['layout']} {kw['tower_height']}, seed {seed}: "
                 f"{outcome['status']} in {outcome['trace']} steps, displacement {outcome['displacement']:.3f} m",
                 fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def episode_gif(policy_path, out: Path, seed: int = 0, env_kwargs: dict | None = None, fps: float = 5.0) -> tuple:
    """One episode of the policy as an animated GIF: per step the cameras side by side, ``fps`` steps a second
    (the last frame held a second). (path, the episode's outcome)."""
    policy = load_policy(policy_path)
    frames, outcome = episode_frames(policy, env_kwargs or policy.card["env_kwargs"], seed)
    images = [Image.fromarray(np.concatenate(list(f.values()), axis=1)) for f in frames]
    out.parent.mkdir(parents=True, exist_ok=True)
    gap = int(round(1000 / fps))
    images[0].save(out, save_all=True, append_images=images[1:], duration=[gap] * (len(images) - 1) + [1000], loop=0)
    return out, outcome
