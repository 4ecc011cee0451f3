"""Steps per second of the simulator: in-process without cameras, with two cameras, and
through sim_node in lockstep driven by a client in a separate process. Ratios are against
the in-process figure with cameras, measured in the same run.

    .venv/bin/python bench/sim_speed.py [--steps 300]
"""
from __future__ import annotations

import argparse
import os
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


def client(n, images="decoded"):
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
    def on_raw_image(data, cam):
        # the header stamp sits right after the 4-byte CDR encapsulation: int32 sec, uint32 nanosec
        last[cam] = (int.from_bytes(data[4:8], "little", signed=True), int.from_bytes(data[8:12], "little"))

    for cam in ("camera_xz", "camera_yz"):
        if images == "decoded":
            node.create_subscription(Image, f"{cam}/image_raw",
                                     lambda m, c=cam: last.__setitem__(c, (m.header.stamp.sec, m.header.stamp.nanosec)),
                                     qos_profile_sensor_data)
        elif images == "raw":
            node.create_subscription(Image, f"{cam}/image_raw", lambda d, c=cam: on_raw_image(d, c),
                                     qos_profile_sensor_data, raw=True)
    pub = node.create_publisher(GripperShift, "gripper_shift", RELIABLE)
    reset = node.create_client(ResetCell, "reset")
    if not reset.wait_for_service(timeout_sec=30):
        raise SystemExit("sim_node did not come up")
    while pub.get_subscription_count() == 0:
        ex.spin_once(timeout_sec=0.05)
    future = reset.call_async(ResetCell.Request(use_seed=True, seed=1))
    rclpy.spin_until_future_complete(node, future, executor=ex, timeout_sec=30)
    if images == "none":
        last["camera_xz"] = last["camera_yz"] = None

    def stamps_for(k):  # the image stamp a step must have arrived with (None: images not awaited)
        return None if images == "none" else stamps.get(k)
    while last["state"] != 1 or last["camera_xz"] != stamps_for(1):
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
        while not (last["state"] == k + 1 and last["camera_xz"] == last["camera_yz"] == stamps_for(k + 1)):
            ex.spin_once(timeout_sec=0.01)
            if time.monotonic() > deadline:
                raise SystemExit(f"step {k + 1} did not arrive")
    print(n / (time.perf_counter() - t0))
    rclpy.shutdown()


def pin(core):
    """Pin this process to one core (when the machine has two or more); returns whether it did."""
    if PIN and len(CPUS) >= 2:
        os.sched_setaffinity(0, {CPUS[core]})
        return True
    return False


PIN = True
CPUS = sorted(os.sched_getaffinity(0))  # before any pinning, so children can be placed on other cores


def through_node(n, images="decoded"):
    sim = subprocess.Popen([sys.executable, "-m", "kuka_sim.sim_node", "--ros-args", "-p", "max_steps:=100000",
                            "-p", "seed:=1", "-p", "publish_images:=always"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           preexec_fn=(lambda: pin(0)) if PIN else None)
    try:
        out = subprocess.run([sys.executable, __file__, "--client", str(n), "--images", images]
                             + ([] if PIN else ["--no-pin"]), capture_output=True, text=True, timeout=300)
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
    p.add_argument("--images", default="decoded", help=argparse.SUPPRESS)
    p.add_argument("--no-pin", action="store_true",
                   help="let the OS place the processes (default: simulator and in-process runs on core 0, client on core 1)")
    opts = p.parse_args()
    global PIN
    PIN = not opts.no_pin
    if opts.client:
        pin(1)
        return client(opts.client, opts.images)
    pinned = pin(0)
    n = opts.steps
    no_cam = in_process(n, False)
    cams_before = in_process(n, True)
    graph = through_node(n)
    raw = through_node(n, "raw")
    state_only = through_node(n, "none")
    cams_after = in_process(n, True)
    cams = 0.5 * (cams_before + cams_after)  # measured before and after the graph runs, to average out drift
    print(f"{'configuration':<46}{'steps/s':>10}{'ratio':>8}")
    print(f"{'in-process core, no cameras':<46}{no_cam:>10.1f}{no_cam / cams:>8.2f}")
    print(f"{'in-process core, two 128x128 cameras':<46}{cams:>10.1f}{1.0:>8.2f}"
          f"   (before {cams_before:.1f}, after {cams_after:.1f})")
    print(f"{'sim_node lockstep, client in another process':<46}{graph:>10.1f}{graph / cams:>8.2f}")
    print(f"{'  same, client takes images raw (no decoding)':<46}{raw:>10.1f}{raw / cams:>8.2f}")
    print(f"{'  same, client waits for cell_state only':<46}{state_only:>10.1f}{state_only / cams:>8.2f}")
    print(f"graph overhead vs in-process with cameras: {100 * (cams / graph - 1):+.1f}% time per step"
          f" ({'processes pinned to separate cores' if pinned else 'processes not pinned'})")


if __name__ == "__main__":
    main()
