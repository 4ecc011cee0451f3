"""bag-repair: make a bag whose recorder crashed or was killed (no metadata.yaml) readable again.

Reads the MCAP file record by record up to its last complete record (everything the
recorder had flushed), writes a complete bag (index, summary, metadata.yaml) with the
same topics, types, definitions, QoS and timestamps, and keeps the damaged file beside
it as ``<name>.mcap.orig``. Nothing is overwritten: a bag that already has metadata is
left alone. Prints how many messages were recovered per topic.
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from .common import BagError, fail, typestore


def qos_from_yaml(text: str) -> list[Qos]:
    """The offered_qos_profiles string of a rosbag2 MCAP channel -> rosbags Qos list."""
    out = []
    for d in yaml.safe_load(text or "[]") or []:
        def t(key, d=d):
            v = d.get(key) or {}
            return QosTime(int(v.get("sec", 0)), int(v.get("nsec", 0)))

        def enum(cls, key, default, d=d):
            return cls.__members__.get(str(d.get(key, default)).upper(), cls[default.upper()])

        out.append(Qos(enum(QosHistory, "history", "unknown"), int(d.get("depth", 0)),
                       enum(QosReliability, "reliability", "reliable"), enum(QosDurability, "durability", "volatile"),
                       t("deadline"), t("lifespan"), enum(QosLiveliness, "liveliness", "automatic"),
                       t("liveliness_lease_duration"), bool(d.get("avoid_ros_namespace_conventions", False))))
    return out


def recover(mcap_path: Path):
    """(schemas, channels, messages) read from the start of an MCAP file up to its last complete record."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, messages, error = {}, {}, [], None
    with mcap_path.open("rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message):
                    messages.append((rec.channel_id, rec.log_time, bytes(rec.data)))
        except Exception as exc:  # a torn last record (McapError, EOFError, struct.error...) ends the file
            error = exc
    return schemas, channels, messages, error


def repair(bag: str) -> dict:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg

    path = Path(bag)
    if not path.is_dir():
        raise BagError(f"{path} is not a bag folder")
    if (path / "metadata.yaml").exists():
        raise BagError(f"{path} has metadata.yaml already; nothing to repair")
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"{path} has no .mcap file (only MCAP bags can be repaired)")
    if len(files) > 1:
        raise BagError(f"{path} has several .mcap files: {[f.name for f in files]}")
    schemas, channels, messages, error = recover(files[0])
    if not channels:
        raise BagError(f"{files[0]} holds no complete channel record: nothing to recover")
    store = typestore()
    work = path.parent / f".{path.name}.repairing"
    if work.exists():
        shutil.rmtree(work)
    tmp = work / path.name  # the writer names its file and metadata after the folder
    writer = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns, counts = {}, {}
    for cid, ch in sorted(channels.items()):
        schema = schemas.get(ch.schema_id)
        msgtype = schema.name if schema else ""
        if msgtype not in store.fielddefs and schema is not None:
            store.register(get_types_from_msg(schema.data.decode(), msgtype))
        conns[cid] = writer.add_connection(ch.topic, msgtype, typestore=store, serialization_format=ch.message_encoding,
                                           offered_qos_profiles=qos_from_yaml(ch.metadata.get("offered_qos_profiles", "")))
        counts[ch.topic] = 0
    for cid, stamp, data in sorted(messages, key=lambda m: m[1]):
        if cid in conns:
            writer.write(conns[cid], stamp, data)
            counts[channels[cid].topic] += 1
    writer.close()
    original = files[0].with_name(files[0].name + ".orig")
    files[0].rename(original)
    for item in tmp.iterdir():
        item.rename(path / item.name)
    shutil.rmtree(work)
    return {"bag": str(path), "messages": counts, "total": sum(counts.values()), "original": str(original),
            "stopped_at": repr(error) if error else "end of file"}


def main(args=None, prog="kuka-cell bag-repair") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("bag", help="bag folder without metadata.yaml")
    opts = p.parse_args(args)
    try:
        rep = repair(opts.bag)
    except BagError as exc:
        return fail(prog, exc)
    print(f"bag-repair: {rep['bag']}: recovered {rep['total']} messages (reading stopped at: {rep['stopped_at']}); "
          f"the damaged file is kept as {rep['original']}")
    for topic, n in sorted(rep["messages"].items()):
        print(f"  {topic}: {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
