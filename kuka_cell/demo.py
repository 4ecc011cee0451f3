"""The closed-loop demo: starts sim_node in its own process and drives it over ROS topics.

Until the PPO agent exists, the driver is a scripted proportional controller that reads
``cell_state`` and publishes ``gripper_shift`` (lockstep, echoing the step index), the
same topics an agent uses. It prints one line per step and a summary per episode.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np

DESCRIPTION = __doc__.split("\n\n")[0]


def scripted_shift(state, limit: float = 0.1) -> np.ndarray:
    """Move the grasp point (Pick) or the held block (Place) toward the goal, from above."""
    grip = np.array([state.gripper_pose.position.x, state.gripper_pose.position.y, state.gripper_pose.position.z])
    here = grip
    if state.task == "place" and state.goal_block >= 0:
        b = state.block_poses[state.goal_block].position
        here = np.array([b.x, b.y, b.z])
    goal = np.array([state.goal.x, state.goal.y, state.goal.z])
    d = goal - here
    if np.linalg.norm(d[:2]) > 0.005:
        d[2] = max(d[2], 0.0)
    return np.clip(d, -limit, limit)


def main(args=None, prog="kuka-cell demo") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    parser.add_argument("--task", default="pick", choices=("pick", "place"))
    parser.add_argument("--layout", default="", help="tower|row (pick), absolute|relative (place)")
    parser.add_argument("--tower-height", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=120.0, help="give up after this many seconds")
    parser.add_argument("--warmup", type=float, default=0.0,
                        help="wait this long once the graph is up before the first episode (lets a recorder join)")
    opts = parser.parse_args(args)
    layout = opts.layout or ("tower" if opts.task == "pick" else "relative")

    import rclpy
    from kuka_cell_msgs.msg import CellState, GripperShift
    from kuka_cell_msgs.srv import ResetCell
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from kuka_sim.sim_node import RELIABLE

    sim = subprocess.Popen([sys.executable, "-m", "kuka_sim.sim_node", "--ros-args", "-p", f"task:={opts.task}",
                            "-p", f"layout:={layout}", "-p", f"tower_height:={opts.tower_height}",
                            "-p", "auto_reset:=false"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("demo_driver", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    states: list = []
    node.create_subscription(CellState, "cell_state", states.append, RELIABLE)
    pub = node.create_publisher(GripperShift, "gripper_shift", RELIABLE)
    reset = node.create_client(ResetCell, "reset")
    deadline = time.monotonic() + opts.timeout
    results = []
    try:
        print(f"demo: sim_node pid {sim.pid}; task {opts.task}/{layout}, tower height {opts.tower_height}")
        if not reset.wait_for_service(timeout_sec=30.0):
            print("demo: sim_node did not come up:\n" + (sim.stderr.read() if sim.poll() is not None else ""))
            return 1
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        warm_end = time.monotonic() + opts.warmup
        while time.monotonic() < warm_end:
            executor.spin_once(timeout_sec=0.05)
        for ep in range(opts.episodes):
            states.clear()
            future = reset.call_async(ResetCell.Request(use_seed=True, seed=opts.seed + ep))
            rclpy.spin_until_future_complete(node, future, executor=executor, timeout_sec=30.0)
            if not future.done() or not future.result().success:
                print(f"demo: reset failed: {future.result().message if future.done() else 'no answer'}")
                return 1
            t0, answered = time.monotonic(), 0
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
                if not states or states[-1].episode_id != future.result().episode_id:
                    continue
                s = states[-1]
                if s.status != CellState.STATUS_RUNNING:
                    break
                if s.step == answered:
                    continue
                dx, dy, dz = scripted_shift(s)
                cmd = GripperShift(step=s.step, dx=float(dx), dy=float(dy), dz=float(dz), dyaw=0.0)
                cmd.header.stamp, cmd.header.frame_id = s.header.stamp, s.header.frame_id
                answered = s.step
                pub.publish(cmd)
                print(f"  step {s.step:3d}  grip ({s.gripper_pose.position.x:+.3f}, {s.gripper_pose.position.y:+.3f},"
                      f" {s.gripper_pose.position.z:+.3f})  reward {s.reward:+8.3f}  -> shift ({dx:+.3f}, {dy:+.3f}, {dz:+.3f})")
            else:
                print("demo: timed out")
                return 1
            status = {1: "success", 2: "failure", 3: "truncated"}.get(s.status, "running")
            results.append(status == "success")
            print(f"episode {ep + 1}: {status} after {s.step - 1} steps ({s.status_reason}); reward {s.reward:+.2f}, "
                  f"block displacement {s.block_displacement:.4f} m, {time.monotonic() - t0:.2f} s wall")
        print(f"demo: {sum(results)}/{len(results)} episodes reached their goal through the ROS graph")
        return 0 if all(results) else 1
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        sim.terminate()
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()


if __name__ == "__main__":
    raise SystemExit(main())
