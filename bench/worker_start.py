"""Start-up cost of worker processes: the forkserver with ``rl_agent.workers.WORKER_MODULES`` preloaded
(what training and evaluation do) against a plain forkserver (each worker imports torch, SB3 and PyBullet itself).

Each round starts two fresh Python processes in turn, one per variant (the forkserver is started once per process,
so a variant needs a process of its own), alternating which goes first. Each process times, in seconds:

- ``first vecenv``: a 3-worker SubprocVecEnv of Pick cells up to its first reset (the forkserver's start included);
- ``next vecenv``: a second one in the same process (what ``reproduce`` and a test run see from then on);
- ``eval pool``: 4 episodes of a 1-step-trained policy over 2 ``evaluate`` workers.

Medians over the rounds, and preloaded / plain for each figure.

    .venv/bin/python bench/worker_start.py [--rounds 3]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, time
preload = sys.argv[1] == "preloaded"
from rl_agent import workers
if not preload:
    workers.preload_workers = lambda: None
from rl_agent import evaluate, learner
from rl_agent.config import TrainConfig
from rl_agent.train import train
c = TrainConfig(task="pick", tower_height=1, obs="none", max_steps=8)
out = {}
for key in ("first vecenv", "next vecenv"):
    t = time.monotonic()
    venv = learner.in_process_env(c, 3, 0)
    venv.reset()
    out[key] = time.monotonic() - t
    venv.close()
tiny = c.replace(total_steps=16, n_envs=1, n_steps=16, batch_size=16, n_epochs=1, eval_episodes=0, net=(8,))
train(tiny, __import__("pathlib").Path(sys.argv[2]), progress=False, subprocess_envs=False)
t = time.monotonic()
evaluate.run_episodes(sys.argv[2], c.env_kwargs(), 4, workers=2)
out["eval pool"] = time.monotonic() - t
print(json.dumps(out))
"""

VARIANTS = ("preloaded", "plain")


def one(variant: str) -> dict:
    with tempfile.TemporaryDirectory() as run:
        done = subprocess.run([sys.executable, "-c", CHILD, variant, f"{run}/p"], capture_output=True, text=True,
                              check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    got = {v: [] for v in VARIANTS}
    for r in range(args.rounds):
        for v in (VARIANTS if r % 2 == 0 else VARIANTS[::-1]):
            got[v].append(one(v))
    print(f"worker start-up, seconds (medians of {args.rounds} rounds, alternating)")
    print(f"{'figure':<14} {'preloaded':>10} {'plain':>10} {'preloaded / plain':>18}")
    for key in got["plain"][0]:
        pre, plain = (statistics.median(x[key] for x in got[v]) for v in VARIANTS)
        print(f"{key:<14} {pre:>10.2f} {plain:>10.2f} {pre / plain:>18.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
