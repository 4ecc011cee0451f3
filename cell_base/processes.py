"""Nodes as processes: what to start (:class:`NodeSpec`), starting one with its own log file, the end of a log,
and stopping a group the way Ctrl-C would. The demos, training through the graph (``--cells N``), the benches
and the launch file all start nodes through this module."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class NodeSpec:
    name: str
    """What the caller calls it (and the ROS node's name)."""
    module: str
    """The Python module whose ``main`` runs the node (what ``kuka-cell <command>`` runs)."""
    executable: str
    """The ROS executable (``ros2 run kuka_cell <executable>``)."""
    parameters: dict = field(default_factory=dict)
    package: str = "kuka_cell"
    """The ROS package."""
    remaps: dict = field(default_factory=dict)
    """Topic remappings, from -> to (``-r from:=to``)."""

    def ros_args(self, namespace: str = "") -> list[str]:
        """``--ros-args`` with every parameter and remapping, and the namespace when one is given."""
        remaps = [arg for k, v in self.remaps.items() for arg in ("-r", f"{k}:={v}")]
        return (["--ros-args"] + param_args(self.parameters) + remaps
                + (["-r", f"__ns:={namespace}"] if namespace else []))

    def command(self, namespace: str = "") -> list[str]:
        """The command line that runs the node in this interpreter (exactly what ``kuka-cell <command>`` runs)."""
        return [sys.executable, "-m", self.module] + self.ros_args(namespace)


NODE_MODULES = {
    "sim_node": "kuka_sim.ros.sim_node",
    "perception_node": "perception_vae.ros.perception_node",
    "agent_node": "rl_agent.ros.agent_node",
    "arm_bridge_node": "arm_bridge.ros.arm_bridge_node",
}
"""Every node of the package: its ROS executable (``ros2 run kuka_cell <name>``, setup.py's entry points) -> the
module whose ``main`` runs it."""


def package_node(name: str, parameters: dict | None = None) -> NodeSpec:
    """The NodeSpec of the package's node ``name`` (a key of ``NODE_MODULES``) with ``parameters``."""
    return NodeSpec(name, NODE_MODULES[name], name, dict(parameters or {}))


def sigint_ignorer(enabled: bool = True):
    """A call that makes the process it runs in ignore SIGINT (with ``enabled``; else it does nothing), unless that
    is the process that made it: an environment worker leaves Ctrl-C to the learner, which saves and then closes
    it (a worker killed by the same SIGINT would lose the save). Where the environments run in the learner's own
    process (a DummyVecEnv), the call leaves its SIGINT alone: ignoring it there would also reach every process it
    starts later (an ignored signal survives exec), and those would no longer stop on Ctrl-C."""
    maker = os.getpid()

    def ignore() -> None:
        if enabled and os.getpid() != maker:
            signal.signal(signal.SIGINT, signal.SIG_IGN)

    return ignore


def param_args(parameters: dict) -> list[str]:
    """``-p name:=value`` arguments for ``--ros-args`` (booleans as ROS writes them: true/false)."""
    out = []
    for k, v in parameters.items():
        out += ["-p", f"{k}:={str(v).lower() if isinstance(v, bool) else v}"]
    return out


def on_cpu(cpu: int | None):
    """A ``subprocess.Popen`` ``preexec_fn`` that pins the child to ``cpu`` (None: no preexec_fn)."""
    return None if cpu is None else (lambda: os.sched_setaffinity(0, {cpu}))


def start_logged(args: list[str], log_path: Path, cpu: int | None = None, stdout_to_log: bool = True) -> subprocess.Popen:
    """Start ``args`` with its output in ``log_path`` (a pipe nobody reads would block a node once it has logged
    64 KiB, in the middle of a long run); the path is kept as ``proc.log_path``. ``stdout_to_log`` false sends
    only stderr (the ROS logger) there and drops stdout."""
    with open(log_path, "w") as log:  # the child keeps its own descriptor
        out = log if stdout_to_log else subprocess.DEVNULL
        err = subprocess.STDOUT if stdout_to_log else log
        proc = subprocess.Popen(args, stdout=out, stderr=err, text=True, preexec_fn=on_cpu(cpu))
    proc.log_path = log_path
    return proc


def log_tail(path: Path, lines: int = 8, indent: str = "    ") -> str:
    """The last ``lines`` non-empty lines of a log (pybullet's bare ``argv[0]=`` lines left out), indented."""
    try:
        text = [ln for ln in Path(path).read_text(errors="replace").splitlines()
                if ln.strip() and ln.strip() != "argv[0]="]
    except OSError:
        return ""
    return "\n".join(indent + ln for ln in text[-lines:])


def logs_of(procs: list[subprocess.Popen], lines: int = 15) -> str:
    """The end of each started process's log, with its exit status (for error messages)."""
    out = []
    for p in procs:
        path = getattr(p, "log_path", None)
        if path is None:
            continue
        state = "running" if p.poll() is None else f"exited {p.returncode}"
        out.append(f"--- {path} ({state})\n" + log_tail(path, lines, indent=""))
    return "\n".join(out)


def stop_all(procs: list[subprocess.Popen], timeout: float = 10.0) -> None:
    """SIGINT to every process still running (a node's Ctrl-C: it shuts down cleanly), then wait for each
    (killed after ``timeout`` s)."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
