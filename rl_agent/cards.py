"""Policy cards: ``card.json`` and ``card.md`` in a run directory (command, seed, revision, settings, training
time, evaluation), written at the end of training and whenever an evaluation or a selection adds to them."""
from __future__ import annotations

import json
from pathlib import Path

from cell_base.cards import commands_text
from rl_agent.budgets import FEATURE_BUDGETS, VISUAL

CARD_VERSION = 1


def full_steps(card: dict) -> int | None:
    """The env steps of ``kuka-cell reproduce``'s full budget for this card's policy (None where it has none)."""
    kw = card.get("env_kwargs") or {}
    if (card.get("config") or {}).get("obs") == "latent":
        return VISUAL["budgets"]["full"]["total_steps"].get(kw.get("world", "kuka"))
    return FEATURE_BUDGETS["full"]["total_steps"].get(kw.get("task"))


def budget_label(card: dict) -> str:
    """`` (REDUCED budget: ...)`` where the policy trained on fewer env steps than the full budget, else ``""``."""
    full = full_steps(card)
    if not full or card["env_steps"] >= full:
        return ""
    if card.get("algo", "ppo") in ("ppo", "scripted"):
        return f" (REDUCED budget: the full one is {full:,} env steps)"
    return f" (REDUCED budget against the thesis's PPO one, {full:,} env steps)"


def observation_line(card: dict) -> list[str]:
    """A latent policy's observation and reward (the VAE it sees through), as a card line; none for features."""
    cfg = card.get("config") or {}
    if cfg.get("obs") != "latent":
        return []
    engine = f", encoded by {card['encoder_engine']}" if "encoder_engine" in card else ""
    return [f"- observation: the latent of `{cfg['vae']}` (model_id {str(card.get('vae_model_id', '?'))[:16]}"
            f"{engine}); reward {cfg['reward']}; goal {cfg['goal']}; goal-conditioned {cfg['goal_conditioned']}"]


def write_card(run: Path, card: dict, name: str | None = None) -> None:
    """``card.json`` as given and ``card.md`` for people: how the policy was made and its evaluation rows (a feature
    policy's table rows, or a latent policy's Table 4.2 rows). ``name``: the policy's folder name where ``run`` is
    a temporary folder that will be renamed (default: ``run``'s own name)."""
    (run / "card.json").write_text(json.dumps(card, indent=2) + "\n")
    lines = [f"# Policy card: {name or run.name}", "",
             f"- command: {commands_text(card['command'])}", f"- algorithm: {card['algo']}, seed {card['seed']}",
             f"- revision: {card['revision']}", *observation_line(card),
             f"- env: {json.dumps(card['env_kwargs'])}",
             f"- env steps: {card['env_steps']} ({card['n_envs']} envs), training time {card['train_seconds']} s "
             f"({card['steps_per_second']} steps/s), device {card['device']}{threads_text(card)}{budget_label(card)}",
             *hyperparams_line(card),
             f"- finished: {card['finished']}" + (" (interrupted)" if card["interrupted"] else ""),
             f"- versions: {json.dumps(card['versions'])}"]
    if card.get("note"):
        lines += ["", f"> {card['note']}"]
    ev = card.get("evaluation")
    if ev:
        lines += ["", "## Evaluation (deterministic policy)", "", commands_text(ev.get("command", "")), ""]
        lines += latent_rows(ev["rows"]) if ev.get("table") == "4.2" else feature_rows(ev["rows"])
    (run / "card.md").write_text("\n".join(lines) + "\n")


def hyperparams_line(card: dict) -> list[str]:
    """Which entry of rl_agent/hyperparams gave the run's settings (rl_agent.hyperparams), where one did."""
    h = card.get("hyperparams")
    if not h:
        return []
    over = f"; given on the command line instead: {', '.join(h['overridden'])}" if h["overridden"] else ""
    return [f"- settings from `{h['file']}` entry `{h['entry']}`: {', '.join(h['applied'])}{over}"]


def threads_text(card: dict) -> str:
    """The learner's torch threads, where the card records them (cards written before it did not)."""
    if "torch_threads" not in card:
        return ""
    n = card["torch_threads"]
    return f", {n} torch thread{'s' if n != 1 else ''}"


def feature_rows(rows: list[dict]) -> list[str]:
    lines = ["| test | episodes | success rate | trace | displacement | displ. in successful runs |",
             "|---|---|---|---|---|---|"]
    return lines + [f"| {r['name']} | {r['episodes']} | {r['success_rate']:.4f} | {r['trace']:.2f} | "
                    f"{r['displacement']:.4f} | {r['displacement_success']:.4f} |" for r in rows]


def latent_rows(rows: list[dict]) -> list[str]:
    lines = ["| initial distance | episodes | initial latent | final latent | success (state space) | state distance |",
             "|---|---|---|---|---|---|"]
    return lines + [f"| {r['distance']:g} | {r['episodes']} | {r['initial']:.4f} | {r['final']:.4f} | "
                    f"{r['success_rate']:.3f} | {r['state_initial']:.3f} -> {r['state_final']:.3f} |" for r in rows]
