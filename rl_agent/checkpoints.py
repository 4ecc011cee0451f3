"""A run directory's saved models: checkpoints (``checkpoints/ckpt_<steps>_steps.zip``, SB3's CheckpointCallback
names) and what is saved beside each, and the newest of them for ``--resume``."""
from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path

TIMELINE = "timeline.jsonl"
"""A run's time line: one JSON line per checkpoint, ``{"env_steps": ..., "train_seconds": ...}``, the training
time (learning only, as the card counts it) that the run had spent when it saved that checkpoint."""


def read_timeline(run: Path) -> list[dict]:
    """The entries of ``RUN/timeline.jsonl`` ([] without one)."""
    path = Path(run) / TIMELINE
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def saved_beside(model_zip: Path, kind: str, final: str) -> Path:
    """The file saved with the model ``model_zip``: ``ckpt_<kind>_<steps>_steps.<ext>`` beside a checkpoint
    ``ckpt_<steps>_steps.zip`` (CheckpointCallback's names), else ``final`` beside a final ``model.zip``."""
    m = re.search(r"_(\d+)_steps\.zip$", model_zip.name)
    return model_zip.with_name(f"ckpt_{kind}_{m.group(1)}_steps{Path(final).suffix}" if m else final)


def newest_checkpoint(path: Path) -> tuple[Path, Path | None]:
    """(model zip, normalisation pkl or None) of the newest save in a run dir, or of a given zip."""
    if path.is_file():
        stats = saved_beside(path, "vecnormalize", "vecnormalize.pkl")
        return path, stats if stats.exists() else None
    if not path.is_dir():
        raise FileNotFoundError(f"nothing to resume at {path}: no such run directory or checkpoint")
    candidates = []
    for z in list((path / "checkpoints").glob("ckpt_*_steps.zip")) + [path / "model.zip"]:
        if z.exists():
            candidates.append((z.stat().st_mtime, z))
    if not candidates:
        raise FileNotFoundError(f"nothing to resume in {path}: no model.zip and no checkpoints/ckpt_*_steps.zip")
    whole = [(t, z) for t, z in candidates if zipfile.is_zipfile(z)]
    for _, z in sorted(set(candidates) - set(whole)):
        print(f"resume: skipping {z}, a torn save (not a whole zip file; the process was killed writing it?)",
              flush=True)
    if not whole:
        raise FileNotFoundError(f"nothing to resume in {path}: every saved model is torn")
    return newest_checkpoint(max(whole)[1])
