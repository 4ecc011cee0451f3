"""``kuka-cell bundle-policy``: a trained policy copied into the package's models, with its card.

A bundled policy (``rl_agent/models/<name>/``) is a run directory cut down to what acting
needs, plus the card that says how it was made::

    model.zip           the policy (a run's final model, or RUN/best from select-policy)
    normalization.npz   its observation statistics, where it has them
    config.json         the run's settings
    card.json, card.md  the run's card, with ``bundled_from`` (the run it was copied from) and a note

The policy is loaded before anything is written, so a damaged zip, a run without a card or a run
whose card's revision is ``+dirty`` (trained, or resumed, from uncommitted changes) is an error, not
a bundle; the copy is written to a temporary folder and renamed, so an interrupted call leaves no
half-bundled policy. An existing bundle is replaced only with ``--force``.

    .venv/bin/kuka-cell bundle-policy RUN NAME [--note TEXT] [--force]
    .venv/bin/kuka-cell evaluate rl_agent/models/NAME --write-card   # its rows on its card
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path

from rl_agent.bundled_models import MODELS
from rl_agent.cards import write_card
from rl_agent.policy import Policy

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
"""A bundle's name: one folder name, no path."""
FILES = ("model.zip", "normalization.npz", "config.json")
"""What a bundle copies from the run (normalization.npz and config.json where the run has them)."""


def source_name(run: Path) -> str:
    """The run as the card names it: relative to the working folder where it lies under it, else its last two
    parts (a card never holds a machine's absolute path)."""
    resolved = run.resolve()
    try:
        return resolved.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return Path(*resolved.parts[-2:]).as_posix()


def bundle_card(run: Path, note: str | None) -> dict:
    """The run's card with ``bundled_from`` and ``note`` (the given note first, then what the card said)."""
    card = json.loads((run / "card.json").read_text())
    card["bundled_from"] = source_name(run)
    text = " ".join(t for t in (note, card.get("note")) if t)
    if text:
        card["note"] = text
    return card


def bundle(run: Path, name: str, note: str | None = None, models: Path = MODELS, force: bool = False) -> Path:
    """Copy the policy of ``run`` to ``models/name`` (see the module docstring). Returns the bundle's folder."""
    run = Path(run)
    if not NAME.fullmatch(name):
        raise ValueError(f"a bundle's name is one folder name of letters, digits, '.', '_', '-': {name!r}")
    if not (run / "card.json").exists():
        raise FileNotFoundError(f"{run} has no card.json: bundle a finished or stopped run (its card is written "
                                f"when training ends), or RUN/best from select-policy")
    Policy(run)  # loads, or raises PolicyError: nothing is written for a policy that does not load
    revision = str(json.loads((run / "card.json").read_text()).get("revision", "unknown"))
    if "+dirty" in revision or "unknown" in revision:
        raise ValueError(f"{run} was trained from a tree with uncommitted changes or no known revision "
                         f"({revision}): a bundled policy must come from a committed revision; commit, then "
                         f"train (or resume) again")
    dest = Path(models) / name
    if dest.exists() and not force:
        raise FileExistsError(f"{dest} exists (--force replaces it)")
    tmp = dest.with_name(f".{name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for f in FILES:
        if (run / f).exists():
            shutil.copyfile(run / f, tmp / f)
    write_card(tmp, bundle_card(run, note), name=name)
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)
    return dest


def main(args=None, prog="kuka-cell bundle-policy") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="a train-agent run directory, or RUN/best from select-policy")
    p.add_argument("name", help="the bundle's folder name under --models")
    p.add_argument("--note", help="what the card should say about this policy (kept before the card's own note)")
    p.add_argument("--models", type=Path, default=MODELS, help="where bundles live (default: the package's models)")
    p.add_argument("--force", action="store_true", help="replace a bundle of that name")
    o = p.parse_args(args)
    try:
        dest = bundle(o.run, o.name, o.note, o.models, o.force)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:  # PolicyError is a ValueError
        print(f"error: {exc}", file=sys.stderr)
        return 2
    card = json.loads((dest / "card.json").read_text())
    print(f"bundle-policy: {card['bundled_from']} -> {dest} ({card['env_steps']:,} env steps, seed {card['seed']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
