"""Policy cards: ``card.json`` and ``card.md`` in a run directory (command, seed, revision, settings, training
time, evaluation), written at the end of training and whenever an evaluation or a selection adds to them."""
from __future__ import annotations

import json
from pathlib import Path

CARD_VERSION = 1


def write_card(run: Path, card: dict) -> None:
    """``card.json`` as given and ``card.md`` for people: how the policy was made and its evaluation rows (a feature
    policy's table rows, or a latent policy's Table 4.2 rows)."""
    (run / "card.json").write_text(json.dumps(card, indent=2) + "\n")
    lines = [f"# Policy card: {run.name}", "",
             f"- command: `{card['command']}`", f"- algorithm: {card['algo']}, seed {card['seed']}",
             f"- revision: {card['revision']}",
             f"- env: {json.dumps(card['env_kwargs'])}",
             f"- env steps: {card['env_steps']} ({card['n_envs']} envs), training time {card['train_seconds']} s "
             f"({card['steps_per_second']} steps/s), device {card['device']}",
             f"- finished: {card['finished']}" + (" (interrupted)" if card["interrupted"] else ""),
             f"- versions: {json.dumps(card['versions'])}"]
    if card.get("note"):
        lines += ["", f"> {card['note']}"]
    ev = card.get("evaluation")
    if ev:
        lines += ["", "## Evaluation (deterministic policy)", "", ev.get("command", ""), ""]
        lines += latent_rows(ev["rows"]) if ev.get("table") == "4.2" else feature_rows(ev["rows"])
    (run / "card.md").write_text("\n".join(lines) + "\n")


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
