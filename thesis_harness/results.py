"""``kuka-cell results``: the results pages, one per thesis chapter, written from what the project's commands made.

Each page puts our rows beside the thesis's numbers and says which command produced each: the bundled models'
cards (``rl_agent/models``, ``perception_vae/models``: their evaluation rows, budgets and commands) and
the outputs of ``kuka-cell reproduce``, ``kuka-cell evaluate --markdown`` and ``kuka-cell eval-vae`` kept under
``docs/results/chapter3/`` and ``docs/results/chapter4/`` (their ``table.md``, ``metrics.md`` and figures, as
those commands wrote them). A page is regenerated, never edited: run this again after a model or an output changes.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from cell_base.cards import commands_text
from cell_base.paths import PACKAGE_PARENT
from kuka_sim.config import WORLD_RULES, WORLDS, CellConfig
from perception_vae.bundled_models import BUNDLED_VAE
from rl_agent.bundled_models import BUNDLED_LATENT, MODELS
from rl_agent.evaluate import policy_label
from rl_agent.visual_eval import markdown as latent_markdown
from thesis_harness import seeds
from thesis_harness.evaluate import markdown_table
from thesis_harness.seeds import latent_markdown as latent_seeds_markdown
from thesis_harness.seeds import markdown as seeds_markdown
from thesis_harness.seeds import model_kind
from thesis_harness.thesis import THESIS_MACHINES, THESIS_TABLE_4_2, THESIS_TRAINING_TIMES, lam_key

DOCS = PACKAGE_PARENT / "docs" / "results"
HEADER = "<!-- written by `kuka-cell results`; edit the models or the outputs it reads, then run it again -->\n\n"
PICK, PLACE = ("pick3-sens", "pick3-none"), ("place4-rel-sens_no_gr", "place4-abs-none")
OTHER_ROWS_NOTE = ("The rows of Tables 3.4 and 3.2 that no bundled policy stands for, each trained once at the small "
                   "budget by `kuka-cell reproduce --only`. `all in obs` pads the blocks to `all_max_blocks` (19), "
                   "so it is tested beyond its training height too; the thesis, whose vector grows with the blocks, "
                   "reports it on the training height only. Their `curves.png` are these runs' TensorBoard scalars (the "
                   "thesis's learning curves, Figures 3.9 and 3.6, are not in this repository and are not compared "
                   "with them); the bundled policies' own TensorBoard logs were not kept with them.")
FIG_3_5_NOTE = ("Figure 3.5 compares PPO and DDPG by their cumulative reward on Pick. The same Pick 3 `none` "
                "policy, trained with each at the same budget over three seeds: `curves.png` draws the figure's "
                "quantity (episode reward against env steps) for these runs, not compared with the thesis's figure "
                "point by point; the table gives their success, per seed and over the seeds.")
TALL_NOTE = ("Where the bundled Place policy's failures on towers of 8 and 9 come from: each episode's start "
             "against the relative sphere (its radius 0.15 m; a tall tower's sphere lies partly above the "
             "workspace, so those starts are clipped nearer), the grasp point's closest approach in the episodes "
             "that timed out, and the scripted Place baseline (straight at X_goal, above the tower) on the same "
             "cells and seeds: an episode that it fails too points at the cell, one it solves at the policy.")
VANILLA_VAE_NOTE = ("Its vanilla rows use a Reacher vanilla VAE that is not bundled (`runs/vae`, made by the "
                    "commands of docs/training.md).")
REACHER_NOTE = ("The thesis's Reacher has \"a physical boundary of 180 degrees\" and no legal path through the "
                "board's centre (section 4.4.2 and Table 4.2's discussion); its action-VAE policy failed beyond 90 "
                "degrees. `reacher_bounds=thesis` gives ours those limits (the bottom joint stops at +-180 degrees, "
                "the elbow at +-90; kuka_sim's CellConfig): the policies trained in it, then the bundled policy, "
                "trained in the open world, tested in it. " + VANILLA_VAE_NOTE)
VAE_FOLDERS_NOTE = ("Each card gives the command as it ran, in the folders of that run (the Kuka VAE's data sat in "
                    "`runs/data-kuka`); docs/training.md gives the same commands with every folder under `runs/vae/` "
                    "(`runs/vae/data-kuka`, `runs/vae/kuka-action`), where `kuka-cell reproduce --vaes runs/vae` "
                    "looks. `collect`'s defaults are `--policy mix` and `--grasp-point fingers`.")
KUKA_200_NOTE = ("The Kuka's three policies of the table above, trained again (the command below) and tested over "
                 "200 episodes per initial distance. Its vanilla rows use a Kuka vanilla VAE that is not bundled "
                 "(`runs/vae/kuka-vanilla`, trained on a 1 GB collection by the commands of docs/training.md); its "
                 "action row uses the bundled action VAE, `perception_vae/models/kuka-action` (model_id {id}), "
                 "copied to `runs/vae/kuka-action`. One seed per row at 12,288 env steps (the bundled policy has "
                 "{bundled:,}): every row ends nearer its goal, in latent and state space. The thesis's vanilla rows "
                 "end farther from the goal image in latent space than they start (13.9 against 5.4 at 1 block); ours "
                 "do not: on our vanilla latent, with either reward, the policy ends nearer the goal. The action row "
                 "has the smallest final / initial latent distance at every initial distance, but not the highest "
                 "success at this budget.")
REACHER_200_NOTE = ("The Reacher's three policies of the table above, trained again (the command below) and "
                    "tested over 200 episodes per initial distance in the open world. " + VANILLA_VAE_NOTE +
                    " Its action row is a run of its own, not the bundled policy, which `kuka-cell reproduce "
                    "table-4.2` made at revision 8b9351e (its card has the command); the two differ in their "
                    "weights.")
FIG_4_6_NOTE = ("Its `curves.png` draws the reward and success of its six runs, the quantities of the thesis's "
                "Figure 4.6; it is not compared with that figure point by point.")
GC_NOTE = ("PPO on [z_t, z_goal] with a new goal every episode, trained in the thesis's limits at a reduced budget "
           "by `kuka-cell train-agent --world reacher --task reach --obs latent --reward state-similarity --vae "
           "perception_vae/models/reacher-action/model.pt --goal random --goal-conditioned true --reacher-bounds "
           "thesis --max-steps 20 --total-steps 49152 --seed 1 --n-steps 512 --batch-size 256 --eval-episodes 0 --out "
           "runs/reacher-gc-thesis`; tested there at each initial distance from a random goal.")
STOP_NOTE = ("The bundled Reacher policies' goal has its bottom joint at 0 degrees, so a start within 180 degrees of "
             "it never has the thesis's stop between them. Here the goal is at 160 degrees (`--reacher-goal-base "
             "160`, the elbow at 1 rad), 20 degrees from the stop: the action-VAE, state-similarity policy trained in "
             "the thesis's limits from random starts, three seeds of one command at a reduced budget, then tested from "
             "starts d degrees past the stop (`--reacher-start across_stop`: the direct turn of d degrees runs through "
             "the stop, the legal one turns 360 - d the other way; `state distance` is that legal turn in rad) and "
             "from starts on the free side (`clear`). With a fixed goal and one start per d the world draws nothing "
             "else, so every episode of a policy at one d is the same one (hence ± 0 and 20 episodes). A final state "
             "distance near 5.95 rad is the arm held at the stop, 20 degrees short of the goal through it. The "
             "thesis's policy reached the goal only where the angle differed by less than 90 degrees (section "
             "4.5.1).")
GC_HER_NOTE = ("TQC (`--algo tqc`) with SB3's HerReplayBuffer (`--her true`: each stored step relabelled with 4 "
               "goals reached later in its episode) on [z_t, z_goal], a new random goal every episode, trained in the "
               "thesis's limits from random starts: three seeds of `kuka-cell train-agent --algo tqc --world reacher "
               "--task reach --obs latent --reward state-similarity --vae perception_vae/models/reacher-action/model.pt "
               "--goal random --goal-conditioned true --her true --reacher-bounds thesis --max-steps 20 --total-steps "
               "40000 --learning-starts 1000 --checkpoint-every 5000 --seed S --eval-episodes 0 --out "
               "runs/reacher-gc-her-sS`. Tested from a random goal at each initial distance, from starts on the free "
               "side (`clear`) and past the stop (`across_stop`, the goal drawn within d degrees of a stop), 100 "
               "episodes each. The PPO policy of \"A goal-conditioned policy in the thesis's Reacher\" above learns from the "
               "same inputs.")
SEEDS_4_NOTE = ("The bundled fixed-goal policy (seed 1) and two more seeds of its command, each evaluated over 200 "
                "episodes per initial distance.")
CHI_NOTE = ("The thesis defines a block's configuration chi_o as its coordinates x, y, z and its orientation quaternion "
            "q (eq. 3.2): `pose` (`--chi pose`) is the thesis's reading of eq. 3.8. Its Table 3.5 has Pick policies "
            "trained with λ > 0 that still succeed (none in obs: 0.928 at λ = 0, 0.944 at 1/36). The same policy "
            "trained with each reading (λ = 1/36, two seeds, 40,960 env steps) shows which reproduces that at this "
            "budget: `position`, the centre only, is this project's deviation from eq. 3.2 and its default since this "
            "comparison (kuka_sim.reward). The λ sweep over both readings at the thesis's budget that would settle "
            "the default is not run yet.")
TABLE_3_5_NOTE = ("Pick 3 trained with eq. 3.8's displacement penalty at the λ of the thesis's Table 3.5, chi = "
                  "position (the default; with chi = pose the λ = 1/36 policy never succeeds, as the comparison above "
                  "shows). Every policy has 81,920 env steps, one seed: about the bundled pick3-none's budget ({none:,}), "
                  "far below the bundled pick3-sens's ({sens:,}), so the `sens` rows are further from converged. "
                  "With `none`, as in the thesis, success holds at λ = 1/36 and the displacement falls as λ grows; "
                  "at λ = 1/25 and 1/16 success falls much less than the thesis's (0.40 and 0.45 there), and the "
                  "execution trace grows with λ where the thesis's shrinks.")


def card(path: Path) -> dict:
    return json.loads((path / "card.json").read_text())


def budget_line(c: dict) -> str:
    """How a policy was trained: its env steps of the planned budget, the cells, the command."""
    cfg = c.get("config", {})
    planned = cfg.get("total_steps", c["env_steps"])
    cut = "" if c.get("finished", True) else f" of the planned {planned:,}"
    if c.get("selected"):
        cut = (f", the checkpoint that `kuka-cell select-policy` chose from {c['selected']['candidates']} of a "
               f"{planned:,}-step run")
    kw = c["env_kwargs"]
    grasp = WORLD_RULES[kw.get("world", CellConfig.world)].grasp_point
    point = f", grasp point {kw.get('grasp_point', 'link')}" if grasp else ""  # cards without one were link's
    return (f"{c['env_steps']:,} env steps{cut} (reduced budget), seed {c['seed']}{point}, revision {c['revision']}; "
            f"trained by {commands_text(c['command'])}")


def policy_section(name: str) -> list[str]:
    """A bundled feature policy: how it was made and its evaluation rows beside the thesis's."""
    c = card(MODELS / name)
    ev = c.get("evaluation") or {}
    results = [{"row": row, "label": policy_label(c), "lam": float(c["env_kwargs"].get("lam", 0.0)),
                "env_kwargs": c["env_kwargs"]} for row in ev.get("rows", [])]
    lines = [f"### {name}", "", f"- {budget_line(c)}", f"- evaluated by {commands_text(ev.get('command', ''))}"]
    if c.get("note"):
        lines.append(f"- {c['note']}")
    return lines + ["", markdown_table(results), ""]


def duration(seconds: float) -> str:
    """Seconds as the thesis writes a training time: ``1h 8m 17s``."""
    s = int(round(seconds))
    h, m = divmod(s // 60, 60)
    return (f"{h}h " if h else "") + f"{m}m {s % 60}s"


def training_times(table: str, rows: list[tuple[str, str]]) -> list[str]:
    """Our bundled policies' training times (``(model name, the thesis's key)``) beside the thesis's Table
    ``table``: their env steps (reduced budgets) on this project's 2 vCPUs against the thesis's machine."""
    lines = [f"| policy | experiment | env steps | training time here (2 vCPUs) | env steps/s | thesis, Table {table} "
             f"({THESIS_MACHINES[table]}) |", "|---|---|---|---|---|---|"]
    for name, key in rows:
        c = card(MODELS / name)
        lines.append(f"| {name} | {key.replace('|', ', λ=')} | {c['env_steps']:,} | {duration(c['train_seconds'])} | "
                     f"{c.get('steps_per_second') or c['env_steps'] / c['train_seconds']:.0f} | "
                     f"{THESIS_TRAINING_TIMES[table].get(key, '-')} |")
    return lines + [""]


TIMES_NOTE = ("The thesis does not give its budgets in env steps. A time here is the whole run's, as its card "
              "records it (a selected checkpoint's run went on after it), and includes whatever else the machine "
              "ran then (the cards' notes say so): an upper bound for this machine.")


def _key(name: str, with_lam: bool) -> str:
    c = card(MODELS / name)
    label = policy_label(c)
    return f"{label}|{lam_key(float(c['env_kwargs'].get('lam', 0.0)))}" if with_lam else label


def reproduced(docs: Path, folder: Path, figures: tuple[str, ...] = ("curves.png",),
               made_by: str = "kuka-cell reproduce") -> list[str]:
    """A ``kuka-cell reproduce`` output kept in ``folder``: its table (with the command it states) and figures. Its
    rows across training seeds are computed again from its ``results.json`` (the per-seed values), so the page
    shows today's interval method whatever the output was written with."""
    table = folder / "table.md"
    if not table.exists():
        return [f"Not kept here: `{made_by}` writes `table.md`; copy its output to `{folder.name}/`.", ""]
    body = [ln for ln in table.read_text().strip().splitlines() if not ln.startswith("# ")]
    if (folder / "results.json").exists():
        results = json.loads((folder / "results.json").read_text())
        if isinstance(results, list) and all("row" in r for r in results):  # a table 3.x's (4.2's are its own)
            body = with_fresh_table(body, markdown_table(results))
            body = with_fresh_seeds(body, seeds.from_named_runs(results), seeds_markdown)
    pics = [f"![{f}]({folder.relative_to(docs)}/{f})" for f in figures if (folder / f).exists()]
    return body + [""] + pics + [""]


def chapter3(docs: Path) -> str:
    lines = ["# Chapter 3: fixed-size observations", "", HEADER.strip(), "",
             "Our rows come from the bundled policies (each at a reduced budget: far fewer environment steps than the "
             "thesis's hours of training) evaluated over 2000 deterministic episodes per test cell; the thesis's "
             "rows are its Tables 3.2, 3.4 and 3.5 (2000 trials each). Every figure is mean ± relative standard "
             "error. Displacement is in metres, summed over the other blocks (the thesis does not state its unit).",
             "", "## Table 3.4: Pick, trained on a tower of 3", ""]
    for name in PICK:
        lines += policy_section(name)
    lines += ["## Table 3.2: Place, trained on a tower of 4", ""]
    for name in PLACE:
        lines += policy_section(name)
    lines += ["## Tables 3.4 and 3.2: the other rows (reduced budget)", "", OTHER_ROWS_NOTE, ""]
    for table in ("table-3.4", "table-3.2"):
        lines += [f"### {table}", ""] + reproduced(docs, docs / "chapter3" / table)
    lines += ["## Figure 3.5: PPO against DDPG (reduced budget)", "", FIG_3_5_NOTE, ""]
    lines += reproduced(docs, docs / "chapter3" / "fig-3.5")
    lines += ["## Place on towers of 8 and 9: where the failures come from", "", TALL_NOTE, ""]
    lines += reproduced(docs, docs / "chapter3" / "place-tall")
    lines += ["## Eq. 3.8: a block's position or its pose (reduced budget)", "", CHI_NOTE, ""]
    lines += reproduced(docs, docs / "chapter3" / "eq-3.8")
    bundled = {k: card(MODELS / f"pick3-{k}")["env_steps"] for k in ("none", "sens")}
    lines += ["## Table 3.5: the λ of eq. 3.8 (reduced budget)", "", TABLE_3_5_NOTE.format(**bundled), ""]
    lines += reproduced(docs, docs / "chapter3" / "table-3.5")
    lines += ["## Across training seeds", ""] + seeds_section(docs / "chapter3" / "seeds")
    lines += ["## Training times (Tables 3.1 and 3.3)", ""]
    lines += training_times("3.3", [(n, _key(n, True)) for n in PICK])
    lines += training_times("3.1", [(n, _key(n, False)) for n in PLACE]) + [TIMES_NOTE, ""]
    return "\n".join(lines).rstrip() + "\n"


def with_fresh_table(body: list[str], table: str) -> list[str]:
    """``body`` (a kept output's lines) with its first table, ours beside the thesis's, rendered again from its
    results (the thesis's rows as thesis_harness.thesis matches them today)."""
    start = next((i for i, ln in enumerate(body) if ln.startswith("| test | experiment | source |")), None)
    if start is None:
        return body
    return body[:start] + table.splitlines() + body[table_end(body, start):]


def table_end(body: list[str], i: int) -> int:
    """The index after the Markdown table that starts at line ``i`` of ``body`` or after the blank lines there."""
    while i < len(body) and not body[i].strip():
        i += 1
    while i < len(body) and body[i].startswith("|"):
        i += 1
    return i


def with_fresh_seeds(body: list[str], rows: list[dict], render) -> list[str]:
    """``body`` (a kept output's lines) with its across-seeds heading and table rendered again from ``rows``."""
    start = next((i for i, ln in enumerate(body) if ln.startswith("Across training seeds")), None)
    if start is None or not rows:
        return body
    return body[:start] + [seeds.heading(rows), "", render(rows)] + body[table_end(body, start + 1):]


def seeds_section(folder: Path) -> list[str]:
    """The ``kuka-cell evaluate --across-seeds --json`` outputs kept in ``folder``: per experiment its command, how
    each seed's run was trained, and the rows over the seeds (thesis_harness.seeds, computed again from the
    per-seed values)."""
    kept = sorted(folder.glob("*.json"))
    if not kept:
        return [f"Not kept here: `kuka-cell evaluate RUN_s1 RUN_s2 ... --across-seeds --json {folder.name}/NAME.json` "
                "writes one.", ""]
    return [line for path in kept for line in [f"### {path.stem}", ""] + kept_seeds(path, folder)]


def latent_seeds_section(folder: Path, name: str = "seeds", trained: bool = True) -> list[str]:
    """A kept ``kuka-cell evaluate RUN_s1 RUN_s2 ... --across-seeds --json NAME.json --markdown NAME.md`` of latent
    policies (``seeds.json`` with ``table.md`` by default): how each seed's run was trained (its card, bundled or
    kept in ``folder/cards/``; not with ``trained`` false, where the page said it above), then what the command
    printed."""
    kept, table = folder / f"{name}.json", folder / ("table.md" if name == "seeds" else f"{name}.md")
    if not kept.exists():
        return [f"Not kept here: `kuka-cell evaluate RUN_s1 RUN_s2 ... --across-seeds --json {folder.name}/{kept.name} "
                f"--markdown {folder.name}/{table.name}` writes it.", ""]
    rows = json.loads(kept.read_text())["across_seeds"]
    body = [ln for ln in table.read_text().strip().splitlines() if not ln.startswith("# ")]
    body = with_fresh_seeds(body, rows, latent_seeds_markdown)
    runs = trained_lines((p for r in rows for p in r["policies"]), folder) + [""] if trained else []
    return runs + body + [""]


def trained_lines(runs, folder: Path) -> list[str]:
    """One line per run (each once, in order): how it was trained, from its card (bundled, or kept in
    ``folder/cards/``)."""
    return [run_line(run, kept_card(run, folder)) for run in dict.fromkeys(runs)]


def run_line(run: str, c: dict, note: bool = False) -> str:
    """A run's line on a page: how it was trained (:func:`budget_line`), with ``note`` its card's note too."""
    return f"- `{run}`: {budget_line(c)}" + (f". {c['note']}" if note and c.get("note") else "")


def vae_section(world: str) -> list[str]:
    c = card(BUNDLED_VAE[world].parent)
    m = c.get("eval_vae", {})
    lines = [f"### {BUNDLED_VAE[world].parent.name}", "",
             f"- trained by {commands_text(c['command'])} (seed {c['seed']}, revision {c['revision']}; {c['steps']} "
             f"steps + {c['action_steps']} action-VAE steps, {c['train_seconds']} s, reduced budget)",
             f"- data: {'; '.join(c.get('data_made_by', c['data']))}",
             f"- held-out reconstruction MSE per pixel: {c['heldout_mse_per_pixel']:.5f}"]
    if m:
        lines.append(f"- `kuka-cell eval-vae` on {m['observations']} held-out observations: triplet order "
                     f"{m['triplet_order']:.3f}, triangle-inequality violations {m['triangle_violation_rate']:.3f}, "
                     f"Spearman {m['spearman']:.3f}, action alignment {m['action_alignment']:.3f}")
    return lines + [""]


def latent_section(world: str) -> list[str]:
    name = BUNDLED_LATENT[world]
    c = card(MODELS / name)
    ev = c.get("evaluation") or {}
    rows = [{**r, "policy": f"{world} {name}"} for r in ev.get("rows", [])]
    lines = [f"### {name}", "", f"- {budget_line(c)}"]
    if ev.get("command"):
        lines.append(f"- evaluated by {commands_text(ev['command'])}")
    if not rows:
        return lines + ["- no evaluation rows in its card", ""]
    return lines + ["", latent_markdown(rows, THESIS_TABLE_4_2), ""]


def chapter4(docs: Path) -> str:
    lines = ["# Chapter 4: a reward learned from pictures", "", HEADER.strip(), "",
             "The bundled action-regularised VAEs and the PPO policies trained on their latents, as their cards "
             "record them; then Table 4.2 at the small budget, all six policies of the thesis's comparison. Latent "
             "distances are each in its own VAE's latent space; success is the last state within the state-space "
             "tolerance.", "", "## The VAEs", "", VAE_FOLDERS_NOTE, ""]
    for world in WORLDS:
        lines += vae_section(world)
    lines += ["## Table 4.2: the bundled latent policies", ""]
    for world in WORLDS:
        lines += latent_section(world)
    lines += ["## Table 4.2 (reduced budget)", "", FIG_4_6_NOTE, ""] + reproduced(docs, docs / "chapter4" / "table-4.2")
    note = KUKA_200_NOTE.format(id=card(BUNDLED_VAE["kuka"].parent)["model_id"],
                                bundled=card(MODELS / BUNDLED_LATENT["kuka"])["env_steps"])
    lines += ["### Kuka at 200 episodes per initial distance", "", note, ""]
    lines += reproduced(docs, docs / "chapter4" / "table-4.2-kuka")
    lines += ["### Reacher at 200 episodes per initial distance", "", REACHER_200_NOTE, ""]
    lines += reproduced(docs, docs / "chapter4" / "table-4.2-reacher")
    lines += ["## Table 4.2 in the thesis's Reacher (reduced budget)", "", REACHER_NOTE, ""]
    lines += reproduced(docs, docs / "chapter4" / "table-4.2-reacher-thesis")
    lines += ["### The bundled Reacher policy in the thesis's Reacher", ""]
    lines += reproduced(docs, docs / "chapter4" / "reacher-bundled-thesis")
    lines += ["### A goal-conditioned policy in the thesis's Reacher", "", GC_NOTE, ""]
    lines += reproduced(docs, docs / "chapter4" / "reacher-gc-thesis")
    lines += ["## The thesis's Reacher with the stop between start and goal", "", STOP_NOTE, ""]
    lines += starts_sections(docs / "chapter4" / "reacher-stop", "###", ("across", "clear"))
    lines += ["### A goal-conditioned TQC + HER policy in the thesis's Reacher", "", GC_HER_NOTE, ""]
    lines += starts_sections(docs / "chapter4" / "reacher-gc-her", "####", ("clear", "across"))
    for world in WORLDS:
        lines += [f"## Across training seeds (Table 4.2, {world.capitalize()}, action VAE)", "", SEEDS_4_NOTE, ""]
        lines += latent_seeds_section(docs / "chapter4" / f"seeds-{world}")
    lines += ["## Training times (Table 4.1)", ""]
    lines += training_times("4.1", [(BUNDLED_LATENT[w], f"{w} action, state-similarity") for w in WORLDS])
    lines += [TIMES_NOTE, ""]
    return "\n".join(lines + eval_vae_section(docs)).rstrip() + "\n"


STARTS = {"across": ("past the stop", "across_stop"), "clear": ("on the free side", "clear")}
"""The kept outputs of a Reacher start experiment (``NAME.json`` / ``NAME.md``): where its starts lie, and the
``--reacher-start`` that put them there."""


def starts_sections(folder: Path, level: str, order: tuple[str, ...]) -> list[str]:
    """A Reacher start experiment kept in ``folder``: a summary line per kept output (:func:`stop_summary`), then
    each output in ``order`` under a ``level`` heading, the runs' training listed with the first."""
    lines = stop_summary(folder)
    for name in order:
        where, flag = STARTS[name]
        lines += [f"{level} Starts {where} ({flag})", ""]
        lines += latent_seeds_section(folder, name, trained=name == order[0])
    return lines


def stop_summary(folder: Path) -> list[str]:
    """One line per kept output of ``folder`` (:data:`STARTS`): success over the seeds at each initial distance,
    mean [95% t-interval] (computed again from the per-seed values of its ``across_seeds`` rows)."""
    lines = []
    for name, (where, _) in STARTS.items():
        path = folder / f"{name}.json"
        if not path.exists():
            continue
        rows = json.loads(path.read_text())["across_seeds"]
        stats = [(r["distance"], seeds.interval(r["success_rate"]["per_seed"], bounds=(0.0, 1.0))) for r in rows]
        cells = [f"{d:g} degrees {st['mean']:.3f} [{st['mean_ci'][0]:.3f}, {st['mean_ci'][1]:.3f}]" for d, st in stats]
        lines.append(f"- Starts {where}, success over the {len(rows[0]['seeds'])} seeds (mean [95% t-interval]): "
                     f"{', '.join(cells)}.")
    return lines + [""] if lines else []


def eval_vae_section(docs: Path) -> list[str]:
    """The latent-structure metrics and Figures 4.4 and 4.5 of each world's vanilla and action VAE, as
    ``kuka-cell eval-vae`` wrote them (kept in ``chapter4/eval-vae``)."""
    folder = docs / "chapter4" / "eval-vae"
    lines = []
    for world in WORLDS:
        metrics = folder / f"metrics-{world}.md"
        if not metrics.exists():
            continue
        lines += [f"## The latent spaces, {world} (Figures 4.4 and 4.5)", "",
                  f"`kuka-cell eval-vae runs/vae/{world}-vanilla/model.pt runs/vae/{world}-action/model.pt --out "
                  f"runs/vae/eval-{world} --episodes 40 --steps 20 --seed 12345` (the VAEs of the commands in "
                  "docs/training.md; `kuka-action` and `reacher-action` are the bundled ones):", "",
                  metrics.read_text().strip(), ""]
        lines += [f"![{f.name}]({f.relative_to(docs)})" for f in sorted(folder.glob(f"fig4.*-{world}.png"))] + [""]
    return lines


LEARNERS_NOTE = ("PPO is the thesis's learner, and its rows stay the thesis's method; TQC (sb3-contrib's Truncated "
                 "Quantile Critics, `train-agent --algo tqc`, its settings from `rl_agent/hyperparams/tqc.yml`) is a "
                 "row beside them, named as such. The two are compared by what a result costs: success on the "
                 "training cell against env steps and against wall time (`kuka-cell time-to-result`: every "
                 "checkpoint scored by `select-policy`'s deterministic episodes, cell seeds 7,000,000+i), then on "
                 "fresh evaluation seeds across their training seeds. PPO's bundled runs kept no checkpoints, so "
                 "each is one point (`PPO (end only)`): its card's env steps, training time and evaluation; one more "
                 "PPO run of the bundled seed 1's command kept its checkpoints and time line for a curve (`PPO`).")


def kept_card(policy: str, folder: Path) -> dict:
    """A policy's card: the copy kept in ``folder/cards/`` (a run that is not in the tree; read even where the run
    is here, so that a page is the same in every clone), else the bundled one."""
    kept = folder / "cards" / (policy.strip("/").replace("/", "-") + ".json")
    return json.loads(kept.read_text()) if kept.exists() else card(PACKAGE_PARENT / policy)


def kept_seeds(path: Path, folder: Path, notes: bool = False) -> list[str]:
    """A kept ``kuka-cell evaluate ... --across-seeds --json`` output: its command, how each run was trained (its
    card, bundled or kept in ``folder/cards/``; with ``notes``, the card's note too) and the rows over the seeds,
    computed again from their values, each naming the model of its run as the card says today."""
    if not path.exists():
        return [f"Not kept here: `kuka-cell evaluate RUN_s1 RUN_s2 ... --across-seeds --json {path.name}` writes it.", ""]
    data = json.loads(path.read_text())
    policies = list(dict.fromkeys(r["policy"] for r in data["runs"]))
    cards = {p: kept_card(p, folder) for p in policies}
    for row in data["across_seeds"]:
        row["models"] = [model_kind(cards[p]) for p in row["policies"]]
    lines = [f"- evaluated by {commands_text(data.get('command', ''))}"]
    lines += [run_line(p, cards[p], notes) for p in policies]
    return lines + ["", seeds.heading(data["across_seeds"]), "", seeds_markdown(data["across_seeds"]), ""]


def curve_runs(folder: Path, shown: set[str]) -> list[str]:
    """How each run of a kept ``time-to-result`` output that has a curve was trained (its card, kept in
    ``folder/cards/``, with its note: what else shared the machine), but for those in ``shown`` (listed elsewhere on
    the page)."""
    path = folder / "results.json"
    if not path.exists():
        return []
    runs = [r["run"] for r in json.loads(path.read_text())["runs"] if r["curve"] and r["run"] not in shown]
    lines = [run_line(run, kept_card(run, folder), note=True) for run in runs]
    return ["How the runs with a curve trained:", ""] + lines + [""] if lines else []


def learners(docs: Path) -> str:
    folder = docs / "learners" / "pick3-sens"
    lines = ["# Learners: what a result costs", "", HEADER.strip(), "", LEARNERS_NOTE, "",
             "## Pick 3 `sens`: success against env steps and against wall time", ""]
    lines += reproduced(docs, folder, made_by="kuka-cell time-to-result")
    fresh = [folder / name for name in ("seeds-tqc.json", "seeds-tqc-row.json")]
    shown = {r["policy"] for path in fresh if path.exists() for r in json.loads(path.read_text())["runs"]}
    lines += curve_runs(folder, shown)
    lines += ["## Pick 3 `sens` on fresh seeds: TQC", ""]
    for path in fresh:
        lines += kept_seeds(path, folder, notes=True)
    lines += ["## Pick 3 `sens` on fresh seeds: PPO (the bundled policies)", ""]
    for name in ("pick3-sens.json", "pick3-sens-row.json"):
        lines += kept_seeds(docs / "chapter3" / "seeds" / name, folder, notes=True)
    return "\n".join(lines).rstrip() + "\n"


PAGES = {"chapter3.md": chapter3, "chapter4.md": chapter4, "learners.md": learners}


def main(args=None, prog="kuka-cell results") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=DOCS, help="the results folder (its chapter3/ and chapter4/ hold "
                   "the kept command outputs)")
    o = p.parse_args(args)
    o.out.mkdir(parents=True, exist_ok=True)
    for name, page in PAGES.items():
        (o.out / name).write_text(page(o.out))
        print(f"results: wrote {o.out / name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
