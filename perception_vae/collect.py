"""``kuka-cell collect OUT``: (o_t, a_t, o_t+1) triples from the simulator for VAE training (see data.py)."""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

import numpy as np

from cell_base.params import DefaultsHelpFormatter
from kuka_sim.config import GRASP_POINTS, CellConfig
from perception_vae.data import CollectionInterrupted, collect, episode_kwargs


def main(args=None, prog="kuka-cell collect") -> int:

    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0],
                                formatter_class=DefaultsHelpFormatter)
    p.add_argument("out", type=Path, help="dataset folder to create (shards + index.json)")
    p.add_argument("--world", choices=("kuka", "reacher"), default="kuka")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--steps", type=int, default=20, help="steps per episode (fewer when an episode ends)")
    p.add_argument("--policy", choices=("random", "unit", "mix"), default="mix",
                   help="exploration: uniform shifts, the signed unit actions, or each step one of them")
    p.add_argument("--unit-scale", type=float, default=0.5, help="unit actions, in normalised action units")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shard-size", type=int, default=500, help="triples per shard file")
    p.add_argument("--image-size", type=int, default=128)

    p.add_argument("--grasp-point", choices=GRASP_POINTS, default=CellConfig.grasp_point,
                   help="Kuka: the cells' X_grip (kuka_sim's CellConfig; the bundled Kuka VAE's data: fingers)")
    p.add_argument("--no-progress", action="store_true")
    o = p.parse_args(args)
    if o.episodes < 1 or o.steps < 1 or o.shard_size < 1 or not 0 < o.unit_scale <= 1:
        print("error: --episodes, --steps and --shard-size must be >= 1 and --unit-scale in (0, 1]", file=sys.stderr)
        return 2


    signals = []

    def on_signal(signum, frame):
        """Ctrl-C or SIGTERM: the collection stops before its next step and keeps what it collected
        (data.collect's should_stop); a second one stops at once."""
        signals.append(signum)
        if len(signals) > 1:
            raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, on_signal)
    old_int = signal.signal(signal.SIGINT, on_signal)
    try:
        # the cell's own check of --image-size, before the progress bar starts, on a cell of this world
        CellConfig(**episode_kwargs(o.world, np.random.default_rng(0), o.image_size))
        index = collect(o.out, o.world, o.episodes, o.steps, o.policy, o.seed, o.shard_size, o.image_size,
                        o.unit_scale, progress=not o.no_progress, grasp_point=o.grasp_point,
                        should_stop=lambda: bool(signals))
    except (FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the output folder cannot be made or written
        print(f"error: cannot write {o.out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except CollectionInterrupted as stop:
        print(f"\ncollect: interrupted after {stop.index['episodes_finished']} of {o.episodes} episodes; {o.out} "
              f"holds {stop.index['triples']} triples and its index.json (marked interrupted): it trains as it is",
              file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"\ncollect: interrupted before anything was written to {o.out}", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
    size = sum(s["bytes"] for s in index["shards"])
    print(f"collect: {index['triples']} triples in {len(index['shards'])} shard(s), {size / 1e6:.1f} MB "
          f"({size / 1e6 / max(o.episodes, 1):.2f} MB an episode) -> {o.out}")
    return 0
