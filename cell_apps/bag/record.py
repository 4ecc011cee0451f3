"""bag_record: record topics to a rosbag2 bag (metadata version 9, MCAP by default, sqlite3 on request).

Messages are stored as the serialized bytes received (raw subscriptions, no decode or
re-encode), with each topic's offered QoS and full message definition, so other tools
(ros2 bag, rosbags, mcap) read our custom types without our code. Topics are found in
the graph as their publishers appear; each is subscribed with a QoS compatible with every
publisher (reliable only when all are; transient-local only when all are, so latched goal
images are kept). SIGINT/SIGTERM close the bag with complete metadata, after writing what the readers
already hold (every message a reliable writer saw acknowledged; a second signal closes at once). With MCAP, the
pending chunk is written and flushed every ``flush_interval`` seconds, so after a crash
or ``kill -9`` the file stays readable up to the last flush: ``kuka-cell bag-repair BAG``
rebuilds its index and metadata. Never overwrites: an existing output path is an error.

Files are named as ros2 bag names them (``BAG/BAG_0.mcap``, ...): with ``max_bag_size`` or
``max_bag_duration`` the recording moves on to a new file when the current one holds that
much message data or spans that long, and ``metadata.yaml`` lists every file (see split.py).
Latched (transient-local) messages are stored once, in the file that was open when they
arrived, as with ros2 bag.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from cell_apps.bag.common import CONTRACT_TOPICS, BagError, import_type, run_tool, to_bag_qos, typestore
from cell_apps.bag.split import SplitError, SplitWriter
from cell_base.params import ParamSpec, help_text
from cell_base.ros import contract
from cell_base.ros.node import declare, split_ros_args

SPECS = [
    ParamSpec("output", "", "bag folder to create (required; must not exist)"),
    ParamSpec("storage", "mcap", "storage plugin", choices=("mcap", "sqlite3")),
    ParamSpec("topics", "", "comma-separated topic names (relative names resolve in the node's namespace); "
              "empty: the interface contract"),
    ParamSpec("all_topics", False, "record every topic in the graph (overrides topics)"),
    ParamSpec("flush_interval", 1.0, "MCAP: write and flush the pending chunk this often (s); bounds crash loss",
              min=0.05, max=3600.0),
    ParamSpec("max_bag_size", 0, "start a new file when the current one holds this many bytes of message data "
              "(0: one file)", min=0, max=2**62),
    ParamSpec("max_bag_duration", 0.0, "start a new file when the current one spans this many seconds "
              "(0: one file)", min=0.0, max=1e9),
    ParamSpec("duration", 0.0, "stop after this many seconds (0: until SIGINT/SIGTERM)", min=0.0, max=1e9),
    ParamSpec("max_messages", 0, "stop after this many messages in all (0: no limit)", min=0, max=2**62),
    ParamSpec("discovery_period", 0.2, "look for new topics in the graph this often (s)", min=0.01, max=60.0),
]


SEQUENCE_UNSUPPORTED = 2**64 - 1
"""What an RMW that does not number its samples gives as ``publication_sequence_number``."""


class _Losses:
    """One topic's lost messages: what the middleware reports (``message_lost`` events) and the gaps in the
    publishers' sequence numbers between the messages the recorder received.

    A latched writer of depth 1 that publishes while this recorder is being matched replaces its sample before
    the recorder gets it: the middleware counts that as lost, though the recording only starts at the next one.
    So the bag is said to lack what both agree on: the smaller of the two counts (a number that decreases is a
    new publisher, not a gap; where the RMW does not number samples, the middleware's count stands)."""

    def __init__(self):
        self.reported = 0
        self.gaps = 0
        self.numbered = True
        self._last: int | None = None

    def received(self, seq: int | None) -> None:
        if seq is None or seq == SEQUENCE_UNSUPPORTED:
            self.numbered = False
            return
        if self._last is not None and seq > self._last + 1:
            self.gaps += seq - self._last - 1
        self._last = seq

    @property
    def missing(self) -> int:
        return min(self.reported, self.gaps) if self.numbered else self.reported

    @property
    def before_first(self) -> int:
        return self.reported - self.missing


class Recorder:
    """A node that subscribes raw to topics and writes what it receives to a rosbags Writer."""

    def __init__(self, node, output: str, storage: str = "mcap", topics: list[str] | None = None,
                 all_topics: bool = False, flush_interval: float = 1.0, discovery_period: float = 0.2,
                 max_bag_size: int = 0, max_bag_duration: float = 0.0,
                 declared: dict[str, tuple[str, object]] | None = None):
        """``declared``: topic -> (message type, the QoS its publishers offer), subscribed at once instead of when
        discovery finds a publisher. A reader that exists before its writer is matched by the writer when the
        writer is created; one created on discovery is matched when the writer's process has taken in its
        announcement, which under load can come after the first messages (a volatile topic then loses them:
        seen, a demo bag without an episode's first commands)."""
        self.node = node
        self.path = Path(output)
        if not output:
            raise BagError("no output bag given (-o PATH)")
        if self.path.exists():
            raise BagError(f"{self.path} exists already; not overwriting (choose a new path)")
        self.all_topics = all_topics
        wanted = list(topics or CONTRACT_TOPICS)
        self.wanted = {node.resolve_topic_name(t) for t in wanted}
        typestore()  # fails early, before creating anything, if our message definitions are missing
        try:
            self.writer = SplitWriter(self.path, storage, max_bag_size, int(round(max_bag_duration * 1e9)))
        except SplitError as exc:
            raise BagError(str(exc)) from None
        self.connections = {}  # topic -> rosbags Connection
        self.counts: dict[str, int] = {}
        self._losses: dict[str, _Losses] = {}
        self.bytes = 0
        self.t0 = time.monotonic()
        self.closed = False
        self._subs = []
        for topic, (msgtype, qos) in (declared or {}).items():
            self._subscribe(node.resolve_topic_name(topic), msgtype, [qos])
        self.discover()
        node.create_timer(discovery_period, self.discover)
        if storage == "mcap":
            node.create_timer(flush_interval, self.flush)

    @property
    def lost(self) -> dict[str, int]:
        """Per topic, the messages the bag lacks (see _Losses)."""
        return {t: v.missing for t, v in self._losses.items()}

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def discover(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.connections or not (self.all_topics or topic in self.wanted):
                continue
            if "/_action/" in topic:  # action internals: record the action's own topics instead
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if infos:
                self._subscribe(topic, types[0], [i.qos_profile for i in infos])

    def all_matched(self) -> bool:
        """Whether there is a subscription and every one counts a publisher (matched on the reader's side)."""
        return bool(self._subs) and all(sub.get_publisher_count() > 0 for sub in self._subs)

    @property
    def subscriptions(self) -> int:
        """How many topics are subscribed (declared ones at once, the others on discovery)."""
        return len(self._subs)

    def _subscribe(self, topic: str, msgtype: str, offered: list) -> None:
        """Record ``topic`` with a subscription that takes what every one of the ``offered`` QoS profiles sends."""

        try:
            cls = import_type(msgtype)
        except BagError as exc:
            self.node.get_logger().warning(f"not recording {topic}: {exc}")
            self.connections[topic] = None
            return
        reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
        latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
        # reliable: KEEP_ALL, so a burst back-pressures the writer instead of being overwritten in our
        # history (a KEEP_LAST reader acknowledges and then drops, and no event reports it)
        qos = contract.profile(reliable, latched, depth=max(1000, max(q.depth for q in offered)), keep_all=reliable)
        conn = self.writer.add_connection(topic, msgtype, offered_qos_profiles=[to_bag_qos(offered[0])])
        self.connections[topic] = conn
        self.counts[topic] = 0
        losses = self._losses[topic] = _Losses()

        def on_lost(event):
            losses.reported += event.total_count_change

        def on_data(data, info, topic=topic, conn=conn):
            if self.closed:
                return
            self.writer.write(conn, time.time_ns(), data)
            self.counts[topic] += 1
            self.bytes += len(data)
            losses.received(info.get("publication_sequence_number"))

        events = SubscriptionEventCallbacks(message_lost=on_lost)
        try:
            sub = self.node.create_subscription(cls, topic, on_data, qos, raw=True, event_callbacks=events)
        except UnsupportedEventTypeError:  # an RMW without the message-lost event: record without loss counts
            sub = self.node.create_subscription(cls, topic, on_data, qos, raw=True)
        self._subs.append(sub)
        self.node.get_logger().info(f"recording {topic} [{msgtype}] ({'reliable' if reliable else 'best effort'}"
                                    f"{', transient-local' if latched else ''})")

    def flush(self) -> None:
        """MCAP: write the pending chunk and flush the file, so a crash loses at most one interval."""
        if not self.closed:
            self.writer.flush()

    def close(self) -> dict:
        if not self.closed:
            self.closed = True
            self.writer.close()
        return self.report()

    def report(self) -> dict:
        return {"path": str(self.path), "messages": dict(self.counts), "lost": dict(self.lost),
                "replaced_before_first": {t: v.before_first for t, v in self._losses.items() if v.before_first},
                "bytes": self.bytes, "duration_s": time.monotonic() - self.t0, "total": self.total,
                "files": self.writer.files if self.closed else None}


def print_report(rep: dict, out=sys.stdout) -> None:
    files = rep.get("files") or []
    print(f"bag_record: wrote {rep['path']}: {rep['total']} messages, {rep['bytes'] / 1e6:.2f} MB of message data "
          f"in {rep['duration_s']:.1f} s, {len(files)} file{'s' if len(files) != 1 else ''} ({', '.join(files)})",
          file=out)
    for topic, n in sorted(rep["messages"].items()):
        lost = rep["lost"].get(topic, 0)
        early = rep.get("replaced_before_first", {}).get(topic, 0)
        print(f"  {topic}: {n}" + (f" (lost {lost})" if lost else "") +
              (f" (joined a running stream: {early} reported lost before the first arrived; none missing since)"
               if early else ""), file=out)
    if not any(rep["lost"].values()):
        print("  no messages lost", file=out)


def parser(prog: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0], epilog=help_text(SPECS),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", help="bag folder to create")
    p.add_argument("-s", "--storage", choices=("mcap", "sqlite3"), help="storage format (default mcap)")
    p.add_argument("-a", "--all", action="store_true", help="record every topic")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--max-messages", type=int, help="stop after this many messages")
    p.add_argument("--flush-interval", type=float, help="seconds between flushes to disk (MCAP; what a crash keeps)")
    p.add_argument("-b", "--max-bag-size", type=int, help="split: bytes of message data per file")
    p.add_argument("-d", "--max-bag-duration", type=float, help="split: seconds per file")
    p.add_argument("topics", nargs="*", help="topics to record (default: the interface contract)")
    return p


def parse(args, prog):
    p = parser(prog)
    argv = sys.argv[1:] if args is None else list(args)

    own, ros = split_ros_args(argv)
    return p.parse_args(own), ros


def drain(executor, recorder, stop: list, idle: float = 0.05, limit: float = 5.0) -> None:
    """Before the bag closes on a signal or at ``duration``: take and write what the readers already hold.

    A reliable writer counts a message as delivered once it is in our reader's history, not once we wrote
    it; a recorder that lags behind a burst holds many such messages, and closing at once dropped them (a
    SIGINT right after a publisher's ``wait_for_all_acked`` lost the last ones). Spins until nothing new has
    come for ``idle`` seconds, at most ``limit`` seconds; a further signal stops at once."""
    signals, end = len(stop), time.monotonic() + limit
    quiet_since, seen = time.monotonic(), recorder.total
    while len(stop) == signals and time.monotonic() < end and time.monotonic() - quiet_since < idle:
        executor.spin_once(timeout_sec=idle / 5)
        if recorder.total != seen:
            quiet_since, seen = time.monotonic(), recorder.total


def overrides_from(opts) -> list[Parameter]:
    """The command line's options as parameter overrides of the node (its parameters say the same things)."""
    names = ("output", "storage", "duration", "max_messages", "flush_interval", "max_bag_size", "max_bag_duration")
    overrides = [Parameter(n, value=getattr(opts, n)) for n in names if getattr(opts, n) is not None]
    if opts.topics:
        overrides.append(Parameter("topics", value=",".join(opts.topics)))
    if opts.all:
        overrides.append(Parameter("all_topics", value=True))
    return overrides


def checked_topics(node, text: str) -> list[str]:
    """The ``topics`` parameter as names; BagError naming one that is no valid topic name."""
    topics = [t.strip() for t in text.split(",") if t.strip()]
    for t in topics:
        try:
            node.resolve_topic_name(t)
        except Exception as exc:  # rclpy raises its C-level error type for an invalid name
            raise BagError(f"{t!r} is not a valid topic name: {str(exc).splitlines()[0][:200]}") from None
    return topics


def record(node, executor, stop: list) -> None:
    """Record what the node's parameters ask for until a signal, ``duration`` or ``max_messages``; the bag is
    closed (and its report printed) whatever happens."""
    p = declare(node, SPECS)
    topics = checked_topics(node, p["topics"])
    recorder = Recorder(node, p["output"], p["storage"], topics or None, p["all_topics"], p["flush_interval"],
                        p["discovery_period"], p["max_bag_size"], p["max_bag_duration"])
    executor.add_node(node)
    t_end = time.monotonic() + p["duration"] if p["duration"] > 0 else float("inf")

    def full() -> bool:
        return bool(p["max_messages"]) and recorder.total >= p["max_messages"]

    try:
        while not stop and time.monotonic() < t_end and not full():
            executor.spin_once(timeout_sec=0.05)
        if not full():
            drain(executor, recorder, stop)
    finally:
        print_report(recorder.close())


def main(args=None, prog="bag_record") -> int:
    opts, ros_args = parse(args, prog)
    return run_tool(prog, ros_args, "bag_record", overrides_from(opts), record)

if __name__ == "__main__":
    raise SystemExit(main())
