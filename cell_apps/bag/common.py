"""Shared by the bag tools: a rosbags typestore that knows our messages, type import, QoS mapping."""
from __future__ import annotations

import importlib
import signal
import sys
from functools import lru_cache
from pathlib import Path

import rclpy
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from cell_base.paths import PACKAGE_PARENT
from cell_base.ros import contract
from cell_base.ros.contract import TOPICS
from cell_base.ros.node import ros_init

# The interface contract (relative names, see docs/interfaces.md): recorded by default.
CONTRACT_TOPICS = tuple(TOPICS)


class BagError(Exception):
    """A bag tool cannot go on: the message says why and what to do."""


def msg_dirs() -> list[Path]:
    """Where the kuka_cell_msgs .msg files are: the ament index (a sourced ROS install), else this
    environment's share folder (the pip install has no AMENT_PREFIX_PATH), else this repository."""
    dirs = []
    try:
        dirs.append(Path(get_package_share_directory("kuka_cell_msgs")) / "msg")
    except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH not set
        pass
    dirs.append(Path(sys.prefix) / "share" / "kuka_cell_msgs" / "msg")
    dirs.append(PACKAGE_PARENT / "msg_defs" / "msg")
    return [d for d in dirs if d.is_dir()]


@lru_cache(maxsize=1)
def typestore():
    """ROS 2 Jazzy's standard types plus kuka_cell_msgs, for writing definitions and decoding."""

    store = get_typestore(Stores.ROS2_JAZZY)
    dirs = msg_dirs()
    if not dirs:
        raise BagError("kuka_cell_msgs .msg files not found; run scripts/setup.sh")
    types = {}
    for path in sorted(dirs[0].glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"kuka_cell_msgs/msg/{path.stem}"))
    store.register(types)
    return store


def import_type(name: str):
    """'pkg/msg/Type' -> the rclpy message class."""
    try:
        pkg, kind, cls = name.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)
    except (ValueError, ImportError, AttributeError):
        raise BagError(f"message type {name!r} is not available in this environment") from None


def to_bag_qos(profile) -> Qos:
    """rclpy QoSProfile -> rosbags Qos (stored as the connection's offered_qos_profiles)."""
    def dur(d):
        return QosTime(int(d.nanoseconds // 1_000_000_000), int(d.nanoseconds % 1_000_000_000))

    return Qos(QosHistory(int(profile.history)), int(profile.depth), QosReliability(int(profile.reliability)),
               QosDurability(int(profile.durability)), dur(profile.deadline), dur(profile.lifespan),
               QosLiveliness(int(profile.liveliness)), dur(profile.liveliness_lease_duration), False)


def to_rclpy_qos(qos: Qos | None, default_depth: int = 10):
    """rosbags Qos -> rclpy QoSProfile (reliability, durability, history/depth)."""

    if qos is None:
        return contract.profile(reliable=True, latched=False, depth=default_depth)
    depth = qos.depth if qos.history == QosHistory.KEEP_LAST and qos.depth > 0 else default_depth
    return contract.profile(reliable=qos.reliability != QosReliability.BEST_EFFORT,
                            latched=qos.durability == QosDurability.TRANSIENT_LOCAL, depth=depth)


def fail(prog: str, exc: Exception) -> int:
    print(f"{prog}: error: {exc}", file=sys.stderr)
    return 2


def run_tool(prog: str, ros_args: list[str], node_name: str, overrides: list, work) -> int:
    """The bag tools' main: rclpy with the tool's own signal handling (SIGINT and SIGTERM append to ``stop``, which
    ``work(node, executor, stop)`` polls, so a bag is always closed), one node with the command line's parameter
    ``overrides``, and any refusal as one line with exit 2."""
    stop = []
    ros_init(args=[prog] + ros_args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(True))
    executor = SingleThreadedExecutor()
    node = None
    try:
        node = Node(node_name, parameter_overrides=overrides)
        work(node, executor, stop)
        return 0
    except (BagError, ValueError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
        return fail(prog, exc)
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
