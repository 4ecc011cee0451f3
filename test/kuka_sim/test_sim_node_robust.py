"""sim_node under hostile input: finished episodes, command bursts, terminal steps by service, signals."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from helpers import call, reset, send_shift, spin_until, start

from cell_base.ros import contract


def test_command_after_the_episode_ended_is_rejected_and_the_node_lives(ros):
    """auto_reset:=false: a gripper_shift for a finished episode used to kill the node (RuntimeError)."""
    sim, rec = start(ros, max_steps=2)
    reset(ros, rec, use_seed=True, seed=1)
    executor = ros[1]
    assert spin_until(executor, lambda: rec.latest() is not None and rec.latest().step == 1)
    send_shift(rec, 0, [0.01, 0, 0, 0])
    assert spin_until(executor, lambda: rec.latest().step == 2 and rec.latest().status == 3, 10.0)
    assert sim.cell.done
    for _ in range(3):
        send_shift(rec, 0, [0.01, 0, 0, 0])
    assert spin_until(executor, lambda: sim.rejected == 3, 10.0), sim.rejected
    assert reset(ros, rec, use_seed=True, seed=2).success  # still serving


def test_a_burst_of_commands_is_all_accounted_for(ros):
    """200 back-to-back commands: every one is applied or rejected and counted (none vanish in DDS)."""
    sim, rec = start(ros)
    reset(ros, rec, use_seed=True, seed=1)
    executor = ros[1]
    assert spin_until(executor, lambda: rec.latest() is not None)
    for _ in range(200):
        send_shift(rec, 999, [0.01, 0, 0, 0])  # a future step: rejected, counted, never applied
    assert spin_until(executor, lambda: sim.rejected == 200, 20.0), sim.rejected
    assert sim.cell.step_index == 1


def test_step_service_answers_the_terminal_step_it_caused_with_auto_reset(ros):
    from kuka_cell_msgs.msg import CellState
    from kuka_cell_msgs.srv import StepCell

    sim, rec = start(ros, max_steps=2, auto_reset=True)
    reset(ros, rec, use_seed=True, seed=1)
    first = sim.episode_id
    req = StepCell.Request()
    req.gripper.dx = 0.01
    resp = call(ros[1], rec.node, rec.step, req)
    assert resp.success and resp.state.step == 2 and resp.state.status == CellState.STATUS_TRUNCATED
    assert resp.state.episode_id == first and resp.features.step == 2
    assert f"started episode {first + 1}" in resp.message
    assert sim.episode_id == first + 1 and sim.cell.step_index == 1


def test_sigterm_while_stepping_exits_cleanly():
    """SIGTERM in the middle of a stream of steps: exit 0, no traceback (was RCLError, exit 1)."""
    import rclpy
    from kuka_cell_msgs.msg import GripperShift
    from rclpy.node import Node

    from cell_base.ros.contract import RELIABLE
    ns = f"/term{os.getpid()}"
    proc = subprocess.Popen([sys.executable, "-m", "kuka_sim.ros.sim_node", "--ros-args", "-r", f"__ns:={ns}",
                             "-p", "publish_images:=always"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("term_client", context=context, namespace=ns)
    pub = node.create_publisher(GripperShift, contract.GRIPPER_SHIFT, RELIABLE)
    try:
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline and proc.poll() is None, "sim_node did not come up"
            time.sleep(0.05)
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:  # keep it stepping (step 0 = latest, always accepted)
            pub.publish(GripperShift(step=0, dx=0.02, dz=-0.01))
            time.sleep(0.002)
        proc.send_signal(signal.SIGTERM)
        for _ in range(50):
            pub.publish(GripperShift(step=0, dx=-0.02))
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        context.destroy()
    assert proc.returncode == 0, out
    assert "Traceback" not in out, out


def test_run_node_reports_only_start_up_errors_as_one_line():
    """A ValueError in a callback is a bug: its traceback shows (it was disguised as 'error: ...', exit 2)."""
    code = ("import sys; from rclpy.node import Node; from cell_base.ros.node import run_node\n"
            "class N(Node):\n"
            "    def __init__(self):\n"
            "        super().__init__('n'); self.create_timer(0.01, self.boom)\n"
            "    def boom(self):\n"
            "        raise ValueError('bug in a callback')\n"
            "def bad():\n"
            "    raise ValueError('bad parameter: x must be > 0')\n"
            "sys.exit(run_node(N if sys.argv[1] == 'late' else bad, ['n']))\n")
    late = subprocess.run([sys.executable, "-c", code, "late"], capture_output=True, text=True, timeout=60)
    assert late.returncode not in (0, 2) and "Traceback" in late.stderr and "bug in a callback" in late.stderr
    early = subprocess.run([sys.executable, "-c", code, "early"], capture_output=True, text=True, timeout=60)
    assert early.returncode == 2 and early.stderr.strip().endswith("error: bad parameter: x must be > 0")
    assert "Traceback" not in early.stderr


def test_huge_strings_are_not_echoed_whole_and_a_bad_reset_changes_nothing(ros):
    sim, rec = start(ros)
    assert reset(ros, rec, use_seed=True, seed=4).success
    before = (sim.episode_id, sim.cell.seed)
    resp = reset(ros, rec, task="x" * 100_000)
    assert not resp.success and "task" in resp.message and len(resp.message) < 400
    assert (sim.episode_id, sim.cell.seed) == before
    from kuka_cell_msgs.msg import GripperShift

    msg = GripperShift(step=0, dx=0.01)
    msg.header.frame_id = "f" * 100_000
    rec.shift.publish(msg)
    assert spin_until(ros[1], lambda: sim.rejected == 1, 10.0)
    assert sim.cell.step_index == 1


def test_a_signal_while_the_node_is_built_is_a_clean_stop_and_a_bug_while_building_is_not():
    """SIGTERM that lands while a node is still being built (its first publish finds the context shut down): exit
    0 and no traceback. The same RCLError with the context alive is a bug: its traceback shows."""
    code = ("import os, signal, sys, time, rclpy; from std_msgs.msg import String; from rclpy.node import Node\n"
            "from cell_base.ros.node import run_node\n"
            "class N(Node):\n"
            "    def __init__(self):\n"
            "        super().__init__('n'); pub = self.create_publisher(String, 'x', 1)\n"
            "        if sys.argv[1] == 'signal':\n"
            "            os.kill(os.getpid(), signal.SIGTERM)\n"
            "            while rclpy.ok(): time.sleep(0.01)\n"
            "            pub.publish(String(data='first'))\n"
            "        else:\n"
            "            pub.publish('not a message')\n"
            "sys.exit(run_node(N, ['n']))\n")
    stopped = subprocess.run([sys.executable, "-c", code, "signal"], capture_output=True, text=True, timeout=60)
    assert stopped.returncode == 0 and "Traceback" not in stopped.stderr, stopped.stderr
    bug = subprocess.run([sys.executable, "-c", code, "bug"], capture_output=True, text=True, timeout=60)
    assert bug.returncode not in (0, 2) and "Traceback" in bug.stderr, bug.stderr
