"""The closed-loop demo: starts sim_node and agent_node in their own processes; they close the loop over ROS topics.

With ``--driver agent`` (the default) the bundled PPO policy for the task (``rl_agent/models``,
each with its card) runs in ``agent_node`` as a separate process, exactly as ``kuka-cell agent``
would, and this demo only resets episodes and reports what it sees on ``cell_state``.
``--driver scripted`` drives the cell from here with a proportional controller instead
(reads ``cell_state``, publishes ``gripper_shift`` in lockstep). One line per step and a
summary per episode; the exit code is 0 when every episode ran to its end.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from kuka_cell_msgs.msg import CellState, GripperShift
from kuka_cell_msgs.srv import ResetCell
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from cell_apps.graph import feature_loop, feature_policy
from cell_base.processes import log_tail, start_logged, stop_all
from cell_base.ros import contract
from cell_base.ros.node import ros_init
from kuka_sim.config import TASK_RULES
from rl_agent.policy import trained_cell
from rl_agent.scripted import PLACE_CLEAR, approach

DESCRIPTION = __doc__.split("\n\n")[0]


class Stop(RuntimeError):
    """The demo cannot go on (the message says why); exit 1."""


def scripted_shift(state, limit: float = 0.1, limit_yaw: float = 0.5) -> np.ndarray:
    """Move the grasp point (Pick, turning the fingers to a diagonal first) or the held block (Place) toward the
    goal, from above: rl_agent.scripted.approach on this step's cell_state. (dx, dy, dz, dyaw)."""

    grip = np.array([state.gripper_pose.position.x, state.gripper_pose.position.y, state.gripper_pose.position.z])
    goal = np.array([state.goal.x, state.goal.y, state.goal.z])
    if TASK_RULES[state.task].holds_goal_block and state.goal_block >= 0:
        b = state.block_poses[state.goal_block].position
        d = approach(goal, np.array([b.x, b.y, b.z]), clear=PLACE_CLEAR)
    else:
        d = approach(goal, grip, yaw=state.gripper_yaw)
    return np.clip(d, -np.array([limit] * 3 + [limit_yaw]), [limit] * 3 + [limit_yaw])


def parse(args, prog: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    parser.add_argument("--task", default="pick", choices=("pick", "place"))
    parser.add_argument("--layout", default="", help="tower|row (pick), absolute|relative (place)")
    parser.add_argument("--tower-height", type=int, default=None,
                        help="blocks in the tower (default: the bundled policy's training tower; 3 when scripted)")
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
    opts.layout = opts.layout or TASK_RULES[opts.task].headline_layout
    return opts


@dataclass
class Driver:
    """The demo's node: it resets episodes, reads cell_state and (scripted) publishes gripper_shift; it watches the
    node processes it started, each logging to its own file (read when it fails)."""

    deadline: float
    procs: dict = field(default_factory=dict)
    states: list = field(default_factory=list)

    def open(self) -> Driver:
        self.context = rclpy.Context()
        ros_init(context=self.context)
        self.node = Node("demo_driver", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.node.create_subscription(CellState, contract.CELL_STATE, self.states.append, contract.LATCHED)
        self.pub = self.node.create_publisher(GripperShift, contract.GRIPPER_SHIFT, contract.RELIABLE)
        self.reset_client = self.node.create_client(ResetCell, contract.RESET_SERVICE)
        return self

    def start(self, specs, logs: Path) -> None:
        for spec in specs:
            self.procs[spec.name] = start_logged(spec.command(), logs / f"{spec.name}.log", stdout_to_log=False)

    def check(self, name: str) -> None:
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is not None:
            raise Stop(f"{name} exited:\n" + log_tail(proc.log_path, 40))

    def spin_once(self) -> None:
        self.executor.spin_once(timeout_sec=0.05)

    def reset(self, seed: int) -> int:
        future = self.reset_client.call_async(ResetCell.Request(use_seed=True, seed=seed))
        rclpy.spin_until_future_complete(self.node, future, executor=self.executor, timeout_sec=30.0)
        if not future.done() or not future.result().success:
            raise Stop(f"reset failed: {future.result().message if future.done() else 'no answer'}")
        return future.result().episode_id

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        stop_all(list(self.procs.values()))


def wait_for_graph(d: Driver, warmup: float) -> None:
    """Until the sim serves ``reset`` and subscribes ``gripper_shift`` and (agent) the agent publishes it."""
    if not d.reset_client.wait_for_service(timeout_sec=30.0):
        d.check("sim_node")
        raise Stop("sim_node did not come up")
    agent = "agent_node" in d.procs
    # the sim subscribes gripper_shift; an agent publishes it beside our own (idle) publisher
    while not (d.pub.get_subscription_count() > 0 and (not agent or d.node.count_publishers(contract.GRIPPER_SHIFT) >= 2)) \
            and time.monotonic() < d.deadline:
        d.spin_once()
        d.check("agent_node")
    warm_end = time.monotonic() + warmup
    while time.monotonic() < warm_end:
        d.spin_once()


def step_line(s) -> str:
    p = s.gripper_pose.position
    return f"  step {s.step:3d}  grip ({p.x:+.3f}, {p.y:+.3f}, {p.z:+.3f})  reward {s.reward:+8.3f}"


def drive(d: Driver, s) -> None:
    """Answer step ``s`` with the scripted controller's shift."""
    dx, dy, dz, dyaw = scripted_shift(s)
    cmd = GripperShift(step=s.step, dx=float(dx), dy=float(dy), dz=float(dz), dyaw=float(dyaw))
    cmd.header.stamp, cmd.header.frame_id = s.header.stamp, s.header.frame_id
    d.pub.publish(cmd)
    print(step_line(s) + f"  -> shift ({dx:+.3f}, {dy:+.3f}, {dz:+.3f})")


def run_episode(d: Driver, index: int, seed: int) -> bool:
    """One episode, a line per step (the agent's, or the scripted driver's answer); True when it succeeded."""
    d.states.clear()
    episode_id = d.reset(seed)
    t0, answered, agent = time.monotonic(), 0, "agent_node" in d.procs
    while True:
        if time.monotonic() >= d.deadline:
            raise Stop("timed out")
        d.spin_once()
        if not d.states or d.states[-1].episode_id != episode_id:
            continue
        s = d.states[-1]
        if s.status != CellState.STATUS_RUNNING:
            break
        if s.step == answered:
            continue
        answered = s.step
        if agent:  # the agent answers; report what it did
            print(step_line(s))
            d.check("agent_node")
        else:
            drive(d, s)
    status = contract.STATUS_NAMES.get(s.status, "running")
    print(f"episode {index + 1}: {status} after {s.step - 1} steps ({s.status_reason}); reward {s.reward:+.2f}, "
          f"block displacement {s.block_displacement:.4f} m, {time.monotonic() - t0:.2f} s wall")
    return status == "success"


def main(args=None, prog="kuka-cell demo") -> int:
    opts = parse(args, prog)
    space, policy = "sens", None
    if opts.driver == "agent":
        found = feature_policy(opts.task, opts.layout)
        if found is None:
            print(f"demo: no bundled policy for {opts.task}/{opts.layout}; use --driver scripted", file=sys.stderr)
            return 2
        space, policy = found
    if opts.tower_height is None:
        opts.tower_height = int(trained_cell(policy).get("tower_height", 3)) if policy else 3
    d = Driver(time.monotonic() + opts.timeout).open()
    try:
        d.start(feature_loop(opts.task, opts.layout, opts.tower_height, policy, space),
                Path(tempfile.mkdtemp(prefix="kuka_demo_")))
        print(f"demo: sim_node pid {d.procs['sim_node'].pid}"
              + (f", agent_node pid {d.procs['agent_node'].pid} ({policy.name})" if policy else ", scripted driver")
              + f"; task {opts.task}/{opts.layout}, tower height {opts.tower_height}, features {space}")
        wait_for_graph(d, opts.warmup)
        results = [run_episode(d, ep, opts.seed + ep) for ep in range(opts.episodes)]
        print(f"demo: {sum(results)}/{len(results)} episodes reached their goal through the ROS graph"
              + (" (driven by agent_node)" if policy else " (scripted driver)"))
        return 0
    except Stop as exc:
        print(f"demo: {exc}")
        return 1
    finally:
        d.close()


if __name__ == "__main__":
    raise SystemExit(main())
