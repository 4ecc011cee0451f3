"""Steps per second of the simulator: in-process without cameras, with two cameras, and
through sim_node in lockstep driven by a client in a separate process. Ratios are against
the in-process figure with cameras, measured in the same run: each round brackets its
graph runs with two in-process runs, and medians over rounds are reported, because this
2-vCPU VM drifts by several percent within a minute. The paired rows go further: one client process alternates
blocks of lockstep steps with blocks of in-process steps of its own cell (on sim_node's core, while sim_node
waits), so each ratio compares two runs a few hundred milliseconds apart; one paired row runs both with the full
meshes, a slower render, to show how the ratio depends on the cost of a step.

    .venv/bin/python bench/sim_speed.py [--steps 300] [--rounds 3] [--pin process|same|main|none] [--paired-block 25]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from cell_base.ros import contract

ACTIONS_SEED = 0


def actions(n):
    rng = np.random.default_rng(ACTIONS_SEED)
    return rng.uniform(-0.03, 0.03, (n, 4))


def in_process(n, cameras, mesh="lowpoly", backdrop=True):
    """Steps/s of a cell of this process; ``backdrop`` False rasterises the table on every frame (with ``mesh``
    "full": the render path before this project made it faster, the baseline of the render speed-up)."""
    from kuka_sim.config import CellConfig
    from kuka_sim.worlds import make_cell
    cell = make_cell(CellConfig(task="pick", max_steps=10**6, render_mesh=mesh))
    cell.static_backdrop = backdrop  # read when the cell loads its table, at its first reset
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


def client(n, images="decoded", sim_pid=0, busy_wait_us=0, paired_block=0, mesh="lowpoly"):
    """Run in a separate process: drive sim_node in lockstep, waiting for both images of each step.

    ``paired_block`` > 0: blocks of that many lockstep steps alternate with as many in-process steps of a cell of
    this process (the same work as :func:`in_process`, run on sim_node's core while sim_node waits), so both see
    the same minutes of the machine; prints the graph rate, the in-process rate and the median per-block ratio.

    ``images``: ``decoded`` (message objects, rclpy's executor), ``raw`` (raw bytes, the executor),
    ``fast`` (raw bytes taken from one wait set, cell_base.ros.fast_spin.SubscriptionWaiter, as
    rl_agent.ros.graph_env waits; ``busy_wait_us`` polls before sleeping) or ``none`` (cell_state only)."""
    import rclpy
    from kuka_cell_msgs.msg import CellState, GripperShift
    from kuka_cell_msgs.srv import ResetCell
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from cell_base import cdr
    from cell_base.ros.contract import RELIABLE
    rclpy.init()
    node = Node("bench_client")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    last = {"state": 0, "camera_xz": 0, "camera_yz": 0}
    stamps = {}

    def on_state(m):
        last["state"] = m.step
        stamps[m.step] = (m.header.stamp.sec, m.header.stamp.nanosec)

    def on_raw_state(data):
        sec, nsec, step = cdr.read_stamp_step(data)
        last["state"] = step
        stamps[step] = (sec, nsec)

    subs = [node.create_subscription(CellState, contract.CELL_STATE, on_raw_state if images == "fast" else on_state, RELIABLE,
                                     raw=images == "fast")]

    def on_raw_image(data, cam):
        last[cam] = cdr.read_stamp(data)

    for cam in ("camera_xz", "camera_yz"):
        if images == "decoded":
            node.create_subscription(Image, contract.camera_topic(cam),
                                     lambda m, c=cam: last.__setitem__(c, (m.header.stamp.sec, m.header.stamp.nanosec)),
                                     contract.SENSOR)
        elif images in ("raw", "fast"):
            subs.append(node.create_subscription(Image, contract.camera_topic(cam), lambda d, c=cam: on_raw_image(d, c),
                                                 contract.SENSOR, raw=True))
    pub = node.create_publisher(GripperShift, contract.GRIPPER_SHIFT, RELIABLE)
    reset = node.create_client(ResetCell, contract.RESET_SERVICE)
    if not reset.wait_for_service(timeout_sec=30):
        raise SystemExit("sim_node did not come up")
    if PIN_MODE == "main" and sim_pid:
        # only the main threads: the DDS threads of both processes stay free to run on either core
        os.sched_setaffinity(sim_pid, {CPUS[0]})
        os.sched_setaffinity(0, {CPUS[1]})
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
    if images == "fast":
        from cell_base.ros.fast_spin import SubscriptionWaiter
        waiter = SubscriptionWaiter(node.context, subs, busy_wait=busy_wait_us * 1e-6)
        wait = waiter.wait
    else:
        def wait(timeout):
            ex.spin_once(timeout_sec=timeout)
    def graph_step(a):
        k = last["state"]
        pub.publish(GripperShift(step=k, dx=a[0], dy=a[1], dz=a[2], dyaw=a[3]))
        deadline = time.monotonic() + 10
        while not (last["state"] == k + 1 and last["camera_xz"] == last["camera_yz"] == stamps_for(k + 1)):
            wait(0.01)
            if time.monotonic() > deadline:
                raise SystemExit(f"step {k + 1} did not arrive")

    if paired_block:
        print(paired(graph_step, acts, paired_block, mesh))
        rclpy.shutdown()
        return
    for i in range(n + 1):
        if i == 1:
            t0 = time.perf_counter()  # the first step warms up discovery
        graph_step(acts[min(i, n - 1)])
    print(n / (time.perf_counter() - t0))
    rclpy.shutdown()


def paired(graph_step, acts, block, mesh="lowpoly"):
    """Alternate blocks of lockstep steps (``graph_step``, this process on core 1) and in-process steps (a cell of
    this process, moved to core 0, sim_node's, while sim_node waits for its next command), first one then the
    other in turn. Returns "graph_rate inproc_rate median_block_ratio" (ratio: in-process time / graph time)."""
    from kuka_sim.config import CellConfig
    from kuka_sim.worlds import make_cell
    cell = make_cell(CellConfig(task="pick", max_steps=10**6, render_mesh=mesh))
    cell.reset(seed=1)
    here = os.sched_getaffinity(0)
    graph_step(acts[0])  # the first step warms up discovery
    cell.step(acts[0])
    cell.features()
    cell.images()

    def local_step(a):
        cell.step(a)
        cell.features()
        cell.images()

    times = {"graph": [], "local": []}
    for b in range(len(acts) // block):
        chunk = acts[b * block:(b + 1) * block]
        for kind in (("graph", "local") if b % 2 == 0 else ("local", "graph")):
            if kind == "local" and len(CPUS) >= 2 and PIN_MODE in ("process", "same"):
                os.sched_setaffinity(0, {CPUS[0]})
            t0 = time.perf_counter()
            for a in chunk:
                (graph_step if kind == "graph" else local_step)(a)
            times[kind].append(time.perf_counter() - t0)
            os.sched_setaffinity(0, here)
    cell.close()
    steps = block * len(times["graph"])
    ratios = [lo / g for lo, g in zip(times["local"], times["graph"])]
    return f"{steps / sum(times['graph'])} {steps / sum(times['local'])} {np.median(ratios)}"


def pin(core):
    """Pin this process to one core (when the machine has two or more); returns whether it did."""
    if PIN_MODE != "none" and len(CPUS) >= 2:
        os.sched_setaffinity(0, {CPUS[core]})
        return True
    return False


PIN_MODE = "process"
# all cores this run may use, taken before any pinning (children inherit them through the environment)
CPUS = [int(c) for c in os.environ.get("SIM_SPEED_CPUS", "").split(",") if c] or sorted(os.sched_getaffinity(0))
os.environ["SIM_SPEED_CPUS"] = ",".join(map(str, CPUS))


def unpin():
    os.sched_setaffinity(0, CPUS)


def through_node(n, images="decoded", client_busy_us=0, paired_block=0, mesh="lowpoly"):
    sim = subprocess.Popen([sys.executable, "-m", "kuka_sim.ros.sim_node", "--ros-args", "-p", "max_steps:=100000",
                            "-p", "seed:=1", "-p", "publish_images:=always",
                            "-p", f"render_mesh:={mesh}"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           preexec_fn=(lambda: pin(0)) if PIN_MODE in ("process", "same") else unpin)
    try:
        out = subprocess.run([sys.executable, __file__, "--client", str(n), "--images", images, "--sim-pid", str(sim.pid),
                              "--pin", PIN_MODE, "--busy-wait-us", str(client_busy_us),
                              "--paired-block", str(paired_block), "--mesh", mesh],
                             capture_output=True, text=True, timeout=300,
                             preexec_fn=unpin)
        if out.returncode != 0:
            raise SystemExit(out.stderr)
        last = out.stdout.strip().splitlines()[-1]
        return tuple(map(float, last.split())) if paired_block else float(last)
    finally:
        sim.terminate()
        sim.wait(timeout=10)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--rounds", type=int, default=3, help="measurement rounds; medians are reported")
    p.add_argument("--client", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--images", default="decoded", help=argparse.SUPPRESS)
    p.add_argument("--sim-pid", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--mesh", default="lowpoly", help=argparse.SUPPRESS)
    p.add_argument("--pin", choices=("process", "same", "main", "none"), default="process",
                   help="process: the simulator process and the in-process runs on core 0, the client process on "
                        "core 1 (default; the steadiest figures); same: the client on core 0 too (a lockstep "
                        "hand-over then stays on one core, as train-agent --cells 1 places them); main: pin only the "
                        "main threads and let DDS threads run anywhere; none: let the OS place everything")
    p.add_argument("--paired-block", type=int, default=25,
                   help="also measure lockstep in paired blocks: the client alternates this many lockstep steps with "
                        "as many in-process steps of its own cell on sim_node's core (0: skip those rows)")
    p.add_argument("--busy-wait-us", type=int, default=10000,
                   help="also measure the one-wait-set client polling this long before it sleeps (the graph "
                        "client's busy_wait; 0: skip that row)")
    opts = p.parse_args()
    global PIN_MODE
    PIN_MODE = opts.pin
    if opts.client:
        if PIN_MODE in ("process", "same"):
            pin(1 if PIN_MODE == "process" else 0)
        return client(opts.client, opts.images, opts.sim_pid, opts.busy_wait_us, opts.paired_block, opts.mesh)
    pinned = pin(0)
    n = opts.steps
    no_cam = in_process(n, False)
    rows = {"decoded": [], "raw": [], "fast": [], "none": [], "busy": []}
    paired_rows = {"decoded": [], "fast": [], "full": []}
    baselines, full_mesh, rasterised = [], [], []
    for _ in range(opts.rounds):
        # each round brackets its graph runs with in-process runs, so drift on the machine cancels
        # the render path before the low-poly meshes and the backdrop
        full_mesh.append(in_process(n, True, "full", backdrop=False))
        rasterised.append(in_process(n, True, backdrop=False))  # low-poly meshes, the table rasterised
        before = in_process(n, True)
        graph = {mode: through_node(n, mode) for mode in ("decoded", "raw", "fast", "none")}
        if opts.paired_block:
            for mode in ("decoded", "fast"):
                paired_rows[mode].append(through_node(n, mode, paired_block=opts.paired_block))
            paired_rows["full"].append(through_node(n, "decoded", paired_block=opts.paired_block, mesh="full"))
        if opts.busy_wait_us:
            graph["busy"] = through_node(n, "fast", opts.busy_wait_us)
        after = in_process(n, True)
        base = 0.5 * (before + after)
        baselines.append(base)
        for mode, rate in graph.items():
            rows[mode].append((rate, rate / base))
    cams = float(np.median(baselines))

    def line(label, results):
        rates, ratios = zip(*results)
        spread = f"   (ratios {min(ratios):.2f}..{max(ratios):.2f})" if len(ratios) > 1 else ""
        print(f"{label:<46}{np.median(rates):>10.1f}{np.median(ratios):>8.2f}{spread}")

    print(f"{opts.rounds} round(s) of {n} steps; medians over rounds, each ratio against its own round's in-process figure")
    print(f"{'configuration':<46}{'steps/s':>10}{'ratio':>8}")
    print(f"{'in-process core, no cameras':<46}{no_cam:>10.1f}{no_cam / cams:>8.2f}")
    print(f"{'in-process core, two 128x128 cameras':<46}{cams:>10.1f}{1.0:>8.2f}"
          f"   (rounds {' '.join(f'{b:.1f}' for b in baselines)})")
    full = float(np.median(full_mesh))
    render_ratios = [b / f for b, f in zip(baselines, full_mesh)]
    print(f"{'  same, full meshes, table rasterised (before)':<46}{full:>10.1f}{full / cams:>8.2f}"
          f"   (this render / that one per round: {' '.join(f'{r:.2f}' for r in render_ratios)}; "
          f"median {np.median(render_ratios):.2f})")
    raster = float(np.median(rasterised))
    print(f"{'  same, low-poly meshes, table rasterised':<46}{raster:>10.1f}{raster / cams:>8.2f}"
          f"   (backdrop / rasterised table per round: {' '.join(f'{b / r:.2f}' for b, r in zip(baselines, rasterised))})")
    line("sim_node lockstep, client in another process", rows["decoded"])
    line("  same, client takes images raw (no decoding)", rows["raw"])
    line("  same, raw, one wait set (as rl_agent.ros.graph_env)", rows["fast"])
    line("  same, client waits for cell_state only", rows["none"])
    if rows["busy"]:
        line(f"  one wait set, the client polls {opts.busy_wait_us} us before sleeping", rows["busy"])
    for mode, label in (("decoded", "client in another process"), ("fast", "raw, one wait set"),
                        ("full", "full meshes (slower render)")):
        if paired_rows[mode]:
            g, lo, r = zip(*paired_rows[mode])
            print(f"{'paired blocks of ' + str(opts.paired_block) + ': ' + label:<46}{np.median(g):>10.1f}{np.median(r):>8.2f}"
                  f"   (in-process in the same blocks {np.median(lo):.1f} steps/s; per round {' '.join(f'{x:.2f}' for x in r)})")
    ratio = float(np.median([r for _, r in rows["decoded"]]))
    how = {"main": "main threads pinned to separate cores", "process": "processes pinned to separate cores",
           "same": "sim_node and client pinned to one core", "none": "processes not pinned"}[PIN_MODE if pinned else "none"]
    print(f"graph overhead vs in-process with cameras: {100 * (1 / ratio - 1):+.1f}% time per step ({how})")

if __name__ == "__main__":
    main()
