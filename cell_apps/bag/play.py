"""bag_play: publish a rosbag2 bag's messages on their topics, with their recorded QoS.

The serialized bytes are published exactly as recorded (no decode), so subscribers get
byte-identical messages with their original header stamps. Timing: the recorded
intervals scaled by ``rate`` (default), ``--fast`` (no waiting), or ``--lockstep``
(each message is published only after every subscriber of the previous one has
acknowledged it; reliable topics only, best-effort ones are paced by ``lockstep_gap``).
``--clock`` publishes rosgraph_msgs/Clock from the bag's time on ``clock``. Topics can be
selected, remapped (``--remap old:=new``) and looped.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException
from rclpy.expand_topic_name import expand_topic_name
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.errors import ReaderError
from rosgraph_msgs.msg import Clock

from cell_apps.bag.common import BagError, import_type, run_tool, to_rclpy_qos
from cell_apps.bag.split import unfinished_files
from cell_base.convert import to_time
from cell_base.params import ParamSpec, help_text
from cell_base.ros import contract
from cell_base.ros.node import declare, split_ros_args

SPECS = [
    ParamSpec("bag", "", "bag folder to play (required)"),
    ParamSpec("rate", 1.0, "playback speed factor of the recorded timing", min=1e-3, max=1e6),
    ParamSpec("timing", "recorded", "recorded: recorded intervals / rate; fast: no waiting; lockstep: wait until "
              "each message is acknowledged by every subscriber", choices=("recorded", "fast", "lockstep")),
    ParamSpec("clock", False, "publish clock from bag time"),
    ParamSpec("loop", False, "start again at the end"),
    ParamSpec("topics", "", "comma-separated topics to play (default: all)"),
    ParamSpec("remap", "", "comma-separated old:=new topic renames"),
    ParamSpec("wait_for_subscribers", 0.0, "wait up to this long (s) until every topic has a subscriber", min=0.0,
              max=3600.0),
    ParamSpec("lockstep_timeout", 5.0, "lockstep: give up waiting for acknowledgements after this long (s)",
              min=0.01, max=3600.0),
]


def open_bag(path: str):
    """An opened rosbags Reader over ``path``, or BagError saying what is wrong."""

    p = Path(path)
    if not path:
        raise BagError("no bag given")
    if not p.exists():
        raise BagError(f"{p} does not exist")
    if not (p / "metadata.yaml").exists():
        raise BagError(f"{p} has no metadata.yaml (a recorder that was killed?): run 'kuka-cell bag-repair {p}'")
    try:
        reader = Reader(p)
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError) as exc:
        raise BagError(f"{p} is not a readable rosbag2 bag: {' '.join(str(exc).split())[:200]}") from None
    unfinished = unfinished_files(p)
    if unfinished:
        print(f"note: {p} also has an unfinished file ({', '.join(f.name for f in unfinished)}), not read: it is still "
              f"being recorded, or its recorder was killed (then run 'kuka-cell bag-repair {p}')", file=sys.stderr)
    return reader


LOCKSTEP_GAP = 0.01
"""lockstep: seconds between a best-effort message and the next (measured: 2 ms lost about one 128x128 image in
three replays of a 12-image episode where two image pairs came back to back; 10 ms lost none in 10)."""


class Player:
    def __init__(self, node, bag: str, topics: list[str] | None = None, remap: dict[str, str] | None = None,
                 own_clock: bool = False):
        self.node = node
        self.reader = open_bag(bag)
        available = {c.topic for c in self.reader.connections}
        if topics:  # a relative name is the player's namespace's topic, as bag-record takes it
            topics = [node.resolve_topic_name(t) for t in topics]
            unknown = sorted(set(topics) - available)
            if unknown:
                self.reader.close()
                raise BagError(f"topics not in the bag: {unknown}; it has {sorted(available)}")
        self.connections = [c for c in self.reader.connections if not topics or c.topic in topics]
        remap = remap or {}
        if own_clock:  # --clock: one clock only; the recorded one would run beside ours
            clock_name = node.resolve_topic_name(contract.CLOCK)
            dropped = [c.topic for c in self.connections if remap.get(c.topic, c.topic) == clock_name]
            self.connections = [c for c in self.connections if remap.get(c.topic, c.topic) != clock_name]
            if dropped:
                node.get_logger().info(f"--clock: not playing the recorded {dropped[0]}; publishing the bag's time instead")
        self.pubs = {}
        for c in self.connections:
            qos = to_rclpy_qos(c.ext.offered_qos_profiles[0] if c.ext.offered_qos_profiles else None)
            self.pubs[c.id] = node.create_publisher(import_type(c.msgtype), remap.get(c.topic, c.topic), qos)
        self.published = 0

    def wait_for_subscribers(self, executor, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while any(p.get_subscription_count() == 0 for p in self.pubs.values()):
            if time.monotonic() > deadline:
                return False
            executor.spin_once(timeout_sec=0.02)
        return True

    def play(self, executor, timing="recorded", rate=1.0, clock_pub=None, stop=lambda: False,
             lockstep_timeout=5.0) -> int:


        t_bag0 = t_wall0 = None
        previous = None
        for conn, stamp, data in self.reader.messages(connections=self.connections):
            if stop():
                break
            if timing == "recorded":
                if t_bag0 is None:
                    t_bag0, t_wall0 = stamp, time.monotonic()
                due = t_wall0 + (stamp - t_bag0) * 1e-9 / rate
                while time.monotonic() < due and not stop():
                    executor.spin_once(timeout_sec=min(0.01, max(0.0, due - time.monotonic())))
            elif timing == "lockstep" and previous is not None:
                pub = self.pubs[previous]
                if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                    if not pub.wait_for_all_acked(Duration(seconds=lockstep_timeout)):
                        self.node.get_logger().warning(f"lockstep: {pub.topic_name} not acknowledged in time")
                else:  # best effort has no acknowledgements: give the reader lockstep_gap to take it
                    gap_end = time.monotonic() + LOCKSTEP_GAP
                    while time.monotonic() < gap_end:
                        executor.spin_once(timeout_sec=max(0.0, gap_end - time.monotonic()))
            if clock_pub is not None:
                clock_pub.publish(Clock(clock=to_time(stamp * 1e-9)))
            self.pubs[conn.id].publish(bytes(data))
            self.published += 1
            previous = conn.id
            executor.spin_once(timeout_sec=0)
        if timing == "lockstep" and previous is not None:
            self.pubs[previous].wait_for_all_acked(Duration(seconds=lockstep_timeout))
        return self.published

    def close(self):
        self.reader.close()


def parser(prog: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0], epilog=help_text(SPECS),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", nargs="?", help="bag folder")
    p.add_argument("-r", "--rate", type=float, help="play this many times as fast as recorded (default 1)")
    p.add_argument("--fast", action="store_true", help="publish as fast as possible")
    p.add_argument("--lockstep", action="store_true", help="wait until each message is acknowledged")
    p.add_argument("--clock", action="store_true", help="publish clock from bag time")
    p.add_argument("-l", "--loop", action="store_true", help="play again from the start until Ctrl-C")
    p.add_argument("--topics", nargs="+", help="play only these topics (default: all)")
    p.add_argument("--remap", action="extend", nargs="+", default=[], metavar="OLD:=NEW",
                   help="publish topic OLD as NEW (several allowed)")
    p.add_argument("--wait-for-subscribers", type=float, metavar="SECONDS",
                   help="wait up to this long for a subscriber of every topic before playing")
    return p


def parse(args, prog):
    p = parser(prog)
    argv = sys.argv[1:] if args is None else list(args)
    own, ros = split_ros_args(own_remaps(argv))
    return p.parse_args(own), ros


def own_remaps(argv: list[str]) -> list[str]:
    """``--remap OLD:=NEW ...`` as ``--remap=OLD:=NEW ...``: rclpy takes a bare ``a:=b`` word outside ``--ros-args``
    for a (deprecated) ROS remap of the node itself and removes it, which left ``--remap`` without its value."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] == "--ros-args":
            return out + argv[i:]
        if argv[i] == "--remap":
            j = i + 1
            while j < len(argv) and ":=" in argv[j] and not argv[j].startswith("-"):
                out.append(f"--remap={argv[j]}")
                j += 1
            if j > i + 1:
                i = j
                continue
        out.append(argv[i])
        i += 1
    return out


def overrides_from(opts) -> list[Parameter]:
    """The command line's options as parameter overrides of the node (its parameters say the same things)."""
    overrides = [Parameter(k, value=v) for k, v in (
        ("bag", opts.bag), ("rate", opts.rate), ("wait_for_subscribers", opts.wait_for_subscribers)) if v is not None]
    if opts.fast or opts.lockstep:
        overrides.append(Parameter("timing", value="fast" if opts.fast else "lockstep"))
    overrides += [Parameter(flag, value=True) for flag in ("clock", "loop") if getattr(opts, flag)]
    if opts.topics:
        overrides.append(Parameter("topics", value=",".join(opts.topics)))
    if opts.remap:
        overrides.append(Parameter("remap", value=",".join(opts.remap)))
    return overrides


def parse_remap(text: str) -> dict[str, str]:
    """``OLD:=NEW,OLD2:=NEW2`` -> {old: new}; BagError naming a malformed item."""
    remap = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        if ":=" not in item:
            raise BagError(f"remap {item!r} is not OLD:=NEW")
        old, new = (x.strip() for x in item.split(":=", 1))
        if not old or not new:
            raise BagError(f"remap {item!r} has an empty side; write OLD:=NEW with both topic names")
        for name in (old, new):
            why = topic_name_problem(name)
            if why:
                raise BagError(f"remap {item!r}: {name!r} is not a valid topic name ({why})")
        remap[old] = new
    return remap


def topic_name_problem(name: str) -> str | None:
    """Why ``name`` is not a valid ROS 2 topic name once expanded (rcl's rules), or None."""
    try:
        validate_full_topic_name(expand_topic_name(name, "bag_play", "/"))
    except (ValueError, InvalidTopicNameException) as exc:
        text = str(exc).splitlines()[0]
        text = text.split(" is invalid: ", 1)[-1].split(", at ", 1)[0]  # rcl's reason, without its source line
        return text.removeprefix("Invalid topic name: ").rstrip(":")
    return None


def play(node, executor, stop: list) -> None:
    """Play the bag the node's parameters name (again and again with ``loop``) until it ends or ``stop``."""
    p = declare(node, SPECS)
    topics = [t.strip() for t in p["topics"].split(",") if t.strip()]
    player = Player(node, p["bag"], topics or None, parse_remap(p["remap"]), own_clock=p["clock"])
    executor.add_node(node)
    clock_pub = node.create_publisher(Clock, contract.CLOCK, contract.RELIABLE) if p[contract.CLOCK] else None
    try:
        if p["wait_for_subscribers"] and not player.wait_for_subscribers(executor, p["wait_for_subscribers"]):
            node.get_logger().warning("not every topic has a subscriber; playing anyway")
        while True:
            player.play(executor, p["timing"], p["rate"], clock_pub, lambda: bool(stop), p["lockstep_timeout"])
            if not p["loop"] or stop:
                break  # with --loop: again from the start (each play() reads the bag anew)
        print(f"bag_play: published {player.published} messages from {p['bag']}")
    finally:
        player.close()


def main(args=None, prog="bag_play") -> int:
    opts, ros_args = parse(args, prog)
    return run_tool(prog, ros_args, "bag_play", overrides_from(opts), play)

if __name__ == "__main__":
    raise SystemExit(main())
