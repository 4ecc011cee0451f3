"""PPO environment steps per second: in-process vs through the ROS graph, with 1 and 2 cells, in one run.

For each cell count the same PPO configuration learns for ``--steps`` environment steps
(a) in-process (DummyVecEnv for 1 cell, SubprocVecEnv for more) and (b) through the graph
(``sim_node`` processes in /cell1.., stepped by GraphVecEnv), with the CPU placement of
``train-agent`` (``--cpu-affinity auto``: SubprocVecEnv workers and several cells on CPU i mod n,
one cell on the learner's CPU) and as the OS places them (``none``). Rounds alternate the variants,
and the medians are reported with the ratio graph / in-process at equal cell count, and
where the time goes: environment (rollout collection) vs learner (PPO updates). Every variant uses
train-agent's default PPO (SB3's rollout loop); three more rows run ``--rollout-loop overlapped``
(``rl_agent.overlapped_ppo.OverlappedPPO``: a step's bookkeeping runs while the environments compute the next),
in-process and through the graph placed both ways (with ``none`` a single cell is not on the learner's CPU,
so its step can run beside the learner's bookkeeping).

The **paired** rows (``--paired 1``, the default; :func:`paired_run`) measure the same ratio with one learner
in one process that alternates rollouts between the in-process environments and the graph's cells, so the two
sides are compared a few seconds apart instead of a minute (the unpaired rounds spread by a quarter on a 2-vCPU machine).

    .venv/bin/python bench/agent_speed.py [--steps 2048] [--rounds 3] [--cells 1 2] [--paired 1]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time


def rollout_timer():
    """An SB3 callback that sums the time of rollout collection (``env_s``); the rest of ``learn`` is the learner's."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Timer(BaseCallback):
        def __init__(self):
            super().__init__()
            self.env_s, self._t = 0.0, 0.0

        def _on_rollout_start(self):
            self._t = time.perf_counter()

        def _on_rollout_end(self):
            self.env_s += time.perf_counter() - self._t

        def _on_step(self):
            return True

    return Timer()


def bench_config(cells: int, n_steps: int, affinity: str):
    """The TrainConfig of every run here: PPO on pick 3 on 3 with the sensing sphere, ``cells`` environments."""
    from rl_agent.config import TrainConfig
    return TrainConfig(task="pick", tower_height=3, obs="sens", n_envs=cells, n_steps=n_steps, batch_size=64,
                       cpu_affinity=affinity)


def bench_model(venv, n_steps: int, rollout: str):
    """The learner of every run here, with SB3's rollout loop or ``overlapped`` (as train-agent --rollout-loop)."""
    from stable_baselines3 import PPO

    from rl_agent.overlapped_ppo import OverlappedPPO
    algo = OverlappedPPO if rollout == "overlapped" else PPO
    return algo("MlpPolicy", venv, n_steps=n_steps, batch_size=64, n_epochs=10, seed=0, device="cpu",
                policy_kwargs={"net_arch": [128, 128], "log_std_init": -1.5})


def one_run(cells: int, graph: bool, steps: int, n_steps: int, busy_wait_us: int = 0, affinity: str = "none",
            rollout: str = "sb3") -> dict:
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from rl_agent.learner import in_process_env as build_vec_env
    from rl_agent.ros.cells import launch_cells, stop_cells
    from rl_agent.ros.graph_vec_env import graph_vec_env
    from rl_agent.workers import pinned
    c = bench_config(cells, n_steps, affinity)
    procs = []
    placement = pinned(cells, affinity if graph else "none")  # train-agent --cells (in-process: build_vec_env)
    cpus = placement.__enter__()
    if graph:
        names, procs = launch_cells(cells, c.env_kwargs(), prefix=f"/bench{int(time.time() * 1000) % 100000}_",
                                    busy_wait_us=busy_wait_us, cpus=cpus)
        venv = VecMonitor(graph_vec_env(names, c.env_kwargs(), busy_wait=busy_wait_us * 1e-6))
    else:
        venv = build_vec_env(c, cells, 0)
    venv.seed(0)
    venv = VecNormalize(venv, gamma=c.gamma)

    model = bench_model(venv, n_steps, rollout)
    timer = rollout_timer()
    try:
        model.learn(total_timesteps=n_steps * cells)  # warm-up rollout (imports, first resets)
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps, callback=timer, reset_num_timesteps=False)
        total = time.perf_counter() - t0
    finally:
        venv.close()
        stop_cells(procs)
        placement.__exit__(None, None, None)
    return {"steps_per_s": steps / total, "env_s": timer.env_s, "learner_s": total - timer.env_s, "total_s": total}


def paired_run(cells: int, steps: int, n_steps: int, affinity: str = "auto", rollout: str = "sb3") -> dict:
    """One PPO learner alternating rollouts between an in-process VecEnv and the graph at equal cell count.

    The unpaired rows compare runs in separate processes tens of seconds apart, and a virtual machine's speed drifts
    over such times (their rounds spread from 0.76 to 1.04). Here one model learns in blocks of one rollout
    (``n_steps`` per env) and its update, on the in-process environments and on the graph's cells in turn:
    A B B A A B ..., ``steps`` environment steps on each. Each side keeps its own VecNormalize and continues
    its own episodes across blocks (the model's last observation is swapped with the environment), so
    neither pays extra resets. Placement as train-agent's: the in-process side as ``build_vec_env`` places
    its workers; for the graph, ``pinned`` (with one cell, the learner joins the cell's CPU for graph blocks).
    ``rollout``: the loop of both sides, SB3's or ``overlapped`` (rl_agent.overlapped_ppo; with one in-process env, a
    DummyVecEnv, it has nothing to overlap and costs what SB3's loop does)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from rl_agent.learner import in_process_env as build_vec_env
    from rl_agent.ros.cells import launch_cells, stop_cells
    from rl_agent.ros.graph_vec_env import graph_vec_env
    from rl_agent.workers import pinned
    c = bench_config(cells, n_steps, affinity)
    with pinned(cells, affinity) as cpus:  # the cells' CPUs; the learner is pinned per graph block below
        names, procs = launch_cells(cells, c.env_kwargs(), prefix=f"/paired{int(time.time() * 1000) % 100000}_",
                                    cpus=cpus)
    envs = {}
    try:
        envs["graph"] = VecNormalize(VecMonitor(graph_vec_env(names, c.env_kwargs())), gamma=c.gamma)
        envs["in-process"] = VecNormalize(build_vec_env(c, cells, 0), gamma=c.gamma)
        for v in envs.values():
            v.seed(0)

        model = bench_model(envs["in-process"], n_steps, rollout)
        state = {}  # each side's (last observation, episode starts) between its blocks

        def block(side: str, timer=None) -> float:
            model.set_env(envs[side], force_reset=side not in state)
            if side in state:
                model._last_obs, model._last_episode_starts = state[side]
            with pinned(cells, affinity if side == "graph" else "none"):
                t0 = time.perf_counter()
                model.learn(total_timesteps=n_steps * cells, callback=timer, reset_num_timesteps=False)
                dt = time.perf_counter() - t0
            state[side] = (model._last_obs, model._last_episode_starts)
            return dt

        sides = ["in-process", "graph"]
        for side in sides:  # warm-up: first resets, imports
            block(side)
        total = {s: 0.0 for s in sides}
        timers = {s: rollout_timer() for s in sides}
        blocks = max(1, steps // (n_steps * cells))
        for i in range(blocks):
            for side in sides if i % 2 == 0 else sides[::-1]:
                total[side] += block(side, timers[side])
    finally:
        for v in envs.values():
            v.close()
        stop_cells(procs)
    done = blocks * n_steps * cells
    return {s: {"steps_per_s": done / total[s], "env_s": timers[s].env_s, "learner_s": total[s] - timers[s].env_s,
                "total_s": total[s]} for s in sides}


def run_in_child(cells: int, graph: bool, steps: int, n_steps: int, busy_wait_us: int, affinity: str,
                 rollout: str, torch_threads: int) -> dict:
    """one_run in a fresh Python process, as each ``kuka-cell train-agent`` is: no DDS threads, thread pools
    or CPU affinities left over from the runs before it."""
    args = [sys.executable, __file__, "--one", json.dumps([cells, graph, steps, n_steps, busy_wait_us, affinity,
                                                           rollout]),
            "--torch-threads", str(torch_threads)]
    return _child(args)


def _child(args: list[str]) -> dict:
    out = subprocess.run(args, capture_output=True, text=True, timeout=900)
    if out.returncode != 0:
        raise SystemExit(f"agent_speed: a run failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def paired_in_child(cells: int, steps: int, n_steps: int, affinity: str, torch_threads: int,
                    rollout: str = "sb3") -> dict:
    """paired_run in a fresh Python process."""
    return _child([sys.executable, __file__, "--one-paired", json.dumps([cells, steps, n_steps, affinity, rollout]),
                   "--torch-threads", str(torch_threads)])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=2048, help="measured environment steps per run")
    parser.add_argument("--n-steps", type=int, default=256, help="PPO steps per env per rollout")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--cells", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--torch-threads", type=int, default=0,
                        help="torch threads of the learner (0: what kuka-cell train-agent uses, "
                             "rl_agent.train.learner_threads)")
    parser.add_argument("--busy-wait-us", type=int, default=0,
                        help="also measure the graph with the learner and the sim_nodes polling this long before "
                             "they sleep (TrainConfig.busy_wait_us)")
    parser.add_argument("--paired", type=int, default=1, choices=(0, 1),
                        help="1 (default): also run the paired rows (paired_run: one learner, rollouts alternating "
                             "between in-process and the graph, --cpu-affinity auto)")
    parser.add_argument("--one", help=argparse.SUPPRESS)  # a child: one run, its result as JSON on stdout
    parser.add_argument("--one-paired", help=argparse.SUPPRESS)  # a child: one paired run
    opts = parser.parse_args()
    import torch

    from rl_agent.train import learner_threads
    threads = opts.torch_threads or learner_threads()
    if opts.one:
        torch.set_num_threads(threads)
        tempfile.tempdir = tempfile.mkdtemp(prefix="agent_speed_")
        print(json.dumps(one_run(*json.loads(opts.one))))
        return 0
    if opts.one_paired:
        torch.set_num_threads(threads)
        tempfile.tempdir = tempfile.mkdtemp(prefix="agent_speed_")
        print(json.dumps(paired_run(*json.loads(opts.one_paired))))
        return 0
    print(f"learner: {threads} torch thread(s); each run in a fresh process", flush=True)
    results, paired = {}, {}
    # (graph, busy_wait_us, cpu affinity, rollout loop): in-process and through the graph, each placed as
    # train-agent does by default (auto) and by the OS (none), with train-agent's default rollout loop (SB3's) and
    # with --rollout-loop overlapped (rl_agent.overlapped_ppo); the ratios are against in-process auto, SB3's loop
    O, S = "overlapped", "sb3"  # noqa: E741
    variants = [(False, 0, "auto", S), (False, 0, "none", S), (True, 0, "auto", S), (True, 0, "none", S),
                (False, 0, "auto", O), (True, 0, "auto", O), (True, 0, "none", O)]
    if opts.busy_wait_us:
        variants.append((True, opts.busy_wait_us, "none", S))
    label = {(False, 0, "auto", S): "in-process (--cpu-affinity auto)", (False, 0, "none", S): "in-process (none)",
             (True, 0, "auto", S): "graph (--cpu-affinity auto)", (True, 0, "none", S): "graph (none)",
             (False, 0, "auto", O): "in-process (auto), --rollout-loop overlapped",
             (True, 0, "auto", O): "graph (auto), --rollout-loop overlapped",
             (True, 0, "none", O): "graph (none), --rollout-loop overlapped"}
    if opts.busy_wait_us:
        label[True, opts.busy_wait_us, "none", S] = f"graph busy {opts.busy_wait_us} us, unpinned"
    for r in range(opts.rounds):
        for cells in opts.cells:
            # 1 env in-process is a DummyVecEnv: nothing to pin, nothing to overlap
            vs = [v for v in variants if v[0] or (v[2] == "auto" and v[3] == S) or cells > 1]
            for v in vs if r % 2 == 0 else vs[::-1]:
                graph, busy, affinity, rollout = v
                res = run_in_child(cells, graph, opts.steps, opts.n_steps, busy, affinity, rollout, threads)
                results.setdefault((cells, *v), []).append(res)
                print(f"round {r + 1} cells={cells} {label[v]}: "
                      f"{res['steps_per_s']:.1f} steps/s (env {res['env_s']:.1f} s, learner {res['learner_s']:.1f} s)",
                      flush=True)
            if opts.paired:
                res = paired_in_child(cells, opts.steps, opts.n_steps, "auto", threads)
                paired.setdefault(cells, []).append(res)
                g, b = res["graph"], res["in-process"]
                print(f"round {r + 1} cells={cells} paired rollouts (auto): in-process {b['steps_per_s']:.1f}, "
                      f"graph {g['steps_per_s']:.1f} steps/s, ratio {g['steps_per_s'] / b['steps_per_s']:.2f} "
                      f"(env {b['env_s']:.1f} : {g['env_s']:.1f} s, learner {b['learner_s']:.1f} : {g['learner_s']:.1f} s)",
                      flush=True)
    print("\n| cells | variant | steps/s | / in-process (per round) | env s : learner s |")
    print("|---|---|---|---|---|")
    for cells in opts.cells:
        base = results[(cells, False, 0, "auto", S)]
        for v in variants:
            if (cells, *v) not in results:
                continue
            runs = results[(cells, *v)]
            med = statistics.median(x["steps_per_s"] for x in runs)
            env_s = statistics.median(x["env_s"] for x in runs)
            learner_s = statistics.median(x["learner_s"] for x in runs)
            ratios = [g["steps_per_s"] / b["steps_per_s"] for g, b in zip(runs, base)]
            rel = "1.00" if v == (False, 0, "auto", S) else (f"{statistics.median(ratios):.2f} "
                                            f"(rounds {', '.join(f'{x:.2f}' for x in ratios)})")
            print(f"| {cells} | {label[v]} | {med:.1f} | {rel} | {env_s:.1f} : {learner_s:.1f} |")
        for side in ("in-process", "graph") if cells in paired else ():
            runs = [x[side] for x in paired[cells]]
            med = statistics.median(x["steps_per_s"] for x in runs)
            ratios = [x["graph"]["steps_per_s"] / x["in-process"]["steps_per_s"] for x in paired[cells]]
            rel = ("1.00" if side == "in-process" else
                   f"{statistics.median(ratios):.2f} (rounds {', '.join(f'{x:.2f}' for x in ratios)})")
            print(f"| {cells} | paired rollouts, {side} (auto) | {med:.1f} | {rel} | "
                  f"{statistics.median(x['env_s'] for x in runs):.1f} : {statistics.median(x['learner_s'] for x in runs):.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
