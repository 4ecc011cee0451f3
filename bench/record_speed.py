"""Recording throughput: camera pairs/s and MB/s that bag_record writes to MCAP, against the
rate a plain raw subscriber receives from the same publisher, in the same run, with loss.

A publisher process sends N pairs of 128x128 rgb8 images (camera_xz, camera_yz) as fast as
reliable delivery allows (KEEP_ALL on both sides, so a slow consumer back-pressures the
publisher instead of losing messages). Run 1: a raw subscriber process counts them. Run 2:
``kuka-cell bag-record`` records them; the bag is read back and counted. Rates are measured
at the consumer: messages / (last receipt - first receipt), from the consumer's own clock
(for the recorder, the receive timestamps it stored in the bag). Rounds alternate the two
runs; medians are reported.

    .venv/bin/python bench/record_speed.py [--pairs 1000] [--storage mcap] [--rounds 3]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cell_base.ros import contract

TOPICS = (contract.camera_topic("camera_xz"), contract.camera_topic("camera_yz"))


def _qos():
    return contract.profile(reliable=True, latched=False, keep_all=True)


def publisher(n: int, subscribers: int) -> None:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from cell_base import convert
    rclpy.init()
    node = Node("bench_camera_pub")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    pubs = [node.create_publisher(Image, t, _qos()) for t in TOPICS]
    while any(p.get_subscription_count() < subscribers for p in pubs):
        ex.spin_once(timeout_sec=0.05)
    t = time.monotonic() + 1.5
    while time.monotonic() < t:  # let the other side's readers match too
        ex.spin_once(timeout_sec=0.05)
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (128, 128, 3), dtype=np.uint8) for _ in range(8)]
    for k in range(n):
        stamp = convert.to_time(0.01 * k)
        for i, pub in enumerate(pubs):
            pub.publish(convert.image_msg(frames[(k + i) % 8], stamp, TOPICS[i].split("/")[0] + "_optical"))
    for pub in pubs:  # stay until everything is delivered (the consumer times itself)
        pub.wait_for_all_acked(Duration(seconds=60))
    rclpy.shutdown()


def sink(n: int) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    rclpy.init()
    node = Node("bench_raw_sink")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    seen = {"n": 0, "bytes": 0, "t0": None, "t1": None}

    def on(data):
        now = time.monotonic()
        seen["t0"] = seen["t0"] or now
        seen["t1"] = now
        seen["n"] += 1
        seen["bytes"] += len(data)

    for t in TOPICS:
        node.create_subscription(Image, t, on, _qos(), raw=True)
    deadline = time.monotonic() + 300
    while seen["n"] < 2 * n and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.1)
    span = (seen["t1"] - seen["t0"]) if seen["n"] > 1 else float("nan")
    print(seen["n"], seen["bytes"], span)
    rclpy.shutdown()


def run_raw(n):
    sub = subprocess.Popen([sys.executable, __file__, "--sink", str(n)], stdout=subprocess.PIPE, text=True)
    pub = subprocess.Popen([sys.executable, __file__, "--publish", str(n)], stdout=subprocess.PIPE, text=True)
    out, _ = sub.communicate(timeout=600)
    pub.communicate(timeout=120)
    count, nbytes, span = out.split()
    return int(count), int(nbytes), float(span)


def run_record(n, storage):
    from rosbags.rosbag2 import Reader

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench_bag"
        rec = subprocess.Popen([str(Path(sys.executable).parent / "kuka-cell"), "bag-record", "-o", str(bag),
                                "-s", storage, "--max-messages", str(2 * n), "--duration", "120", *TOPICS],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        pub = subprocess.Popen([sys.executable, __file__, "--publish", str(n)], stdout=subprocess.PIPE, text=True)
        try:
            out, err = rec.communicate(timeout=600)
        finally:
            pub.communicate(timeout=120)
        if rec.returncode != 0:
            raise SystemExit(err)
        with Reader(bag) as reader:
            count = reader.message_count
            stamps = [t for _, t, _ in reader.messages()]
        size = sum(f.stat().st_size for f in bag.iterdir())
        span = (max(stamps) - min(stamps)) * 1e-9 if len(stamps) > 1 else float("nan")
        return count, size, span


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", type=int, default=1000)
    p.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--publish", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--sink", type=int, default=0, help=argparse.SUPPRESS)
    opts = p.parse_args()
    if opts.publish:
        return publisher(opts.publish, 1)
    if opts.sink:
        return sink(opts.sink)
    n = opts.pairs
    raw, rec = [], []
    for _ in range(opts.rounds):
        count, nbytes, span = run_raw(n)
        raw.append((count / 2 / span, nbytes / span / 1e6, 2 * n - count))
        count, size, span = run_record(n, opts.storage)
        rec.append((count / 2 / span, size / span / 1e6, 2 * n - count))
        print(f"round {len(raw)}: raw {raw[-1][0]:.0f} pairs/s, bag_record {rec[-1][0]:.0f} pairs/s", flush=True)
    med = lambda rows, i: float(np.median([r[i] for r in rows]))  # noqa: E731
    ratios = [r[0] / w[0] for r, w in zip(rec, raw)]
    print(f"{n} camera pairs (2 x 128x128 rgb8, {nbytes / (2 * n - raw[-1][2]) / 1e3:.1f} kB a message), reliable "
          f"KEEP_ALL; {opts.rounds} round(s), medians; rates measured at the consumer (first -> last receipt)")
    print(f"{'':<32}{'pairs/s':>10}{'MB/s':>9}{'lost':>7}{'ratio':>8}")
    print(f"{'raw subscriber':<32}{med(raw, 0):>10.1f}{med(raw, 1):>9.1f}{max(r[2] for r in raw):>7d}{1.0:>8.2f}")
    print(f"{'bag_record (' + opts.storage + ')':<32}{med(rec, 0):>10.1f}{med(rec, 1):>9.1f}"
          f"{max(r[2] for r in rec):>7d}{float(np.median(ratios)):>8.2f}   (ratios {min(ratios):.2f}..{max(ratios):.2f};"
          " MB/s of bag file)")

if __name__ == "__main__":
    main()
