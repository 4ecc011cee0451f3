"""A policy's episodes and the section 3.5 indicators: the evaluation core that training, checkpoint selection and
``kuka-cell evaluate`` (``thesis_harness.evaluate``) share.

Episodes run in parallel worker processes (one per core by default), each with its own
cell; episode i of seed s uses the cell seed ``s * 1_000_000 + i``, so a table is
reproducible. The policy acts deterministically (its mean action).

Indicators (Tables 3.2-3.5): success rate, mean policy execution trace (steps), mean
block displacement (metres, summed over the surrounding blocks) and the mean displacement
in successful runs. Each comes with its relative standard error, RSE = SEM / mean, in
percent (the thesis's "± x%"), where SEM is the standard error of the mean over episodes.
Beside each test, how its episodes ended (``breakdown``): outcome counts, the failure reasons
(the cell's own, numbers stripped) and, for Pick, success by the side of the goal block the
tower stands on.
"""
from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kuka_sim.config import ROW, TASK_RULES, CellConfig
from kuka_sim.kinematics import BASE_POS
from rl_agent import visual_eval
from rl_agent.budgets import VISUAL
from rl_agent.cards import write_card
from rl_agent.envs import make_env
from rl_agent.policy import load_policy
from rl_agent.workers import preload_workers

THESIS_GAP = CellConfig().tower_gap
"""The thesis's Pick tower gap (adjacent: 4 mm), which its tables' rows mean."""

_WORKER = {}


@dataclass
class Row:
    """One table row: a policy on one test cell."""

    name: str
    episodes: int
    success_rate: float
    success_rse: float
    trace: float
    trace_rse: float
    displacement: float
    displacement_rse: float
    displacement_success: float
    displacement_success_rse: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def rse(values: np.ndarray) -> float:
    """Relative standard error in percent (NaN for fewer than 2 values or a zero mean)."""
    values = np.asarray(values, dtype=np.float64)
    if values.size < 2 or values.mean() == 0:
        return float("nan")
    return float(values.std(ddof=1) / math.sqrt(values.size) / abs(values.mean()) * 100.0)


def summarise_row(name: str, metrics: list[dict]) -> Row:
    if not metrics:
        raise ValueError("no episodes to summarise")
    s = np.array([bool(m["success"]) for m in metrics], dtype=np.float64)
    t = np.array([m["trace"] for m in metrics], dtype=np.float64)
    d = np.array([m["displacement"] for m in metrics], dtype=np.float64)
    ds = d[s > 0]
    return Row(name, len(metrics), float(s.mean()), rse(s), float(t.mean()), rse(t), float(d.mean()), rse(d),
               float(ds.mean()) if ds.size else float("nan"), rse(ds))




def _init_worker(policy_path: str) -> None:
    import torch

    torch.set_num_threads(1)
    _WORKER["policy"] = load_policy(policy_path)


def _run_episodes(job) -> list[dict]:
    """Worker: episodes ``seeds`` of one test cell; the policy is loaded once per worker."""

    env_kwargs, seeds, all_max_blocks = job
    policy = _WORKER["policy"]
    env = make_env(env_kwargs, all_max_blocks)
    out = []
    try:
        for seed in seeds:
            obs, start = env.reset(seed=int(seed))
            closest = float(start.get("distance", np.nan))
            while True:
                obs, _, terminated, truncated, info = env.step(policy.act(obs))
                closest = min(closest, float(info.get("distance", np.nan)))
                if terminated or truncated:
                    out.append({**info["episode_metrics"], **_episode_context(env, start, closest)})
                    break
    finally:
        env.close()
    return out


def _episode_context(env, start: dict, closest: float) -> dict:
    """What an ended episode's record keeps beside its metrics, to tell failures apart: Pick the tower's sides;
    Place where the arm started (the held block's distance to X_goal after reset), how close the grasp point came
    to X_goal, and X_goal as the episode began (``start``: the reset's info; a toppled tower moves X_goal)."""
    cell = env.unwrapped.cell
    if getattr(getattr(cell, "task", None), "holds_goal_block", False):  # Place: the arm starts holding its block
        return {"start_distance": round(float(start["start_distance"]), 4), "closest": round(closest, 4),
                "goal": [round(float(v), 4) for v in start["goal"]]}
    sides = getattr(cell, "tower_sides", ())
    return {"tower_sides": " ".join(sides)} if sides else {}


def tally(metrics: list[dict], group) -> dict:
    """Successes and episodes per group, sorted by group: ``group(m)`` names an episode's group (None: left out)."""
    counts: dict[str, list[int]] = {}
    for m in metrics:
        if (key := group(m)) is not None:
            c = counts.setdefault(key, [0, 0])
            c[0] += bool(m["success"])
            c[1] += 1
    return {k: {"successes": v[0], "episodes": v[1]} for k, v in sorted(counts.items())}


def tally_text(counts: dict) -> str:
    """A :func:`tally` as ``group successes/episodes, ...``."""
    return ", ".join(f"{k} {v['successes']}/{v['episodes']}" for k, v in counts.items())


def place_starts(metrics: list[dict], radius: float, within: float = 0.01) -> dict:
    """Place ``relative``: successes and episodes by where the start was against the sphere of ``radius``
    (``on the sphere`` within ``within`` m of it, ``nearer``, ``farther``), and the timed-out episodes' closest
    approach to X_goal (metres: min, median, max)."""
    def start(m: dict) -> str | None:
        if "start_distance" not in m:
            return None
        off = m["start_distance"] - radius
        return "on the sphere" if abs(off) <= within else ("nearer" if off < 0 else "farther")

    timeouts = [m["closest"] for m in metrics if m.get("outcome") == "truncated" and "closest" in m]
    out = {"by_start": tally(metrics, start), "by_reach": goal_reach(metrics)}
    if timeouts:
        out["timeouts_closest_m"] = [round(float(np.min(timeouts)), 4), round(float(np.median(timeouts)), 4),
                                     round(float(np.max(timeouts)), 4)]
    return out


def goal_reach(metrics: list[dict], width: float = 0.1) -> dict:
    """Successes and episodes by X_goal's horizontal distance from the arm's base, in bins of ``width`` metres
    (``"0.6-0.7"``): how far the arm must stretch."""
    def reach(m: dict) -> str | None:
        if "goal" not in m:
            return None
        lo = math.floor(float(np.hypot(m["goal"][0] - BASE_POS[0], m["goal"][1] - BASE_POS[1])) / width + 1e-9) * width
        return f"{lo:.1f}-{lo + width:.1f}"

    return tally(metrics, reach)


def run_episodes(policy_path, env_kwargs: dict, episodes: int, seeds=(0,), workers: int = 0) -> list[dict]:
    """Per-episode metrics of the policy at ``policy_path`` on cells made with ``env_kwargs``."""

    probe = load_policy(policy_path)
    max_blocks = int(probe.card.get("config", {}).get("all_max_blocks", 19))
    all_seeds = [s * 1_000_000 + i for s in seeds for i in range(episodes)]
    workers = workers or max(1, os.cpu_count() or 1)
    chunks = [all_seeds[k::workers] for k in range(workers) if all_seeds[k::workers]]
    jobs = [(env_kwargs, c, max_blocks) for c in chunks]
    if len(jobs) == 1:
        _WORKER["policy"] = probe
        return _run_episodes(jobs[0])
    preload_workers()
    ctx = mp.get_context("forkserver")
    with ctx.Pool(len(jobs), initializer=_init_worker, initargs=(str(policy_path),)) as pool:
        parts = pool.map(_run_episodes, jobs)
    return [m for part in parts for m in part]


NUMBER = re.compile(r"-?\d+(?:\.\d+)?")


def reason_kind(reason: str) -> str:
    """A cell's end reason without its measured numbers, so that reasons can be counted
    ("goal block pushed 0.062 m from its start" -> "goal block pushed # m from its start")."""
    return NUMBER.sub("#", reason).strip() or "(no reason given)"


def reason_summary(reasons: list[str]) -> str:
    """Reasons of one kind as one text with their numbers: a number that differs between them becomes its range
    ("goal block pushed 0.031..0.112 m from its start"), one they share stays ("max_steps=50 reached")."""
    numbers = [[float(x) for x in NUMBER.findall(r)] for r in reasons]
    parts = NUMBER.split(reasons[0])
    out = [parts[0]]
    for k, rest in enumerate(parts[1:]):
        col = [n[k] for n in numbers]
        lo, hi = min(col), max(col)
        out.append(f"{lo:g}" if lo == hi else f"{lo:g}..{hi:g}")
        out.append(rest)
    return "".join(out).strip() or "(no reason given)"


def breakdown(metrics: list[dict], env_kwargs: dict | None = None) -> dict:
    """What ended the episodes of one test: outcome counts, failure reasons (numbers stripped),
    for Pick the success rate by the side of the goal block the tower stands on, and for Place ``relative``
    by where the start was (:func:`place_starts`)."""
    outcomes = Counter(m.get("outcome", "success" if m["success"] else "unknown") for m in metrics)
    by_kind: dict[str, list[str]] = {}
    for m in metrics:
        if not m["success"]:
            by_kind.setdefault(reason_kind(m.get("reason", "")), []).append(m.get("reason", ""))
    reasons = Counter({reason_summary(rs) if rs[0] else "(no reason given)": len(rs) for rs in by_kind.values()})
    out = {"outcomes": dict(sorted(outcomes.items())), "failure_reasons": dict(reasons.most_common()),
           "success_by_tower_side": tally(metrics, lambda m: m.get("tower_sides"))}
    kw = env_kwargs or {}
    if kw.get("layout") == "relative":  # Place's start above the goal
        out["place_starts"] = place_starts(metrics, float(kw.get("relative_radius", CellConfig().relative_radius)))
    return out


def breakdown_lines(results: list[dict]) -> str:
    """One markdown bullet per test: how its episodes ended (beneath the table)."""
    lines = []
    for r in results:
        b = r.get("breakdown")
        if not b:
            continue
        text = ", ".join(f"{n} {k}" for k, n in b["outcomes"].items())
        if b["failure_reasons"]:
            text += "; not successful: " + ", ".join(f"{n}x {k}" for k, n in b["failure_reasons"].items())
        if b["success_by_tower_side"]:
            text += "; success by tower side: " + tally_text(b["success_by_tower_side"])
        if starts := b.get("place_starts"):
            text += ("; success by start (the held block's distance to X_goal against the sphere): "
                     + tally_text(starts["by_start"]))
            text += "; by X_goal's distance from the arm's base (m): " + tally_text(starts["by_reach"])
            if "timeouts_closest_m" in starts:
                lo, mid, hi = starts["timeouts_closest_m"]
                text += f"; timed out with the grasp point at best {lo:g}..{hi:g} m from X_goal (median {mid:g})"
        lines.append(f"- {r['row']['name']} ({r['label']}, λ={r['lam']:g}): {text}")
    return "\n".join(lines)


def shared_failures(results: list[dict]) -> str:
    """For each test that two or more policies ran on the same seeds: how many of its episodes every one of them
    failed, and how those ended (outcome counts of the first policy). A failure that a scripted baseline
    shares points at the cell (an unreachable goal, a start out of reach), not at the learned policy."""
    by_test: dict[str, list[dict]] = {}
    for r in results:
        by_test.setdefault(r["row"]["name"], []).append(r)
    lines = []
    for test, rs in by_test.items():
        seeds = [{m["seed"]: m for m in r["episodes"]} for r in rs]
        if len(rs) < 2 or any(set(s) != set(seeds[0]) for s in seeds):
            continue
        failed = [k for k in seeds[0] if not any(s[k]["success"] for s in seeds)]
        ends = Counter(seeds[0][k].get("outcome", "unknown") for k in failed)
        text = ", ".join(f"{n} {k}" for k, n in sorted(ends.items()))
        lines.append(f"- {test} ({'; '.join(r['label'] for r in rs)}): {len(failed)} of {len(seeds[0])}"
                     + (f" ({text})" if text else ""))
    return "\n".join(lines)


def gap_suffix(env_kwargs: dict) -> str:
    """`` (gap 3 cm)`` for a Pick cell whose tower is not the thesis's adjacent one (CellConfig.tower_gap), else ``""``."""
    gap = env_kwargs.get("tower_gap", THESIS_GAP)
    task = env_kwargs.get("task", CellConfig.task)
    return "" if not TASK_RULES[task].tower_gap or gap == THESIS_GAP else f" (gap {100 * gap:g} cm)"


def test_cells(card: dict, heights: list[int] | None, layouts: list[str] | None,
               tower_gap: float | None = None) -> list[tuple[str, dict]]:
    """(row name, env kwargs) for each test: the training cell with other heights/layouts (and, for Pick, another
    ``tower_gap``; a gap other than the thesis's is named in the row)."""
    base = dict(card["env_kwargs"])
    task, train_h = base["task"], base["tower_height"]
    if tower_gap is not None and TASK_RULES[task].tower_gap:
        base["tower_gap"] = float(tower_gap)
    heights = heights or [train_h]
    layouts = layouts or [base["layout"]]
    cells = []
    for layout in layouts:
        for h in heights:
            kw = {**base, "tower_height": h, "layout": layout}
            cells.append((cell_name(task, train_h, base["layout"], layout, h) + gap_suffix(kw), kw))
    return cells


def cell_name(task: str, trained_height: int, trained_layout: str, layout: str, h: int) -> str:
    """A test row's name. On the training layout, by its height (``pick 3 on 4``). On another layout
    (``place 4 on relative``, ``place 4 on relative of 8``), except Pick's row: ``pick 3 on row`` is the thesis's
    row (section 3.5: the goal block with one block on each opposite side, ``tower_height`` 1), and a row of
    towers is named so (``pick 3 on row of towers of 4``)."""
    if layout == trained_layout:
        return f"{task} {trained_height} on {h}"
    if layout == ROW:
        return f"{task} {trained_height} on row" + ("" if h == 1 else f" of towers of {h}")
    return f"{task} {trained_height} on {layout}" + ("" if h == trained_height else f" of {h}")


def policy_label(card: dict) -> str:
    """The thesis's experiment name of a policy: e.g. ``sens, relative, no gr``."""
    kw = card["env_kwargs"]
    if card.get("algo") == "scripted":
        return "scripted baseline"
    space = {"all": "all in obs", "none": "none in obs", "sens": "sens", "sens_no_gr": "sens"}[kw["observation_space"]]
    parts = [space]
    if TASK_RULES[kw["task"]].policy_per_layout:
        parts.append(kw["layout"])
    if kw["observation_space"] == "sens_no_gr":
        parts.append("no gr")
    if card.get("algo", "ppo") != "ppo":  # the thesis's rows are PPO's (Figure 3.5 set DDPG aside)
        parts.append(card["algo"].upper())
    return ", ".join(parts)


def evaluate(policy_path, episodes: int, seeds=(0,), heights=None, layouts=None, workers: int = 0,
             keep_episodes: bool = False, tower_gap: float | None = None) -> list[dict]:
    """One result per test cell: the table row, how its episodes ended (``breakdown``), and with
    ``keep_episodes`` every episode's record (``episodes``: metrics, seed, outcome, reason). ``tower_gap``: test
    Pick on cells with this gap instead of the trained one."""
    card = load_policy(policy_path).card
    if not card.get("env_kwargs"):
        raise ValueError(f"{policy_path} has no card.json with env_kwargs; cannot tell which cell it was trained on")
    results = []
    for name, kw in test_cells(card, heights, layouts, tower_gap):
        metrics = run_episodes(policy_path, kw, episodes, seeds, workers)
        row = summarise_row(name, metrics)
        results.append({"row": row.as_dict(), "label": policy_label(card), "lam": kw.get("lam", 0.0),
                        "env_kwargs": kw, "policy": str(policy_path), "breakdown": breakdown(metrics, kw)}
                       | ({"episodes": metrics} if keep_episodes else {}))
    return results


def store_evaluation(run: Path, evaluation: dict) -> None:
    """The run's card with ``evaluation`` (its rows and the command that made them) in place of the one it had."""
    card = json.loads((run / "card.json").read_text())
    card["evaluation"] = evaluation
    write_card(run, card)


def store_in_card(run: Path, results: list[dict], command: str) -> None:
    """Write evaluation rows (and the command that made them) into the run's card."""
    store_evaluation(run, {"command": command, "rows": [r["row"] for r in results]})


def evaluate_into_card(run: Path, episodes: int) -> None:
    """The card's evaluation at the end of training: a feature policy on its test cells; a latent policy at Table
    4.2's initial distances of its world (what ``kuka-cell evaluate`` does with each)."""
    command = f"kuka-cell evaluate {run} --episodes {episodes}"
    card = json.loads((run / "card.json").read_text())
    if card.get("config", {}).get("obs") != "latent":
        return store_in_card(run, evaluate(run, episodes), command)
    world = card["env_kwargs"].get("world", "kuka")
    store_evaluation(run, {"table": "4.2", "command": command,
                           "rows": visual_eval.evaluate_visual(run, VISUAL["worlds"][world], episodes, name=str(run))})


