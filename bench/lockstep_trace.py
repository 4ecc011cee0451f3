"""Where the time of a lockstep step goes: the step's timeline through the graph, phase by phase,
beside the same steps in-process (same actions, same seed, same run).

The ratio benches (``sim_speed.py``, ``perception_speed.py``, ``agent_speed.py``) say how much
slower a step is through the graph. This one says where the difference is spent. ``sim_node`` (and,
for ``--mode reward``, ``perception_node``) run as separate processes under a tracing wrapper
(``--child``). The wrapper records ``time.monotonic_ns()`` (one clock for every process of the
machine) on entry to and exit from the node methods of the hot path, and the duration of every
``publish``. A client in this process drives the cell in lockstep. It takes raw messages from one
wait set, as ``rl_agent.ros.graph_env`` does, and records when it sends each command and when the last
awaited message of the step arrives.

Modes: ``features`` (no cameras; the client waits for ``features`` and ``cell_state``, as graph
training does), ``images`` (the client waits for both camera images and ``cell_state``) and
``reward`` (sim_node and perception_node; the client waits for ``reward``). The in-process column
times the same work in this process: ``cell.step``, ``cell.features()``, ``cell.images()`` and,
for ``reward``, one encode with the same checkpoint.

    .venv/bin/python bench/lockstep_trace.py [--mode features|images|reward] [--steps 300] [--busy-wait-us 0]
        [--pin none|same|separate] [--task reach|pick]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from bisect import bisect_left
from pathlib import Path

import numpy as np

from perception_vae.bundled_models import BUNDLED_VAE

ROOT = Path(__file__).resolve().parents[1]
CELL = {"world": "kuka", "auto_reset": "true", "max_steps": 100000, "seed": 1}
# --task: reach in free space (the default), or the cell of bench/agent_speed.py's PPO runs (pick 3 on a tower of 3;
# with these small shifts and seed 1 its episode did not end within 400 steps; if one ends, the client says so)
TASKS = {"reach": {"task": "reach", "layout": "free"}, "pick": {"task": "pick", "layout": "tower", "tower_height": 3}}
# the traced methods: a rename in the nodes makes the child fail loudly (AttributeError), never trace nothing
TRACED = {"sim": [("kuka_sim.ros.sim_node", "SimNode", "_command", "command"),
                  ("kuka_sim.ros.sim_publish", "StepPublisher", "step", "publish_step"),
                  ("kuka_sim.ros.sim_publish", "StepPublisher", "_images", "publish_images")],
          "perception": [("perception_vae.ros.perception_node", "PerceptionNode", "_on_image", "on_image"),
                         ("perception_vae.core", "Encoder", "combine", "encode"),
                         ("perception_vae.ros.perception_node", "PerceptionNode", "_emit", "emit"),
                         ("perception_vae.ros.perception_node", "PerceptionNode", "_publish_reward", "reward")]}


def actions(n: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-0.03, 0.03, (n, 4))


def child(which: str, trace: str, ros_args: list[str]) -> int:
    """Run sim_node or perception_node with its hot path traced; the trace is written at exit."""
    import atexit
    import importlib
    from collections import defaultdict

    import rclpy.publisher

    marks, publishes = [], defaultdict(list)

    def wrap(module: str, cls: str, name: str, tag: str) -> None:
        owner = getattr(importlib.import_module(module), cls)
        f = getattr(owner, name)

        def traced(*a, **k):
            marks.append((tag + ">", time.monotonic_ns()))
            try:
                return f(*a, **k)
            finally:
                marks.append((tag + "<", time.monotonic_ns()))
        setattr(owner, name, traced)

    for spec in TRACED[which]:
        wrap(*spec)
    publish = rclpy.publisher.Publisher.publish

    def timed_publish(self, msg):
        t = time.perf_counter_ns()
        try:
            return publish(self, msg)
        finally:
            publishes[self.topic_name.split("/", 2)[-1]].append(time.perf_counter_ns() - t)  # (namespace dropped)
    rclpy.publisher.Publisher.publish = timed_publish
    atexit.register(lambda: Path(trace).write_text(json.dumps({"marks": marks, "publishes": publishes})))
    module = importlib.import_module("kuka_sim.ros.sim_node" if which == "sim" else "perception_vae.ros.perception_node")
    return module.main(ros_args)


def start(which: str, ns: str, params: dict, trace: Path, cpu: int | None = None) -> subprocess.Popen:
    from cell_base.processes import on_cpu, param_args
    args = [sys.executable, __file__, "--child", which, "--trace", str(trace), "--", "--ros-args",
            "-r", f"__ns:={ns}"] + param_args(params)
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, cwd=ROOT, preexec_fn=on_cpu(cpu))


def placement(pin: str) -> dict:
    """CPU of each process for ``--pin``: none (the OS places them), same (all on the first CPU), separate
    (sim_node on the first CPU; the client and perception_node on the second)."""
    import os

    cpus = sorted(os.sched_getaffinity(0))
    if pin == "none" or len(cpus) < 2 and pin == "separate":
        return {"sim": None, "perception": None, "client": None}
    if pin == "same":
        return {"sim": cpus[0], "perception": cpus[0], "client": cpus[0]}
    return {"sim": cpus[0], "perception": cpus[1], "client": cpus[1]}


def drive(mode: str, steps: int, busy_wait_us: int, tmp: Path, pin: str = "none",
          task: str = "reach") -> tuple[list, dict, dict]:
    """Lockstep through the graph: (client marks, sim trace, perception trace)."""
    import os

    import rclpy
    from kuka_cell_msgs.msg import CellState, Features, GripperShift, Reward
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from cell_base import cdr
    from cell_base.ros import contract
    from cell_base.ros.fast_spin import SubscriptionWaiter
    from rl_agent.ros.cells import stop_cells
    ns = f"/trace{int(time.time() * 1000) % 10**6}"
    sim = dict(CELL, **TASKS[task], observation_space="sens" if mode == "features" else "images",
               publish_images="never" if mode == "features" else "auto")
    where = placement(pin)
    procs = [start("sim", ns, sim, tmp / "sim.json", where["sim"])]
    if mode == "reward":
        procs.append(start("perception", ns, {"busy_wait_us": busy_wait_us}, tmp / "perception.json",
                           where["perception"]))
    before = os.sched_getaffinity(0)
    if where["client"] is not None:
        os.sched_setaffinity(0, {where["client"]})  # before the context: its DDS threads inherit it
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("trace_client", namespace=ns, context=ctx)
    got = {"state": {}, "features": set(), "camera_xz": set(), "camera_yz": set(), "reward": set()}

    def on_state(data):
        sec, nsec, step = cdr.read_stamp_step(data)
        got["state"][step] = (sec, nsec)

    subs = [node.create_subscription(CellState, contract.CELL_STATE, on_state, contract.LATCHED, raw=True)]
    if mode == "features":
        subs.append(node.create_subscription(Features, contract.FEATURES, lambda d: got[contract.FEATURES].add(cdr.read_stamp(d)),
                                             contract.LATCHED, raw=True))
    elif mode == "images":
        for cam in contract.KUKA_CAMERAS:
            subs.append(node.create_subscription(Image, contract.camera_topic(cam),
                                                 lambda d, c=cam: got[c].add(cdr.read_stamp(d)), contract.SENSOR, raw=True))
    else:
        subs.append(node.create_subscription(Reward, contract.REWARD, lambda m: got[contract.REWARD].add(m.step),
                                             contract.RELIABLE))
    pub = node.create_publisher(GripperShift, contract.GRIPPER_SHIFT, contract.RELIABLE)
    waiter = SubscriptionWaiter(ctx, subs, busy_wait=busy_wait_us * 1e-6)

    def arrived(k: int) -> bool:
        stamp = got["state"].get(k)
        if mode == "reward":
            return k in got["reward"]
        if stamp is None:
            return False
        if mode == "features":
            return stamp in got["features"]
        return stamp in got["camera_xz"] and stamp in got["camera_yz"]

    def wait_for(cond, timeout, what):
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise SystemExit(f"lockstep_trace: {what} did not arrive within {timeout} s")
            waiter.wait(0.05)

    marks = []
    try:
        wait_for(lambda: pub.get_subscription_count() > 0 and arrived(1), 120.0, "step 1 (and its first reward)")
        for k, a in enumerate(actions(steps), start=1):
            marks.append(("send", time.monotonic_ns()))
            pub.publish(GripperShift(step=k, dx=a[0], dy=a[1], dz=a[2], dyaw=a[3]))
            wait_for(lambda k=k: arrived(k + 1), 30.0, f"step {k + 1}" + (
                " (a Pick episode ends on success or failure, and the trace follows one episode: try fewer --steps)"
                if task == "pick" else ""))
            marks.append(("arrived", time.monotonic_ns()))
    finally:
        waiter.close()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        stop_cells(procs, timeout=15.0)
        os.sched_setaffinity(0, before)
    traces = [json.loads(p.read_text()) if p.exists() else {"marks": [], "publishes": {}}
              for p in (tmp / "sim.json", tmp / "perception.json")]
    if not traces[0]["marks"]:
        raise SystemExit("lockstep_trace: sim_node wrote no trace (did it exit cleanly?)")
    return marks, traces[0], traces[1]


def in_process(mode: str, steps: int, checkpoint: str, task: str = "reach") -> dict:
    """Median ms of each part of the same steps in this process."""
    from cell_base.images import stack_channels
    from cell_base.ros import contract
    from kuka_sim.config import CellConfig
    from kuka_sim.worlds import make_cell
    cell = make_cell(CellConfig(**TASKS[task], max_steps=10**6))
    cell.reset(seed=1)
    encoder = None
    if mode == "reward":
        import torch

        from perception_vae.core import Encoder
        torch.set_num_threads(1)
        encoder = Encoder(checkpoint)
    parts = {"step": [], "features": [], "images": [], "encode": []}
    for a in actions(steps):
        t0 = time.perf_counter()
        cell.step(a)
        t1 = time.perf_counter()
        cell.features()
        t2 = time.perf_counter()
        parts["step"].append(t1 - t0)
        parts["features"].append(t2 - t1)
        if mode != "features":
            imgs = cell.images()
            t3 = time.perf_counter()
            parts["images"].append(t3 - t2)
            if encoder is not None:
                encoder.encode(stack_channels([imgs[c] for c in contract.KUKA_CAMERAS]))  # as perception_node
                parts["encode"].append(time.perf_counter() - t3)
    cell.close()
    return {k: [x * 1e3 for x in v] for k, v in parts.items() if v}


def phases(mode: str, client: list, sim: dict, perception: dict) -> dict:
    """Median ms per phase of the graph step, from the three processes' marks."""
    sends = [t for tag, t in client if tag == "send"]
    arrived = [t for tag, t in client if tag == "arrived"]
    events = sorted([(t, tag) for tag, t in sim["marks"]] + [(t, "p:" + tag) for tag, t in perception["marks"]])
    times = [t for t, _ in events]
    rows: dict[str, list] = {}
    for i in range(10, len(sends) - 1):  # the first steps warm up
        lo, hi = bisect_left(times, sends[i]), bisect_left(times, sends[i + 1])
        first, last = {}, {}
        for t, tag in events[lo:hi]:
            first.setdefault(tag, t)
            last[tag] = t
        try:
            parts = {"command reaches sim_node": first["command>"] - sends[i],
                     "sim_node: the step (physics, reward, features)": first["publish_step>"] - first["command>"]}
            if mode == "features":
                sim_end = last["publish_step<"]
                parts["sim_node: publish features, cell_state, clock, joints"] = sim_end - first["publish_step>"]
            else:  # camera_info, clock and joint_states follow the images, beside the client's part of the step
                sim_end = last["publish_images<"]
                parts["sim_node: publish features, cell_state"] = first["publish_images>"] - first["publish_step>"]
                parts["sim_node: render and publish both images"] = sim_end - first["publish_images>"]
            end = sim_end
            if mode == "reward":
                # the last image's callback before the encode: its delivery, then its reading and its camera's part
                last_in = max(t for t, tag in events[lo:hi] if tag == "p:on_image>" and t <= first["p:encode>"])
                parts["perception_node: the last image delivered"] = last_in - sim_end
                parts["perception_node: read it, its camera's part"] = first["p:encode>"] - last_in
                parts["perception_node: encode"] = last["p:encode<"] - first["p:encode>"]
                # the reward goes out first; the latent follows while the reward travels to the client
                parts["perception_node: publish the reward"] = last["p:reward<"] - last["p:encode<"]
                end = last["p:reward<"]
            parts["delivery to the client"] = arrived[i] - end
            parts["client, until its next command"] = sends[i + 1] - arrived[i]
        except (KeyError, ValueError):  # (ValueError: no image callback before the encode)
            continue  # a step whose marks fell outside its window (a reset, a late mark): not counted
        for k, v in parts.items():
            rows.setdefault(k, []).append(v / 1e6)
        rows.setdefault("total", []).append((sends[i + 1] - sends[i]) / 1e6)
    if not rows:
        raise SystemExit("lockstep_trace: no complete step in the trace")
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--mode", choices=("features", "images", "reward"), default="images")
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--task", choices=tuple(TASKS), default="reach",
                   help="the cell: reach in free space, or pick 3 on a tower of 3 (bench/agent_speed.py's)")
    p.add_argument("--busy-wait-us", type=int, default=0, help="busy_wait_us of perception_node and of the client")
    p.add_argument("--pin", choices=("none", "same", "separate"), default="none",
                   help="CPU placement: the OS's (none), all on one CPU (same), or sim_node on one and the client "
                        "and perception_node on the other (separate)")
    p.add_argument("--checkpoint", default=str(BUNDLED_VAE["kuka"]),
                   help="the VAE of the in-process encode (perception_node uses its bundled one: the same file)")
    p.add_argument("--child", choices=("sim", "perception"), help=argparse.SUPPRESS)
    p.add_argument("--trace", help=argparse.SUPPRESS)
    o, rest = p.parse_known_args()
    if o.child:
        return child(o.child, o.trace, [a for a in rest if a != "--"])
    with tempfile.TemporaryDirectory() as tmp:
        client, sim, perception = drive(o.mode, o.steps + 11, o.busy_wait_us, Path(tmp), o.pin, o.task)
    local = in_process(o.mode, o.steps, o.checkpoint, o.task)
    rows = phases(o.mode, client, sim, perception)
    ph = {k: statistics.median(v) for k, v in rows.items()}
    mean = {k: statistics.fmean(v) for k, v in rows.items()}
    local_mean = {k: statistics.fmean(v) for k, v in local.items()}
    local = {k: statistics.median(v) for k, v in local.items()}
    inproc = sum(local.values())
    print(f"\n{o.mode}: {len(rows['total'])} lockstep steps (ms: median, and mean, which the tails raise), "
          f"busy_wait_us {o.busy_wait_us}, pin {o.pin}, task {o.task}\n")
    print("| phase | graph median | graph mean | in-process median | in-process mean |\n|---|---|---|---|---|")
    same = {"sim_node: the step (physics, reward, features)": ("step", "features"),
            "sim_node: render and publish both images": ("images",), "perception_node: encode": ("encode",)}

    def ref(table, k):
        keys = same.get(k, ())
        return f"{sum(table[x] for x in keys):.3f}" if keys and all(x in table for x in keys) else ""

    for k, v in ph.items():
        if k != "total":
            print(f"| {k} | {v:.3f} | {mean[k]:.3f} | {ref(local, k)} | {ref(local_mean, k)} |")
    print(f"| **one step** | **{ph['total']:.3f}** | **{mean['total']:.3f}** | **{inproc:.3f}** | "
          f"**{sum(local_mean.values()):.3f}** |")
    p90 = float(np.percentile(rows["total"], 90))
    print(f"\none graph step: p90 {p90:.3f} ms, max {max(rows['total']):.3f} ms; steps over twice the median: "
          f"{sum(t > 2 * ph['total'] for t in rows['total'])} of {len(rows['total'])}")
    if o.pin == "same":
        print("\n(--pin same: the processes take turns on one CPU, so a mark can wait for the CPU after the next "
              "process has run; the phases between processes are not meaningful there, only the whole step)")
    print(f"\nthe graph takes {ph['total'] / inproc:.2f}x the in-process time per step "
          f"(ratio in-process / graph {inproc / ph['total']:.2f}); in-process parts: "
          + ", ".join(f"{k} {v:.3f}" for k, v in local.items()))
    for who, trace in (("sim_node", sim), ("perception_node", perception)):
        if trace["publishes"]:
            print(f"{who} publish, median us per call: " + ", ".join(
                f"{t} {statistics.median(v) / 1e3:.0f}" for t, v in sorted(trace["publishes"].items()) if len(v) > 10))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
