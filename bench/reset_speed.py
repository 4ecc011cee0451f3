"""Cost of a Kuka reset, keeping the table, floor and arm loaded (KukaCell.reuse_static_world,
the default) against rebuilding the whole world at each reset (the old path), in one run.

Two figures, each in alternating rounds (kept, rebuilt, kept, ...) with medians over rounds,
because this 2-vCPU VM drifts by several percent within a minute:

- ``reset``: milliseconds per ``reset(seed)`` of a Pick cell (3-block tower).
- ``episodes``: environment steps per second over whole episodes of the scripted Pick
  policy (resets included), the mix a learner sees once its episodes are short (about 8 steps).

    .venv/bin/python bench/reset_speed.py [--resets 100] [--episodes 30] [--rounds 5]
"""
from __future__ import annotations

import argparse
import statistics
import time


def make(reuse: bool):
    from kuka_sim.config import CellConfig
    from kuka_sim.worlds import make_cell
    cell = make_cell(CellConfig(task="pick", tower_height=3))
    cell.reuse_static_world = reuse
    cell.reset(seed=0)  # the first reset loads everything on both paths
    return cell


def resets(reuse: bool, n: int) -> float:
    cell = make(reuse)
    t0 = time.perf_counter()
    for seed in range(n):
        cell.reset(seed=seed)
    dt = time.perf_counter() - t0
    cell.close()
    return dt / n * 1e3


def episodes(reuse: bool, n: int) -> float:
    from rl_agent.scripted import ScriptedPolicy
    cell, policy, steps = make(reuse), ScriptedPolicy(), 0
    t0 = time.perf_counter()
    for seed in range(n):
        cell.reset(seed=seed)
        while True:
            result = cell.step(policy.shift(cell.features("none")))
            steps += 1
            if result.terminated or result.truncated:
                break
    dt = time.perf_counter() - t0
    cell.close()
    return steps / dt


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--resets", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--rounds", type=int, default=5)
    opts = parser.parse_args()
    figures = {"reset ms": {True: [], False: []}, "episode steps/s": {True: [], False: []}}
    for r in range(opts.rounds):
        for reuse in (True, False) if r % 2 == 0 else (False, True):
            figures["reset ms"][reuse].append(resets(reuse, opts.resets))
            figures["episode steps/s"][reuse].append(episodes(reuse, opts.episodes))
    print(f"{opts.rounds} rounds, {opts.resets} resets and {opts.episodes} scripted Pick episodes per round and path")
    for name, by in figures.items():
        kept, rebuilt = statistics.median(by[True]), statistics.median(by[False])
        print(f"{name:16s} kept {kept:7.1f}   rebuilt {rebuilt:7.1f}   kept/rebuilt {kept / rebuilt:.2f}   "
              f"(rounds kept {[round(x, 1) for x in by[True]]}, rebuilt {[round(x, 1) for x in by[False]]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
