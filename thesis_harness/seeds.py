"""Results across training seeds (no rclpy): runs that differ only in their training seed form one experiment, and
each of its test rows is reported over the seeds, beside every seed's own number. One seed is an anecdote; these rows
are what a claim rests on.

The seed is the unit of replication (a run's episodes are its measurement, so each seed's value already carries its
own sampling error). Over n seeds a row gives:

- the **mean with a 95% Student-t interval**, mean +- t(0.975, n-1) s / sqrt(n), clipped to what the metric can
  take (a success rate lies in [0, 1]): the interval a claim rests on;
- the **range** of the seeds, [min, max], named so: at n = 3 it covers the true mean only about 75% of the time
  (``test/thesis_harness/test_seeds.py`` measures both by simulation);
- from :data:`IQM_MIN_SEEDS` seeds up, the **IQM** (interquartile mean) with a 95% stratified-bootstrap interval
  (rliable, Agarwal et al. 2021); below that the 25% trim removes nothing and the IQM is the mean.

Beside the thesis's figure (one training run, 2000 trials, mean +- relative standard error), a row is called above
or below the thesis only where its t-interval clears the thesis's own 95% interval (mean +- 1.96 standard errors);
else the two overlap (:func:`against_thesis`).
"""
from __future__ import annotations

import dataclasses
import json
import re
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


IQM_MIN_SEEDS = 5
"""Seeds from which a row also reports the IQM (below 5 it trims nothing, and equals the mean)."""
BOUNDS = {"success_rate": (0.0, 1.0), "trace": (0.0, np.inf), "displacement": (0.0, np.inf), "final": (0.0, np.inf),
          "final_over_initial": (0.0, np.inf)}
"""What a metric can take, where its t-interval is clipped (a rate lies in [0, 1]; steps and distances are >= 0)."""


def t_interval(values, bounds: tuple[float, float] | None = None) -> tuple[float, float]:
    """The 95% Student-t interval of the mean of ``values`` (one per seed, at least two), clipped to ``bounds``."""
    from scipy import stats

    x = np.asarray(values, dtype=np.float64)
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x))
    lo, hi = x.mean() - half, x.mean() + half
    if bounds is not None:
        lo, hi = max(lo, bounds[0]), min(hi, bounds[1])
    return float(lo), float(hi)


def interval(values, seed: int = 0, bounds: tuple[float, float] | None = None) -> dict:
    """The mean of ``values`` (one per training seed) with its 95% t-interval, the seeds' range, and from
    IQM_MIN_SEEDS seeds up the IQM with its 95% stratified-bootstrap interval."""
    x = np.asarray(values, dtype=np.float64)
    out = {"n": len(x), "mean": float(x.mean()), "mean_ci": list(t_interval(x, bounds)),
           "range": [float(x.min()), float(x.max())]}
    if len(x) >= IQM_MIN_SEEDS:
        out["iqm"], out["iqm_ci"] = _iqm_bootstrap(x, seed)
    return out


def _iqm_bootstrap(x: np.ndarray, seed: int) -> tuple[float, list[float]]:
    """rliable's IQM of ``x`` and its 95% stratified-bootstrap interval (one task), reproducibly."""
    from rliable import library as rly
    from rliable import metrics

    # rliable's StratifiedBootstrap draws its resamples from numpy's global generator (its random_state does not
    # reach them): seed that one for the call, and give the caller's state back
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        point, ci = rly.get_interval_estimates({"x": x.reshape(-1, 1)}, lambda s: np.array([metrics.aggregate_iqm(s)]),
                                               reps=REPS)
    finally:
        np.random.set_state(saved)
    return float(point["x"][0]), [float(ci["x"][0][0]), float(ci["x"][1][0])]


def refreshed(row: dict, metrics=METRICS) -> dict:
    """A kept across-seeds row with each metric's statistics computed again from its per-seed values (a page
    regenerated from an output that an older interval method wrote shows today's)."""
    row = dict(row)
    for m in metrics:
        if m in row:
            row[m] = {"per_seed": row[m]["per_seed"], **interval(row[m]["per_seed"], bounds=BOUNDS.get(m))}
    return row


def thesis_interval(cell: str) -> tuple[float, float]:
    """The thesis's 95% interval of a ``"mean ± RSE%"`` cell: mean +- 1.96 standard errors."""
    mean, rse = cell.replace("%", "").split("±")
    m = float(mean)
    half = 1.96 * m * float(rse) / 100.0
    return m - half, m + half


def against_thesis(ours: tuple[float, float], cell: str | None) -> str:
    """``above`` / ``below`` where our interval clears the thesis's 95% interval, ``overlaps`` where not, ``-``
    where the thesis has no figure."""
    if not cell or "±" not in cell:
        return "-"
    lo, hi = thesis_interval(cell)
    return "above" if ours[0] > hi else "below" if ours[1] < lo else "overlaps"


def model_kind(card: dict) -> str:
    """Which model of its run a policy is: ``final``, or ``selected at 260,000`` (env steps) for a checkpoint that
    ``kuka-cell select-policy`` chose (its card's ``selected``)."""
    chosen = card.get("selected")
    return f"selected at {chosen['env_steps']:,}" if chosen else "final"


def across_seeds(results: list[dict], cards: dict[str, dict]) -> list[dict]:
    """One row per experiment and test cell with at least two seeds (:func:`seed_row`): each metric's statistics
    over the seeds, and the seeds with their own values and models (:func:`model_kind`)."""
    out = []
    for runs in group_by_experiment(results, cards).values():
        by_test: dict[str, list[dict]] = {}
        for r in runs:
            by_test.setdefault(r["row"]["name"], []).append(r)
        for test, rows in by_test.items():
            seeds = [cards[r["policy"]].get("seed") for r in rows]
            if len(rows) < 2:
                continue
            out.append(seed_row(test, rows, seeds, [model_kind(cards[r["policy"]]) for r in rows]))
    return out


def seed_row(test: str, rows: list[dict], seeds: list, models: list[str]) -> dict:
    """One test cell over training seeds: ``rows`` are its evaluation results, one per seed (``seeds``, and which
    model of each run, ``models``); each metric's per-seed values with their :func:`interval` statistics."""
    entry = {"test": test, "label": rows[0]["label"], "lam": rows[0]["lam"],
             "chi": rows[0].get("env_kwargs", {}).get("chi"), "seeds": seeds,
             "episodes": [r["row"]["episodes"] for r in rows], "policies": [r["policy"] for r in rows],
             "models": models}
    for m in METRICS:
        values = [r["row"][m] for r in rows]
        entry[m] = {"per_seed": values, **interval(values, bounds=BOUNDS.get(m))}
    return entry


LATENT_METRICS = ("success_rate", "final", "final_over_initial")
"""Table 4.2's indicators that ``latent_across_seeds`` reports over seeds."""


def latent_across_seeds(rows: dict[str, list[dict]], cards: dict[str, dict]) -> list[dict]:
    """Table 4.2's rows over training seeds: ``rows`` maps each policy to its rl_agent.visual_eval rows (one
    per initial distance); per experiment with two or more seeds and distance, each of :data:`LATENT_METRICS` with its
    :func:`interval` statistics, beside every seed's value."""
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
                entry[m] = {"per_seed": values, **interval(values, bounds=BOUNDS.get(m))}
            out.append(entry)
    return out


HEADING = ("Across training seeds (seeds {seeds}; the mean over the seeds with its 95% Student-t interval, the seeds' "
           "range, and from 5 seeds the IQM with its 95% stratified-bootstrap interval; thesis_harness.seeds):")
"""The heading of every across-seeds table (``{seeds}``: the training seeds)."""


def heading(rows: list[dict]) -> str:
    seeds = sorted({k for r in rows for k in r["seeds"]})
    return HEADING.format(seeds=", ".join(map(str, seeds)) or "none")


def latent_markdown(rows: list[dict]) -> str:
    """``latent_across_seeds``'s rows as a table, with which model of each run (final, or a selected checkpoint)."""
    lines = ["| world | initial distance | seeds | model | success (state space): mean [95% t-interval] | range | "
             "per seed | IQM [95% CI] | final latent: mean [95% t] | final / initial: mean [95% t] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in map(lambda r: refreshed(r, LATENT_METRICS), rows):
        s = r["success_rate"]
        per = ", ".join(f"{v:.3f} (s{k})" for v, k in zip(s["per_seed"], r["seeds"]))
        lines.append(f"| {r['world']} | {r['distance']:g} | {len(r['seeds'])} | {_models(r)} | {_ci(s, 'mean')} | "
                     f"{_range(s)} | {per} | {_iqm(s)} | {_ci(r['final'], 'mean')} | "
                     f"{_ci(r['final_over_initial'], 'mean')} |")
    return "\n".join(lines)


def markdown(rows: list[dict]) -> str:
    """The across-seeds rows as a table: which model of each run (final, or a selected checkpoint), the mean
    [95% t-interval], the seeds' range, each seed's value, the thesis's success rate for the row (one training
    run, 2000 trials; "-" where it has none) and whether our interval clears its 95% interval, then the IQM (from
    5 seeds), trace and displacement."""
    lines = ["| test | experiment | seeds | model | success rate: mean [95% t-interval] | range | per seed | thesis | "
             "against the thesis | IQM [95% CI] | execution trace: mean [95% t] | block displacement: mean [95% t] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in map(refreshed, rows):
        s, t, d = r["success_rate"], r["trace"], r["displacement"]
        per = ", ".join(f"{v:.3f} (s{k})" for v, k in zip(s["per_seed"], r["seeds"]))
        thesis = (thesis_row(r["test"], r["label"], r["lam"]) or ["-"])[0]
        setting = f" ({reward_setting(r['lam'], r.get('chi'))})" if r["lam"] else ""
        lines.append(f"| {r['test']} | {r['label']}{setting} | {len(r['seeds'])} | {_models(r)} | {_ci(s, 'mean')} | "
                     f"{_range(s)} | {per} | {thesis} | {against_thesis(s['mean_ci'], thesis)} | {_iqm(s)} | "
                     f"{_ci(t, 'mean', 2)} | {_ci(d, 'mean')} |")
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


def _range(m: dict, digits: int = 3) -> str:
    lo, hi = m["range"]
    return f"{lo:.{digits}f} .. {hi:.{digits}f}"


def _iqm(m: dict) -> str:
    return _ci(m, "iqm") if "iqm" in m else f"- (n < {IQM_MIN_SEEDS})"


def from_named_runs(results: list[dict]) -> list[dict]:
    """Across-seeds rows from evaluation results whose policies are named ``<experiment>-s<seed>`` (a kept
    ``kuka-cell reproduce --seeds`` output's results.json, whose runs are not kept beside it): each final."""
    groups: dict[tuple, list[dict]] = {}
    for r in results:
        m = re.fullmatch(r"(.+)-s(\d+)", Path(r["policy"]).name)
        if m:
            groups.setdefault((m.group(1), r["row"]["name"]), []).append({**r, "seed": int(m.group(2))})
    return [seed_row(test, rows, [r["seed"] for r in rows], ["final"] * len(rows))
            for (_, test), rows in groups.items() if len(rows) >= 2]


def load_cards(paths) -> dict[str, dict]:
    """Each policy's card, by the path string evaluate's results name it with."""
    cards = {}
    for p in paths:
        run = Path(p) if Path(p).is_dir() else Path(p).parent
        cards[str(p)] = json.loads((run / "card.json").read_text())
    return cards
