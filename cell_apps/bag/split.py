"""A rosbag2 bag written as one or more storage files, split by size or duration (no rclpy).

The layout is ros2 bag's: ``BAG/BAG_0.mcap``, ``BAG/BAG_1.mcap``, ... and one
``BAG/metadata.yaml`` that lists every file (``relative_file_paths`` and ``files``) with the
topics' summed message counts. Each file is a complete bag file on its own (MCAP with its
summary and index, or sqlite3 with its tables), written by a rosbags ``Writer``.

While a file is being written it lives in its own folder, ``BAG/BAG_k/BAG_k.mcap`` (the
rosbags Writer names a file after its folder). When it is closed (a split, or the end of
the recording) it moves up to ``BAG/BAG_k.mcap`` and ``metadata.yaml`` is rewritten
atomically, so at every moment ``metadata.yaml`` describes exactly the finished files.
After a crash, the unfinished file is the one left in a ``BAG/BAG_k/`` folder: ``bag-repair``
rebuilds it and adds it to the metadata.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError

from cell_apps.bag.common import BagError, typestore


class SplitError(Exception):
    """The bag cannot be created or written (message says why)."""


@dataclass
class _Topic:
    topic: str
    msgtype: str
    qos: list
    serialization_format: str


def storage_suffix(storage: str) -> str:
    return {"mcap": ".mcap", "sqlite3": ".db3"}[storage]


def file_name(bag: Path, index: int, storage: str) -> str:
    return f"{bag.name}_{index}{storage_suffix(storage)}"


def writing_folders(bag: Path) -> list[Path]:
    """The ``NAME_k/`` writing folders in ``bag``. NAME is the bag's name when it was recorded, which is not its
    folder's name any more once the bag is copied or renamed, so any ``*_<digits>`` folder counts."""
    return sorted(sub for sub in bag.glob("*_*") if sub.is_dir() and sub.name.rsplit("_", 1)[-1].isdigit())


def unfinished_files(bag: Path) -> list[Path]:
    """Storage files still inside their ``BAG_k/`` writing folder (the recorder did not close them)."""
    out = []
    for sub in writing_folders(bag):
        if not (sub / "metadata.yaml").exists():
            out.extend(sorted(p for p in sub.iterdir() if p.suffix in (".mcap", ".db3")))
    return out


def merge_metadata(parts: list[dict]) -> dict:
    """One ``rosbag2_bagfile_information`` from the per-file ones, in file order."""
    if not parts:
        raise ValueError("no files to describe")
    first = parts[0]
    starts = [p["starting_time"]["nanoseconds_since_epoch"] for p in parts if p["message_count"]]
    ends = [p["starting_time"]["nanoseconds_since_epoch"] + p["duration"]["nanoseconds"] for p in parts
            if p["message_count"]]
    start = min(starts) if starts else first["starting_time"]["nanoseconds_since_epoch"]
    topics: dict[tuple[str, str], dict] = {}
    for p in parts:
        for t in p["topics_with_message_count"]:
            key = (t["topic_metadata"]["name"], t["topic_metadata"]["type"])
            if key in topics:
                topics[key]["message_count"] += t["message_count"]
            else:
                topics[key] = {"topic_metadata": dict(t["topic_metadata"]), "message_count": t["message_count"]}
    return {
        "version": first["version"],
        "storage_identifier": first["storage_identifier"],
        "relative_file_paths": [f for p in parts for f in p["relative_file_paths"]],
        "duration": {"nanoseconds": (max(ends) - start) if ends else 0},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(p["message_count"] for p in parts),
        "topics_with_message_count": list(topics.values()),
        "compression_format": first.get("compression_format", ""),
        "compression_mode": first.get("compression_mode", ""),
        "files": [f for p in parts for f in p["files"]],
        "custom_data": None,
        "ros_distro": first.get("ros_distro", "rosbags"),
    }


def read_metadata(path: Path) -> dict:
    """The bag's rosbag2_bagfile_information, or BagError for a file that is not such YAML."""

    try:
        return yaml.safe_load(path.read_text())["rosbag2_bagfile_information"]
    except (UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f"{path} is not rosbag2 metadata ({type(exc).__name__}); the bag is damaged") from None


def write_metadata(bag: Path, parts: list[dict]) -> None:
    """Write ``BAG/metadata.yaml`` for ``parts`` atomically (a reader never sees half a file)."""
    tmp = bag / "metadata.yaml.tmp"
    tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": merge_metadata(parts)}, sort_keys=False))
    tmp.replace(bag / "metadata.yaml")


def finish_file(bag: Path, folder: Path) -> dict:
    """Move a closed rosbags bag in ``folder`` (one storage file + metadata.yaml) up into ``bag``."""
    meta = read_metadata(folder / "metadata.yaml")
    for name in meta["relative_file_paths"]:
        target = bag / name
        if target.exists():
            raise SplitError(f"{target} exists already; not overwriting")
        (folder / name).rename(target)
    shutil.rmtree(folder)
    return meta


ROSBAGS_FLUSH_TESTED = "0.11.9"


def rosbags_version() -> str:

    return version("rosbags")


def flush_internals_ok(storage) -> bool:
    """The private parts of rosbags' MCAP storage writer that SplitWriter.flush uses are all there."""
    return (callable(getattr(storage, "close_chunk", None)) and hasattr(getattr(storage, "chunk", None), "bio")
            and callable(getattr(getattr(storage, "bio", None), "flush", None)))


class SplitWriter:
    """Writes a new bag at ``path``; starts a new file when the current one holds ``max_bytes`` of
    message data or spans ``max_duration_ns`` of receive time (0: no limit)."""

    def __init__(self, path: str | Path, storage: str = "mcap", max_bytes: int = 0, max_duration_ns: int = 0):

        self.path = Path(path)
        if storage not in ("mcap", "sqlite3"):
            raise SplitError(f"unknown storage {storage!r} (mcap or sqlite3)")
        if max_bytes < 0 or max_duration_ns < 0:
            raise SplitError("split limits must be >= 0")
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise SplitError(f"{self.path} exists already; not overwriting (choose a new path)") from None
        except OSError as exc:
            raise SplitError(f"cannot create {self.path}: {exc}") from None
        self.storage = storage
        self.plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.max_bytes, self.max_duration_ns = max_bytes, max_duration_ns
        self.topics: list[_Topic] = []
        self.parts: list[dict] = []  # metadata of the finished files
        self.index = -1
        self.writer = None
        self.closed = False
        self._open_next()

    # -- files ----------------------------------------------------------------------------------
    def _open_next(self) -> None:

        self.index += 1
        self._folder = self.path / Path(file_name(self.path, self.index, self.storage)).stem
        self.writer = Writer(self._folder, version=9, storage_plugin=self.plugin)
        try:
            self.writer.open()
        except WriterError as exc:
            raise SplitError(str(exc)) from None
        store = typestore()
        self._conns = [self.writer.add_connection(t.topic, t.msgtype, typestore=store, offered_qos_profiles=t.qos,
                                                  serialization_format=t.serialization_format)
                       for t in self.topics]
        self._bytes = 0
        self._first_ns = None

    def _close_current(self) -> None:
        self.writer.close()
        self.writer = None
        self.parts.append(finish_file(self.path, self._folder))
        write_metadata(self.path, self.parts)

    def split(self) -> None:
        """Close the current file and start the next one."""
        self._close_current()
        self._open_next()

    @property
    def files(self) -> list[str]:
        return [f for p in self.parts for f in p["relative_file_paths"]]

    # -- writing --------------------------------------------------------------------------------
    def add_connection(self, topic: str, msgtype: str, offered_qos_profiles=(), serialization_format: str = "cdr") -> int:
        """Register a topic (in this and every later file); returns its handle for write()."""
        t = _Topic(topic, msgtype, list(offered_qos_profiles), serialization_format)
        self._conns.append(self.writer.add_connection(topic, msgtype, typestore=typestore(), offered_qos_profiles=t.qos,
                                                      serialization_format=serialization_format))
        self.topics.append(t)
        return len(self.topics) - 1

    def write(self, handle: int, timestamp_ns: int, data: bytes | memoryview) -> None:
        if self.closed:
            raise SplitError("the bag is closed")
        if self._first_ns is not None and (
                (self.max_bytes and self._bytes + len(data) > self.max_bytes) or
                (self.max_duration_ns and timestamp_ns - self._first_ns >= self.max_duration_ns)):
            self.split()
        if self._first_ns is None:
            self._first_ns = timestamp_ns
        self.writer.write(self._conns[handle], timestamp_ns, data)
        self._bytes += len(data)

    def flush(self) -> None:
        """MCAP: write the pending chunk and flush the file, so a crash loses at most what came since.

        rosbags has no public flush: this uses its MCAP writer's internals (``storage.close_chunk``,
        ``storage.chunk.bio``, ``storage.bio``) as they are in the pinned rosbags (ROSBAGS_FLUSH_TESTED;
        requirements.lock pins it). test_bag checks them and fails loudly when an upgrade changes them."""
        if self.writer is None or self.plugin.name != "MCAP":
            return  # nothing open, or sqlite3 (it commits per write)
        storage = getattr(self.writer, "storage", None)
        if not flush_internals_ok(storage):
            raise RuntimeError(f"rosbags {rosbags_version()} changed the MCAP writer internals flush() relies on "
                               f"(tested with {ROSBAGS_FLUSH_TESTED}); update cell_apps/bag/split.py")
        if storage.chunk.bio.tell():
            storage.close_chunk()
        storage.bio.flush()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._close_current()
