"""A lean spin loop for the lockstep hot path: subscriptions are taken and called straight from one
wait set; everything else (services, clients, timers, QoS events) goes to an ordinary executor.

rclpy's ``SingleThreadedExecutor.spin_once`` walks every entity of its nodes in Python, builds a
new wait set, a timeout timer and a task on each call: about 0.3 ms, paid once or more per lockstep
step by every node in the loop. It is kept where it earns its place: ``bench/spin_speed.py`` runs each
node's lockstep loop spun both ways, paired. perception_node (three messages a step) and agent_node (two)
gain 10% or more over repeated runs, and spin here by default (their ``spin`` parameter); sim_node, whose
step is mostly PyBullet, gains a few percent and uses ``rclpy.spin``. :class:`SubscriptionWaiter` serves
the graph training clients (rl_agent.ros.graph_env), whose gain ``bench/sim_speed.py`` measures.

:class:`FastSpinner` waits on all of a node's entities at once (so a service request, a timer or a QoS
event wakes it as before), takes every ready subscription's messages itself and calls their
callbacks in order, and hands anything else to ``executor.spin_once(timeout_sec=0)``. So
callbacks, their order per subscription, and the node's services behave as under ``rclpy.spin``;
only the cost of a message changes. This is what ``rclpy.wait_for_message`` does for one
subscription, with rclpy's own wait-set binding. A node with a guard condition of its own, a
multi-threaded callback group or a reentrant one is spun by the plain executor instead.
:class:`SubscriptionWaiter` waits on chosen subscriptions only (a client's own hot loop).
"""
from __future__ import annotations

import time

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.waitable import NumberOfEntities


def take_ready(subs, ready) -> None:
    """Take every queued message of each subscription in ``subs`` whose handle is in ``ready`` (a wait
    set's ready subscriptions) and call its callback, in ``subs`` order, as the executor would."""
    for s in subs:
        if s.handle.pointer in ready:
            with_info = s._callback_type is not s.CallbackType.MessageOnly
            while (taken := s.handle.take_message(s.msg_type, s.raw)) is not None:
                s.callback(*taken) if with_info else s.callback(taken[0])


def wait_polling(fill, ready, timeout_sec: float | None, busy_wait: float):
    """Wait on the wait set that ``fill()`` returns filled: first poll it (timeout 0) for up to ``busy_wait``
    seconds until ``ready(ws)``, then sleep in it for the rest of ``timeout_sec`` (None: forever).
    Returns the wait set, waited."""
    if busy_wait > 0:
        end = time.perf_counter() + (busy_wait if timeout_sec is None else min(busy_wait, timeout_sec))
        while True:
            ws = fill()
            ws.wait(0)
            if ready(ws):
                return ws
            if time.perf_counter() >= end:
                break
        timeout_sec = None if timeout_sec is None else max(0.0, timeout_sec - busy_wait)
    ws = fill()
    ws.wait(-1 if timeout_sec is None else int(timeout_sec * 1e9))
    return ws


class SubscriptionWaiter:
    """Waits on some subscriptions alone (and rclpy's SIGINT guard condition) and runs their callbacks.

    For a client that spins its own hot loop (rl_agent.ros.graph_env waits for a step's messages) while
    its node's services and clients stay with an executor: a message either path takes reaches the
    same callback."""

    def __init__(self, context, subscriptions, busy_wait: float = 0.0):
        """``busy_wait``: as :class:`FastSpinner`'s, poll that many seconds before sleeping."""

        if not busy_wait >= 0:
            raise ValueError(f"busy_wait must be >= 0 seconds, got {busy_wait!r}")
        self.busy_wait = float(busy_wait)
        self.subs = list(subscriptions)
        self._sigint = SignalHandlerGuardCondition(context=context)
        self._ws = _rclpy.WaitSet(len(self.subs), 1, 0, 0, 0, 0, context.handle)

    def _fill(self):
        ws = self._ws
        ws.clear_entities()
        for s in self.subs:
            ws.add_subscription(s.handle)
        ws.add_guard_condition(self._sigint.handle)
        return ws

    def wait(self, timeout_sec: float) -> None:
        """Wait up to ``timeout_sec`` for a message, then take what is ready."""
        ws = wait_polling(self._fill, lambda w: w.get_ready_entities("subscription")
                          or w.get_ready_entities("guard_condition"), timeout_sec, self.busy_wait)
        take_ready(self.subs, ws.get_ready_entities("subscription"))

    def close(self) -> None:
        self._sigint.destroy()


class FastSpinner:
    """Spins ``node`` (alone) on ``executor`` with subscriptions on the fast path."""

    def __init__(self, node, executor=None, busy_wait: float = 0.0):
        """``busy_wait`` > 0: poll the wait set (timeout 0) for up to that many seconds before sleeping in it.
        A lockstep node's next message comes within a millisecond or two of its last publish; polling keeps
        its core awake for it, where a VM's idle vCPU wakes slowly. It costs that much CPU per wait."""

        self.node = node
        self.executor = executor or SingleThreadedExecutor(context=node.context)
        if node not in self.executor.get_nodes():
            self.executor.add_node(node)
        self._rclpy = _rclpy
        self._sigint = SignalHandlerGuardCondition(context=node.context)
        self._ws = None
        self._shape = None
        if not busy_wait >= 0:
            raise ValueError(f"busy_wait must be >= 0 seconds, got {busy_wait!r}")
        self.busy_wait = float(busy_wait)

    def _wait_set(self):
        """The wait set, rebuilt when the node's entities change (a new subscription, say)."""
        n = self.node
        shape = (tuple(n.subscriptions), tuple(n.timers), tuple(n.clients), tuple(n.services), tuple(n.waitables))
        if shape != self._shape:

            subs, timers, clients, services, waitables = shape
            count = NumberOfEntities(len(subs), 1, len(timers), len(clients), len(services))
            for w in waitables:
                count += w.get_num_entities()
            self._ws = self._rclpy.WaitSet(count.num_subscriptions, count.num_guard_conditions, count.num_timers,
                                           count.num_clients, count.num_services, count.num_events,
                                           self.node.context.handle)
            self._shape = shape
        return self._ws, shape

    def _fill(self, ws, shape):
        subs, timers, clients, services, waitables = shape
        ws.clear_entities()
        for s in subs:
            ws.add_subscription(s.handle)
        ws.add_guard_condition(self._sigint.handle)
        for t in timers:
            ws.add_timer(t.handle)
        for c in clients:
            ws.add_client(c.handle)
        for s in services:
            ws.add_service(s.handle)
        for w in waitables:
            w.add_to_wait_set(ws)
        return ws

    def spin_once(self, timeout_sec: float | None) -> None:
        ws, shape = self._wait_set()
        subs, waitables = shape[0], shape[4]

        def ready(w) -> bool:
            return bool(w.get_ready_entities("subscription") or w.get_ready_entities("timer")
                        or w.get_ready_entities("client") or w.get_ready_entities("service")
                        or w.get_ready_entities("guard_condition") or any(x.is_ready(w) for x in waitables))

        ws = wait_polling(lambda: self._fill(ws, shape), ready, timeout_sec, self.busy_wait)
        take_ready(subs, ws.get_ready_entities("subscription"))
        other = (ws.get_ready_entities("timer") or ws.get_ready_entities("client")
                 or ws.get_ready_entities("service") or any(w.is_ready(ws) for w in waitables))
        if other:
            self.executor.spin_once(timeout_sec=0)

    def spin(self) -> None:
        """Until the context shuts down (a KeyboardInterrupt from SIGINT propagates, as from rclpy.spin)."""
        ctx = self.node.context
        while ctx.ok():
            self.spin_once(1.0)

    def close(self) -> None:
        self._sigint.destroy()


def can_fast_spin(node) -> bool:
    """True when every entity is in a mutually exclusive callback group and the node has no guard
    condition of its own (the fast path calls subscriptions directly, one at a time)."""

    groups = {e.callback_group for e in (*node.subscriptions, *node.timers, *node.clients, *node.services,
                                         *node.waitables)}
    return not list(node.guards) and all(isinstance(g, MutuallyExclusiveCallbackGroup) for g in groups)
