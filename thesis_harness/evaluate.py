"""``kuka-cell evaluate``: run policies over many episodes and print the section 3.5 indicators beside the
thesis's (Tables 3.2-3.5), or Table 4.2's columns for latent policies; across training seeds with
``--across-seeds``. The episodes and indicators are ``rl_agent.evaluate``'s; this module adds the thesis's rows,
the tables, the curves, strips and files it writes. ``--episodes-out`` writes every episode as a JSON line.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import get_args

from cell_base.outputs import output_dir_problem, output_file_problem
from cell_base.params import field_problem
from kuka_sim.config import WORLD_RULES, CellConfig, ReacherBounds, ReacherStart
from rl_agent import visual_eval
from rl_agent.budgets import VISUAL
from rl_agent.evaluate import (
    breakdown_lines,
    evaluate,
    gap_suffix,
    shared_failures,
    store_evaluation,
    store_in_card,
)
from rl_agent.policy import SCRIPTED, Policy, PolicyError, read_card, run_dir
from thesis_harness.curves import plot_curves
from thesis_harness.seeds import across_seeds, heading, latent_across_seeds, latent_markdown, load_cards
from thesis_harness.seeds import markdown as seeds_markdown
from thesis_harness.strip import episode_gif, execution_strip
from thesis_harness.thesis import THESIS_TABLE_4_2, reward_setting, thesis_row


def fmt(value: float, rse_pct: float, digits: int = 4) -> str:
    if value != value:
        return "N/A"
    e = "" if rse_pct != rse_pct else f" ± {rse_pct:.2f}%"
    return f"{value:.{digits}f}{e}"


def markdown_table(results: list[dict]) -> str:
    """Rows of ours beside the thesis's (same columns)."""
    lines = ["| test | experiment | source | episodes | success rate | execution trace | block displacement | "
             "displ. in successful runs |", "|---|---|---|---|---|---|---|---|"]
    for r in results:
        row = r["row"]
        setting = reward_setting(r["lam"], r.get("env_kwargs", {}).get("chi"))
        lines.append(f"| {row['name']} | {r['label']} | ours ({setting}) | {row['episodes']} | "
                     f"{fmt(row['success_rate'], row['success_rse'])} | {fmt(row['trace'], row['trace_rse'])} | "
                     f"{fmt(row['displacement'], row['displacement_rse'])} | "
                     f"{fmt(row['displacement_success'], row['displacement_success_rse'])} |")
        thesis_test = row["name"].removesuffix(gap_suffix(r.get("env_kwargs", {})))  # its own (adjacent) tower
        t = thesis_row(thesis_test, r["label"], r["lam"])
        if t:
            lines.append(f"| {thesis_test} | {r['label']} | thesis | 2000 | " + " | ".join(t) + " |")
        else:
            lines.append(f"| {thesis_test} | {r['label']} | thesis | - | not reported | | | |")
    return "\n".join(lines)


def write_csv(path: Path, results: list[dict]) -> None:
    keys = ["name", "episodes", "success_rate", "success_rse", "trace", "trace_rse", "displacement",
            "displacement_rse", "displacement_success", "displacement_success_rse"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["policy", "experiment", "lam"] + keys)
        for r in results:
            w.writerow([r["policy"], r["label"], r["lam"]] + [r["row"][k] for k in keys])


def _run_config(path: Path) -> dict:
    """The training settings of a policy path (a run dir, its model.zip or a checkpoint zip): the card's, or, for
    a run still training, its config.json ({} when neither exists or cannot be read)."""

    try:
        return read_card(run_dir(path)).get("config", {})
    except (ValueError, TypeError):  # a damaged or foreign card: nothing known of its settings
        return {}


def _latent_policies(paths) -> bool:
    configs = [_run_config(Path(p)) for p in paths if str(p) not in SCRIPTED]
    return bool(configs) and all(c.get("obs") == "latent" for c in configs)


def _evaluate_visual(opts) -> int:
    """Policies that see VAE latents: Table 4.2's columns (rl_agent.visual_eval) at each initial distance
    (``--write-card``: each policy's rows into its card, with the command)."""

    rows, by_policy = [], {}
    try:
        for p in opts.policies:
            policy = Policy(p)
            world = policy.env_kwargs.get("world", "kuka")
            overrides, name = _reacher_overrides(policy.env_kwargs, opts.reacher_bounds, opts.reacher_start)
            own = []
            for d in opts.distances or VISUAL["worlds"][world]:
                for seed in opts.seeds:
                    records = visual_eval.run_episodes(policy, d, opts.episodes, seed, overrides)
                    own.append(visual_eval.summarise(f"{world} {p}{name}", d, records))
            rows += own
            by_policy[str(p)] = own
            if opts.write_card:
                store_evaluation(p if p.is_dir() else p.parent, {"table": "4.2", "command": opts.command, "rows": own})
    except (PolicyError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = visual_eval.markdown(rows, THESIS_TABLE_4_2)
    seeds = latent_across_seeds(by_policy, load_cards(opts.policies)) if opts.across_seeds else None
    text += _seeds_text(seeds, latent_markdown)
    print(text)
    if opts.json:
        data = rows if seeds is None else {"command": opts.command, "runs": rows, "across_seeds": seeds}
        opts.json.write_text(json.dumps(data, indent=2) + "\n")
    _write_markdown(opts, text)
    return 0


def _seeds_text(seeds: list[dict] | None, table) -> str:
    """``--across-seeds``: the rows over training seeds as ``table`` writes them, under their heading ("" without
    the option)."""
    if seeds is None:
        return ""
    if not seeds:
        return "\n\nAcross training seeds: no experiment has two seeds among these runs"
    return f"\n\n{heading(seeds)}\n\n{table(seeds)}"


def _write_markdown(opts, text: str) -> None:
    """``--markdown FILE``: what evaluate printed, headed by the command that printed it (a results page keeps it)."""
    if opts.markdown:
        opts.markdown.write_text(f"Command: `{opts.command}`\n\n{text.strip()}\n")


def _reacher_overrides(env_kwargs: dict, bounds: str | None, start: str | None) -> tuple[dict, str]:
    """``--reacher-bounds`` and ``--reacher-start``: the Reacher cell's overrides and what a row's name adds where
    they differ from the policy's training world (CellConfig.reacher_bounds, reacher_start)."""
    if not WORLD_RULES[env_kwargs.get("world", CellConfig.world)].joint_bounds:
        return {}, ""
    overrides, words = {}, []
    trained = env_kwargs.get("reacher_bounds", CellConfig.reacher_bounds)
    if bounds is not None and bounds != trained:
        overrides["reacher_bounds"] = bounds
        words.append(f"{bounds} bounds; trained {trained}")
    if start is not None and start != env_kwargs.get("reacher_start", CellConfig.reacher_start):
        overrides["reacher_start"] = start
        words.append(f"start {start}")
    return overrides, f" ({'; '.join(words)})" if words else ""


def options_problem(opts) -> str | None:
    """What is wrong with evaluate's options, or None: checked before any episode runs, so that the results are
    never computed and then lost to an output path that cannot be written."""
    if opts.episodes < 1:
        return "--episodes must be >= 1"
    if opts.tower_gap is not None and (why := field_problem(CellConfig, "tower_gap", opts.tower_gap)):
        return f"--tower-gap {why}"
    if any(s < 0 for s in opts.seeds):
        return f"--seeds must be >= 0, got {' '.join(map(str, opts.seeds))}"
    if opts.workers < 0:
        return f"--workers must be >= 0 (0: one per core), got {opts.workers}"
    for path in (opts.csv, opts.json, opts.episodes_out, opts.curves, opts.markdown):
        if path is not None and (problem := output_file_problem(path)):
            return problem
    return output_dir_problem(opts.strips) if opts.strips is not None else None


def parse(args, prog: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="+", type=Path,
                        help="run directories (or model.zip) of trained policies; 'scripted' (Pick) or "
                             "'scripted-place' (Place) for a scripted baseline")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per seed and test cell")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="evaluation seeds")
    parser.add_argument("--heights", type=int, nargs="+", default=None, help="test tower heights (default: trained)")
    parser.add_argument("--layouts", nargs="+", default=None, help="test layouts (default: trained), e.g. tower row")
    parser.add_argument("--tower-gap", type=float, default=None,
                        help="Pick: test on cells whose tower stands this far from the goal block, metres (default: "
                             "the trained gap; the thesis's is 0.004)")
    parser.add_argument("--workers", type=int, default=0, help="worker processes (0: one per core)")
    parser.add_argument("--csv", type=Path, default=None, help="also write the rows as CSV")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows as JSON")
    parser.add_argument("--episodes-out", type=Path, default=None,
                        help="also write every episode as one JSON line (test, policy, seed, success, trace, "
                             "displacement, outcome, reason, tower_sides)")
    parser.add_argument("--write-card", action="store_true", help="store the rows in each policy's card")
    parser.add_argument("--markdown", type=Path, default=None,
                        help="also write what it prints, headed by this command, as markdown (a kept output)")
    parser.add_argument("--curves", type=Path, default=None, help="also plot the policies' training curves (PNG)")
    parser.add_argument("--strips", type=Path, default=None,
                        help="also write one policy-execution strip PNG per policy and test cell into this folder")
    parser.add_argument("--across-seeds", action="store_true",
                        help="also report the runs that differ only in their training seed as one experiment: per "
                             "test cell the mean over the seeds with its 95%% t-interval, the seeds' range, each "
                             "seed's value and from 5 seeds the IQM (thesis_harness.seeds); with --json the file holds "
                             "{runs, across_seeds}")
    parser.add_argument("--video", type=Path, default=None,
                        help="also write one episode (seed 0) per policy and test cell as an animated GIF into this "
                             "folder: the cameras side by side, step by step")
    parser.add_argument("--reacher-bounds", choices=get_args(ReacherBounds), default=None,
                        help="Reacher policies on VAE latents: test in this world's joint limits (default: the "
                             "policy's own; kuka_sim's CellConfig.reacher_bounds)")
    parser.add_argument("--reacher-start", choices=get_args(ReacherStart), default=None,
                        help="Reacher policies on VAE latents: where each start lies, clear (its direct path to the "
                             "goal free) or across_stop (thesis bounds: the direct path through the bottom joint's "
                             "stop; default: the policy's own; kuka_sim's CellConfig.reacher_start)")
    parser.add_argument("--distances", type=float, nargs="+", default=None,
                        help="policies on VAE latents (reach): initial distances to test (Kuka blocks, Reacher "
                             "degrees; default Table 4.2's)")
    return parser.parse_args(args)


def evaluate_all(opts, command: str) -> list[dict]:
    """Every policy on its test cells (and, ``--write-card``, the rows into its card)."""
    results = []
    for p in opts.policies:
        res = evaluate(p, opts.episodes, opts.seeds, opts.heights, opts.layouts, opts.workers,
                       keep_episodes=True, tower_gap=opts.tower_gap)
        results += res
        if opts.write_card:
            store_in_card(p if p.is_dir() else p.parent, res, command)
    return results


def write_outputs(opts, results: list[dict], seeds: list[dict] | None = None) -> None:
    """The files the options ask for: every episode as JSON lines, curves, strips, CSV, JSON."""
    if opts.episodes_out:
        with open(opts.episodes_out, "w") as f:
            for r in results:
                for m in r.pop("episodes"):
                    f.write(json.dumps({"test": r["row"]["name"], "policy": r["policy"], **m}) + "\n")
    if opts.curves:
        plot_curves([p if p.is_dir() else p.parent for p in opts.policies if str(p) not in SCRIPTED], opts.curves)
    for r in results if opts.strips else ():
        name = f"{Path(r['policy']).name}-{r['row']['name'].replace(' ', '_')}.png"
        execution_strip(r["policy"], opts.strips / name, seed=0, env_kwargs=r["env_kwargs"])
    for r in results if opts.video else ():
        name = f"{Path(r['policy']).name}-{r['row']['name'].replace(' ', '_')}.gif"
        path, outcome = episode_gif(r["policy"], opts.video / name, seed=0, env_kwargs=r["env_kwargs"])
        print(f"video: {path} ({outcome['status']} in {outcome['trace']} steps)")
    if opts.csv:
        write_csv(opts.csv, results)
    if opts.json:
        data = results if seeds is None else {"command": opts.command, "runs": results, "across_seeds": seeds}
        opts.json.write_text(json.dumps(data, indent=2) + "\n")


def main(args=None, prog="kuka-cell evaluate") -> int:
    opts = parse(args, prog)
    if problem := options_problem(opts):
        print(f"error: {problem}", file=sys.stderr)
        return 2
    opts.command = "kuka-cell evaluate " + " ".join(sys.argv[2:] if args is None else args)
    if _latent_policies(opts.policies):
        return _evaluate_visual(opts)
    try:
        results = evaluate_all(opts, opts.command)
    except (PolicyError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = markdown_table(results) + "\n\nHow the episodes ended:\n\n" + breakdown_lines(results)
    if shared := shared_failures(results):
        text += "\n\nEpisodes that every policy failed (the same cell and seed):\n\n" + shared
    if opts.episodes_out is None:
        for r in results:
            r.pop("episodes")
    seeds = across_seeds(results, load_cards(opts.policies)) if opts.across_seeds else None
    text += _seeds_text(seeds, seeds_markdown)
    print(text)
    _write_markdown(opts, text)
    write_outputs(opts, results, seeds)
    return 0
