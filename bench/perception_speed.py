"""Lockstep steps per second through perception_node vs sim_node alone, in one run (issue: perception keeps up).

Two processes as a user runs them (``sim_node`` lockstep, and ``perception_node``) and a
client in this process. Each round measures

(a) **images**: sim_node alone; the client sends a ``gripper_shift`` and waits for both
    camera images of the step it produced, then sends the next (what an image-based agent
    without perception would wait for);
(b) **reward**: sim_node + perception_node; the client waits for the ``reward`` of that
    step instead (the encode time adds to every step).

Rounds alternate (a) and (b); medians and the ratio (b)/(a) are printed (target: >= 0.8). Then the
paired rounds (``--paired-block``): both graphs run at once in two namespaces, and one client alternates
blocks of steps between them while the other graph waits, so each ratio compares runs a few hundred
milliseconds apart (this 2-vCPU VM drifts by more than the gap to the target within a minute).
``--engines`` measures (b) once per encoder engine of perception_node (default ``auto``, which
is onnxruntime on this CPU; ``--engines auto torch`` puts torch eager beside it), and each
engine's encode time in this process (median of 200, hot) is printed at the end.
The encoder is the checkpoint given, or the default architecture untrained (``--untrained``:
the same compute as a trained one, for when no model exists yet).

    .venv/bin/python bench/perception_speed.py [--checkpoint M.pt | --untrained] [--steps 100] [--rounds 3]
        [--engines auto torch] [--paired-block 20]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from perception_vae.bundled_models import BUNDLED_VAE

ROOT = Path(__file__).resolve().parents[1]
def start(module: str, ns: str, params: dict, cpu: int | None = None) -> subprocess.Popen:
    from cell_base.processes import param_args
    args = [sys.executable, "-m", module, "--ros-args", "-r", f"__ns:={ns}"] + param_args(params)
    from cell_base.processes import on_cpu
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=None, cwd=ROOT,  # start-up errors show
                            preexec_fn=on_cpu(cpu))


def one_round(kind: str, checkpoint: str, steps: int, world: str, tag: str, torch_threads: int = 1,
              busy_wait_us: int = 0, engine: str = "auto", one_cpu: bool = False) -> float:
    """Steps/s of one lockstep run; ``one_cpu``: this client, sim_node and perception_node all on one CPU."""
    before = os.sched_getaffinity(0)
    cpu = min(before) if one_cpu and len(before) >= 2 else None
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})  # before the context: its DDS threads inherit it
    try:
        return _round(kind, checkpoint, steps, world, tag, torch_threads, busy_wait_us, engine, cpu)
    finally:
        os.sched_setaffinity(0, before)


def graph(kind: str, ns: str, checkpoint: str, world: str, torch_threads: int = 1, busy_wait_us: int = 0,
          engine: str = "auto", cpu: int | None = None) -> list:
    """The processes of one measured graph in namespace ``ns``: sim_node, and for ``reward`` perception_node."""
    procs = [start("kuka_sim.ros.sim_node", ns, {"world": world, "task": "reach", "layout": "free",
                                              "observation_space": "images", "auto_reset": "true",
                                              "max_steps": 100000, "seed": 1, "busy_wait_us": busy_wait_us},
                   cpu)]
    if kind == "reward":
        procs.append(start("perception_vae.ros.perception_node", ns, {"checkpoint": checkpoint,
                                                                   "torch_threads": torch_threads, "engine": engine,
                                                                   "busy_wait_us": busy_wait_us}, cpu))
    return procs


class Client:
    """A lockstep client of one graph: ``step()`` sends a shift and waits for what ``kind`` waits for (images:
    both camera images of the new step; reward: its reward)."""

    def __init__(self, ex, ctx, ns: str, kind: str, world: str):
        import numpy as np
        from kuka_cell_msgs.msg import CellState, GripperShift, JointShift, Reward
        from rclpy.node import Node
        from sensor_msgs.msg import Image

        from cell_base.ros import contract
        self.ex, self.kind, self.world = ex, kind, world
        self.node = Node("perception_bench", namespace=ns, context=ctx)
        ex.add_node(self.node)
        self.cams = contract.KUKA_CAMERAS if world == "kuka" else contract.REACHER_CAMERAS
        self.got = got = {"step": 0, "images": {}, "reward": 0}
        self.node.create_subscription(CellState, contract.CELL_STATE, lambda m: got.__setitem__(contract.STEP_SERVICE, m.step),
                                      contract.LATCHED)
        if kind == "images":
            for c in self.cams:
                self.node.create_subscription(Image, contract.camera_topic(c),
                                              lambda m, c=c: got["images"].__setitem__(c, m.header.stamp.sec * 10**9
                                                                                       + m.header.stamp.nanosec),
                                              contract.SENSOR)
        else:
            # latched like its writer: a reward published before this reader matched still arrives
            self.node.create_subscription(Reward, contract.REWARD, lambda m: got.__setitem__(contract.REWARD, m.step),
                                          contract.LATCHED)
        self.msg = GripperShift if world == "kuka" else JointShift
        self.pub = self.node.create_publisher(self.msg, contract.GRIPPER_SHIFT if world == "kuka" else
                                              contract.JOINT_SHIFT, contract.RELIABLE)
        self.rng = np.random.default_rng(0)
        self.last = None

    def wait(self, cond, timeout=60.0):
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise TimeoutError(f"{self.kind}: no answer in {timeout} s")
            self.ex.spin_once(timeout_sec=0.01)

    def ready(self, k) -> bool:
        got = self.got
        if self.kind == "images":
            return got["step"] >= k and len(got["images"]) == len(self.cams) and len(set(got["images"].values())) == 1 \
                and got["images"] != self.last
        return got["reward"] >= k

    def start(self) -> None:
        got = self.got
        self.wait(lambda: got["step"] >= 1 and self.pub.get_subscription_count() > 0, 120.0)
        self.wait(lambda: (self.kind == "images" and len(got["images"]) == len(self.cams))
                  or (self.kind == "reward" and got["reward"] >= 1),
                  120.0)  # the late-subscriber re-send of step 1 (and, with perception, its first reward)

    def step(self) -> None:
        k = self.got["step"]
        self.last = dict(self.got["images"])
        if self.world == "kuka":
            a = self.rng.uniform(-0.03, 0.03, 4)
            self.pub.publish(self.msg(step=int(k), dx=a[0], dy=a[1], dz=a[2], dyaw=a[3]))
        else:
            self.pub.publish(self.msg(step=int(k), shifts=list(self.rng.uniform(-0.2, 0.2, 2))))
        self.wait(lambda: self.ready(k + 1))


def _round(kind, checkpoint, steps, world, tag, torch_threads, busy_wait_us, engine, cpu) -> float:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    ns = f"/pbench{tag}"
    procs = graph(kind, ns, checkpoint, world, torch_threads, busy_wait_us, engine, cpu)
    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    client = Client(ex, ctx, ns, kind, world)
    try:
        client.start()
        t0 = None
        for i in range(steps + 5):  # 5 warm-up steps
            if i == 5:
                t0 = time.perf_counter()
            client.step()
        return steps / (time.perf_counter() - t0)
    finally:
        client.node.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)
        from rl_agent.ros.cells import stop_cells
        stop_cells(procs, timeout=15.0)


def paired_round(checkpoint, steps, world, tag, block, torch_threads=1, engine="auto") -> tuple[float, float, float]:
    """Both graphs at once, in two namespaces: sim_node alone, and sim_node + perception_node. One client
    alternates blocks of ``block`` lockstep steps between them, first one then the other in turn, while the
    other graph waits for its next command (idle). So each ratio compares runs a few hundred milliseconds
    apart. Returns (images steps/s, reward steps/s, median over block pairs of the reward / images ratio)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    spaces = {"images": f"/pbpairA{tag}", "reward": f"/pbpairB{tag}"}
    procs = [p for kind, ns in spaces.items() for p in graph(kind, ns, checkpoint, world, torch_threads, 0, engine)]
    ctx = Context()
    rclpy.init(context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    clients = {kind: Client(ex, ctx, ns, kind, world) for kind, ns in spaces.items()}
    try:
        for c in clients.values():
            c.start()
            for _ in range(5):  # warm-up
                c.step()
        times = {"images": [], "reward": []}
        for b in range(max(1, steps // block)):
            for kind in (("images", "reward") if b % 2 == 0 else ("reward", "images")):
                t0 = time.perf_counter()
                for _ in range(block):
                    clients[kind].step()
                times[kind].append(time.perf_counter() - t0)
        n = block * len(times["images"])
        ratios = [ti / tr for ti, tr in zip(times["images"], times["reward"])]
        return n / sum(times["images"]), n / sum(times["reward"]), statistics.median(ratios)
    finally:
        for c in clients.values():
            c.node.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)
        from rl_agent.ros.cells import stop_cells
        stop_cells(procs, timeout=15.0)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default=str(BUNDLED_VAE["kuka"]))
    p.add_argument("--untrained", action="store_true", help="time the default architecture, untrained")
    p.add_argument("--world", choices=("kuka", "reacher"), default="kuka")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--torch-threads", type=int, default=1, help="perception_node's torch_threads")
    from perception_vae.core import ENGINES
    p.add_argument("--engines", nargs="+", default=["auto"], choices=ENGINES,
                   help="perception_node's encoder engine(s), each measured in every round")
    p.add_argument("--busy-wait-us", type=int, default=0,
                   help="also measure both clients with sim_node and perception_node at busy_wait_us:=this")
    p.add_argument("--paired-block", type=int, default=20,
                   help="also measure in paired blocks: both graphs run at once (two namespaces) and one client "
                        "alternates this many steps between them (0: skip)")
    p.add_argument("--one-cpu", action="store_true",
                   help="also measure both clients with every process of the run (this client, sim_node, "
                        "perception_node) pinned to one CPU")
    o = p.parse_args()
    checkpoint = o.checkpoint
    if o.untrained:
        from perception_vae.model import ActionVAE, StateVAE, VAEConfig, save_checkpoint
        c = VAEConfig(in_channels=6 if o.world == "kuka" else 3, action_dim=4 if o.world == "kuka" else 2)
        checkpoint = str(Path(tempfile.mkdtemp()) / "untrained.pt")
        save_checkpoint(checkpoint, StateVAE(c).eval(), ActionVAE(c).eval())
    # placements: (busy_wait_us, all on one CPU)
    places = [(0, False)] + ([(o.busy_wait_us, False)] if o.busy_wait_us else []) + ([(0, True)] if o.one_cpu else [])
    kinds = ["images"] + [f"reward:{e}" for e in o.engines]
    rates = {(kind, w, one): [] for w, one in places for kind in kinds}
    for r in range(o.rounds):
        order = list(rates) if r % 2 == 0 else list(rates)[::-1]
        for kind, w, one in order:
            base, _, engine = kind.partition(":")
            rate = one_round(base, checkpoint, o.steps, o.world, f"{r}{kind[0]}{w}{int(one)}{int(time.time()) % 10000}",
                             o.torch_threads, w, engine or "auto", one)
            rates[kind, w, one].append(rate)
            print(f"round {r + 1} {kind:20s} busy_wait_us {w}{', one CPU' if one else ''}: {rate:7.1f} steps/s",
                  flush=True)
    first = f"reward:{o.engines[0]}"
    paired = []
    for r in range(o.rounds if o.paired_block else 0):
        paired.append(paired_round(checkpoint, o.steps, o.world, f"{r}{int(time.time()) % 10000}", o.paired_block,
                                   o.torch_threads, o.engines[0]))
        print(f"round {r + 1} paired blocks of {o.paired_block}: images {paired[-1][0]:.1f}, reward {paired[-1][1]:.1f} "
              f"steps/s, ratio {paired[-1][2]:.2f}", flush=True)

    def per_round(w, one, kind=first) -> str:
        return ", ".join(f"{b / a:.2f}" for a, b in zip(rates["images", w, one], rates[kind, w, one]))

    for w, one in places[1:]:
        a, b = statistics.median(rates["images", w, one]), statistics.median(rates[first, w, one])
        how = "every process on one CPU" if one else f"busy_wait_us:={w} in sim_node and perception_node"
        print(f"\nwith {how}: images {a:.1f}, reward {b:.1f} steps/s, ratio of medians {b / a:.2f}; "
              f"per round {per_round(w, one)}")
    a = statistics.median(rates["images", 0, False])
    print(f"\n{o.world}, {o.steps} steps x {o.rounds} rounds, checkpoint {checkpoint}{' (untrained)' if o.untrained else ''}"
          f", perception torch_threads {o.torch_threads}, processes placed by the OS")
    print(f"sim_node alone, waiting for the images : {a:7.1f} steps/s (median)")
    for e in o.engines:
        b = statistics.median(rates[f"reward:{e}", 0, False])
        print(f"through perception_node ({e:11s}): {b:7.1f} steps/s (median), ratio reward / images {b / a:.2f} "
              f"(target >= 0.8); per round {per_round(0, False, f'reward:{e}')}")
    if paired:
        print(f"paired blocks of {o.paired_block} ({o.engines[0]}): images {statistics.median([p[0] for p in paired]):.1f}, "
              f"reward {statistics.median([p[1] for p in paired]):.1f} steps/s (medians), ratio reward / images "
              f"{statistics.median([p[2] for p in paired]):.2f} (target >= 0.8); per round "
              + ", ".join(f"{p[2]:.2f}" for p in paired))
    import numpy as np
    import torch

    from perception_vae.core import Encoder
    torch.set_num_threads(o.torch_threads)
    obs = np.random.default_rng(0).integers(0, 256, (128, 128, 6 if o.world == "kuka" else 3), dtype=np.uint8)
    for e in o.engines:
        enc = Encoder(checkpoint, engine=e, threads=o.torch_threads)
        for _ in range(20):
            enc.encode(obs)
        times = []
        for _ in range(200):
            t0 = time.perf_counter()
            enc.encode(obs)
            times.append(time.perf_counter() - t0)
        print(f"encode in this process, engine {e} ({enc.engine}): {statistics.median(times) * 1e3:.3f} ms "
              f"(median of 200, hot)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
