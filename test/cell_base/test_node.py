"""cell_base.ros.node's spin ends when the context shuts down the way rclpy's signal handling shuts it down:
from another thread, at the C++ level, after the executor has already been woken (a node without timers then
waited for ever, and a SIGINT at the wrong instant left sim_node running)."""
from __future__ import annotations

import threading

import pytest
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from cell_base.ros.node import spin


def _spin_in_thread(node) -> threading.Event:
    ended = threading.Event()

    def run():
        try:
            spin(node)
        except ExternalShutdownException:
            pass
        finally:
            ended.set()

    threading.Thread(target=run, daemon=True).start()
    return ended


@pytest.mark.parametrize("fast", [False, True], ids=["rclpy-spin", "fast-spin"])
def test_spin_ends_once_the_context_is_shut_down_behind_the_executors_back(fast):
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("quiet", context=context)  # no timer, no traffic: nothing but the shutdown can wake it
    node.fast_spin = fast
    try:
        ended = _spin_in_thread(node)
        assert not ended.wait(0.5), "spin returned before the shutdown"
        context.handle.shutdown()  # what rclpy's signal thread does: no Python on_shutdown callbacks run
        assert ended.wait(3.0), "spin still waiting 3 s after its context shut down"
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
