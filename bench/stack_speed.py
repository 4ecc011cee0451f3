"""The cameras' channel stack: ``cell_base.images.stack_channels`` against ``np.concatenate(axis=2)``, the
baseline, in one run (alternating rounds, medians), with the same bytes checked.

    .venv/bin/python bench/stack_speed.py [--size 128] [--cameras 2] [--calls 500] [--rounds 5]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--cameras", type=int, default=2)
    p.add_argument("--calls", type=int, default=500)
    p.add_argument("--rounds", type=int, default=5)
    o = p.parse_args()
    from cell_base.images import stack_channels
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (o.size, o.size, 3), dtype=np.uint8) for _ in range(o.cameras)]
    assert np.array_equal(stack_channels(images), np.concatenate(images, axis=2))
    ways = {"np.concatenate(axis=2)": lambda: np.concatenate(images, axis=2), "stack_channels": lambda: stack_channels(images)}
    us = {k: [] for k in ways}
    for r in range(o.rounds):
        for name, f in (ways.items() if r % 2 == 0 else reversed(list(ways.items()))):
            t = time.perf_counter()
            for _ in range(o.calls):
                f()
            us[name].append((time.perf_counter() - t) / o.calls * 1e6)
    base = statistics.median(us["np.concatenate(axis=2)"])
    print(f"{o.cameras} x {o.size}x{o.size}x3 uint8, {o.calls} calls x {o.rounds} rounds (medians)")
    for name, v in us.items():
        m = statistics.median(v)
        print(f"{name:24s} {m:8.1f} us per stack   {m / base:.2f} of np.concatenate")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
