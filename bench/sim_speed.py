"""Steps per second of the simulator: in-process without cameras, with two cameras, and
through sim_node in lockstep driven by a client in a separate process. Ratios are against
the in-process figure with cameras, measured in the same run.

    .venv/bin/python bench/sim_speed.py [--steps 300]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np

ACTIONS_SEED = 0


def actions(n):
    rng = np.random.default_rng(ACTIONS_SEED)
    return rng.uniform(-0.03, 0.03, (n, 4))


def in_process(n, cameras):
    from kuka_sim import CellConfig, make_cell

    cell = make_cell(CellConfig(task="pick", max_steps=10**6))
    cell.reset(seed=1)
    t0 = time.perf_counter()
    for a in actions(n):
        cell.step(a)
        cell.features()
        if cameras:
            cell.images()
    dt = time.perf_counter() - t0
    cell.close()
    return n / dt


def client(n):
    """Run in a separate process: drive sim_node in lockstep, waiting for both images of each step."""
    import rclpy
    from kuka_cell_msgs.msg import CellState, GripperShift
    from kuka_cell_msgs.srv import ResetCell
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image

    from kuka_sim.sim_node import RELIABLE

    rclpy.init()
    node = Node("bench_client")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    last = {"state": 0, "camera_xz": 0, "camera_yz": 0}
    stamps = {}

    def on_state(m):
        last["state"] = m.step
        stamps[m.step] = (m.header.stamp.sec, m.header.stamp.nanosec)

    node.create_subscription(CellState, "cell_state", on_state, RELIABLE)
    for cam in ("camera_xz", "camera_yz"):
        node.create_subscription(Image, f"{cam}/image_raw",
                                 lambda m, c=cam: last.__setitem__(c, (m.header.stamp.sec, m.header.stamp.nanosec)),
                                 qos_profile_sensor_data)
    pub = node.create_publisher(GripperShift, "gripper_shift", RELIABLE)
    reset = node.create_client(ResetCell, "reset")
    if not reset.wait_for_service(timeout_sec=30):
        raise SystemExit("sim_node did not come up")
    while pub.get_subscription_count() == 0:
        ex.spin_once(timeout_sec=0.05)
    future = reset.call_async(ResetCell.Request(use_seed=True, seed=1))
    rclpy.spin_until_future_complete(node, future, executor=ex, timeout_sec=30)
    while last["state"] != 1 or last["camera_xz"] != stamps.get(1):
        ex.spin_once(timeout_sec=0.05)
    acts = actions(n)
    t0 = None
    for i in range(n + 1):
        k = last["state"]
        if i == 1:
            t0 = time.perf_counter()  # the first step warms up discovery
        a = acts[min(i, n - 1)]
        pub.publish(GripperShift(step=k, dx=a[0], dy=a[1], dz=a[2], dyaw=a[3]))
        deadline = time.monotonic() + 10
        while not (last["state"] == k + 1 and last["camera_xz"] == last["camera_yz"] == stamps.get(k + 1)):
            ex.spin_once(timeout_sec=0.01)
            if time.monotonic() > deadline:
                raise SystemExit(f"step {k + 1} did not arrive")
    print(n / (time.perf_counter() - t0))
    rclpy.shutdown()


def through_node(n):
    sim = subprocess.Popen([sys.executable, "-m", "kuka_sim.sim_node", "--ros-args", "-p", "max_steps:=100000",
                            "-p", "seed:=1", "-p", "publish_images:=always"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run([sys.executable, __file__, "--client", str(n)], capture_output=True, text=True, timeout=300)
        if out.returncode != 0:
            raise SystemExit(out.stderr)
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        sim.terminate()
        sim.wait(timeout=10)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--client", type=int, default=0, help=argparse.SUPPRESS)
    opts = p.parse_args()
    if opts.client:
        return client(opts.client)
    n = opts.steps
    no_cam = in_process(n, False)
    cams = in_process(n, True)
    graph = through_node(n)
    print(f"{'configuration':<46}{'steps/s':>10}{'ratio':>8}")
    print(f"{'in-process core, no cameras':<46}{no_cam:>10.1f}{no_cam / cams:>8.2f}")
    print(f"{'in-process core, two 128x128 cameras':<46}{cams:>10.1f}{1.0:>8.2f}")
    print(f"{'sim_node lockstep, client in another process':<46}{graph:>10.1f}{graph / cams:>8.2f}")
    print(f"graph overhead vs in-process with cameras: {100 * (cams / graph - 1):+.1f}% time per step")


if __name__ == "__main__":
    main()
