"""``kuka-cell reproduce TABLE --budget small|full``: train what a thesis table needs (3.2, 3.4, 3.5, 4.2), then evaluate it.

Tables (the thesis, sections 3.5 and 4.5):

- ``table-3.4``: Pick, trained on a 3-block tower, tested on 3, 4, 2 and row: ``sens``, ``none``, ``sens, no gr``
  and ``all`` (its blocks padded to ``all_max_blocks``, so it is tested beyond its training height too; the
  thesis, whose ``all`` vector grows with the blocks, reports it on the training height only).
- ``table-3.2``: Place, trained on 4, tested on 3, 4 and 8: ``sens, relative, no gr``, ``none, absolute``,
  ``sens, relative``, ``sens, absolute`` and ``all, absolute``.
- ``table-3.5``: Pick, the lambda sweep of eq. 3.8 (``none`` at 0, 1/36, 1/25, 1/16; ``sens`` at 0, 1/25).
- ``eq-3.8``: what eq. 3.8's chi of a block is, measured: Pick 3, ``none``, lambda = 1/36, trained once with
  ``chi=position`` and once with ``chi=pose`` (kuka_sim.reward), tested on 3 and 2.
- ``fig-3.5``: PPO against DDPG on Pick 3, ``none`` (Figure 3.5 compares their cumulative rewards on Pick):
  ``curves.png`` is the figure, the table their success.
- ``table-4.2``: the visual loop (Chapter 4): PPO on VAE latents of the goal-image reach
  tasks, Kuka (tested 1, 2, 4, 5 blocks from the goal) and Reacher (30..160 degrees), for
  ``vanilla, hand-crafted``, ``vanilla, state-similarity`` and ``action, state-similarity``;
  initial/final latent distance, final/initial, and success in the state space
  (rl_agent.visual_eval). The VAEs are inputs, not trained here: ``--vaes DIR`` holds
  ``{kuka,reacher}-{vanilla,action}/model.pt`` as ``kuka-cell train-vae`` writes them
  (default ``runs/vae``; see README "Learning from pictures").

``small`` is a reduced budget: each policy trains in about 10 to 15 minutes on 2 cores (a table's
headline pair in about 30); every table it writes says so. Table 3.5 trains six policies, so its ``small``
gives each half the steps of the other tables' (30k instead of 60k: at 60k it took about an hour).
``full`` is the real reproduction (more steps, 2000 evaluation episodes like the thesis; scales with
cores via ``--n-envs``).
``--chi`` sets eq. 3.8's chi of the policies that do not fix it themselves; ``--only NAME`` trains and
evaluates only the named policies of a table. Runs are kept in ``OUT/<policy>`` and reused: a finished run is evaluated again, an
interrupted one resumed. Output: ``OUT/table.md``, ``table.csv``, ``results.json``,
``curves.png`` (TensorBoard scalars) and one execution strip PNG per policy.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import get_args

from cell_base.outputs import output_dir_problem
from kuka_sim.config import GRASP_POINTS, WORLD_RULES, Chi, ReacherBounds
from rl_agent import grid
from rl_agent.budgets import FEATURE_BUDGETS, VISUAL
from rl_agent.config import TrainConfig
from rl_agent.evaluate import breakdown_lines, evaluate
from rl_agent.train import learner_threads, train
from rl_agent.visual_eval import evaluate_visual, markdown
from thesis_harness.curves import plot_curves
from thesis_harness.evaluate import markdown_table, write_csv
from thesis_harness.seeds import across_seeds, heading, load_cards
from thesis_harness.seeds import markdown as seeds_markdown
from thesis_harness.strip import execution_strip
from thesis_harness.thesis import THESIS_TABLE_4_2

BUDGETS = FEATURE_BUDGETS
TABLES = {
    "table-3.4": {
        "policies": [("pick3-sens", dict(task="pick", tower_height=3, obs="sens")),
                     ("pick3-none", dict(task="pick", tower_height=3, obs="none")),
                     ("pick3-sens_no_gr", dict(task="pick", tower_height=3, obs="sens_no_gr")),
                     ("pick3-all", dict(task="pick", tower_height=3, obs="all"))],
        "tests": [{"heights": [3, 4, 2], "layouts": ["tower"]}, {"heights": [1], "layouts": ["row"]}],
    },
    "table-3.2": {
        "policies": [("place4-rel-sens_no_gr", dict(task="place", layout="relative", tower_height=4, obs="sens_no_gr")),
                     ("place4-abs-none", dict(task="place", layout="absolute", tower_height=4, obs="none")),
                     ("place4-rel-sens", dict(task="place", layout="relative", tower_height=4, obs="sens")),
                     ("place4-abs-sens", dict(task="place", layout="absolute", tower_height=4, obs="sens")),
                     ("place4-abs-all", dict(task="place", layout="absolute", tower_height=4, obs="all"))],
        "tests": [{"heights": [3, 4, 8], "layouts": None}],
    },
    "table-3.5": {
        "total_steps": {"small": {"pick": 30_000}},  # six policies in about 30 minutes (budget's own: 60k)
        "policies": [(f"pick3-{obs}-lam{name}", dict(task="pick", tower_height=3, obs=obs, lam=lam))
                     for obs, lams in (("none", ((0.0, "0"), (1 / 36, "1_36"), (1 / 25, "1_25"), (1 / 16, "1_16"))),
                                       ("sens", ((0.0, "0"), (1 / 25, "1_25"))))
                     for lam, name in lams],
        "tests": [{"heights": [3, 2], "layouts": ["tower"]}],
    },
    "eq-3.8": {
        "total_steps": {"small": {"pick": 40_960}},  # two policies; the steps of the first measured comparison
        "policies": [(f"pick3-none-lam1_36-{chi}", dict(task="pick", tower_height=3, obs="none", lam=1 / 36, chi=chi))
                     for chi in ("position", "pose")],
        "tests": [{"heights": [3, 2], "layouts": ["tower"]}],
    },
    "fig-3.5": {
        "total_steps": {"small": {"pick": 40_960}},  # two policies
        "policies": [(f"pick3-none-{algo}", dict(task="pick", tower_height=3, obs="none", algo=algo))
                     for algo in ("ppo", "ddpg")],
        "tests": [{"heights": [3], "layouts": ["tower"]}],
    },
}


def table_steps(table: str, budget: str, task: str) -> int:
    """Training steps of each policy of ``table`` under ``budget`` (a table may set its own)."""
    own = TABLES[table].get("total_steps", {}).get(budget, {})
    return own.get(task, BUDGETS[budget]["total_steps"][task])




def reproduce_visual(opts) -> int:
    """Table 4.2 (see the module docstring)."""

    budget = VISUAL["budgets"][opts.budget]
    bounds = "" if opts.reacher_bounds == TrainConfig.reacher_bounds else f"-reacher-{opts.reacher_bounds}"
    out = opts.out or Path("runs") / "reproduce" / f"table-4.2-{opts.budget}{bounds}"
    out.mkdir(parents=True, exist_ok=True)
    episodes = opts.episodes or budget["episodes"]
    reduced = opts.budget != "full" or opts.steps is not None or opts.episodes is not None
    banner = ("reproduce table-4.2, budget " + opts.budget +
              (" (REDUCED: far fewer training steps and evaluation episodes than the thesis)" if reduced else ""))
    print(banner, flush=True)
    worlds = opts.worlds or list(VISUAL["worlds"])
    missing = [str(opts.vaes / f"{w}-{k}" / "model.pt") for w in worlds for k in ("vanilla", "action")
               if not (opts.vaes / f"{w}-{k}" / "model.pt").exists()]
    if missing:
        print(f"error: VAE checkpoint(s) missing: {', '.join(missing)} (train them with kuka-cell train-vae, "
              f"or pass --vaes DIR)", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    rows, runs, times = [], [], {}
    for world in worlds:
        for kind, reward in VISUAL["policies"]:
            name = f"{world} {kind}, {reward}"
            limits = {"reacher_bounds": opts.reacher_bounds} if WORLD_RULES[world].joint_bounds else {}
            config = TrainConfig(world=world, task="reach", obs="latent", reward=reward, goal="fixed", **limits,
                                 vae=str(opts.vaes / f"{world}-{kind}" / "model.pt"), max_steps=VISUAL["max_steps"],
                                 seed=opts.seed, n_envs=opts.n_envs, n_steps=opts.rollout,
                                 batch_size=min(256, opts.rollout), eval_episodes=0, grasp_point=opts.grasp_point,
                                 total_steps=opts.steps or budget["total_steps"][world])
            run = out / name.replace(", ", "-").replace(" ", "-")
            runs.append(run)
            stop = _train_if_needed(name, run, config, opts, "table-4.2")
            if stop is not None:
                return stop
            times[name] = json.loads((run / "card.json").read_text())["train_seconds"]
            print(f"== {name}: evaluating over {episodes} episodes per initial distance", flush=True)
            rows += evaluate_visual(run, VISUAL["worlds"][world], episodes, seed=0, name=name)
    md = markdown(rows, THESIS_TABLE_4_2)
    header = [f"# Table 4.2, budget {opts.budget}" + (" (reduced)" if reduced else ""), "",
              f"Command: `{_command('table-4.2', opts, opts.grasp_point)}`; {episodes} "
              f"evaluation episodes per initial distance (evaluation seed 0), {VISUAL['max_steps']} observations per "
              f"episode, one fixed goal (Kuka: grasp point (0.55, 0, 0.3); Reacher: joints (0, 1) rad); Reacher's "
              f"joint limits {opts.reacher_bounds} (CellConfig.reacher_bounds); wall time "
              f"{time.monotonic() - t0:.0f} s. Initial distance: Kuka blocks, Reacher degrees. Latent distances are "
              f"each in its own VAE's latent space. Training (env steps, seconds): "
              + ", ".join(f"{n} {json.loads((r / 'card.json').read_text())['env_steps']} / {times[n]:.0f} s"
                          for n, r in zip(times, runs)) + ".", ""]
    (out / "table.md").write_text("\n".join(header) + md + "\n")
    (out / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    plot_curves(runs, out / "curves.png", tags=("episode/final_latent_distance", "episode/success_rate",
                                                "rollout/ep_rew_mean"))
    print(md)
    print(f"reproduce: wrote {out / 'table.md'}, results.json and curves.png", flush=True)
    return 0


def _train_if_needed(name: str, run: Path, config: TrainConfig, opts, table: str) -> int | None:
    """Train (or resume) ``run`` unless it finished with ``config``; an exit code when reproduce must stop."""

    try:
        state = _needs_training(run, config)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if state == "done":
        return None
    print(f"== {name}: {'resuming' if state == 'resume' else 'training'} for {config.total_steps} env steps", flush=True)
    card = train(config, run, resume=run if state == "resume" else None, progress=not opts.no_progress,
                 command=_command(table, opts, config.grasp_point))
    if card["interrupted"]:
        print(f"reproduce: interrupted while training {name}; run the same command again to resume", flush=True)
        return 0
    return None


def write_results(out: Path, results: list[dict]) -> None:
    """``table.csv`` and ``results.json``, each row naming its run by its name in OUT (not this machine's path:
    the outputs are kept in docs/results)."""
    results = [{**r, "policy": Path(r["policy"]).name} for r in results]
    write_csv(out / "table.csv", results)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")


def _command(table: str, opts, grasp_point: str) -> str:
    """The reproduce command line that made a table (and its policies' cards): every setting that changes the result
    (not the output folder or the progress bar)."""
    seeds = f"--seeds {' '.join(map(str, seeds_of(opts)))}" if getattr(opts, "seeds", None) else f"--seed {opts.seed}"
    words = [f"kuka-cell reproduce {table} --budget {opts.budget} {seeds} --grasp-point {grasp_point}"]
    for flag, value, default in (("--n-envs", opts.n_envs, 0), ("--episodes", opts.episodes, None),
                                 ("--steps", opts.steps, None), ("--rollout", opts.rollout, 512)):
        if value != default:
            words.append(f"{flag} {value}")
    if table == "table-4.2":
        words.append(f"--vaes {opts.vaes}" + (f" --worlds {' '.join(opts.worlds)}" if opts.worlds else ""))
        if opts.reacher_bounds != TrainConfig.reacher_bounds:
            words.append(f"--reacher-bounds {opts.reacher_bounds}")
    else:
        if opts.chi != TrainConfig.chi and any("chi" not in spec for _, spec in selected_policies(opts)):
            words.append(f"--chi {opts.chi}")
        if opts.only:
            words.append(f"--only {' '.join(opts.only)}")
    return " ".join(words)


def _needs_training(run: Path, config: TrainConfig) -> str:
    """'train', 'resume' or 'done' for the run directory of ``config``."""
    card_path = run / "card.json"
    if not (run / "model.zip").exists() or not card_path.exists():
        return "train"
    card = json.loads(card_path.read_text())
    try:  # a card written before a setting existed holds that setting's default (grasp_point: link, from_dict)
        same = TrainConfig.from_dict(card.get("config") or {}).as_dict() == config.as_dict()
    except (TypeError, ValueError):
        same = False
    if not same:
        raise ValueError(f"{run} holds a policy trained with other settings; use another --out")
    return "done" if card.get("finished") else "resume"


def _options_problem(opts) -> str | None:
    """What is wrong with reproduce's numbers or output folder, or None (an explicit 0 is refused, not read as
    "the budget's")."""

    for name in ("steps", "episodes"):
        if getattr(opts, name) is not None and getattr(opts, name) < 1:
            return f"--{name} must be >= 1 (leave it out for the budget's), got {getattr(opts, name)}"
    if opts.ray and opts.table == "table-4.2":
        return "--ray trains the policies of the tables 3.x and eq-3.8 (table-4.2 trains in this process)"
    if opts.seeds and (opts.table == "table-4.2" or min(opts.seeds) < 0):
        return f"--seeds takes seeds >= 0, for the tables 3.x (Table 4.2: one --seed), got {opts.seeds}"
    if opts.only:
        if opts.table not in TABLES:
            return f"--only is for the tables 3.x and eq-3.8, got {opts.table}"
        names = [n for n, _ in TABLES[opts.table]["policies"]]
        unknown = [n for n in opts.only if n not in names]
        if unknown:
            return f"--only: {opts.table} has no policy {', '.join(unknown)} (its policies: {', '.join(names)})"
    if opts.n_envs < 0 or opts.rollout < 1 or opts.seed < 0:
        return (f"--n-envs must be >= 0, --rollout >= 1 and --seed >= 0, got {opts.n_envs}, {opts.rollout} and "
                f"{opts.seed}")
    return output_dir_problem(opts.out) if opts.out is not None else None


def main(args=None, prog="kuka-cell reproduce") -> int:

    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    parser.add_argument("table", choices=sorted(TABLES) + ["table-4.2"])
    parser.add_argument("--budget", choices=sorted(BUDGETS), default="small")
    parser.add_argument("--out", type=Path, default=None, help="results directory (default runs/reproduce/TABLE-BUDGET)")
    parser.add_argument("--seed", type=int, default=1, help="training seed of every policy")
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="tables 3.x: train every policy once per seed (runs OUT/<policy>-s<seed>) and report each "
                             "row over the seeds: the mean with its 95%% t-interval and the seeds' range "
                             "(thesis_harness.seeds)")
    parser.add_argument("--n-envs", type=int, default=0, help="parallel environments (0: one per core)")
    parser.add_argument("--episodes", type=int, default=None, help="evaluation episodes per test (default by budget)")
    parser.add_argument("--steps", type=int, default=None,
                        help="training steps per policy instead of the budget's (marks the table reduced)")
    parser.add_argument("--rollout", type=int, default=512, help="PPO steps per environment per update")
    parser.add_argument("--grasp-point", choices=GRASP_POINTS, default="fingers",
                        help="the Kuka cells' X_grip (kuka_sim's CellConfig; fingers: midway between the finger tips, "
                             "the default; link: the first default, 2.4 cm off them)")
    parser.add_argument("--chi", choices=get_args(Chi), default=TrainConfig.chi,
                        help="eq. 3.8's chi of the policies that do not fix it (tables 3.x): a block's position or "
                             "its pose (kuka_sim.reward)")
    parser.add_argument("--only", nargs="+", metavar="POLICY", default=None,
                        help="train and evaluate only these policies of the table (tables 3.x and eq-3.8)")
    parser.add_argument("--ray", metavar="auto|ADDRESS", default=None,
                        help="tables 3.x: train the policies (every seed) as Ray tasks, each with the CPUs of its "
                             "environments, then evaluate here: auto starts a Ray of this machine on the loopback "
                             "address, ADDRESS joins a cluster (rl_agent.grid)")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--vaes", type=Path, default=Path("runs/vae"),
                        help="table-4.2: folder with {kuka,reacher}-{vanilla,action}/model.pt")
    parser.add_argument("--worlds", nargs="+", choices=("kuka", "reacher"), default=None,
                        help="table-4.2: only these worlds (default both)")
    parser.add_argument("--reacher-bounds", choices=get_args(ReacherBounds), default=TrainConfig.reacher_bounds,
                        help="table-4.2: the Reacher's joint limits, open or the thesis's (no path through the "
                             "board's centre; kuka_sim's CellConfig.reacher_bounds)")
    opts = parser.parse_args(args)
    if problem := _options_problem(opts):
        print(f"error: {problem}", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(learner_threads())  # as kuka-cell train-agent (the evaluations set their own)
    if opts.table == "table-4.2":
        return reproduce_visual(opts)

    return reproduce_features(opts)


def selected_policies(opts) -> list[tuple[str, dict]]:
    """The policies of ``opts.table`` to train and evaluate: all of them, or those ``--only`` names."""
    policies = TABLES[opts.table]["policies"]
    return [(n, spec) for n, spec in policies if not opts.only or n in opts.only]


def seeds_of(opts) -> list[int]:
    """The training seeds: ``--seeds``, or the one ``--seed``."""
    return list(dict.fromkeys(opts.seeds)) if opts.seeds else [opts.seed]


def run_name(name: str, seed: int, opts) -> str:
    """A policy's run folder in OUT: its name, with ``-s<seed>`` when several seeds are trained."""
    return f"{name}-s{seed}" if len(seeds_of(opts)) > 1 else name


def reproduce_features(opts) -> int:
    """Tables 3.2, 3.4 and 3.5 (see the module docstring), each policy for every training seed."""
    table, budget = TABLES[opts.table], BUDGETS[opts.budget]
    out = opts.out or Path("runs") / "reproduce" / f"{opts.table}-{opts.budget}"
    out.mkdir(parents=True, exist_ok=True)
    episodes = opts.episodes or budget["episodes"]
    reduced = opts.budget != "full" or opts.steps is not None or opts.episodes is not None
    banner = (f"reproduce {opts.table}, budget {opts.budget}" +
              (" (REDUCED: fewer training steps and evaluation episodes than the thesis; not a full reproduction)"
               if reduced else ""))
    print(banner, flush=True)
    t0 = time.monotonic()
    planned = [(out / run_name(name, seed, opts), feature_config(opts, seed, spec))
               for seed in seeds_of(opts) for name, spec in selected_policies(opts)]
    if opts.ray and (stop := train_on_ray(planned, opts)) is not None:
        return stop
    results, runs = [], []
    for run, config in planned:
        runs.append(run)
        stop = _train_if_needed(run.name, run, config, opts, opts.table)
        if stop is not None:
            return stop
        print(f"== {run.name}: evaluating over {episodes} episodes per test", flush=True)
        for test in table["tests"]:
            results += evaluate(run, episodes, (0,), test["heights"], test["layouts"], opts.n_envs)
        execution_strip(run, out / f"strip-{run.name}.png")
    md = markdown_table(results) + "\n\nHow the episodes ended:\n\n" + breakdown_lines(results)
    md += _across_seeds(out, opts, results, runs)
    header = [f"# {opts.table}, budget {opts.budget}" + (" (reduced)" if reduced else ""), "",
              f"Command: `{_command(opts.table, opts, opts.grasp_point)}`; "
              f"{episodes} evaluation episodes per test (evaluation seed 0); wall time "
              f"{time.monotonic() - t0:.0f} s (a finished run is reused, not trained again). " + _training_line(runs),
              "Displacement is in metres (summed over the surrounding blocks); the thesis does not state its unit.", ""]
    (out / "table.md").write_text("\n".join(header) + md + "\n")
    write_results(out, results)
    plot_curves(runs, out / "curves.png")
    print(banner)
    print(md)
    print(f"reproduce: wrote {out / 'table.md'}, table.csv, results.json, curves.png and the strips", flush=True)
    return 0


def feature_config(opts, seed: int, spec: dict) -> TrainConfig:
    """The settings of one policy of a table 3.x for one training seed."""
    return TrainConfig(seed=seed, n_envs=opts.n_envs, n_steps=opts.rollout, batch_size=min(256, opts.rollout),
                       eval_episodes=0, grasp_point=opts.grasp_point,
                       total_steps=opts.steps or table_steps(opts.table, opts.budget, spec["task"]),
                       **{"chi": opts.chi, **spec})


def train_task(config: dict, run: str, resume: bool, command: str) -> bool:
    """One policy's training as a Ray task (rl_agent.grid): whether it was interrupted."""
    import torch

    torch.set_num_threads(learner_threads())
    card = train(TrainConfig.from_dict(config), Path(run), resume=Path(run) if resume else None, progress=False,
                 command=command)
    return bool(card["interrupted"])


def train_on_ray(planned: list[tuple[Path, TrainConfig]], opts) -> int | None:
    """``--ray``: train every run of ``planned`` that is not finished as a Ray task, each with the CPUs of its
    environments; an exit code when reproduce must stop (a refused run, or Ctrl-C), else None (evaluate next)."""
    tasks = []
    for run, config in planned:
        try:
            state = _needs_training(run, config)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if state != "done":
            tasks.append(grid.Task(name=run.name, function="thesis_harness.reproduce:train_task",
                                   kwargs={"config": config.as_dict(), "run": str(run), "resume": state == "resume",
                                           "command": _command(opts.table, opts, config.grasp_point)},
                                   cpus=grid.cpus_for(config.n_envs)))
    if not tasks:
        return None
    interrupted = grid.run(tasks, opts.ray)
    if any(flag is not False for flag in interrupted):
        print("reproduce: interrupted while training on Ray; run the same command again to resume", flush=True)
        return 0
    return None


def _training_line(runs: list[Path]) -> str:
    """Each run's training as its card records it: env steps and seconds."""
    cards = {r.name: json.loads((r / "card.json").read_text()) for r in runs}
    return ("Training per policy (env steps / seconds): "
            + ", ".join(f"{n} {c['env_steps']} / {c.get('train_seconds', 0):.0f} s" for n, c in cards.items()) + ".")


def _across_seeds(out: Path, opts, results: list[dict], runs: list[Path]) -> str:
    """With several seeds: each policy's rows over its seeds (thesis_harness.seeds: mean and t-interval, range),
    also kept as ``seeds.json`` (the format ``kuka-cell results`` reads from docs/results/chapter3/seeds/)."""
    if len(seeds_of(opts)) < 2:
        return ""
    rows = across_seeds(results, load_cards(runs))
    named = [{**r, "policy": str(Path(r["policy"]).name)} for r in results]
    (out / "seeds.json").write_text(json.dumps({"command": _command(opts.table, opts, opts.grasp_point),
                                                "runs": named, "across_seeds": rows}, indent=2) + "\n")
    return f"\n\n{heading(rows)}\n\n{seeds_markdown(rows)}" if rows else ""
