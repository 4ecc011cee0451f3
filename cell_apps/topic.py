"""``kuka-cell topic list|info|echo|hz`` and ``kuka-cell node list``: the everyday part of ``ros2 topic`` and
``ros2 node`` on rclpy, for installs without the ``ros2`` command line (the PyPI wheels have none).

Flags are ros2's where it has them (``-t``/``--show-types``, ``-v``/``--verbose``, ``--once``, ``--no-arr``,
``--window``). A topic's reader matches what its publishers offer (a best-effort camera, a latched state), so echo
and hz see what a node of the graph would. ``--ros-args`` (a domain, a namespace) work as for any node.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from cell_apps.bag.common import BagError, import_type
from cell_base.ros import contract
from cell_base.ros.node import ros_init, split_ros_args

DISCOVERY_S = 2.0
"""How long list, info and node list listen for the graph before they answer (DDS discovery takes a moment)."""
NAMES_S = 5.0
"""How much longer info and node list wait, at most, for the names of the nodes whose endpoints they found."""
INFO_S = 10.0
"""How long info waits, at most, for the topic it is asked about to be discovered (it answers once it is: a
loaded machine discovers slowly, and an unknown topic is an error, not an empty answer)."""
QUIET_S = 1.0
"""info: how long a topic's endpoint counts must stay the same before it answers (a participant that another
discovered first can take a while longer on a loaded machine)."""
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
"""rclpy's node name of an endpoint whose node's name has not reached this participant yet."""


def parser(prog: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="verb", required=True)
    ls = sub.add_parser("list", help="the topics of the graph")
    ls.add_argument("-t", "--show-types", action="store_true", help="each topic's message type too")
    info = sub.add_parser("info", help="a topic's type and its publishers and subscribers")
    info.add_argument("topic")
    info.add_argument("-v", "--verbose", action="store_true", help="each endpoint's node and QoS too")
    echo = sub.add_parser("echo", help="print a topic's messages")
    echo.add_argument("topic")
    echo.add_argument("--once", action="store_true", help="print one message, then exit")
    echo.add_argument("--no-arr", action="store_true", help="print the length of arrays, not their values")
    echo.add_argument("--field", default="", help="print only this field of each message (dots for nested ones: "
                      "header.stamp.sec), as ros2 topic echo --field")
    echo.add_argument("--timeout", type=float, default=0.0, help="give up after this many seconds (0: never)")
    hz = sub.add_parser("hz", help="a topic's publishing rate")
    hz.add_argument("topic")
    hz.add_argument("-w", "--window", type=int, default=10000, help="messages the statistics are taken over")
    hz.add_argument("--duration", type=float, default=0.0, help="report for this many seconds, then exit (0: never)")
    for verb in (ls, info, echo, hz):
        verb.add_argument("--spin-time", type=float, default=DISCOVERY_S, help="seconds to discover the graph first")
    return p


class Graph:
    """A node of its own that looks at the graph: discovery, topic types, the QoS publishers offer."""

    def __init__(self, name: str = "kuka_cell_topic"):
        self.node = Node(name, start_parameter_services=False)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def spin(self, seconds: float, until=lambda: False) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            self.executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))

    def topics(self) -> dict[str, str]:
        return {name: types[0] for name, types in self.node.get_topic_names_and_types() if types}

    def resolve(self, topic: str) -> str:
        return self.node.resolve_topic_name(topic)

    def reader_qos(self, topic: str, depth: int = 10):
        """A profile that matches every publisher of ``topic``: best effort if any offers it, transient-local if
        all do (a latched topic's last message then arrives too)."""
        offered = [i.qos_profile for i in self.node.get_publishers_info_by_topic(topic)]
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = bool(offered) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        return contract.profile(reliable=reliable, latched=latched, depth=depth)

    def subscribe(self, topic: str, callback, raw: bool = False):
        """Subscribe ``topic`` with its publishers' type and QoS; BagError when nobody publishes it."""
        name = self.resolve(topic)
        types = self.topics()
        if name not in types:
            raise BagError(f"no publisher of {name} in the graph (kuka-cell topic list shows what there is)")
        return self.node.create_subscription(import_type(types[name]), name, callback, self.reader_qos(name), raw=raw)

    def endpoints(self, topic: str) -> tuple[list, list]:
        """(publishers, subscriptions) of ``topic``, each an rclpy TopicEndpointInfo."""
        return self.node.get_publishers_info_by_topic(topic), self.node.get_subscriptions_info_by_topic(topic)

    def await_node_names(self, topics, seconds: float = NAMES_S) -> None:
        """A node's name reaches the graph a little after its endpoints (later still on a loaded machine): spin,
        at most ``seconds``, until every endpoint of ``topics`` has its node's name."""
        def named() -> bool:
            return all(i.node_name != UNKNOWN_NODE for t in topics for e in self.endpoints(t) for i in e)
        self.spin(seconds, until=named)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def as_text(value, indent: str = "", no_arr: bool = False) -> str:
    """A message as ros2 topic echo writes it: ``field: value`` lines, nested messages indented."""
    if hasattr(value, "get_fields_and_field_types"):
        lines = []
        for field in value.get_fields_and_field_types():
            v = getattr(value, field)
            if hasattr(v, "get_fields_and_field_types"):
                lines.append(f"{indent}{field}:\n" + as_text(v, indent + "  ", no_arr))
            else:
                lines.append(f"{indent}{field}: {scalar_text(v, no_arr)}")
        return "\n".join(lines)
    return f"{indent}{scalar_text(value, no_arr)}"


def scalar_text(v, no_arr: bool) -> str:
    if isinstance(v, (bytes, bytearray, list, tuple, np.ndarray)) or type(v).__name__ == "array":
        n = len(v)
        if no_arr or n > 32:
            return f"'<sequence of {n} values>'"
        return "[" + ", ".join(scalar_text(x, no_arr) for x in v) + "]"
    if hasattr(v, "get_fields_and_field_types"):
        return "{" + as_text(v, "", no_arr).replace("\n", ", ") + "}"
    return repr(v) if isinstance(v, str) else str(v)


def do_list(g: Graph, o) -> int:
    for name, typ in sorted(g.topics().items()):
        print(f"{name} [{typ}]" if o.show_types else name)
    return 0


def settle(g: Graph, name: str, seconds: float = NAMES_S, quiet: float = QUIET_S) -> None:
    """Spin until the counts of ``name``'s publishers and subscriptions have not changed for ``quiet`` s (at most
    ``seconds``): a topic is seen as soon as one endpoint is, its other endpoints may come a moment later."""
    end, last, since = time.monotonic() + seconds, None, time.monotonic()
    while time.monotonic() < end:
        counts = tuple(map(len, g.endpoints(name)))
        if counts != last:
            last, since = counts, time.monotonic()
        elif time.monotonic() - since >= quiet:
            return
        g.spin(0.05)


def do_info(g: Graph, o) -> int:
    name = g.resolve(o.topic)
    typ = g.topics().get(name)
    if typ is None:
        raise BagError(f"unknown topic {name}")
    settle(g, name)
    g.await_node_names([name])
    pubs, subs = g.endpoints(name)
    print(f"Type: {typ}\n\nPublisher count: {len(pubs)}")
    for i in pubs if o.verbose else ():
        print(f"  {i.node_namespace.rstrip('/')}/{i.node_name}: {qos_text(i.qos_profile)}")
    print(f"\nSubscription count: {len(subs)}")
    for i in subs if o.verbose else ():
        print(f"  {i.node_namespace.rstrip('/')}/{i.node_name}: {qos_text(i.qos_profile)}")
    return 0


def qos_text(q) -> str:
    rel = "reliable" if q.reliability == ReliabilityPolicy.RELIABLE else "best effort"
    dur = "transient-local" if q.durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
    return f"{rel}, {dur}, depth {q.depth}"


def field_of(msg, path: str):
    """The field ``path`` (``a.b.c``) of a message; BagError naming the first part it lacks."""
    value = msg
    for part in path.split(".") if path else ():
        if not hasattr(value, "get_fields_and_field_types") or part not in value.get_fields_and_field_types():
            raise BagError(f"{type(msg).__name__} has no field {path!r} (its fields: "
                           f"{', '.join(msg.get_fields_and_field_types())})")
        value = getattr(value, part)
    return value


def do_echo(g: Graph, o) -> int:
    got = []

    def show(m) -> None:
        print(as_text(field_of(m, o.field), no_arr=o.no_arr) + "\n---", flush=True)
        got.append(1)

    g.subscribe(o.topic, show)
    end = time.monotonic() + o.timeout if o.timeout > 0 else math.inf
    while not (o.once and got) and time.monotonic() < end:
        g.executor.spin_once(timeout_sec=0.05)
    if not got and o.timeout > 0:
        raise BagError(f"no message on {g.resolve(o.topic)} within {o.timeout:g} s")
    return 0


def rate_line(stamps: list[float]) -> str:
    """ros2 topic hz's report over the arrival times ``stamps`` (seconds)."""
    gaps = np.diff(stamps)
    return (f"average rate: {1.0 / float(np.mean(gaps)):.3f}\n\tmin: {gaps.min():.3f}s max: {gaps.max():.3f}s "
            f"std dev: {statistics.pstdev(gaps.tolist()):.5f}s window: {len(stamps)}")


def do_hz(g: Graph, o) -> int:
    stamps: list[float] = []
    g.subscribe(o.topic, lambda data: stamps.append(time.monotonic()), raw=True)
    end = time.monotonic() + o.duration if o.duration > 0 else math.inf
    next_report = time.monotonic() + 1.0
    while time.monotonic() < end:
        g.executor.spin_once(timeout_sec=0.05)
        del stamps[:-o.window]
        if time.monotonic() >= next_report:
            next_report += 1.0
            print(rate_line(stamps) if len(stamps) > 1 else "no new messages", flush=True)
    return 0


def wait_for_publisher(g: Graph, o) -> None:
    """Echo and hz wait for their topic to appear, as ros2 topic does: up to ``--timeout`` / ``--duration`` when
    given, else until Ctrl-C (saying so once ``--spin-time`` has passed)."""
    limit = o.timeout if o.verb == "echo" else o.duration
    name, start, said = g.resolve(o.topic), time.monotonic(), False
    while name not in g.topics():
        waited = time.monotonic() - start
        if limit > 0 and waited >= limit:
            return  # the verb says there is no publisher
        if not said and waited >= o.spin_time:
            print(f"waiting for a publisher of {name} ...", file=sys.stderr, flush=True)
            said = True
        g.spin(0.1)


VERBS = {"list": do_list, "info": do_info, "echo": do_echo, "hz": do_hz}


def main(args=None, prog="kuka-cell topic") -> int:
    own, ros = split_ros_args(sys.argv[1:] if args is None else list(args))
    o = parser(prog).parse_args(own)
    ros_init(args=[prog] + ros)
    g = None
    try:
        g = Graph()
        if o.verb in ("echo", "hz"):
            wait_for_publisher(g, o)
        else:
            g.spin(o.spin_time)  # discovery, as ros2 topic does without its daemon
            if o.verb == "info":  # a loaded machine discovers slowly: wait on for the topic asked about
                g.spin(INFO_S, until=lambda: g.resolve(o.topic) in g.topics())
        return VERBS[o.verb](g, o)
    except BagError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    finally:
        if g is not None:
            g.close()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
