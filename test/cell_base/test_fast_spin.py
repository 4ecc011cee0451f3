"""cell_base.ros.fast_spin: the lean loop gives a node what rclpy.spin gives it (subscriptions in order,
message info, services, timers, QoS events, entities added later), and the lockstep graph uses it."""
from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.node import Node
from std_msgs.msg import Int32
from std_srvs.srv import Trigger

from cell_base.ros import contract
from cell_base.ros.fast_spin import FastSpinner, can_fast_spin


def _spin_both(spinner, executor, predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "deadline passed"
        spinner.spin_once(0.01)
        executor.spin_once(timeout_sec=0.01)


@pytest.mark.parametrize("busy_wait", [0.0, 0.002])
def test_subscriptions_services_timers_and_events_all_run(ros, busy_wait):
    context, executor = ros
    served = Node("served", context=context)
    got, infos, ticks, matched = [], [], [], []
    served.create_subscription(Int32, "numbers", got.append, 100)
    served.create_subscription(Int32, "numbers", lambda m, info: infos.append(info), 100)  # with MessageInfo
    served.create_service(Trigger, "trigger", lambda req, res: (setattr(res, "success", True), res)[1])
    served.create_timer(0.05, lambda: ticks.append(1))
    spinner = FastSpinner(served, busy_wait=busy_wait)  # its own executor: served is spun by the spinner alone
    try:
        assert can_fast_spin(served)
        client = Node("client", context=context)
        executor.add_node(client)
        from rclpy.event_handler import PublisherEventCallbacks

        pub = client.create_publisher(Int32, "numbers", contract.profile(reliable=True, latched=False, depth=100),
                                      event_callbacks=PublisherEventCallbacks(matched=matched.append))
        _spin_both(spinner, executor, lambda: pub.get_subscription_count() == 2 and matched)
        for i in range(50):
            pub.publish(Int32(data=i))
        _spin_both(spinner, executor, lambda: len(got) == 50 and len(infos) == 50)
        assert [m.data for m in got] == list(range(50))  # every message, in order
        assert all("source_timestamp" in info for info in infos)
        cli = client.create_client(Trigger, "trigger")
        _spin_both(spinner, executor, cli.service_is_ready)
        future = cli.call_async(Trigger.Request())
        _spin_both(spinner, executor, future.done)
        assert future.result().success
        _spin_both(spinner, executor, lambda: len(ticks) >= 3)
        late = []
        served.create_subscription(Int32, "later", late.append, 10)  # the wait set is rebuilt
        pub2 = client.create_publisher(Int32, "later", 10)
        _spin_both(spinner, executor, lambda: pub2.get_subscription_count() == 1)
        pub2.publish(Int32(data=7))
        _spin_both(spinner, executor, lambda: late)
        assert late[0].data == 7
    finally:
        spinner.close()
        spinner.executor.shutdown()
        served.destroy_node()


def test_busy_wait_polls_then_sleeps_out_the_rest_of_the_timeout(ros):
    context, _ = ros
    node = Node("idle", context=context)
    node.create_subscription(Int32, "nothing", lambda m: None, 10)
    with pytest.raises(ValueError, match="busy_wait"):
        FastSpinner(node, busy_wait=float("nan"))
    spinner = FastSpinner(node, busy_wait=0.05)
    try:
        t0, c0 = time.monotonic(), time.process_time()
        spinner.spin_once(0.3)  # nothing arrives: 0.05 s of polling, then asleep for the rest
        wall, cpu = time.monotonic() - t0, time.process_time() - c0
        assert 0.29 <= wall < 2.0, wall
        assert cpu < 0.25, cpu  # it did not poll for the whole timeout
    finally:
        spinner.close()
        node.destroy_node()


def test_spin_returns_when_the_context_shuts_down():
    import threading

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("n", context=context)
    spinner = FastSpinner(node)
    t = threading.Thread(target=spinner.spin)
    t.start()
    t.join(timeout=0.2)
    assert t.is_alive()  # spinning, in its wait set (nothing to take)
    rclpy.shutdown(context=context)  # wakes the wait set (rclpy's shutdown guard) or the 1 s timeout
    t.join(timeout=5)
    assert not t.is_alive()
    spinner.close()
    node.destroy_node()


def test_a_reentrant_node_is_not_fast_spun(ros):
    from rclpy.callback_groups import ReentrantCallbackGroup

    context, _ = ros
    node = Node("re", context=context)
    assert can_fast_spin(node)
    node.create_subscription(Int32, "x", lambda m: None, 1, callback_group=ReentrantCallbackGroup())
    assert not can_fast_spin(node)
    node.destroy_node()


def test_the_rclpy_internals_it_leans_on_are_there(ros):
    """fast_spin uses rclpy internals that no public API offers (a raw take from one wait set of the node's own
    subscriptions). An rclpy release that renames or reshapes them fails here, by name, instead of a node that
    hangs or spins on rclpy.spin without saying why (the ``spin`` parameter chooses rclpy's executor meanwhile)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.signals import SignalHandlerGuardCondition
    from rclpy.subscription import Subscription
    from rclpy.waitable import NumberOfEntities

    methods = ("clear_entities", "add_subscription", "add_guard_condition", "add_timer", "add_client",
               "add_service", "wait", "get_ready_entities")
    assert [m for m in methods if not hasattr(_rclpy.WaitSet, m)] == []
    assert NumberOfEntities(1, 1, 0, 0, 0).num_subscriptions == 1
    assert Subscription.CallbackType.MessageOnly is not Subscription.CallbackType.WithMessageInfo
    context, _ = ros
    node = Node("internals", context=context)
    try:
        sub = node.create_subscription(Int32, "internals_probe", lambda m: None, contract.RELIABLE)
        assert sub._callback_type is Subscription.CallbackType.MessageOnly
        assert isinstance(sub.handle.pointer, int) and callable(sub.handle.take_message)
        assert sub.handle.take_message(Int32, False) is None  # nothing queued: a take returns None, not raises
        guard = SignalHandlerGuardCondition(context=context)
        guard.destroy()
    finally:
        node.destroy_node()
