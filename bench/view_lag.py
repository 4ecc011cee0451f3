"""How far ``kuka-cell view`` falls behind a free-running cell: the visual loop's three nodes in lockstep with
``auto_reset`` (the agent steps the cell as fast as 2 cores allow), and the view's own Scene and Dispatch in this
process, serving its recording as ``kuka-cell view`` does. For every message the view draws, the lag is the time
from its publication (DDS's source timestamp) to the end of the view's handling of it (logged to rerun); the report
gives the median and the 90th percentile per kind, and the rates. What a browser then draws from the served
recording is not in it (software GL on a loaded machine adds its own delay; test_view looks at the page).

    .venv/bin/python bench/view_lag.py [--seconds 60] [--warmup 10] [--image-rate 10]
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def timing(lags: dict, start: list):
    """``cell_apps.view.subscribe``'s ``wrap``: each handled message's lag goes to ``lags[topic]`` once the warm-up
    (``start[0]``, wall seconds) has passed; a latched topic's (the robot model, published once) is not timed."""
    from cell_base.ros import contract

    def wrap(topic, handler):
        if contract.TOPICS[topic][1] == "latched" and topic != contract.REWARD:
            return handler

        def handle(msg, info):
            handler(msg)
            if time.time() >= start[0]:
                lags.setdefault(topic, []).append(time.time() - info["source_timestamp"] / 1e9)

        return handle

    return wrap


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=60.0, help="measured seconds, after the warm-up")
    p.add_argument("--warmup", type=float, default=10.0, help="seconds of the running loop left out first")
    p.add_argument("--image-rate", type=float, default=10.0, help="the view's --image-rate")
    o = p.parse_args()

    import rclpy
    import rerun as rr
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from cell_apps.graph import visual_loop
    from cell_apps.view import Dispatch, Scene, subscribe
    from cell_apps.view_address import free_port
    from cell_base.processes import log_tail, start_logged, stop_all
    from cell_base.ros.node import ros_init
    from perception_vae.bundled_models import BUNDLED_VAE

    ns, tmp = f"/viewlag{os.getpid()}", Path(tempfile.mkdtemp())
    specs = visual_loop("kuka", max_steps=20)
    specs[0].parameters["auto_reset"] = True  # lockstep, episode after episode: as fast as the agent steps it
    procs = [start_logged(s.command(ns), tmp / f"{s.name}.log") for s in specs]
    rec = rr.RecordingStream("kuka_cell_view_lag")
    rec.serve_relay(grpc_port=free_port())
    ros_init(args=["view_lag", "--ros-args", "-r", f"__ns:={ns}"])
    node = Node("view_lag")
    lags: dict[str, list[float]] = {}
    start = [float("inf")]
    subscribe(node, Dispatch(Scene("kuka", BUNDLED_VAE["kuka"], [rec], o.image_rate)), timing(lags, start))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        deadline = time.time() + 180.0
        while start[0] == float("inf"):
            executor.spin_once(timeout_sec=0.1)
            if (tmp / "agent_node.log").exists() and "(at the goal)" in (tmp / "agent_node.log").read_text():
                start[0] = time.time() + o.warmup
            if time.time() > deadline or any(pr.poll() is not None for pr in procs):
                raise SystemExit("the loop did not start:\n" + "\n".join(log_tail(pr.log_path, 6) for pr in procs))
        end = start[0] + o.seconds
        while time.time() < end:
            executor.spin_once(timeout_sec=0.1)
    finally:
        stop_all(procs, timeout=15.0)
        node.destroy_node()
        rclpy.try_shutdown()
    print(f"the view behind a free-running Kuka visual loop (lockstep, auto_reset), image rate {o.image_rate:g}/s of "
          f"sim time, {o.seconds:g} s measured after {o.warmup:g} s of warm-up")
    print(f"{'topic':34s} {'msgs/s':>8s} {'median lag (s)':>15s} {'p90 lag (s)':>12s}")
    for topic, values in sorted(lags.items()):
        print(f"{topic:34s} {len(values) / o.seconds:8.1f} {statistics.median(values):15.4f} "
              f"{percentile(values, 0.9):12.4f}")
    every = [v for values in lags.values() for v in values]
    print(f"{'all':34s} {len(every) / o.seconds:8.1f} {statistics.median(every):15.4f} {percentile(every, 0.9):12.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
