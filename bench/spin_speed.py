"""Does cell_base.ros.fast_spin earn its place? Each lockstep node's loop spun by it and by rclpy's executor, paired.

For each node (``sim``, ``agent``, ``perception``) two processes of it run at once, identical but for how
they spin: ``/fast`` (cell_base.ros.fast_spin.FastSpinner) and ``/rclpy`` (``rclpy.spin``), whatever the node
itself would choose (each runs under this script's ``--child`` mode, which builds the node and spins it the
asked way). A client in this process plays the node's peers in lockstep and alternates blocks of
``--block`` steps between the two, ABBA, so both see the same minutes of the machine; while one is driven the
other waits, idle. A step is one round trip through the node's hot path:

- ``sim``: a ``gripper_shift`` in, the next ``cell_state`` out (Pick, 3-block tower, no cameras);
- ``agent``: ``features`` and ``cell_state`` in (the bundled pick3-sens policy), its ``gripper_shift`` out;
- ``perception``: two camera images and ``cell_state`` in (the bundled Kuka VAE), ``latent`` out.

Reported per node: round trips per second of each variant (median over blocks) and the median of the per-pair
ratios fast / rclpy with its range. The client's own cost is in both variants alike.

    .venv/bin/python bench/spin_speed.py [--nodes sim agent perception] [--block 100] [--pairs 6]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cell_base.processes import logs_of, package_node, start_logged, stop_all
from cell_base.ros import contract

VARIANTS = ("fast", "rclpy")
NODES = {
    "sim": package_node("sim_node", {"task": "pick", "tower_height": 3, "publish_images": "never", "publish_tf": False,
                     "max_steps": 1_000_000, "seed": 1}),
    "agent": package_node("agent_node", {"cell_check_timeout": 0.0}),
    "perception": package_node("perception_node", {}),
}


class Peer:
    """The client side of one node process: publish a step's inputs, spin until its output for that step is here."""

    def __init__(self, node, ns: str, which: str):
        from kuka_cell_msgs.msg import CellState, Features, GripperShift, LatentState

        from cell_base import convert
        self.node, self.ns, self.which, self.got = node, ns, which, set()
        self.step, self.CellState, self.Features, self.GripperShift = 0, CellState, Features, GripperShift
        self.convert = convert
        q = contract.LATCHED_QUEUE
        if which == "sim":
            self.pub = node.create_publisher(GripperShift, f"{ns}/{contract.GRIPPER_SHIFT}", contract.COMMANDS)
            node.create_subscription(CellState, f"{ns}/{contract.CELL_STATE}", lambda m: self.got.add(m.step), q)
        elif which == "agent":
            self.pub_features = node.create_publisher(Features, f"{ns}/{contract.FEATURES}", q)
            self.pub_state = node.create_publisher(CellState, f"{ns}/{contract.CELL_STATE}", q)
            node.create_subscription(GripperShift, f"{ns}/{contract.GRIPPER_SHIFT}", lambda m: self.got.add(m.step),
                                     contract.COMMANDS)
        else:
            self.pub_state = node.create_publisher(CellState, f"{ns}/{contract.CELL_STATE}", q)
            self.pub_images = [node.create_publisher(convert.Image, f"{ns}/{contract.camera_topic(c)}", contract.SENSOR)
                               for c in contract.KUKA_CAMERAS]
            node.create_subscription(LatentState, f"{ns}/{contract.LATENT}", lambda m: self.got.add(m.header.stamp.sec),
                                     q)
        self.images = np.random.default_rng(0).integers(0, 256, (128, 128, 3), dtype=np.uint8)

    def ready(self) -> bool:
        """Whether the node has matched this client's publishers and subscriptions (its side is up)."""
        if self.which == "sim":
            return self.pub.get_subscription_count() > 0 and 1 in self.got
        pubs = [self.pub_features, self.pub_state] if self.which == "agent" else [self.pub_state, *self.pub_images]
        return all(p.get_subscription_count() > 0 for p in pubs)

    def send(self) -> int:
        """Publish the inputs of the next step; the key its output will carry."""
        self.step += 1
        return self.publish()

    def publish(self) -> int:
        """Publish the inputs of the current step (again: a best-effort image sent before the node's reader has
        matched this writer is lost, so the warm-up sends until the first answer comes)."""
        if self.which == "sim":
            self.pub.publish(self.GripperShift(step=self.step, dz=0.001 if self.step % 2 else -0.001))
            return self.step + 1
        stamp = self.convert.to_time(float(self.step))
        state = self.CellState(step=self.step, episode_id=1, world="kuka", task="pick", layout="tower",
                               tower_height=3, status=self.CellState.STATUS_RUNNING)
        state.header.stamp = stamp
        if self.which == "agent":
            feats = self.Features(step=self.step, episode_id=1, space="sens",
                                   data=self.convert.float32s(np.zeros(self.size)))
            feats.header.stamp = stamp
            self.pub_features.publish(feats)
            self.pub_state.publish(state)
            return self.step
        self.pub_state.publish(state)
        for cam, pub in zip(contract.KUKA_CAMERAS, self.pub_images):
            pub.publish(self.convert.image_msg(self.images, stamp, f"{cam}_optical"))
        return self.step


def spin_until(executor, done, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not done():
        if time.monotonic() > end:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True


def block(executor, peer: Peer, n: int) -> float:
    """``n`` lockstep round trips; their rate per second."""
    t0 = time.perf_counter()
    for _ in range(n):
        key = peer.send()
        if not spin_until(executor, lambda k=key: k in peer.got, 10.0):
            raise RuntimeError(f"{peer.ns}: no answer to step {peer.step} within 10 s")
        peer.got.discard(key)
    return n / (time.perf_counter() - t0)


def first_answer(executor, peer: Peer, timeout: float = 60.0) -> None:
    """The first round trip, its inputs sent again each second until the node answers (it may still load)."""
    key, end = peer.send(), time.monotonic() + timeout
    while not spin_until(executor, lambda: key in peer.got, 1.0):
        if time.monotonic() > end:
            raise RuntimeError(f"{peer.ns}: no answer to its first step within {timeout:g} s")
        peer.publish()
    peer.got.discard(key)


def measure(which: str, opts, logs: Path) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    spec = NODES[which]
    procs = []
    for v in VARIANTS:
        args = [sys.executable, __file__, "--child", which, v] + spec.ros_args(f"/{v}")
        procs.append(start_logged(args, logs / f"{which}-{v}.log"))
    rclpy.init()
    client = Node(f"spin_bench_{which}")
    executor = SingleThreadedExecutor()
    executor.add_node(client)
    try:
        peers = {v: Peer(client, f"/{v}", which) for v in VARIANTS}
        if which == "agent":
            from rl_agent.bundled_models import bundled_policy
            from rl_agent.policy import Policy
            size = Policy(bundled_policy("pick", "sens")).obs_size
            for p in peers.values():
                p.size = size
        if not spin_until(executor, lambda: all(p.ready() for p in peers.values()), 60.0):
            raise RuntimeError(f"the {which} nodes did not come up; logs in {logs}")
        for p in peers.values():
            first_answer(executor, p)
            block(executor, p, opts.block // 2)  # warm-up (the policy's or VAE's first passes, caches)
        rates = {v: [] for v in VARIANTS}
        for i in range(opts.pairs):
            order = VARIANTS if i % 2 == 0 else VARIANTS[::-1]
            for v in order:
                rates[v].append(block(executor, peers[v], opts.block))
        return rates
    except RuntimeError as exc:
        raise RuntimeError(f"{exc}\n{logs_of(procs)}") from None
    finally:
        executor.shutdown()
        client.destroy_node()
        rclpy.shutdown()
        stop_all(procs)


CLASSES = {"sim": ("kuka_sim.ros.sim_node", "SimNode"), "agent": ("rl_agent.ros.agent_node", "AgentNode"),
           "perception": ("perception_vae.ros.perception_node", "PerceptionNode")}


def child(which: str, how: str, ros_args: list[str]) -> int:
    """Run the node ``which`` from ``ros_args`` as its own main does (cell_base.ros.node.run_node), but spun ``how``
    (fast or rclpy) whatever its own choice: run_node's spin reads the node's ``fast_spin``."""
    import importlib

    from cell_base.ros.node import run_node
    module, cls = CLASSES[which]
    node_class = getattr(importlib.import_module(module), cls)

    def build():
        node = node_class()
        node.fast_spin = how == "fast"
        return node

    return run_node(build, ["spin_speed"] + ros_args)


def main() -> int:
    if len(sys.argv) > 3 and sys.argv[1] == "--child":
        return child(sys.argv[2], sys.argv[3], sys.argv[4:])
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--nodes", nargs="+", choices=list(NODES), default=list(NODES))
    p.add_argument("--block", type=int, default=100, help="round trips per block")
    p.add_argument("--pairs", type=int, default=6, help="blocks per variant (alternating, ABBA)")
    opts = p.parse_args()
    print(f"spin: fast (cell_base.ros.fast_spin) vs rclpy (rclpy.spin), {opts.pairs} paired blocks of {opts.block} "
          "lockstep round trips per node")
    print(f"{'node':12s} {'fast /s':>9s} {'rclpy /s':>9s} {'fast / rclpy: median [min, max] of pairs':>44s}")
    with tempfile.TemporaryDirectory() as tmp:
        for which in opts.nodes:
            rates = measure(which, opts, Path(tmp))
            ratios = [f / r for f, r in zip(rates["fast"], rates["rclpy"])]
            print(f"{which:12s} {statistics.median(rates['fast']):9.1f} {statistics.median(rates['rclpy']):9.1f} "
                  f"{statistics.median(ratios):30.3f} [{min(ratios):.3f}, {max(ratios):.3f}]", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
