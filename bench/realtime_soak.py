"""The visual loop in realtime mode for a while: how many of the simulator's steps the agent answered.

sim_node (``mode:=realtime``, ``rate_hz``), perception_node and agent_node (``mode:=realtime``) run as three
processes with the bundled Kuka models (cell_apps.graph.visual_loop), episodes one after the other
(``auto_reset``). A watcher in this process counts every running step that ``cell_state`` announces and every
``gripper_shift`` the agent sends: a step is answered when a command carrying its step number arrives while its
episode runs (a command for the last episode's step that comes after the next one started is counted as late:
the simulator would take it for a step of the new episode).
It reports the steps, the answered share, steps answered more than once, the simulator's watchdog holds (from
its log) and the commands it rejected, all counted after the first command (the start, while the models load,
holds by design).

    .venv/bin/python bench/realtime_soak.py [--seconds 600] [--rate-hz 10]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections import Counter
from pathlib import Path

import rclpy
from kuka_cell_msgs.msg import CellState, GripperShift
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from cell_apps.graph import visual_loop
from cell_base.processes import logs_of, start_logged, stop_all
from cell_base.ros import contract


class Watch:
    """Steps announced (episode, step) and the answers to them."""

    def __init__(self, node: Node):
        self.steps: set[tuple[int, int]] = set()
        self.answers: Counter = Counter()
        self.episodes: list[int] = []
        self.rejected = self.late = self.unmatched = 0
        node.create_subscription(CellState, contract.CELL_STATE, self._state, contract.LATCHED_QUEUE)
        node.create_subscription(GripperShift, contract.GRIPPER_SHIFT, self._command, contract.COMMANDS)

    def _state(self, msg: CellState) -> None:
        if not self.episodes or self.episodes[-1] != msg.episode_id:
            self.episodes.append(msg.episode_id)
        if msg.status == contract.STATUS["running"]:
            self.steps.add((msg.episode_id, msg.step))
        self.rejected = msg.rejected_commands

    def _command(self, msg: GripperShift) -> None:
        if self.episodes and (self.episodes[-1], msg.step) in self.steps:
            self.answers[(self.episodes[-1], msg.step)] += 1
        elif len(self.episodes) > 1 and (self.episodes[-2], msg.step) in self.steps:
            self.late += 1  # after its episode ended: sim_node takes it for a step of the new episode, or rejects it
        else:
            self.unmatched += 1


def _holds(logs: Path) -> int:
    """The simulator's watchdog holds so far, from its log."""
    return (logs / "sim_node.log").read_text(errors="replace").count("watchdog: no command")


def run(seconds: float, rate_hz: float, logs: Path) -> dict:
    specs = visual_loop("kuka", max_steps=50)
    ns = f"/soak{os.getpid()}"
    for spec in specs:
        if spec.name == "sim_node":
            spec.parameters.update(mode="realtime", rate_hz=rate_hz, auto_reset=True)
        if spec.name == "agent_node":
            spec.parameters.update(mode="realtime")
    rclpy.init()
    node = Node("soak_watch", namespace=ns)
    watch = Watch(node)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    procs = [start_logged(spec.command(ns), logs / f"{spec.name}.log") for spec in specs]
    try:
        deadline = time.monotonic() + 120
        while not watch.answers and time.monotonic() < deadline:  # the models load, then the loop starts
            executor.spin_once(timeout_sec=0.1)
        if not watch.answers:
            raise RuntimeError(f"no command within 120 s\n{logs_of(procs)}")
        watch.steps.clear()
        watch.answers.clear()
        watch.late = watch.unmatched = 0
        first_rejected = watch.rejected
        holds_before = _holds(logs)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        last = max(watch.steps, default=None)
        for _ in range(10):  # the answer to the last step is on its way
            executor.spin_once(timeout_sec=0.05)
    finally:
        stop_all(procs)
        node.destroy_node()
        rclpy.try_shutdown()
    steps = watch.steps - {last}
    answered = sum(1 for s in steps if watch.answers[s] > 0)
    holds = _holds(logs) - holds_before
    return {"seconds": seconds, "rate_hz": rate_hz, "steps": len(steps), "answered": answered,
            "share": answered / max(len(steps), 1), "twice": sum(1 for s in steps if watch.answers[s] > 1),
            "late": watch.late, "unmatched": watch.unmatched, "watchdog_holds": holds,
            "rejected": watch.rejected - first_rejected, "episodes": len(set(e for e, _ in steps)),
            "load": os.getloadavg()[0]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=600.0, help="how long to count, after the first command")
    p.add_argument("--rate-hz", type=float, default=10.0, help="the simulator's (and the agent's) step rate")
    p.add_argument("--logs", type=Path, default=None, help="keep the nodes' logs in this folder")
    o = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        logs = o.logs or Path(tmp)
        logs.mkdir(parents=True, exist_ok=True)
        r = run(o.seconds, o.rate_hz, logs)
    print(f"realtime soak: {r['seconds']:.0f} s at {r['rate_hz']:g} Hz, {r['episodes']} episodes, "
          f"load average {r['load']:.2f}")
    print(f"steps {r['steps']}, answered {r['answered']} ({100 * r['share']:.2f}%), answered twice {r['twice']}, "
          f"late (after the episode) {r['late']}, for no seen step {r['unmatched']}, watchdog holds {r['watchdog_holds']}, "
          f"rejected {r['rejected']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
