"""Clean stops from the first instant: SIGINT or SIGTERM at a random moment of a program's start-up (its imports
included, from the package's first statement on) ends every node and command with exit 0 and no traceback
(cell_base.signals)."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import free_port

BIN = Path(sys.executable).parent
SEED = 43
"""The moments' seed: each (program, signal) draws its moment from it, so a failure can be run again."""


def _programs(tmp: Path) -> dict[str, list[str]]:
    """Every kind of program a user or the package starts: the nodes as ``kuka-cell`` commands, as ``ros2 run``'s
    console scripts and as the ``python -m`` processes the demos and training start; the tools; a training run."""
    kc = [str(BIN / "kuka-cell")]
    return {
        "sim": kc + ["sim"],
        "perception": kc + ["perception"],
        "agent": kc + ["agent"],
        "arm-bridge": kc + ["arm-bridge"],
        "sim_node (ros2 run)": [str(BIN / "sim_node")],
        "agent_node (python -m)": [sys.executable, "-m", "rl_agent.ros.agent_node"],
        "bag-record": kc + ["bag-record", "-o", str(tmp / "bag"), "-a"],
        "view": kc + ["view", "--no-browser", "--web-port", str(free_port()), "--grpc-port", str(free_port())],
        "topic echo": kc + ["topic", "echo", "gripper_shift"],
        "train-agent": kc + ["train-agent", "--task", "pick", "--total-steps", "100000", "--out", str(tmp / "run"),
                             "--no-progress", "--eval-episodes", "0"],
    }


def _stop_at(cmd: list[str], sig: int, at: float, ready: Path) -> tuple[int, str]:
    """Start ``cmd``, send ``sig`` ``at`` s after the program's first instant (KUKA_CELL_READY_FILE: before it,
    Python itself is starting, and the signal gets Python's default behaviour); (exit code, output)."""
    ready.unlink(missing_ok=True)
    env = {**os.environ, "KUKA_CELL_READY_FILE": str(ready), "PYTHONFAULTHANDLER": "1"}  # SIGABRT: the stacks
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env=env)
    deadline = time.monotonic() + 60.0
    while not ready.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.001)
    deadline = time.monotonic() + at
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.005)
    proc.send_signal(sig)
    try:
        out = proc.communicate(timeout=60)[0]
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)  # faulthandler prints where every thread waits
        try:
            out = proc.communicate(timeout=10)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            out = proc.communicate()[0]
        out += "\n(did not stop within 60 s of the signal)"
    return proc.returncode, out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_at_any_moment_of_start_up_is_a_clean_stop(tmp_path, sig):
    rng = random.Random(f"{SEED}-{sig.name}")
    unclean = []
    for name, cmd in _programs(tmp_path).items():
        at = rng.uniform(0.0, 2.5)  # from the program's first instant, through its imports, to a node that is up
        rc, out = _stop_at(cmd, sig, at, tmp_path / "ready")
        if rc != 0 or "Traceback" in out:
            unclean.append(f"{name} at {at:.2f} s: rc {rc}\n{out[-4000:]}")
    assert not unclean, "\n\n".join(unclean)
