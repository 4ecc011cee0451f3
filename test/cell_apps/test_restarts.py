"""The visual loop survives its peers: sim_node, perception_node and agent_node as three processes, each killed
with SIGKILL and started again (twice), and a camera image stamped far in the future; after each, the agent's
commands flow again within seconds (docs/interfaces.md, "Restarts")."""
from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
from helpers import spin_until
from kuka_cell_msgs.msg import CellState, JointShift, LatentState
from rclpy.node import Node
from sensor_msgs.msg import Image

from cell_apps.graph import visual_loop
from cell_base.ros import contract

RESUME_S = 60.0  # a generous deadline on a loaded 2-core machine; the test prints what each resume took
FLOW = 5  # commands that count as "flowing again"


class Loop:
    """The three processes in one namespace, each restartable, and a test node counting the agent's commands."""

    def __init__(self, ros, tiny_models, logs):
        context, self.executor = ros
        self.ns = f"/rs{os.getpid()}"
        specs = visual_loop("reacher", max_steps=30, vae=tiny_models / "vae.pt", policy=tiny_models / "policy")
        for spec in specs:
            if spec.name == "sim_node":
                spec.parameters["auto_reset"] = True  # episode after episode: commands flow as long as the loop
        self.specs = {spec.name: spec for spec in specs}
        self.logs, self.procs, self.starts = logs, {}, {}
        self.node = Node("restart_watch", context=context, namespace=self.ns)
        self.executor.add_node(self.node)
        self.commands, self.latents, self.states = [], [], []
        self.node.create_subscription(JointShift, contract.JOINT_SHIFT, self.commands.append, contract.RELIABLE)
        self.node.create_subscription(LatentState, contract.LATENT, self.latents.append, contract.LATCHED_QUEUE)
        self.node.create_subscription(CellState, contract.CELL_STATE, self.states.append, contract.LATCHED_QUEUE)
        self.camera = self.node.create_publisher(Image, contract.camera_topic("camera"), contract.SENSOR)

    def start(self, name: str) -> None:
        self.starts[name] = self.starts.get(name, 0) + 1
        log = open(self.logs / f"{name}-{self.starts[name]}.log", "w")  # noqa: SIM115 (kept open by the child)
        self.procs[name] = subprocess.Popen(self.specs[name].command(self.ns), stdout=log, stderr=subprocess.STDOUT)

    def kill(self, name: str) -> None:
        proc = self.procs[name]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)

    def flowing(self, what: str) -> float:
        """Seconds until FLOW more commands arrive (the test fails past RESUME_S, with the processes' logs)."""
        t0, before = time.monotonic(), len(self.commands)
        seen = len(self.latents), len(self.states)
        if not spin_until(self.executor, lambda: len(self.commands) >= before + FLOW, RESUME_S):
            since = (f"{len(self.latents) - seen[0]} latents, last {self._last(self.latents)}; "
                     f"{len(self.states) - seen[1]} cell_states, last {self._last(self.states)}")
            raise AssertionError(f"no commands within {RESUME_S:.0f} s {what} ({since})\n{self.tails()}")
        return time.monotonic() - t0

    @staticmethod
    def _last(msgs) -> str:
        if not msgs:
            return "none"
        m = msgs[-1]
        return f"step {m.step} at {m.header.stamp.sec}.{m.header.stamp.nanosec:09d}"

    def tails(self) -> str:
        return "\n".join(f"--- {p.name}\n{p.read_text(errors='replace')[-1500:]}" for p in sorted(self.logs.iterdir()))

    def send_future_image(self) -> None:
        """One valid camera image (the VAE's size), stamped 2^31 - 10 s: the far future of this run."""
        img = Image(height=32, width=32, encoding="rgb8", step=96, data=np.zeros(32 * 32 * 3, np.uint8).tobytes())
        img.header.stamp.sec = 2**31 - 10
        self.camera.publish(img)

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def test_the_loop_resumes_after_each_process_is_killed_and_after_a_future_stamp(ros, tiny_models, tmp_path):
    loop = Loop(ros, tiny_models, tmp_path)
    try:
        for name in ("sim_node", "perception_node", "agent_node"):
            loop.start(name)
        took = {"start": loop.flowing("after the start")}
        for round_ in (1, 2):
            for name in ("sim_node", "perception_node", "agent_node"):
                loop.kill(name)
                loop.start(name)
                took[f"{name} restart {round_}"] = loop.flowing(f"after {name} was killed and started again "
                                                                f"(round {round_})")
        assert spin_until(loop.executor, lambda: loop.camera.get_subscription_count() > 0, 10.0)
        loop.send_future_image()
        took["future stamp"] = loop.flowing("after an image stamped 2^31 - 10 s")
        print({k: round(v, 1) for k, v in took.items()})
        assert all(np.isfinite(c.shifts).all() for c in loop.commands)
    finally:
        loop.stop()
