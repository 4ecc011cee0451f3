"""bag-repair: make a bag whose recorder crashed or was killed readable again.

The file the recorder was writing (``BAG/BAG_k/BAG_k.mcap``, see split.py; or a lone MCAP
file without metadata) is read record by record up to its last complete record
(everything the recorder had flushed) and rewritten as a complete file (index, summary)
with the same topics, types, definitions, QoS and timestamps, as ``BAG/BAG_k.mcap``; the
damaged file is kept beside it as ``BAG_k.mcap.orig``. ``metadata.yaml`` is then written
over every file, the finished splits included. A split the kill interrupted is completed
(a file already closed in its writing folder is moved up as it is; an emptied folder is
removed). Nothing is overwritten, and a bag whose metadata describes all its files is left
alone. Prints how many messages were recovered.
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import get_types_from_msg

from cell_apps.bag.common import BagError, fail, typestore
from cell_apps.bag.split import SplitError, finish_file, read_metadata, unfinished_files, write_metadata, writing_folders


def qos_from_yaml(text: str) -> list[Qos]:
    """The offered_qos_profiles string of a rosbag2 MCAP channel -> rosbags Qos list (rosbags' own parser)."""

    try:
        return parse_qos(text or "")
    except Exception as exc:  # rosbags raises its ReaderError for YAML it cannot read
        raise BagError(f"a channel's offered_qos_profiles is not readable: {exc}") from None


def recover(mcap_path: Path):
    """(schemas, channels, messages) read from the start of an MCAP file up to its last complete record."""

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


def _order(p: Path) -> tuple:
    """Sort key: the split index of NAME_k.mcap (files without one first, by name)."""
    stem = p.name.split(".")[0]
    tail = stem.rsplit("_", 1)[-1]
    return (int(tail) if tail.isdigit() else -1, p.name)


def rebuild(src: Path, name: str, work: Path) -> tuple[Path, dict, str]:
    """Rewrite the readable prefix of ``src`` as a complete bag in ``work/<stem of name>``;
    returns (its folder, messages per topic, where reading stopped)."""

    schemas, channels, messages, error = recover(src)
    if not channels:
        raise BagError(f"{src} holds no complete channel record: nothing to recover")
    store = typestore()
    folder = work / Path(name).stem  # the writer names its file and metadata after the folder
    writer = Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP)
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
    return folder, counts, repr(error) if error else "end of file"


def repair(bag: str) -> dict:
    """Rebuild every storage file of ``bag`` that its metadata does not describe (the file a killed
    recorder was writing, left in its ``BAG_k/`` folder, or a lone file with no metadata at all),
    keeping each damaged original as ``<file>.orig``, then rewrite metadata.yaml over all files."""
    path = Path(bag)
    if not path.is_dir():
        raise BagError(f"{path} is not a bag folder")
    meta_path = path / "metadata.yaml"
    parts = [read_metadata(meta_path)] if meta_path.exists() else []
    moved, cleaned = finish_splits(path, parts)
    todo = files_to_rebuild(path, parts, bool(moved or cleaned))
    work = path.parent / f".{path.name}.repairing"
    if work.exists():
        shutil.rmtree(work)
    try:
        done = [rebuild_one(path, src, work, parts, last=src == todo[-1]) for src in todo]
    finally:
        if work.exists():
            shutil.rmtree(work)
    counts: dict[str, int] = {}
    for _, got, _ in done:
        for topic, n in got.items():
            counts[topic] = counts.get(topic, 0) + n
    parts.sort(key=lambda p: _order(Path(p["relative_file_paths"][0])))
    write_metadata(path, parts)
    return {"bag": str(path), "messages": counts, "total": sum(counts.values()),
            "original": ", ".join(o for o, _, _ in done), "stopped_at": "; ".join(stop for _, _, stop in done),
            "files": [f for p in parts for f in p["relative_file_paths"]], "moved": moved, "cleaned": cleaned}


def files_to_rebuild(path: Path, parts: list[dict], finished_splits: bool) -> list[Path]:
    """The storage files of the bag that no metadata describes, in split order; BagError when there are none
    (and no split was finished either) or when the bag is not MCAP."""
    described = {f for p in parts for f in p["relative_file_paths"]}
    unfinished = unfinished_files(path)
    orphans = [f for f in path.glob("*.mcap") if f.name not in described]
    if any(f.suffix == ".db3" for f in unfinished) or (not parts and not orphans and list(path.glob("*.db3"))):
        raise BagError(f"{path}: only MCAP bags can be repaired (sqlite3 storage is not)")
    todo = sorted(orphans + unfinished, key=_order)
    if not todo and not finished_splits:
        if parts:
            raise BagError(f"{path} has metadata.yaml for all its files already; nothing to repair")
        raise BagError(f"{path} has no .mcap file (only MCAP bags can be repaired)")
    return todo


def rebuild_one(path: Path, src: Path, work: Path, parts: list[dict], last: bool) -> tuple[str, dict, str]:
    """Rebuild ``src`` in the bag folder (its original kept as ``<name>.orig``), its metadata appended to ``parts``;
    returns (the original's path, messages per topic, where the file stopped)."""
    name = src.name  # NAME_k.mcap, in the bag folder whether it was finished or not
    original = path / f"{name}.orig"
    if original.exists():
        raise BagError(f"{original} exists already; not overwriting")
    try:
        folder, got, stop = rebuild(src, name, work)
    except BagError:
        if src.parent == path or (not parts and last):
            raise
        # a split killed before its first flush holds nothing: keep it for inspection, describe the rest
        folder, got, stop = None, {}, "nothing flushed yet, dropped"
    src.rename(original)
    if src.parent != path:
        shutil.rmtree(src.parent)  # the unfinished file's writing folder
    if folder is not None:
        parts.append(finish_file(path, folder))
    return str(original), got, f"{name}: {stop}"


def finish_splits(path: Path, parts: list[dict]) -> tuple[list[str], list[str]]:
    """Complete a split that a kill interrupted (SplitWriter._close_current closes the file in its ``BAG_k/``
    writing folder, which writes the folder's metadata.yaml, moves the file up, removes the folder, then
    rewrites the bag's metadata.yaml; each step takes milliseconds, and a kill can fall between any two).
    A folder holding its closed file and readable metadata: the file is moved up and its metadata appended
    to ``parts``. A folder whose file was already moved up (only metadata.yaml, or empty): removed. A folder
    whose metadata.yaml is unreadable (killed while rosbags wrote it) loses that metadata.yaml, and its file
    is then rebuilt as an unfinished one. Returns (files moved up, folders removed)."""
    moved, cleaned = [], []
    for sub in sorted(writing_folders(path), key=_order):
        files = sorted(sub.glob("*.mcap"))
        if not files and (not any(sub.iterdir()) or (sub / "metadata.yaml").exists()):
            shutil.rmtree(sub)
            cleaned.append(sub.name)
        elif files and (sub / "metadata.yaml").exists():
            try:
                parts.append(finish_file(path, sub))
                moved.extend(f.name for f in files)
            except BagError:
                (sub / "metadata.yaml").unlink()
            except SplitError as exc:  # its file is in the bag folder already: leave both for a person to look at
                raise BagError(str(exc)) from None
    return moved, cleaned


def main(args=None, prog="kuka-cell bag-repair") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    p.add_argument("bag", help="bag folder whose recorder was killed")
    opts = p.parse_args(args)
    try:
        rep = repair(opts.bag)
    except BagError as exc:
        return fail(prog, exc)
    done = []
    if rep["moved"]:
        done.append(f"moved up {', '.join(rep['moved'])}, closed before the kill")
    if rep["cleaned"]:
        done.append(f"removed the emptied writing folder {', '.join(rep['cleaned'])}")
    if rep["original"]:
        done.append(f"recovered {rep['total']} messages (reading stopped at: {rep['stopped_at']}); "
                    f"the damaged file is kept as {rep['original']}")
    print(f"bag-repair: {rep['bag']}: {'; '.join(done)}; metadata.yaml now lists {', '.join(rep['files'])}")
    for topic, n in sorted(rep["messages"].items()):
        print(f"  {topic}: {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
