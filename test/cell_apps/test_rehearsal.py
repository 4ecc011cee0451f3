"""The real-cell rehearsal end to end, separate processes: sim_node in the real-cell profile, perception_node,
agent_node in its real-cell mode and the arm bridge. What the agent and the bridge subscribe to is read from the
graph: nothing of the simulator's ground truth."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from geometry_msgs.msg import TwistStamped
from helpers import REPO, call, spin_until
from kuka_cell_msgs.msg import CellState
from kuka_cell_msgs.srv import ResetCell
from rclpy.node import Node

from cell_apps.graph import real_cell_loop
from cell_base.processes import log_tail, start_logged, stop_all
from cell_base.ros import contract

CLI = [sys.executable, "-m", "cell_apps.cli"]
TRUTH = set(contract.GROUND_TRUTH) | set(contract.EVALUATION_TOPICS)
AGENT_SIDE = {"agent_node": {contract.LATENT, contract.GOAL_LATENT, contract.JOINT_STATES},
              "arm_bridge_node": {contract.GRIPPER_SHIFT, contract.JOINT_STATES, contract.EMERGENCY_STOP,
                                  contract.CLOCK}}
"""What each node of the agent's side may subscribe to (besides ROS's own parameter_events); the bridge reads the
simulator's clock (use_sim_time), as it would a real cell's."""


def subscribed(node: Node, name: str, ns: str) -> set[str]:
    """The topics node ``name`` in ``ns`` subscribes to, from the graph, relative to ``ns``; ROS's own left out."""
    topics = {t for t, _ in node.get_subscriber_names_and_types_by_node(name, ns)}
    return {t[len(ns) + 1:] if t.startswith(ns + "/") else t for t in topics} - {"/parameter_events"}


def test_the_agent_and_the_bridge_drive_the_arm_without_any_ground_truth(ros, tmp_path):
    context, executor = ros
    ns = f"/rc{os.getpid()}"
    specs = real_cell_loop("kuka", max_steps=20, seed=1, command="twist")
    procs = [start_logged(s.command(ns), tmp_path / f"{s.name}.log") for s in specs]
    try:
        node = Node("evaluator", context=context, namespace=ns)
        executor.add_node(node)
        twists, states = [], []
        node.create_subscription(TwistStamped, contract.TWIST_COMMAND, twists.append, contract.RELIABLE)
        node.create_subscription(CellState, contract.evaluation_topic(contract.CELL_STATE), states.append,
                                 contract.LATCHED_QUEUE)
        reset = node.create_client(ResetCell, contract.RESET_SERVICE)
        moving = lambda: sum(any((m.twist.linear.x, m.twist.linear.y, m.twist.linear.z)) for m in twists)  # noqa: E731
        # a realtime episode lasts 2 s: reset until perception and the agent are up and the arm moves
        for seed in range(4, 40):
            assert call(executor, node, reset, ResetCell.Request(use_seed=True, seed=seed), timeout=90.0).success
            if spin_until(executor, lambda: moving() >= 5, 4.0):
                break
        assert moving() >= 5, {s.name: log_tail(tmp_path / f"{s.name}.log") for s in specs}
        for name, allowed in AGENT_SIDE.items():
            topics = subscribed(node, name, ns)
            assert topics and not topics & TRUTH, (name, topics)
            assert topics <= allowed, (name, topics - allowed)
        # the evaluator alone reads the ground truth: the arm moved toward the goal
        assert spin_until(executor, lambda: any(s.status != CellState.STATUS_RUNNING for s in states), 60.0)
        assert all(p.poll() is None for p in procs), {s.name: log_tail(tmp_path / f"{s.name}.log") for s in specs}
    finally:
        stop_all(procs, timeout=15.0)


@pytest.mark.parametrize("command", ["trajectory"])
def test_the_rehearsal_demo_reaches_the_goal_and_its_bag_has_no_ground_truth(command, tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run(CLI + ["demo", "--real-cell", command, "--episodes", "2", "--out", str(out), "--namespace",
                              f"/rd{os.getpid()}"], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stdout + r.stderr
    results = json.loads((out / "results.json").read_text())
    assert results["real_cell"] == command and sum(e["success"] for e in results["episodes"]) >= 1, r.stdout
    from rosbags.highlevel import AnyReader

    frames = set()  # tf: the arm's links only; the goal's and the blocks' frames are ground truth
    with AnyReader([out / "bag"]) as reader:
        topics = {c.topic.split("/", 2)[-1] for c in reader.connections}
        counts: dict[str, int] = {}
        for conn, _, raw in reader.messages():
            name = conn.topic.split("/", 2)[-1]
            counts[name] = counts.get(name, 0) + 1
            if name == contract.TF:
                frames |= {t.child_frame_id for t in reader.deserialize(raw, conn.msgtype).transforms}
    assert not topics & TRUTH, topics
    assert frames and not {f for f in frames if f == "goal" or f.startswith("block_")}, sorted(frames)
    assert counts.get(contract.JOINT_TRAJECTORY, 0) >= 10 and counts.get(contract.GRIPPER_SHIFT, 0) >= 10, counts
