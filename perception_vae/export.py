"""``kuka-cell export-vae CHECKPOINT OUT``: a deployable copy of a VAE checkpoint (no optimiser state; same model_id)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cell_base.outputs import output_file_problem


def main(args=None, prog="kuka-cell export-vae") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", type=Path, help="a train-vae checkpoint (RUN/model.pt)")
    p.add_argument("out", type=Path, help="where to write the exported checkpoint")
    p.add_argument("--metrics", type=Path, default=None,
                   help="an eval-vae metrics.json: its row for this checkpoint goes into the card")
    o = p.parse_args(args)
    from perception_vae.model import CheckpointError, export_checkpoint
    if o.out.exists():
        print(f"error: {o.out} exists; not overwriting", file=sys.stderr)
        return 2
    if o.metrics is not None and (problem := metrics_problem(o.metrics, o.checkpoint)):
        print(f"error: {problem}", file=sys.stderr)  # before anything is written: a card without its metrics
        return 2

    try:
        o.out.parent.mkdir(parents=True, exist_ok=True)
        if problem := output_file_problem(o.out):  # torch.save's own error is a RuntimeError from C++
            raise OSError(problem)
        info = export_checkpoint(o.checkpoint, o.out)
    except (CheckpointError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    write_card(o.checkpoint, o.out, info, o.metrics)
    print(f"export-vae: {o.out} ({info['bytes'] / 1e6:.1f} MB), model_id {info['model_id']}; card beside it")
    return 0


def metrics_rows(metrics: Path, src: Path) -> list[dict]:
    """The rows of an eval-vae metrics.json for the checkpoint ``src``."""

    return [r for r in json.loads(metrics.read_text()) if Path(r["checkpoint"]).resolve() == Path(src).resolve()]


def metrics_problem(metrics: Path, src: Path) -> str | None:
    """Why ``--metrics`` cannot give the card its eval-vae row (a missing or foreign file, no row for ``src``)."""
    try:
        rows = metrics_rows(metrics, src)
    except OSError as exc:
        return f"cannot read --metrics {metrics}: {exc.strerror or exc}"
    except (ValueError, TypeError, KeyError) as exc:
        return f"--metrics {metrics} is not an eval-vae metrics.json ({type(exc).__name__}: {exc})"
    if not rows:
        return f"--metrics {metrics} has no row for {src} (eval-vae it first, with this checkpoint path)"
    return None


def write_card(src: Path, out: Path, info: dict, metrics: Path | None) -> None:
    """card.json / card.md beside ``out``: the training run's card (command, seed, revision, data, ...), the
    model_id, and the eval-vae row of this checkpoint when ``metrics`` is given."""

    run_card = src.parent / "card.json"
    card = json.loads(run_card.read_text()) if run_card.exists() else {}
    card.update({"exported_from": str(src), "model_id": info["model_id"], "bytes": info["bytes"]})
    for d in card.get("data", []):  # how each collected dataset was made (its index.json)
        index = Path(d) / "index.json"
        if index.exists():
            i = json.loads(index.read_text())
            card.setdefault("data_made_by", []).append(
                f"kuka-cell collect {d} --world {i['world']} --episodes {i['episodes']} --steps {i['steps']} "
                f"--policy {i['policy']} --seed {i['seed']}"
                + (f" --grasp-point {i['grasp_point']}" if i.get("grasp_point") else "") + f" ({i['triples']} triples)")
    if metrics is not None:
        card["eval_vae"] = metrics_rows(metrics, src)[0]
    (out.parent / "card.json").write_text(json.dumps(card, indent=2) + "\n")
    lines = [f"# VAE card: {out.parent.name}", "",
             f"- command: `{card.get('command', '?')}`; exported with `kuka-cell export-vae {src} {out}`",
             f"- kind {card.get('vae_kind', '?')}, seed {card.get('seed', '?')}, revision {card.get('revision', '?')}",
             f"- data: {'; '.join(card.get('data_made_by', card.get('data', [])))}",
             f"- {card.get('parameters', '?')} parameters; {card.get('steps', '?')} steps "
             f"(+{card.get('action_steps', 0)} action-VAE steps), {card.get('images_seen', '?')} images, "
             f"{card.get('train_seconds', '?')} s on {card.get('device', '?')} (reduced budget: a CPU, minutes)",
             f"- held-out reconstruction MSE per pixel: {card.get('heldout_mse_per_pixel', float('nan')):.5f}",
             f"- model_id {info['model_id']}, {info['bytes'] / 1e6:.1f} MB"]
    if "eval_vae" in card:
        e = card["eval_vae"]
        lines.append(f"- eval-vae ({e['observations']} held-out observations): triplet order {e['triplet_order']:.3f}, "
                     f"triangle violations {e['triangle_violation_rate']:.3f}, Spearman {e['spearman']:.3f}, "
                     f"action alignment {e.get('action_alignment', float('nan')):.3f}"
                     + (f"; gripper only: triplet order {e['gripper_triplet_order']:.3f}, triangle violations "
                        f"{e['gripper_triangle_violation_rate']:.3f}, Spearman {e['gripper_spearman']:.3f}"
                        if "gripper_spearman" in e else ""))
    (out.parent / "card.md").write_text("\n".join(lines) + "\n")
