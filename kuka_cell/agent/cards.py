"""Policy cards: ``card.json`` and ``card.md`` in a run directory (command, seed, revision, settings, training
time, evaluation), written at the end of training and whenever an evaluation or a selection adds to them."""
from __future__ import annotations

import json
from pathlib import Path

CARD_VERSION = 1


def write_card(run: Path, card: dict) -> None:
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
        lines += ["", "## Evaluation (deterministic policy)", "", ev.get("command", ""), "",
                  "| test | episodes | success rate | trace | displacement | displ. in successful runs |",
                  "|---|---|---|---|---|---|"]
        for row in ev["rows"]:
            lines.append(f"| {row['name']} | {row['episodes']} | {row['success_rate']:.4f} | {row['trace']:.2f} | "
                         f"{row['displacement']:.4f} | {row['displacement_success']:.4f} |")
    (run / "card.md").write_text("\n".join(lines) + "\n")
