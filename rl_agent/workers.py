"""Where training's processes run: CPU affinity for lockstep cells and SubprocVecEnv workers (``--cpu-affinity``),
and what those workers (and the evaluation's) start with (:func:`preload_workers`).

Lockstep work hands over between processes every step: the learner waits while the cells
step, and the cells wait while the learner picks actions. On this project's 2-vCPU VM such
hand-overs ran faster when the two sides shared a CPU, or when each worker kept one CPU, than
when the OS moved them between CPUs. The likely cause is the cost of waking an idle vCPU; that
is not established. Measured, each in the same run (``bench/agent_speed.py``):

- in-process PPO, 2 SubprocVecEnv workers pinned: 1.22x the steps/s of unpinned workers
  (207.5 against 170.4); through the graph, 2 cells pinned: 1.10x (186.7 against 170.4);
- through the graph, one cell on the learner's CPU: 0.86 and 0.78 of in-process against 0.65 and
  0.70 unpinned in a slow period of the VM; no difference in a fast one (0.79 against 0.80).

Pinning changes no result: the same seeds give the same episodes wherever they run.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os

from rl_agent.config import CPU_AFFINITIES

WORKER_MODULES = ("__main__", "stable_baselines3.common.vec_env.subproc_vec_env", "rl_agent.envs",
                  "rl_agent.latent", "rl_agent.workers", "rl_agent.evaluate")
"""What the forkserver imports once, before it forks any worker: SB3's SubprocVecEnv worker (torch with it), the
environments and the evaluation's episode runner. ``__main__`` is multiprocessing's own default."""


def preload_workers() -> None:
    """Have the forkserver (SB3's SubprocVecEnv workers and ``evaluate``'s pool fork from it) import
    :data:`WORKER_MODULES` once, so that a worker is a fork of a process that has them, not a fresh import of
    torch and PyBullet. ``bench/worker_start.py`` measures it. Takes effect where the forkserver has not started
    yet (it is started once per process); calling it again changes nothing."""
    multiprocessing.set_forkserver_preload(list(WORKER_MODULES))


def _placeable_cpus(mode: str) -> list[int]:
    """The CPUs that ``mode`` may pin processes to: this process's, when ``auto`` and there are two or
    more (pinning to the only CPU changes nothing); else none."""
    if mode not in CPU_AFFINITIES:
        raise ValueError(f"cpu affinity must be one of {', '.join(CPU_AFFINITIES)}, got {mode!r}")
    if mode == "none" or not hasattr(os, "sched_setaffinity"):
        return []
    cpus = sorted(os.sched_getaffinity(0))
    return cpus if len(cpus) >= 2 else []




@contextlib.contextmanager
def pinned(n_cells: int, mode: str = "auto", perception: bool = False):
    """The CPUs of the ``n_cells`` feature cells that training is about to launch (None: not pinned),
    while the block runs. ``auto``, with two or more CPUs:

    - one cell: this process (the learner) and the cell on the first CPU, this process's CPUs given
      back on exit. In lockstep the learner and a cell never compute at once, so on one CPU each
      hand-over is a context switch instead of a wake-up on the other CPU;
    - several cells: cell i on CPU (i - 1) mod n, the learner unpinned (as :func:`worker_factories`);
      pinning the learner with cell 1 was about 20 % slower with 2 cells on 2 CPUs;
    - cells with a perception_node (``perception``): not pinned. A camera step overlaps rendering one
      image with receiving the other; all on one CPU, the reward lockstep ran at 0.69 of the
      images-only rate against 0.74 placed by the OS (``bench/perception_speed.py --one-cpu``).

    ``none``: the OS places everything."""
    cpus = _placeable_cpus(mode)
    if not cpus or n_cells < 1 or perception:
        yield None
        return
    if n_cells > 1:
        yield [cpus[i % len(cpus)] for i in range(n_cells)]
        return
    os.sched_setaffinity(0, {cpus[0]})
    try:
        yield [cpus[0]]
    finally:
        os.sched_setaffinity(0, cpus)


class _OnCpu:
    """An env factory that pins the worker process it runs in to one CPU first (picklable: SB3's
    SubprocVecEnv sends factories to forkserver workers with cloudpickle)."""

    def __init__(self, make, cpu: int):
        self.make, self.cpu = make, cpu

    def __call__(self):
        os.sched_setaffinity(0, {self.cpu})
        return self.make()


def worker_factories(factories: list, mode: str = "auto") -> list:
    """``auto``, with two or more CPUs: SubprocVecEnv worker i on CPU i mod n (the learner stays unpinned).
    ``none``, or one CPU: the factories unchanged."""
    cpus = _placeable_cpus(mode)
    if not cpus:
        return list(factories)
    return [_OnCpu(f, cpus[i % len(cpus)]) for i, f in enumerate(factories)]
