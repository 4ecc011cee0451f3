"""``kuka-cell time-to-result``: learners compared by what a result costs, success against env steps and against
wall time, over their training seeds.

Each run is a ``train-agent`` run directory. Its curve is its checkpoints, each scored by ``select-policy``'s
deterministic episodes on the training cell (``RUN/selection.json``; the checkpoints it lacks scored here),
placed at the env steps and the training seconds it had cost (``RUN/timeline.jsonl``). A policy without
checkpoints or time line (a bundled one) is one point: its card's env steps, training seconds and evaluation on
the training cell. Writes::

    OUT/curves.png    success against env steps and against training minutes, one line per run, a colour per learner
    OUT/table.md      per learner and seed: the points, the first checkpoint at or above --target, and the success
                      at the --minutes mark (the last checkpoint saved by then); the seeds' mean with its t-interval
    OUT/results.json  every point

    .venv/bin/kuka-cell time-to-result RUN [RUN ...] --out OUT [--episodes 100] [--target 0.99] [--minutes 30]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cell_base.cards import commands_text
from rl_agent.checkpoints import read_timeline
from rl_agent.evaluate import policy_label
from rl_agent.policy import read_card
from rl_agent.selection import SELECTION_FILE, select
from thesis_harness.curves import save_figure
from thesis_harness.seeds import interval


def learner(card: dict, curve: bool = True) -> str:
    """The learner a run stands for: its algorithm, upper case (``PPO``, ``TQC``); a run without a curve is
    counted apart (``PPO (end only)``), so that seeds with and without one are never summarised together."""
    name = card.get("algo", "ppo").upper()
    return name if curve else f"{name} (end only)"


def run_points(run: Path, episodes: int, workers: int) -> dict:
    """A run's curve: (env steps, training seconds, success) per scored checkpoint; a run without a time line is
    the one point of its card (its evaluation's row on the training cell)."""
    card = read_card(run)
    timeline = {e["env_steps"]: e["train_seconds"] for e in read_timeline(run)}
    base = {"run": str(run), "learner": learner(card, bool(timeline)), "seed": card.get("seed"),
            "label": policy_label(card),
            "env_steps": card.get("env_steps"), "train_seconds": card.get("train_seconds")}
    if not timeline:
        row = card_row(card)
        return {**base, "points": [[card["env_steps"], card["train_seconds"], row["success_rate"]]],
                "scored_by": f"its card's evaluation: {row['name']}, {row['episodes']} episodes", "curve": False}
    sel = select(run, episodes, workers, log=lambda m: print(m, flush=True), write_best=False)  # the unscored only
    points = [[e["env_steps"], timeline[e["env_steps"]], e["success_rate"]] for e in sel["entries"]
              if e["env_steps"] in timeline]
    return {**base, "points": points, "curve": True,
            "scored_by": f"select-policy: {episodes} deterministic episodes on the training cell per checkpoint"}


def card_row(card: dict) -> dict:
    """The evaluation row of a card on the cell it was trained on (the first row of its evaluation)."""
    rows = (card.get("evaluation") or {}).get("rows") or []
    if not rows:
        raise ValueError(f"{card.get('command', 'a policy')}: no time line and no evaluation in its card")
    return rows[0]


def at_minutes(points: list, minutes: float) -> list | None:
    """The last point saved within ``minutes`` of training (None when none was)."""
    inside = [p for p in points if p[1] <= minutes * 60]
    return inside[-1] if inside else None


def first_at(points: list, target: float) -> list | None:
    """The first point at or above ``target`` success (None when none reached it)."""
    return next((p for p in points if p[2] >= target), None)


def with_marks(run: dict, target: float, minutes: float) -> dict:
    """``run`` with its marks: its last point, its first point at ``target`` and its point at ``minutes``."""
    points = run["points"]
    return {**run, "last": points[-1], "first_at_target": first_at(points, target),
            "at_minutes": at_minutes(points, minutes)}


def first_per_seed(runs: list[dict]) -> list[dict]:
    """``runs`` with each seed's first run only, in order."""
    out, seen = [], set()
    for r in runs:
        if r["seed"] not in seen:
            seen.add(r["seed"])
            out.append(r)
    return out


def summary(runs: list[dict]) -> list[dict]:
    """Per learner (its runs with their marks, :func:`with_marks`): its seeds, and the mean [t-interval] over the
    seeds of the success at the last point and at the wall-time mark. A seed given twice counts once (its first
    run)."""
    out = []
    for name in dict.fromkeys(r["learner"] for r in runs):
        mine = first_per_seed([r for r in runs if r["learner"] == name])
        entry = {"learner": name, "seeds": [r["seed"] for r in mine], "curve": all(r["curve"] for r in mine)}
        if len(mine) >= 2:
            entry["last_success"] = interval([r["last"][2] for r in mine], bounds=(0.0, 1.0))
            if all(r["at_minutes"] for r in mine):
                entry["timed_success"] = interval([r["at_minutes"][2] for r in mine], bounds=(0.0, 1.0))
        out.append(entry)
    return out


def markdown(runs: list[dict], rows: list[dict], target: float, minutes: float) -> str:
    lines = [f"| learner | seed | env steps | training minutes | success at the end | first at >= {target:g} "
             f"(env steps, minutes) | success at {minutes:g} minutes | scored by |", "|---|---|---|---|---|---|---|---|"]
    for r in runs:
        p, hit, timed = r["last"], r["first_at_target"], r["at_minutes"]
        lines.append(f"| {r['learner']} | {r['seed']} | {p[0]:,} | {p[1] / 60:.1f} | {p[2]:.3f} | "
                     f"{f'{hit[0]:,}, {hit[1] / 60:.1f}' if hit else 'not reached'} | "
                     f"{f'{timed[2]:.3f} ({timed[0]:,} steps)' if timed else '-'} | {r['scored_by']} |")
    lines += ["", "Over the seeds (mean [95% t-interval]; thesis_harness.seeds):", "",
              f"| learner | seeds | success at the end | success at {minutes:g} minutes |", "|---|---|---|---|"]
    for row in rows:
        end = _mean(row.get("last_success"))
        timed = _mean(row.get("timed_success")) if row["curve"] else "- (no curve)"
        lines.append(f"| {row['learner']} | {len(row['seeds'])} | {end} | {timed} |")
    return "\n".join(lines)


def _mean(stat: dict | None) -> str:
    if not stat:
        return "- (one seed)"
    lo, hi = stat["mean_ci"]
    return f"{stat['mean']:.3f} [{lo:.3f}, {hi:.3f}]"


def plot(runs: list[dict], out: Path, target: float) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    colours = {name: f"C{i}" for i, name in enumerate(dict.fromkeys(r["learner"] for r in runs))}
    for r in runs:
        xs, ts, ys = zip(*r["points"])
        style = {"color": colours[r["learner"]], "label": f"{r['learner']} s{r['seed']}"}
        for ax, x in ((axes[0], xs), (axes[1], [t / 60 for t in ts])):
            ax.plot(x, ys, marker="o" if not r["curve"] else ".", **style)
    for ax, xlabel in zip(axes, ("environment steps", "training minutes (wall time)")):
        ax.axhline(target, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("success on the training cell")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].set_xscale("log")
    axes[1].set_xscale("log")
    axes[0].legend(fontsize=7)
    return save_figure(fig, out)


def main(args=None, prog="kuka-cell time-to-result") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="train-agent run directories (or bundled policies)")
    p.add_argument("--out", type=Path, required=True, help="output folder: curves.png, table.md, results.json")
    p.add_argument("--episodes", type=int, default=100, help="select-policy episodes per checkpoint (default 100)")
    p.add_argument("--workers", type=int, default=0, help="evaluation worker processes (0: one per core)")
    p.add_argument("--target", type=float, default=0.99, help="the success that counts as the result (default 0.99)")
    p.add_argument("--minutes", type=float, default=30.0, help="the wall-time mark of the table (default 30)")
    o = p.parse_args(args)
    if o.episodes < 1 or not 0 < o.target <= 1 or o.minutes <= 0:
        print("error: --episodes must be >= 1, --target in (0, 1], --minutes > 0", file=sys.stderr)
        return 2
    if missing := [str(r) for r in o.runs if not r.is_dir()]:
        print(f"error: no run directory at {', '.join(missing)}", file=sys.stderr)
        return 2
    command = "kuka-cell time-to-result " + " ".join(sys.argv[2:] if args is None else args)
    try:
        runs = [with_marks(run_points(r, o.episodes, o.workers), o.target, o.minutes) for r in o.runs]
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = summary(runs)
    text = f"Command: {commands_text(command)}\n\n" + markdown(runs, rows, o.target, o.minutes)
    o.out.mkdir(parents=True, exist_ok=True)
    (o.out / "table.md").write_text(text + "\n")
    (o.out / "results.json").write_text(json.dumps({"command": command, "runs": runs, "learners": rows}, indent=2)
                                        + "\n")
    plot(runs, o.out / "curves.png", o.target)
    print(text)
    print(f"time-to-result: wrote {o.out / 'table.md'}, curves.png and results.json ({SELECTION_FILE} in each run)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
