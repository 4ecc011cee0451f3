"""Evaluating policies that see latents (Table 4.2): initial and final latent distance, and success in the state space.

For each initial distance (``reach_distance``: Kuka blocks, Reacher degrees of the bottom
joint) a policy runs ``episodes`` episodes to ``max_steps`` (cells with
``reach_terminate=false``, as in training: the episode's *last* state is what counts, as in
the thesis's "the final state is the last state of the trial"). Per episode:

- ``initial``: ||z_0 - z_goal|| at reset; ``final``: ||z_T - z_goal|| of the last observation
  (both under the VAE the policy was trained with, so the vanilla and action rows are each in
  their own latent space and compare only with themselves, as the thesis notes for Figure 4.6);
- ``success``: the last state within the task's state tolerance (Kuka: grasp point within
  ``reach_tolerance``, 0.025 m; Reacher: fingertip within ``reacher_success_tolerance``,
  0.02 m), which the thesis did not report;
- ``state_final`` / ``state_initial``: the state-space distances (Kuka metres, Reacher rad).

Mean ± SEM over episodes (Table 4.2 prints mean ± a spread it does not name; SEM fits its
magnitudes). Episode i uses the cell seed ``seed * 1_000_000 + i``.
"""
from __future__ import annotations

import math

import numpy as np

from kuka_sim.envs import CellEnv
from perception_vae.core import Encoder
from rl_agent.latent import policy_input, resolve_vae, vae_env_kwargs
from rl_agent.policy import Policy


def _sem(v) -> float:
    v = np.asarray(v, dtype=np.float64)
    return float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else float("nan")


def run_episodes(policy, distance: float, episodes: int, seed: int = 0, env_overrides: dict | None = None,
                 deterministic: bool = True) -> list[dict]:
    """Per-episode records of ``policy`` (a rl_agent.policy.Policy trained on latents) at one initial distance."""

    cfg = policy.card["config"]
    vae = resolve_vae(cfg["vae"])
    kwargs = vae_env_kwargs({**policy.env_kwargs, "reach_distance": float(distance), "reach_terminate": False,
                             **(env_overrides or {})}, vae)
    enc = Encoder(vae)
    goal_conditioned, goal_input = bool(cfg.get("goal_conditioned", False)), cfg.get("goal_input", "stack")
    env = CellEnv(**kwargs)
    out = []
    try:
        for i in range(episodes):
            obs, info = env.reset(seed=seed * 1_000_000 + i)
            zg = enc.encode(env.goal_observation())
            z = enc.encode(obs)
            d0 = float(np.linalg.norm(z.astype(np.float64) - zg))
            s0 = _state_distance(info)
            while True:
                x = policy_input(z, zg, goal_conditioned, goal_input)
                obs, _, term, trunc, info = env.step(policy.act(x, deterministic))
                z = enc.encode(obs)
                if term or trunc:
                    break
            out.append({"initial": d0, "final": float(np.linalg.norm(z.astype(np.float64) - zg)),
                        "success": bool(info["episode_metrics"]["success"]), "state_initial": s0,
                        "state_final": _state_distance(info), "steps": int(info["episode_metrics"]["trace"])})
    finally:
        env.close()
    return out


def _state_distance(info: dict) -> float:
    return float(info["angle_distance"] if "angle_distance" in info else info["distance"])


def summarise(name: str, distance: float, records: list[dict]) -> dict:
    def col(k):
        return np.array([r[k] for r in records], dtype=np.float64)

    row = {"policy": name, "distance": distance, "episodes": len(records)}
    for k in ("initial", "final", "state_initial", "state_final"):
        row[k], row[k + "_sem"] = float(col(k).mean()), _sem(col(k))
    row["success_rate"] = float(col("success").mean())
    row["final_over_initial"] = row["final"] / row["initial"] if row["initial"] > 0 else float("nan")
    return row


def evaluate_visual(run, distances, episodes: int = 50, seed: int = 0, name: str | None = None) -> list[dict]:

    policy = Policy(run)
    return [summarise(name or str(run), d, run_episodes(policy, d, episodes, seed)) for d in distances]


def markdown(rows: list[dict], thesis: dict | None = None, unit: str = "") -> str:
    """Table 4.2's layout with our columns beside the thesis's (where it reported the row)."""
    lines = ["| policy | initial distance | thesis initial | ours: initial latent | thesis final | ours: final latent "
             "| final / initial | success (state space) | state distance initial -> final |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        t = (thesis or {}).get((r["policy"], r["distance"]))
        lines.append(f"| {r['policy']} | {r['distance']:g}{unit} | {t[0] if t else '-'} | {r['initial']:.4f} ± "
                     f"{r['initial_sem']:.4f} | {t[1] if t else '-'} | {r['final']:.4f} ± {r['final_sem']:.4f} | "
                     f"{r['final_over_initial']:.3f} | {r['success_rate']:.3f} | {r['state_initial']:.3f} -> "
                     f"{r['state_final']:.3f} |")
    return "\n".join(lines)
