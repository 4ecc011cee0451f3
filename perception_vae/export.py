"""``kuka-cell export-vae CHECKPOINT OUT``: a deployable copy of a VAE checkpoint (no optimiser state; same model_id)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(args=None, prog="kuka-cell export-vae") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", type=Path, help="a train-vae checkpoint (RUN/model.pt)")
    p.add_argument("out", type=Path, help="where to write the exported checkpoint")
    o = p.parse_args(args)
    from .model import CheckpointError, export_checkpoint

    if o.out.exists():
        print(f"error: {o.out} exists; not overwriting", file=sys.stderr)
        return 2
    try:
        o.out.parent.mkdir(parents=True, exist_ok=True)
        info = export_checkpoint(o.checkpoint, o.out)
    except (CheckpointError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"export-vae: {o.out} ({info['bytes'] / 1e6:.1f} MB), model_id {info['model_id']}")
    return 0
