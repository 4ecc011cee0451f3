"""``kuka-cell eval-vae CHECKPOINT [CHECKPOINT ...]``: held-out error, latent-structure metrics, Figures 4.4 and 4.5.

For each checkpoint (its world follows from its channels: 6 Kuka, 3 Reacher) this runs
fresh held-out trajectories in the simulator (seeded, exploration as in ``collect``), with
the ground-truth state of every observation (Kuka: grasp point, gripper yaw as (cos, sin)
and every block's position; Reacher: (cos, sin) of both joints), and reports

- the reconstruction error (mean squared error per pixel in [0, 1]);
- the latent-structure metrics of ``perception_vae.metrics`` (triplet order, triangle
  violation rate, Spearman correlation, action alignment); for Kuka also against the arm's
  state alone (grasp point and yaw), since the full state is dominated by block positions
  that differ between episodes and that 128x128 pictures barely show;

and writes PNGs: ``reconstructions.png`` (Figure 4.4: originals, then each checkpoint's
reconstruction) and ``tsne.png`` (Figure 4.5: from one start state every signed unit action
applied 5 times in succession, the latents reduced to 2-D with scikit-learn's t-SNE,
coloured by action; one panel per checkpoint). ``metrics.json`` and ``metrics.md`` hold the
numbers.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from cell_base.outputs import output_dir_problem
from kuka_sim.config import GRASP_POINTS, WORLD_RULES, CellConfig
from kuka_sim.envs import CellEnv
from perception_vae.data import episode_kwargs, exploration_action, unit_actions
from perception_vae.metrics import all_metrics


def trajectories(world: str, episodes: int, steps: int, seed: int, image_size: int, grasp_point: str | None = None):
    """obs (N,H,W,C) uint8, states (N,k), and per transition: index pairs (M,2) and actions (M,A)."""

    rng = np.random.default_rng(seed)
    obs, states, pairs, actions = [], [], [], []
    for _ in range(episodes):
        kw = episode_kwargs(world, rng, image_size, grasp_point)
        env = CellEnv(**kw, max_steps=steps + 1)
        o, _ = env.reset(seed=int(rng.integers(0, 2**62)))
        obs.append(o)
        states.append(state_of(env))
        for _ in range(steps):
            a = exploration_action(rng, env.action_space.shape[0], "mix", 0.5)
            o, _, term, trunc, _ = env.step(a)
            obs.append(o)
            states.append(state_of(env))
            pairs.append((len(obs) - 2, len(obs) - 1))
            actions.append(a * env.action_scale)
            if term or trunc:
                break
        env.close()
    return np.stack(obs), _pad(states), np.asarray(pairs), np.asarray(actions, np.float64)


def _pad(states):
    width = max(len(s) for s in states)
    return np.stack([np.pad(s, (0, width - len(s))) for s in states])


def state_of(env) -> np.ndarray:
    return env.unwrapped.cell.state_vector()


def unit_sequences(world: str, seed: int, image_size: int, repeats: int = 5, scale: float = 0.5,
                   grasp_point: str | None = None):
    """Observations: the start state, then for each signed unit action its ``repeats`` successive steps."""

    kw = episode_kwargs(world, np.random.default_rng(seed), image_size, grasp_point)
    env = CellEnv(**kw, max_steps=repeats + 2)
    o, _ = env.reset(seed=seed)
    out, labels = [o], [-1]
    for k, u in enumerate(unit_actions(env.action_space.shape[0])):
        env.reset(seed=seed)
        for _ in range(repeats):
            o, _, term, trunc, _ = env.step(u * scale)
            out.append(o)
            labels.append(k)
            if term or trunc:
                break
    env.close()
    return np.stack(out), np.asarray(labels)


def encode_all(model, obs: np.ndarray, batch: int = 64) -> np.ndarray:
    import torch

    with torch.no_grad():
        return np.concatenate([model.encode(torch.from_numpy(obs[i:i + batch]))[0].numpy()
                               for i in range(0, len(obs), batch)])


def recon_error(model, obs: np.ndarray) -> float:
    import torch

    from perception_vae.model import StateVAE
    with torch.no_grad():
        err = 0.0
        for i in range(0, len(obs), 64):
            x = torch.from_numpy(obs[i:i + 64])
            err += ((model.decode(model.encode(x)[0]) - StateVAE.to_input(x)) ** 2).mean().item() * len(x)
    return err / len(obs)


def main(args=None, prog="kuka-cell eval-vae") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+", type=Path)
    p.add_argument("--out", type=Path, required=True, help="folder for metrics.json/md and the PNGs")
    p.add_argument("--episodes", type=int, default=20, help="held-out episodes")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--seed", type=int, default=12345, help="held-out seed (use one collect never used)")

    p.add_argument("--grasp-point", choices=GRASP_POINTS, default=CellConfig.grasp_point,
                   help="Kuka: the held-out cells' X_grip (as the VAE's data was collected; the bundled one: fingers)")
    o = p.parse_args(args)
    if o.episodes < 1 or o.steps < 1 or o.seed < 0:
        print(f"error: --episodes and --steps must be >= 1 and --seed >= 0, got {o.episodes}, {o.steps} and {o.seed}",
              file=sys.stderr)
        return 2
    from perception_vae.model import CheckpointError, load_checkpoint
    try:
        models = [(c, *load_checkpoint(c)[:1]) for c in o.checkpoints]
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if problem := output_dir_problem(o.out):
        print(f"error: {problem}", file=sys.stderr)
        return 2
    results, recon_rows, tsne_panels = [], [], []
    data_cache = {}
    for path, model in models:
        c = model.config
        world = "kuka" if c.in_channels == 6 else "reacher"
        key = (world, c.image_size)
        if key not in data_cache:
            data_cache[key] = (trajectories(world, o.episodes, o.steps, o.seed, c.image_size, o.grasp_point),
                               unit_sequences(world, o.seed, c.image_size, grasp_point=o.grasp_point))
        (obs, states, pairs, actions), (seq_obs, seq_labels) = data_cache[key]

        z = encode_all(model, obs)
        m = all_metrics(z, states, z[pairs[:, 1]] - z[pairs[:, 0]], actions, seed=o.seed)
        if WORLD_RULES[world].grasp_point:  # the arm alone (grasp point and yaw): what a reach goal is about
            g = all_metrics(z, states[:, :5], seed=o.seed)
            m.update({f"gripper_{k}": v for k, v in g.items()})
        m.update({"checkpoint": str(path), "kind": c.kind, "world": world, "observations": int(len(obs)),
                  "recon_mse_per_pixel": recon_error(model, obs)})
        results.append(m)
        recon_rows.append((path, model, obs[:: max(1, len(obs) // 6)][:6]))
        tsne_panels.append((path, c.kind, encode_all(model, seq_obs), seq_labels))
    _figure_recon(recon_rows, o.out / "reconstructions.png")
    _figure_tsne(tsne_panels, o.out / "tsne.png", o.seed)
    (o.out / "metrics.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = ["| checkpoint | world | kind | recon MSE/pixel | triplet order | triangle violations | Spearman | "
             "action alignment | gripper only: triplet order / triangle violations / Spearman |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {Path(r['checkpoint']).parent.name}/{Path(r['checkpoint']).name} | {r['world']} | {r['kind']} | "
                     f"{r['recon_mse_per_pixel']:.5f} | {r['triplet_order']:.3f} | "
                     f"{r['triangle_violation_rate']:.3f} (of {r['triangle_triplets']}) | {r['spearman']:.3f} | "
                     f"{r.get('action_alignment', float('nan')):.3f} | " +
                     (f"{r['gripper_triplet_order']:.3f} / {r['gripper_triangle_violation_rate']:.3f} / "
                      f"{r['gripper_spearman']:.3f} |" if "gripper_spearman" in r else "- |"))
    (o.out / "metrics.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"eval-vae: wrote {o.out}/metrics.json, metrics.md, reconstructions.png, tsne.png")
    return 0


def _figure_recon(rows, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    originals = rows[0][2]
    n = len(originals)
    fig, axes = plt.subplots(1 + len(rows), n, figsize=(2.2 * n, 1.2 * (1 + len(rows))), squeeze=False)

    def show(ax, img):
        ax.imshow(np.concatenate([img[:, :, 3 * k:3 * k + 3] for k in range(img.shape[2] // 3)], axis=1))
        ax.set_xticks([])
        ax.set_yticks([])

    for j in range(n):
        show(axes[0][j], originals[j])
    axes[0][0].set_ylabel("original", fontsize=7)
    for i, (path, model, _) in enumerate(rows, start=1):
        with torch.no_grad():
            rec = model.decode(model.encode(torch.from_numpy(originals))[0]).permute(0, 2, 3, 1).numpy()
        for j in range(n):
            show(axes[i][j], (rec[j] * 255).round().astype(np.uint8))
        axes[i][0].set_ylabel(f"{model.config.kind}\n{Path(path).parent.name}", fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def _figure_tsne(panels, out: Path, seed: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.manifold import TSNE

    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 4), squeeze=False)
    for ax, (path, kind, z, labels) in zip(axes[0], panels):
        emb = TSNE(n_components=2, perplexity=min(5.0, len(z) - 1), random_state=seed, init="pca").fit_transform(z)
        for k in sorted(set(labels.tolist())):
            sel = labels == k
            ax.plot(emb[sel, 0], emb[sel, 1], "o-" if k >= 0 else "*", ms=5 if k >= 0 else 14,
                    label="start" if k < 0 else f"{'+' if k % 2 == 0 else '-'}a{k // 2}")
        ax.set_title(f"{kind}: {Path(path).parent.name}\n(+a_k / -a_k: the unit action along action component k, "
                     "repeated from the start; Kuka dx, dy, dz, dyaw; Reacher the two joints)", fontsize=8)
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
