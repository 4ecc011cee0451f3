"""The closed-loop demo: starts sim_node and agent_node in their own processes; they close the loop over ROS topics.

With ``--driver agent`` (the default) the bundled PPO policy for the task (``kuka_cell/agent/models``,
each with its card) runs in ``agent_node`` as a separate process, exactly as ``kuka-cell agent``
would, and this demo only resets episodes and reports what it sees on ``cell_state``.
``--driver scripted`` drives the cell from here with a proportional controller instead
(reads ``cell_state``, publishes ``gripper_shift`` in lockstep). One line per step and a
summary per episode; the exit code is 0 when every episode ran to its end.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np

DESCRIPTION = __doc__.split("\n\n")[0]


def scripted_shift(state, limit: float = 0.1, limit_yaw: float = 0.5) -> np.ndarray:
    """Move the grasp point (Pick, turning the fingers to a diagonal first) or the held block (Place) toward the
    goal, from above: kuka_cell.agent.scripted.approach on this step's cell_state. (dx, dy, dz, dyaw)."""
    from kuka_cell.agent.scripted import PLACE_CLEAR, approach

    grip = np.array([state.gripper_pose.position.x, state.gripper_pose.position.y, state.gripper_pose.position.z])
    goal = np.array([state.goal.x, state.goal.y, state.goal.z])
    if state.task == "place" and state.goal_block >= 0:
        b = state.block_poses[state.goal_block].position
        d = approach(goal, np.array([b.x, b.y, b.z]), clear=PLACE_CLEAR)
    else:
        d = approach(goal, grip, yaw=state.gripper_yaw)
    return np.clip(d, -np.array([limit] * 3 + [limit_yaw]), [limit] * 3 + [limit_yaw])


def main(args=None, prog="kuka-cell demo") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    parser.add_argument("--task", default="pick", choices=("pick", "place"))
    parser.add_argument("--layout", default="", help="tower|row (pick), absolute|relative (place)")
    parser.add_argument("--tower-height", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=120.0, help="give up after this many seconds")
    parser.add_argument("--driver", choices=("agent", "scripted"), default="agent",
                        help="agent: the bundled PPO policy in agent_node (a separate process); scripted: a controller here")
    parser.add_argument("--warmup", type=float, default=0.0,
                        help="wait this long once the graph is up before the first episode (lets a recorder join)")
    opts = parser.parse_args(args)
    if opts.episodes < 1 or opts.seed < 0 or not opts.timeout > 0:
        parser.error(f"--episodes must be >= 1, --seed >= 0 and --timeout > 0, got {opts.episodes}, {opts.seed} and "
                     f"{opts.timeout}")
    layout = opts.layout or ("tower" if opts.task == "pick" else "relative")

    import rclpy
    from kuka_cell_msgs.msg import CellState, GripperShift
    from kuka_cell_msgs.srv import ResetCell
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from kuka_cell.base.contract import CELL_STATE, GRIPPER_SHIFT, LATCHED, RELIABLE, RESET_SERVICE

    space, agent_args, cell = "sens", None, []
    if opts.driver == "agent":
        from kuka_cell.agent.bundled import BUNDLED, bundled_policy

        choices = [(sp, bundled_policy(t, sp)) for (t, sp), name in BUNDLED.items() if t == opts.task
                   and (opts.task == "pick" or name.split("-")[1][:3] == layout[:3])]
        choices = [(sp, path) for sp, path in choices if path is not None]
        if not choices:
            print(f"demo: no bundled policy for {opts.task}/{layout}; use --driver scripted", file=sys.stderr)
            return 2
        space, policy = choices[0]
        agent_args = [sys.executable, "-m", "kuka_cell.agent.agent_node", "--ros-args", "-p", f"policy:={policy}"]
        from kuka_cell.agent.policy import sim_parameters
        from kuka_cell.apps.graph import param_args

        cell = param_args(sim_parameters(policy))  # the sim runs the cell the policy was trained on
    # each node logs to a file (read when it fails): an unread pipe blocks a node once it has logged 64 KiB
    import tempfile

    sim_log, agent_log = (tempfile.TemporaryFile(mode="w+") for _ in range(2))

    def said(log) -> str:
        log.flush()
        log.seek(0)
        return log.read()[-4000:]

    sim = subprocess.Popen([sys.executable, "-m", "kuka_cell.sim.sim_node", "--ros-args", "-p", f"task:={opts.task}",
                            "-p", f"layout:={layout}", "-p", f"tower_height:={opts.tower_height}",
                            "-p", f"observation_space:={space}", "-p", "auto_reset:=false", *cell],
                           stdout=subprocess.DEVNULL, stderr=sim_log)
    agent = None
    if agent_args:
        agent = subprocess.Popen(agent_args, stdout=subprocess.DEVNULL, stderr=agent_log)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("demo_driver", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    states: list = []
    node.create_subscription(CellState, CELL_STATE, states.append, LATCHED)
    pub = node.create_publisher(GripperShift, GRIPPER_SHIFT, RELIABLE)
    reset = node.create_client(ResetCell, RESET_SERVICE)
    deadline = time.monotonic() + opts.timeout
    results = []
    try:
        print(f"demo: sim_node pid {sim.pid}" + (f", agent_node pid {agent.pid} ({policy.name})" if agent else
                                                 ", scripted driver") +
              f"; task {opts.task}/{layout}, tower height {opts.tower_height}, features {space}")
        if not reset.wait_for_service(timeout_sec=30.0):
            print("demo: sim_node did not come up:\n" + (said(sim_log) if sim.poll() is not None else ""))
            return 1
        # the sim subscribes gripper_shift; an agent publishes it beside our own (idle) publisher
        def graph_up() -> bool:
            return pub.get_subscription_count() > 0 and (agent is None or node.count_publishers(GRIPPER_SHIFT) >= 2)

        while not graph_up() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if agent is not None and agent.poll() is not None:
                print("demo: agent_node exited:\n" + said(agent_log))
                return 1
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
                if agent is not None:  # the agent answers; report what it did
                    answered = s.step
                    print(f"  step {s.step:3d}  grip ({s.gripper_pose.position.x:+.3f}, {s.gripper_pose.position.y:+.3f},"
                          f" {s.gripper_pose.position.z:+.3f})  reward {s.reward:+8.3f}")
                    if agent.poll() is not None:
                        print("demo: agent_node exited:\n" + said(agent_log))
                        return 1
                    continue
                dx, dy, dz, dyaw = scripted_shift(s)
                cmd = GripperShift(step=s.step, dx=float(dx), dy=float(dy), dz=float(dz), dyaw=float(dyaw))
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
        print(f"demo: {sum(results)}/{len(results)} episodes reached their goal through the ROS graph"
              + (" (driven by agent_node)" if agent else " (scripted driver)"))
        return 0
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        for proc in (agent, sim):
            if proc is None:
                continue
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


if __name__ == "__main__":
    raise SystemExit(main())
