"""Results across training seeds (no rclpy): runs that differ only in their training seed form one experiment, and
each of its test rows is reported as the interquartile mean and the mean over the seeds, each with a 95%
stratified-bootstrap interval (rliable, Agarwal et al. 2021, the field's library for this), beside every seed's own
number. One seed is an anecdote; these rows are what a claim rests on.

The bootstrap resamples the seeds (one success rate per seed and row: a run's episodes are its measurement, the
seed is the unit of replication), with a fixed random state, so the same runs give the same intervals.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from kuka_sim.config import CellConfig
from rl_agent.config import TrainConfig, legacy_settings
from thesis_harness.thesis import reward_setting, thesis_row

REPS = 5000
"""Bootstrap resamples per interval."""
SEEDLESS = ("seed", "out", "resume")
"""Config fields that do not make two runs different experiments."""
METRICS = ("success_rate", "trace", "displacement")


def _defaults(cls) -> dict:
    return {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}


def experiment_key(card: dict) -> str:
    """What a run is, but for its training seed: its config and the cell it was trained on.

    A setting that a card lacks was added after that run was trained: the run had its declared default (a new
    setting defaults to what the cell did before it), so the default stands in for it and the run is still the
    same experiment as a newer one with that default; except where a setting's default changed
    (``legacy_settings``: a card without ``chi`` was a ``pose`` run). With lambda = 0, chi weighs nothing, so it does
    not tell two runs apart."""
    config = {**_defaults(TrainConfig), **legacy_settings(card.get("config", {}))}
    config = {k: v for k, v in config.items() if k not in SEEDLESS}
    env = card.get("env_kwargs")
    env = {**_defaults(CellConfig), **legacy_settings(env)} if env is not None else None
    if not config.get("lam"):
        config.pop("chi", None)
        if env is not None:
            env.pop("chi", None)
    return json.dumps({"algo": card.get("algo"), "config": config, "env_kwargs": env}, sort_keys=True, default=repr)


def group_by_experiment(results: list[dict], cards: dict[str, dict]) -> dict[str, list[dict]]:
    """Evaluation results (``rl_agent.evaluate.evaluate``'s, from several runs) by experiment, in order."""
    groups: dict[str, list[dict]] = {}
    for r in results:
        groups.setdefault(experiment_key(cards[r["policy"]]), []).append(r)
    return groups


def interval(values, seed: int = 0) -> dict:
    """IQM and mean of ``values`` (one per training seed) with their 95% stratified-bootstrap intervals."""
    from rliable import library as rly
    from rliable import metrics

    scores = np.asarray(values, dtype=np.float64).reshape(-1, 1)  # (seeds, one task)
    # a few seeds have few distinct resamples (3 seeds: 27 in order, against REPS draws): each is aggregated once;
    # the key is the resample's values in order, so every draw gets the very numbers it would get computed afresh
    seen: dict[bytes, np.ndarray] = {}

    def both(x):
        key = x.tobytes()
        if key not in seen:
            seen[key] = np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)])
        return seen[key]

    # rliable's StratifiedBootstrap draws its resamples from numpy's global generator (its random_state does not
    # reach them): seed that one for the call, and give the caller's state back
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        point, ci = rly.get_interval_estimates({"x": scores}, both, reps=REPS)
    finally:
        np.random.set_state(saved)
    (iqm, mean), ((iqm_lo, mean_lo), (iqm_hi, mean_hi)) = point["x"], ci["x"]
    return {"iqm": float(iqm), "iqm_ci": [float(iqm_lo), float(iqm_hi)], "mean": float(mean),
            "mean_ci": [float(mean_lo), float(mean_hi)]}


def model_kind(card: dict) -> str:
    """Which model of its run a policy is: ``final``, or ``selected at 260,000`` (env steps) for a checkpoint that
    ``kuka-cell select-policy`` chose (its card's ``selected``)."""
    chosen = card.get("selected")
    return f"selected at {chosen['env_steps']:,}" if chosen else "final"


def across_seeds(results: list[dict], cards: dict[str, dict]) -> list[dict]:
    """One row per experiment and test cell with at least two seeds: each metric's IQM and mean with intervals,
    and the seeds with their own values and models (:func:`model_kind`)."""
    out = []
    for runs in group_by_experiment(results, cards).values():
        by_test: dict[str, list[dict]] = {}
        for r in runs:
            by_test.setdefault(r["row"]["name"], []).append(r)
        for test, rows in by_test.items():
            seeds = [cards[r["policy"]].get("seed") for r in rows]
            if len(rows) < 2:
                continue
            entry = {"test": test, "label": rows[0]["label"], "lam": rows[0]["lam"],
                     "chi": rows[0].get("env_kwargs", {}).get("chi"), "seeds": seeds,
                     "episodes": [r["row"]["episodes"] for r in rows], "policies": [r["policy"] for r in rows],
                     "models": [model_kind(cards[r["policy"]]) for r in rows]}
            for m in METRICS:
                values = [r["row"][m] for r in rows]
                entry[m] = {"per_seed": values, **interval(values)}
            out.append(entry)
    return out


LATENT_METRICS = ("success_rate", "final", "final_over_initial")
"""Table 4.2's indicators that ``latent_across_seeds`` reports over seeds."""


def latent_across_seeds(rows: dict[str, list[dict]], cards: dict[str, dict]) -> list[dict]:
    """Table 4.2's rows over training seeds: ``rows`` maps each policy to its rl_agent.visual_eval rows (one
    per initial distance); per experiment with two or more seeds and distance, each of :data:`LATENT_METRICS` as
    IQM and mean with 95% stratified-bootstrap intervals, beside every seed's value."""
    groups: dict[str, list[str]] = {}
    for policy in rows:
        groups.setdefault(experiment_key(cards[policy]), []).append(policy)
    out = []
    for policies in groups.values():
        if len(policies) < 2:
            continue
        distances = [r["distance"] for r in rows[policies[0]]]
        for d in distances:
            per = [next(r for r in rows[p] if r["distance"] == d) for p in policies]
            entry = {"world": cards[policies[0]]["env_kwargs"].get("world", "kuka"), "distance": d,
                     "seeds": [cards[p].get("seed") for p in policies], "policies": policies,
                     "episodes": [r["episodes"] for r in per], "models": [model_kind(cards[p]) for p in policies]}
            for m in LATENT_METRICS:
                values = [r[m] for r in per]
                entry[m] = {"per_seed": values, **interval(values)}
            out.append(entry)
    return out


def latent_markdown(rows: list[dict]) -> str:
    """``latent_across_seeds``'s rows as a table, with which model of each run (final, or a selected checkpoint)."""
    lines = ["| world | initial distance | seeds | model | success (state space): IQM [95% CI] | mean [95% CI] | "
             "per seed | final latent: IQM [95% CI] | final / initial: IQM [95% CI] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = r["success_rate"]
        per = ", ".join(f"{v:.3f} (s{k})" for v, k in zip(s["per_seed"], r["seeds"]))
        lines.append(f"| {r['world']} | {r['distance']:g} | {len(r['seeds'])} | {_models(r)} | {_ci(s, 'iqm')} | "
                     f"{_ci(s, 'mean')} | {per} | {_ci(r['final'], 'iqm')} | {_ci(r['final_over_initial'], 'iqm')} |")
    return "\n".join(lines)


def markdown(rows: list[dict]) -> str:
    """The across-seeds rows as a table: which model of each run (final, or a selected checkpoint), IQM [95% CI],
    mean [95% CI], each seed's value, and the thesis's success rate for the row (one training run, 2000 trials; "-"
    where it has none)."""
    lines = ["| test | experiment | seeds | model | success rate: IQM [95% CI] | mean [95% CI] | per seed | thesis | "
             "execution trace: IQM [95% CI] | block displacement: IQM [95% CI] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s, t, d = r["success_rate"], r["trace"], r["displacement"]
        per = ", ".join(f"{v:.3f} (s{k})" for v, k in zip(s["per_seed"], r["seeds"]))
        thesis = (thesis_row(r["test"], r["label"], r["lam"]) or ["-"])[0]
        setting = f" ({reward_setting(r['lam'], r.get('chi'))})" if r["lam"] else ""
        lines.append(f"| {r['test']} | {r['label']}{setting} | {len(r['seeds'])} | {_models(r)} | {_ci(s, 'iqm')} | "
                     f"{_ci(s, 'mean')} | {per} | {thesis} | {_ci(t, 'iqm', 2)} | {_ci(d, 'iqm')} |")
    return "\n".join(lines)


def _models(row: dict) -> str:
    """``final`` where every seed's run is its final model, else each seed's (``s1 selected at 260,000``)."""
    models = row["models"]
    if set(models) == {"final"}:
        return "final"
    return ", ".join(f"s{k} {m}" for k, m in zip(row["seeds"], models))


def _ci(m: dict, which: str, digits: int = 3) -> str:
    lo, hi = m[f"{which}_ci"]
    return f"{m[which]:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def load_cards(paths) -> dict[str, dict]:
    """Each policy's card, by the path string evaluate's results name it with."""
    cards = {}
    for p in paths:
        run = Path(p) if Path(p).is_dir() else Path(p).parent
        cards[str(p)] = json.loads((run / "card.json").read_text())
    return cards
