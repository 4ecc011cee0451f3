"""Behaviour digests: a short hash of what fixed seeds produce, to show that a change altered no behaviour.

    .venv/bin/python bench/digests.py OUT.json      # then compare two OUT.json files (before and after a change)

Covers both worlds, every task and layout in every observation space (observations, rewards, infos and image
bytes over seeded random actions, λ > 0 on Pick), both engines of both bundled VAEs (single, batched and per-camera
encodes), episodes of every bundled policy (the evaluation's own path, feature and latent policies alike) and a
lockstep episode through a sim_node process, checked equal to the in-process one.
"""
from __future__ import annotations

import hashlib
import json
import sys
import time

import numpy as np

from kuka_sim.envs import CellEnv
from perception_vae.bundled_models import BUNDLED_VAE as VAES
from perception_vae.core import Encoder
from rl_agent import evaluate as ev
from rl_agent import visual_eval as vev
from rl_agent.bundled_models import BUNDLED, BUNDLED_LATENT, MODELS
from rl_agent.policy import Policy
from rl_agent.ros.cells import launch_cells, stop_cells
from rl_agent.ros.graph_env import GraphEnv

CELLS = [("kuka", "pick", "tower"), ("kuka", "pick", "row"), ("kuka", "place", "absolute"),
         ("kuka", "place", "relative"), ("kuka", "reach", "free"), ("reacher", "reach", "free")]
SPACES = {"kuka": ("all", "none", "sens", "sens_no_gr", "images"), "reacher": ("none", "images")}


def h(*parts) -> str:
    d = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            d.update(str(p.dtype).encode() + str(p.shape).encode() + np.ascontiguousarray(p).tobytes())
        else:
            d.update(json.dumps(p, sort_keys=True, default=repr).encode())
    return d.hexdigest()[:16]


def plain(info: dict) -> dict:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in sorted(info.items())}


def cells(out: dict, steps: int = 8) -> list[np.ndarray]:
    stacks = {"kuka": [], "reacher": []}
    for world, task, layout in CELLS:
        for space in SPACES[world]:
            lam = 0.1 if task == "pick" else 0.0
            env = CellEnv(world=world, task=task, layout=layout, observation_space=space, lam=lam)
            rows = []
            for seed in (3, 11):
                rng = np.random.default_rng(seed)
                obs, info = env.reset(seed=seed)
                rows.append(h(obs, plain(info), h(env.goal_observation()) if task == "reach" else ""))
                for _ in range(steps):
                    obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
                    rows.append(h(obs, r, term, trunc, plain({k: v for k, v in info.items()})))
                    if space == "images":
                        stacks[world].append(obs)
                    if term or trunc:
                        break
            env.close()
            out[f"cell {world}/{task}/{layout}/{space}"] = h(rows)
    return stacks


def vaes(out: dict, stacks) -> None:
    for world, path in VAES.items():
        obs = np.stack(stacks[world][:12])
        for engine in ("onnxruntime", "torch"):
            enc = Encoder(path, engine=engine)
            one = [enc.encode(o) for o in obs]
            out[f"vae {world} {engine} encode"] = h(*one)
            out[f"vae {world} {engine} batch"] = h(enc.encode_batch(obs))
            if engine == "onnxruntime" and enc.cameras > 1:
                parts = [enc.combine([enc.part(i, o[:, :, 3 * i:3 * i + 3]) for i in range(enc.cameras)]) for o in obs]
                out[f"vae {world} parts"] = h(*parts)


def policies(out: dict) -> None:
    for name in sorted(set(BUNDLED.values())):
        path = MODELS / name
        card = json.loads((path / "card.json").read_text())
        metrics = ev.run_episodes(path, card["env_kwargs"], episodes=4, seeds=(5,), workers=1)
        out[f"policy {name}"] = h(metrics)
    for world, name in sorted(BUNDLED_LATENT.items()):
        recs = vev.run_episodes(Policy(MODELS / name), distance=2 if world == "kuka" else 60, episodes=3, seed=2)
        out[f"policy {name}"] = h(recs)


def graph(out: dict) -> None:
    kwargs = dict(world="kuka", task="pick", layout="tower", observation_space="sens", tower_height=3)
    names, procs = launch_cells(1, kwargs, prefix="/digest")
    try:
        env = GraphEnv(names[0], kwargs)
        inproc = CellEnv(**kwargs)
        rows, same = [], True
        for seed in (4, 9):
            rng = np.random.default_rng(seed)
            o, _ = env.reset(seed=seed)
            p, _ = inproc.reset(seed=seed)
            same &= bool(np.array_equal(o, p))
            rows.append(h(o))
            for _ in range(10):
                a = rng.uniform(-1, 1, 4)
                o, r, te, tr, _ = env.step(a)
                p, q, *_ = inproc.step(a)
                same &= bool(np.array_equal(o, p)) and r == q
                rows.append(h(o, r, te, tr))
                if te or tr:
                    break
        out["graph pick3 sens"] = h(rows)
        out["graph equals in-process"] = same
        env.close()
    finally:
        stop_cells(procs)


def main() -> int:
    out: dict = {}
    t0 = time.monotonic()
    stacks = cells(out)
    vaes(out, stacks)
    policies(out)
    graph(out)
    with open(sys.argv[1], "w") as f:
        json.dump(out, f, indent=1, sort_keys=True)
    print(f"\n{len(out)} digests in {time.monotonic() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
