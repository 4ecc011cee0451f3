"""kuka-cell topic list|info|echo|hz and node list against a running sim_node process."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest

from cell_base.ros import contract

CLI = [sys.executable, "-m", "cell_apps.cli"]


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A realtime sim_node at 20 Hz that always publishes its images, in a namespace of its own, once it has said
    it is ready."""
    ns = f"/topics{os.getpid()}"
    log = tmp_path_factory.mktemp("sim") / "sim.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(CLI + ["sim", "--ros-args", "-r", f"__ns:={ns}", "-p", "mode:=realtime",
                                       "-p", "rate_hz:=20.0", "-p", "publish_images:=always"],
                                stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while "ready:" not in log.read_text():
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.1)
        yield ns
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)


def tool(*args, timeout=60) -> str:
    r = subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def test_topic_list_info_and_node_list_see_the_sim(sim):
    state = f"{sim}/{contract.CELL_STATE}"
    listed = tool("topic", "list", "-t", "--spin-time", "3")
    assert f"{state} [kuka_cell_msgs/msg/CellState]" in listed, listed
    assert f"{sim}/{contract.camera_topic('camera_xz')} [sensor_msgs/msg/Image]" in listed
    info = tool("topic", "info", state, "-v")
    assert "Type: kuka_cell_msgs/msg/CellState" in info and "Publisher count: 1" in info, info
    assert f"{sim}/sim_node: reliable, transient-local" in info, info
    nodes = []
    while len(nodes) < 3 and not any(f"{sim}/sim_node" in n for n in nodes):  # discovery is slower under load
        nodes.append(tool("node", "list", "--spin-time", "3").splitlines())
    assert f"{sim}/sim_node" in nodes[-1], nodes


def test_topic_echo_once_prints_one_cell_state(sim):
    out = tool("topic", "echo", f"{sim}/{contract.CELL_STATE}", "--once", "--no-arr", "--timeout", "30")
    assert out.count("\n---") == 1 and "world: 'kuka'" in out and re.search(r"^step: \d+$", out, re.M), out


def test_topic_hz_measures_the_camera_rate(sim):
    out = tool("topic", "hz", f"{sim}/{contract.camera_topic('camera_xz')}", "--duration", "4")
    rates = [float(x) for x in re.findall(r"average rate: ([\d.]+)", out)]
    assert rates and 12.0 < rates[-1] < 28.0, out  # 20 Hz, on a loaded machine too


def test_an_unknown_topic_is_one_line_and_exit_2():
    r = subprocess.run(CLI + ["topic", "echo", "/no/such/topic", "--timeout", "1"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "no publisher of /no/such/topic" in r.stderr and "Traceback" not in r.stderr


def test_topic_info_counts_what_the_graph_api_counts(sim, ros):
    """A topic seen first by its subscriber (the sim's gripper_shift) still counts the publisher that came with it:
    info waits until the endpoints stop changing, as ros2 topic info's discovery does."""
    from helpers import spin_until
    from kuka_cell_msgs.msg import GripperShift
    from rclpy.node import Node

    context, executor = ros
    node = Node("shifter", context=context)
    executor.add_node(node)
    topic = f"{sim}/{contract.GRIPPER_SHIFT}"
    node.create_publisher(GripperShift, topic, contract.RELIABLE)
    assert spin_until(executor, lambda: node.count_subscribers(topic) >= 1, 30.0)
    for _ in range(4):
        info = tool("topic", "info", topic, "--spin-time", "5")  # a loaded machine discovers slowly
        want = (node.count_publishers(topic), node.count_subscribers(topic))
        got = tuple(int(x) for x in re.findall(r"(?:Publisher|Subscription) count: (\d+)", info))
        assert got == want, (info, want)


def test_topic_echo_field_prints_one_field_as_ros2_does(sim):
    out = tool("topic", "echo", f"{sim}/{contract.CELL_STATE}", "--once", "--field", "header.stamp", "--timeout", "30")
    assert re.fullmatch(r"sec: \d+\nnanosec: \d+\n---\n", out), out
    r = subprocess.run(CLI + ["topic", "echo", f"{sim}/{contract.CELL_STATE}", "--once", "--field", "header.nope",
                              "--timeout", "30"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "has no field 'header.nope'" in r.stderr and "Traceback" not in r.stderr, r.stderr
