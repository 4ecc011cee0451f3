"""Record and replay: rosbag2 bags through real DDS, read back by rosbags and mcap without our types."""
from __future__ import annotations

import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import spin_until
from rclpy.serialization import deserialize_message, serialize_message

from cell_apps.bag.common import BagError, to_bag_qos
from cell_apps.bag.play import Player
from cell_apps.bag.record import Recorder
from cell_apps.bag.repair import repair
from cell_base import convert
from cell_base.ros import contract

RELIABLE = contract.profile(reliable=True, latched=False, depth=50)
LATCHED = contract.profile(reliable=True, latched=True, depth=1)
VENV_BIN = Path(sys.executable).parent


def contract_samples(k: int):
    """One message per contract topic, varied by k: (topic, message, QoS)."""
    from kuka_cell_msgs.msg import CellState, EpisodeEvent, Features, GripperShift, LatentState, Reward
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import CameraInfo, JointState

    stamp = convert.to_time(0.1 * k)
    img = np.full((128, 128, 3), k, np.uint8)
    state = CellState(step=k, episode_id=1, task="pick", status_reason=f"s{k}", reward=-0.5 * k)
    state.block_poses = [convert.pose([0.5, 0.0, 0.025 * i]) for i in range(3)]
    state.header.stamp = stamp
    return [
        ("joint_states", JointState(name=["J0"], position=[0.1 * k]), RELIABLE),
        ("clock", Clock(clock=stamp), RELIABLE),
        ("cell_state", state, RELIABLE),
        ("features", Features(step=k, space="sens", data=[float(k)] * 138), RELIABLE),
        ("episode_events", EpisodeEvent(episode_id=k, reason="r"), RELIABLE),
        ("gripper_shift", GripperShift(step=k, dx=0.01 * k), RELIABLE),
        (contract.camera_topic("camera_xz"), convert.image_msg(img, stamp, "camera_xz_optical"), RELIABLE),
        (contract.camera_topic("camera_yz"), convert.image_msg(img[:, ::-1].copy(), stamp, "camera_yz_optical"), RELIABLE),
        (contract.camera_info_topic("camera_xz"), CameraInfo(width=128, height=128), RELIABLE),
        ("latent", LatentState(step=k, mean=[0.5] * 256), RELIABLE),
        ("reward", Reward(step=k, reward=-1.0 * k), RELIABLE),
    ]


def record_samples(ros, path, n, storage="mcap", **recorder_options):
    from rclpy.node import Node

    context, executor = ros
    pub_node = Node("samples", context=context)
    rec_node = Node("bag_record", context=context)
    executor.add_node(pub_node)
    executor.add_node(rec_node)
    watch_node = Node("watch", context=context)
    executor.add_node(watch_node)
    samples = contract_samples(0)
    pubs = {t: pub_node.create_publisher(type(m), t, q) for t, m, q in samples}
    wire = {t: [] for t in pubs}  # what an independent raw subscriber receives over DDS
    for t, m, q in samples:
        watch_node.create_subscription(type(m), t, lambda d, t=t: wire[t].append(bytes(d)), q, raw=True)
    rec = Recorder(rec_node, str(path), storage, discovery_period=0.05, **recorder_options)
    assert spin_until(executor, lambda: all(p.get_subscription_count() > 1 for p in pubs.values()), 15.0), \
        sorted(rec.connections)
    sent = {t: [] for t in pubs}
    for k in range(1, n + 1):
        for topic, msg, _ in contract_samples(k):
            pubs[topic].publish(msg)
            sent[topic].append(msg)
        executor.spin_once(timeout_sec=0)
    assert spin_until(executor, lambda: rec.total == n * len(pubs) and sum(map(len, wire.values())) == rec.total,
                      15.0), str((dict(rec.counts), {t: len(w) for t, w in wire.items()}))
    report = rec.close()
    return sent, wire, report


def test_every_contract_type_recorded_exactly_and_byte_identical(ros, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    n = 5
    bag = tmp_path / "bag"
    sent, wire, report = record_samples(ros, bag, n)
    assert report["total"] == n * len(sent) and not any(report["lost"].values())
    # raw bytes, exactly as they came over the wire, and they decode to exactly what was sent
    got = {}
    with Reader(bag) as reader:
        assert reader.message_count == n * len(sent)
        for conn, _, raw in reader.messages():
            got.setdefault(conn.topic.lstrip("/"), []).append(bytes(raw))
    assert got == wire, str(({t: len(v) for t, v in got.items()}, {t: len(v) for t, v in wire.items()}))
    for topic, msgs in sent.items():
        assert [deserialize_message(raw, type(m)) for raw, m in zip(got[topic], msgs)] == msgs, topic
    # decoded by rosbags with only the standard Jazzy types: our definitions come from the bag
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        states = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                  if c.topic == "/cell_state"]
    assert [s.step for s in states] == list(range(1, n + 1)) and states[2].status_reason == "s3"
    assert len(states[0].block_poses) == 3
    # decoded by the mcap library's ROS 2 decoder, also from the stored definitions
    with open(bag / "bag_0.mcap", "rb") as f:
        decoded = {}
        for schema, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            decoded.setdefault(channel.topic, []).append((schema.name, msg))
    assert decoded["/latent"][0][0] == "kuka_cell_msgs/msg/LatentState" and len(decoded["/latent"][0][1].mean) == 256
    assert [m.step for _, m in decoded["/gripper_shift"]] == list(range(1, n + 1))
    meta = (bag / "metadata.yaml").read_text()
    assert "version: 9" in meta and "storage_identifier: mcap" in meta and "offered_qos_profiles" in meta


def test_sqlite3_storage_on_request(ros, tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / "sq"
    record_samples(ros, bag, 2, storage="sqlite3")
    assert (bag / "sq_0.db3").exists() and not (bag / "sq_0").exists()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        feats = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == "/features"]
    assert [f.step for f in feats] == [1, 2]


def test_lockstep_episode_recorded_and_replayed_is_identical(ros, tmp_path):
    """A live raw subscriber and a replay subscriber see the same bytes (and so the same stamps)."""
    from kuka_cell_msgs.msg import CellState, GripperShift
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image

    from kuka_sim.ros.sim_node import SimNode
    context, executor = ros
    # cell_state is latched (docs/interfaces.md): the recorder and the watch, both transient-local,
    # also get the step-1 state that the sim published before they subscribed; its images were not latched
    topics = {"cell_state": (CellState, LATCHED), contract.camera_topic("camera_xz"): (Image, contract.SENSOR),
              contract.camera_topic("camera_yz"): (Image, contract.SENSOR)}
    sim = SimNode(context=context, parameter_overrides=[Parameter("auto_reset", value=False),
                                                         Parameter("seed", value=11)])
    rec_node, watch = Node("bag_record", context=context), Node("watch", context=context)
    for node in (sim, rec_node, watch):
        executor.add_node(node)
    live = {t: [] for t in topics}
    subs = [watch.create_subscription(typ, t, live[t].append, qos, raw=True) for t, (typ, qos) in topics.items()]
    cmd = watch.create_publisher(GripperShift, contract.GRIPPER_SHIFT, RELIABLE)
    rec = Recorder(rec_node, str(tmp_path / "ep"), topics=list(topics), discovery_period=0.05)
    assert spin_until(executor, lambda: len(rec.connections) == 3 and cmd.get_subscription_count() > 0
                      and rec.counts.get("/cell_state", 0) == 1 and len(live["cell_state"]) == 1, 10.0), rec.counts
    # every recorder subscription matched (reader side), and every image publisher sees both readers
    assert spin_until(executor, lambda: rec.subscriptions == 3 and rec.all_matched()
                      and all(p.get_subscription_count() >= 2 for p in sim.publish.images.values()), 10.0)
    # readers that joined after step 1 was published get its images once the sim sees them (late subscribers)
    assert spin_until(executor, lambda: not sim.resending
                      and all(rec.counts.get(f"/{t}", 0) >= 1 and live[t] for t in topics if t != "cell_state"), 10.0)
    base = {t: rec.counts.get(f"/{t}", 0) for t in topics}
    for k in range(5):
        cmd.publish(GripperShift(step=0, dx=0.03, dz=-0.04))
        assert spin_until(executor, lambda k=k: rec.counts["/cell_state"] == k + 2
                          and all(rec.counts.get(f"/{t}", 0) == base[t] + k + 1 for t in topics if t != "cell_state"),
                          10.0), rec.counts
    assert spin_until(executor, lambda: len(live["cell_state"]) == 6 and
                      all(len(_unique(v)) == 6 for t, v in live.items() if t != "cell_state"), 10.0)  # the watch too
    rec.close()
    executor.remove_node(sim)
    sim.destroy_node()
    live_counts = {t: 6 if t == "cell_state" else base[t] + 5 for t in topics}  # what the recorder got
    assert {t: len(_unique(v)) for t, v in live.items()} == {"cell_state": 6, contract.camera_topic("camera_xz"): 6,
                                                             contract.camera_topic("camera_yz"): 6}
    for v in live.values():
        v.clear()
    player = Player(Node("bag_play", context=context), str(tmp_path / "ep"))
    executor.add_node(player.node)
    assert player.wait_for_subscribers(executor, 10.0)
    # both sides matched (a best-effort image sent before the reader has matched the player is lost)
    assert spin_until(executor, lambda: all(sub.get_publisher_count() > 0 for sub in subs), 10.0)
    player.play(executor, timing="lockstep")
    if not spin_until(executor, lambda: {t: len(v) for t, v in live.items()} == live_counts, 10.0):
        from rosbags.rosbag2 import Reader

        with Reader(tmp_path / "ep") as reader:
            order = [(conn.topic, t) for conn, t, raw in reader.messages()]
        raise AssertionError((order, {t: len(v) for t, v in live.items()}, live_counts))
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "ep") as reader:
        in_bag = {}
        for conn, _, raw in reader.messages():
            in_bag.setdefault(conn.topic.lstrip("/"), []).append(bytes(raw))
    assert {t: [bytes(m) for m in v] for t, v in live.items()} == in_bag
    player.close()


def _unique(messages) -> list:
    """Messages without repeats of the one before (a late subscriber's re-sent step-1 images)."""
    out = []
    for m in messages:
        if not out or bytes(out[-1]) != bytes(m):
            out.append(m)
    return out


def _recorder_process(bag, *extra):
    return subprocess.Popen([str(VENV_BIN / "kuka-cell"), "bag-record", "-o", str(bag), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _publish_numbered(ros, proc, seconds, rate_hz=100.0, kill_at=None, kill_when=None):
    """Publish gripper_shift with step = 1, 2, ... at rate_hz; returns the last step published.

    With ``kill_at`` (s), SIGKILL the recorder then, mid-stream, and return the last step published before it.
    With ``kill_when`` = (predicate, delay), SIGKILL it ``delay`` s after ``predicate()`` first holds."""
    from kuka_cell_msgs.msg import GripperShift
    from rclpy.node import Node

    context, executor = ros
    node = Node("numbered", context=context)
    executor.add_node(node)
    pub = node.create_publisher(GripperShift, contract.GRIPPER_SHIFT, RELIABLE)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0, 20.0), "recorder did not subscribe"
    from rclpy.duration import Duration

    _publish_numbered.pub = pub  # callers wait for the recorder's acknowledgements on it
    pub.publish(GripperShift(step=1))  # acknowledged only once the recorder's reader has matched too
    assert pub.wait_for_all_acked(Duration(seconds=20)), "the recorder never acknowledged a message"
    k, t0, killed_after = 1, time.monotonic(), None
    while time.monotonic() - t0 < seconds:
        if kill_when is not None and kill_at is None and kill_when[0]():
            kill_at = time.monotonic() - t0 + kill_when[1]
        if kill_at is not None and killed_after is None and time.monotonic() - t0 >= kill_at:
            proc.send_signal(signal.SIGKILL)
            killed_after = k
        if killed_after is not None and time.monotonic() - t0 >= kill_at + 0.3:
            break  # messages kept coming a while after the kill
        k += 1
        pub.publish(GripperShift(step=k))
        executor.spin_once(timeout_sec=1.0 / rate_hz)
    return k if killed_after is None else killed_after


def _all_acked(seconds: float = 20.0) -> bool:
    """Every message of the last _publish_numbered has been acknowledged by the recorder."""
    from rclpy.duration import Duration

    return _publish_numbered.pub.wait_for_all_acked(Duration(seconds=seconds))


def _steps_in(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        return [reader.deserialize(raw, c.msgtype).step for c, _, raw in reader.messages()]


def test_sigterm_mid_record_gives_a_complete_bag(ros, tmp_path):
    bag = tmp_path / "term"
    proc = _recorder_process(bag, "gripper_shift")
    last = _publish_numbered(ros, proc, 1.5)
    assert _all_acked()  # the recorder has every message before it is stopped
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert (bag / "metadata.yaml").exists()
    steps = _steps_in(bag)
    assert steps and steps == list(range(steps[0], last + 1)), (steps[:3], len(steps), last)  # nothing lost
    assert steps[0] <= 5  # recording ran from the start
    assert f"/gripper_shift: {len(steps)}" in out


def test_a_stop_writes_what_the_reader_already_acknowledged(ros, tmp_path):
    """Messages a reliable writer saw acknowledged but the recorder has not yet taken (it lags behind a burst)
    are written when a signal or the duration stops the recording (record.drain), not dropped at close."""
    from kuka_cell_msgs.msg import GripperShift
    from rclpy.duration import Duration

    from cell_apps.bag.record import drain
    executor = ros[1]
    pub_node, rec_node, pub, rec = _keep_all_burst(ros, tmp_path / "burst")
    n = 300
    for k in range(1, n + 1):  # nothing spins meanwhile: the recorder takes none of them yet
        pub.publish(GripperShift(step=k))
    assert pub.wait_for_all_acked(Duration(seconds=20))  # all in the recorder's reader, acknowledged
    assert rec.total == 0  # what a close at this point wrote before: nothing of the burst
    stop = [True]  # as the signal handler leaves it
    drain(executor, rec, stop)
    assert rec.total == n
    rec.close()
    assert _steps_in(tmp_path / "burst") == list(range(1, n + 1))
    # a further signal during the drain (here: after 10 messages reach a watcher) closes without the rest
    stop = [True]
    seen = []
    pub_node.create_subscription(GripperShift, contract.GRIPPER_SHIFT,
                                 lambda m: seen.append(m.step) or (len(seen) == 10 and stop.append(True)), 1000)
    rec2 = Recorder(rec_node, str(tmp_path / "again"), "mcap", ["gripper_shift"], discovery_period=0.05)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 2, 15.0)
    for k in range(1, n + 1):
        pub.publish(GripperShift(step=k))
    assert pub.wait_for_all_acked(Duration(seconds=20))
    drain(executor, rec2, stop)
    assert len(stop) == 2 and rec2.total < n
    rec2.close()


def test_kill_9_mid_record_loses_at_most_one_flush_interval(ros, tmp_path):
    bag = tmp_path / "killed"
    flush, rate = 0.25, 100.0
    proc = _recorder_process(bag, "--flush-interval", str(flush), "gripper_shift")
    last = _publish_numbered(ros, proc, 2.5, rate, kill_at=2.0)  # killed while messages keep coming
    proc.communicate(timeout=30)
    assert not (bag / "metadata.yaml").exists()
    from cell_apps.bag.play import open_bag
    with pytest.raises(BagError, match="bag-repair"):
        open_bag(str(bag))
    copied = tmp_path / "copied"  # a copy (or a renamed bag) keeps its writing folder's old name: killed_0/
    shutil.copytree(bag, copied)
    assert repair(str(copied))["total"] > 0 and not (copied / "killed_0").exists()
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "bag-repair", str(bag)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    steps = _steps_in(bag)
    assert steps and steps == list(range(steps[0], steps[-1] + 1)), "recovered messages must be gap-free"
    lost = last - steps[-1]
    print(f"kill -9: published {last}, recovered {len(steps)}, lost {lost} (flush interval {flush} s at {rate} Hz)")
    assert 0 <= lost <= rate * (flush + 0.5)  # one flush interval plus scheduling slack
    assert (bag / "killed_0.mcap.orig").exists() and not (bag / "killed_0").exists()
    assert _steps_in(copied) == steps  # the same recovery under another folder name


def test_clear_errors_for_existing_path_corrupt_bag_unknown_topic(ros, tmp_path):
    from rclpy.node import Node

    from cell_apps.bag.play import open_bag
    context, _ = ros
    node = Node("errors", context=context)
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="exists already"):
        Recorder(node, str(tmp_path / "exists"))
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9, garbage")
    with pytest.raises(BagError, match="not a readable rosbag2 bag"):
        open_bag(str(corrupt))
    with pytest.raises(BagError, match="does not exist"):
        open_bag(str(tmp_path / "missing"))
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "bag-play", str(corrupt)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "not a readable rosbag2 bag" in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr  # the YAML parser's message in one line
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "view", "--bag", str(corrupt), "--no-browser"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "not a readable rosbag2 bag" in out.stderr and "the view is at" not in out.stdout
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "bag-record", "-o", str(tmp_path / "exists")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "exists already" in out.stderr and "Traceback" not in out.stderr
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "bag-record", "-o", str(tmp_path / "new"), "--flush-interval",
                          "0"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "flush_interval" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "new").exists()
    node.destroy_node()


def test_unknown_topic_on_play_and_dataset_from_a_recorded_demo(ros, tmp_path):
    import threading

    bag = tmp_path / "demo"
    rec = _recorder_process(bag)
    demo = subprocess.Popen([str(VENV_BIN / "kuka-cell"), "demo-features", "--driver", "scripted", "--episodes", "2",
                             "--warmup", "8.0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    needed = {"/" + t for t in (contract.GRIPPER_SHIFT, contract.CELL_STATE,
                                *map(contract.camera_topic, contract.KUKA_CAMERAS))}
    found, log, recording = set(), [], threading.Event()

    def watch():  # the recorder logs "recording <topic>" once subscribed
        for line in rec.stderr:
            log.append(line)
            found.update(t for t in needed if f"recording {t} " in line)
            if found == needed:
                recording.set()

    threading.Thread(target=watch, daemon=True).start()
    assert recording.wait(30.0), "".join(log)  # subscribed during the demo's warm-up, before its first episode
    demo_out, _ = demo.communicate(timeout=120)
    assert demo.returncode == 0, demo_out
    rec.send_signal(signal.SIGINT)  # what it had not received yet is counted below as skipped commands
    rec.wait(timeout=30)
    assert rec.returncode == 0
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "bag-play", str(bag), "--topics", "/no_such_topic"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "topics not in the bag" in out.stderr
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "bag-play", str(bag), "--topics", contract.GRIPPER_SHIFT,
                          "--fast"], capture_output=True, text=True, timeout=60)  # relative, as bag-record takes it
    assert out.returncode == 0, out.stderr
    npz = tmp_path / "triples.npz"
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "dataset", "from-bag", str(bag), str(npz)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    data = np.load(npz)
    assert data["obs"].shape[1:] == (128, 128, 6) and data["obs"].dtype == np.uint8
    assert data["actions"].shape == (len(data["obs"]), 4) and data["next_obs"].shape == data["obs"].shape
    # best-effort camera streams may drop a frame under load: such commands are skipped and counted,
    # so triples + skipped must account for every command in the bag
    skipped = int(out.stdout.split("(")[-1].split()[0])
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        commands = sum(1 for c, _, _ in reader.messages() if c.topic == "/gripper_shift")
    assert len(data["obs"]) >= 1 and len(data["obs"]) + skipped == commands, (len(data["obs"]), skipped, commands)
    assert not np.array_equal(data["obs"][0], data["next_obs"][0])  # the arm moved between o_t and o_t+1
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "dataset", "from-bag", str(bag), str(npz)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "exists already" in out.stderr




def _keep_all_burst(ros, bag):
    """A KEEP_ALL reliable gripper_shift publisher (it keeps every message until the recorder's reader
    acknowledged it) and a Recorder of that topic at ``bag``, in-process and matched both ways."""
    from kuka_cell_msgs.msg import GripperShift
    from rclpy.node import Node

    context, executor = ros
    pub_node, rec_node = Node("burst", context=context), Node("bag_record", context=context)
    executor.add_node(pub_node)
    executor.add_node(rec_node)
    pub = pub_node.create_publisher(GripperShift, contract.GRIPPER_SHIFT,
                                    contract.profile(reliable=True, latched=False, keep_all=True))
    rec = Recorder(rec_node, str(bag), topics=["gripper_shift"], discovery_period=0.05)
    assert spin_until(executor, lambda: pub.get_subscription_count() > 0 and rec.all_matched(), 15.0)
    return pub_node, rec_node, pub, rec


def test_a_burst_on_a_reliable_topic_is_recorded_whole(ros, tmp_path):
    """2000 messages published with no spinning in between: a KEEP_LAST reader would overwrite most of them."""
    from kuka_cell_msgs.msg import GripperShift

    executor = ros[1]
    _, _, pub, rec = _keep_all_burst(ros, tmp_path / "burst")
    n = 2000
    for k in range(1, n + 1):
        pub.publish(GripperShift(step=k))
    assert spin_until(executor, lambda: rec.total == n, 30.0), rec.counts
    rec.close()
    assert _steps_in(tmp_path / "burst") == list(range(1, n + 1))


LATCHED_STREAM = """
import sys, time
import rclpy
from rclpy.node import Node
from kuka_cell_msgs.msg import CellState
from cell_base.ros import contract
rclpy.init()
node = Node("latched_stream")
pub = node.create_publisher(CellState, contract.CELL_STATE, contract.LATCHED)
t0, k = time.monotonic(), 0
while time.monotonic() - t0 < float(sys.argv[1]):
    k += 1
    pub.publish(CellState(step=k))
    time.sleep(0.002)
"""


def test_joining_a_running_latched_stream_is_no_loss_but_a_gap_is():
    """A depth-1 latched writer that publishes while a recorder is being matched replaces the sample the recorder
    was to get first: DDS reports it lost (seen as 'cell_state: (lost 1)' in most joins of a running loop), though
    the recording only starts at the next one. Only a gap in the publisher's sequence is lost from the bag."""
    from cell_apps.bag.record import SEQUENCE_UNSUPPORTED, _Losses
    joined = _Losses()
    joined.reported = 1
    for seq in (921, 922, 923):
        joined.received(seq)
    assert (joined.missing, joined.before_first) == (0, 1)
    gap = _Losses()
    for seq in (5, 6, 9, 10, 2, 3):  # 7 and 8 missing, then a new publisher (a restarted sim) from 2
        gap.received(seq)
    gap.reported = 2
    assert (gap.missing, gap.before_first) == (2, 0)
    unnumbered = _Losses()
    unnumbered.received(SEQUENCE_UNSUPPORTED)
    unnumbered.reported = 3
    assert unnumbered.missing == 3


def test_a_recorder_that_joins_a_running_latched_stream_reports_nothing_lost(ros, tmp_path):
    """Three recorders join, one after the other, a cell_state stream at some 400 Hz from another process: each
    records a gapless run of steps and reports none lost."""
    from rclpy.node import Node

    context, executor = ros
    stream = subprocess.Popen([sys.executable, "-c", LATCHED_STREAM, "60"])
    try:
        for i in range(3):
            node = Node(f"bag_record_{i}", context=context)
            executor.add_node(node)
            rec = Recorder(node, str(tmp_path / f"bag{i}"), topics=["cell_state"], discovery_period=0.05)
            assert spin_until(executor, lambda rec=rec: rec.counts.get("/cell_state", 0) >= 300, 30.0), rec.counts
            report = rec.close()
            executor.remove_node(node)
            node.destroy_node()
            assert report["lost"] == {"/cell_state": 0}, report
            steps = _steps_in(tmp_path / f"bag{i}")
            assert steps == list(range(steps[0], steps[0] + len(steps))), steps[:5]
    finally:
        stream.terminate()
        stream.wait(10)


def test_a_declared_topic_records_what_a_new_publisher_sends_at_once(ros, tmp_path):
    """A volatile command topic declared to the Recorder is subscribed before its publisher exists, so a writer
    created later matches it on creation and the messages it sends at once are recorded (the demo's bag of the
    agent's commands). The same topic left to discovery loses them: nobody reads it yet."""
    import rclpy
    from kuka_cell_msgs.msg import GripperShift
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from cell_base.ros.contract import RELIABLE
    context, executor = ros
    rec_node = Node("bag_record", context=context)
    executor.add_node(rec_node)
    declared = Recorder(rec_node, str(tmp_path / "declared"), topics=["gripper_shift"], discovery_period=0.05,
                        declared={"gripper_shift": ("kuka_cell_msgs/msg/GripperShift", RELIABLE)})
    other = rclpy.Context()  # the agent: another participant
    rclpy.init(context=other)
    try:
        agent = Node("agent", context=other)
        agent_ex = SingleThreadedExecutor(context=other)
        agent_ex.add_node(agent)
        assert spin_until(agent_ex, lambda: agent.count_subscribers(contract.GRIPPER_SHIFT) > 0, 10.0)
        pub = agent.create_publisher(GripperShift, contract.GRIPPER_SHIFT, RELIABLE)
        for k in range(1, 6):  # at once: no wait for a match
            pub.publish(GripperShift(step=k))
        assert spin_until(executor, lambda: declared.total == 5, 10.0), declared.counts
        late = Recorder(rec_node, str(tmp_path / "discovered"), topics=["gripper_shift2"], discovery_period=0.05)
        pub2 = agent.create_publisher(GripperShift, "gripper_shift2", RELIABLE)
        for k in range(1, 6):
            pub2.publish(GripperShift(step=k))
        topic = rec_node.resolve_topic_name("gripper_shift2")
        # subscribed on discovery, after the five went: a sixth, published once the reader is matched, is all it gets
        assert spin_until(executor, lambda: late.connections.get(topic) is not None and late.all_matched(), 10.0)
        assert spin_until(agent_ex, lambda: pub2.get_subscription_count() > 0, 10.0)
        pub2.publish(GripperShift(step=6))
        assert spin_until(executor, lambda: late.total >= 1, 10.0), late.counts
        assert late.total == 1, late.counts
        agent.destroy_node()
    finally:
        rclpy.try_shutdown(context=other)
    declared.close()
    late.close()
    assert _steps_in(tmp_path / "declared") == [1, 2, 3, 4, 5]


def _meta(bag):
    import yaml

    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def test_split_by_size_gives_complete_files_that_read_as_one_bag(ros, tmp_path):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    bag, limit = tmp_path / "sized", 120_000  # one round of samples is ~100 kB (two 49 kB images)
    sent, wire, report = record_samples(ros, bag, 6, max_bag_size=limit)
    meta = _meta(bag)
    files = meta["relative_file_paths"]
    assert len(files) >= 4 and files == [f"sized_{i}.mcap" for i in range(len(files))], files
    assert sorted(p.name for p in bag.iterdir()) == sorted(files + ["metadata.yaml"])  # no writing folders left
    assert report["files"] == files
    assert meta["message_count"] == report["total"] == sum(f["message_count"] for f in meta["files"])
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]} == \
        report["messages"]
    for entry in meta["files"]:  # each file is a complete MCAP on its own, within the size limit
        with open(bag / entry["path"], "rb") as f:
            reader = make_reader(f)
            assert reader.get_summary().statistics.message_count == entry["message_count"]
            data = sum(len(m.data) for _, _, m in reader.iter_messages())
        assert data <= limit or entry["message_count"] == 1, (entry, data)
    got = {}
    with Reader(bag) as reader:  # the files in order are the recording, byte for byte
        for conn, _, raw in reader.messages():
            got.setdefault(conn.topic.lstrip("/"), []).append(bytes(raw))
    assert got == wire


def test_split_by_duration_and_kill_9_after_a_split(ros, tmp_path):
    import yaml

    from cell_apps.bag.play import open_bag
    # closed normally: every file spans at most the limit, and together they hold every step
    bag = tmp_path / "timed"
    proc = _recorder_process(bag, "--max-bag-duration", "0.5", "gripper_shift")
    last = _publish_numbered(ros, proc, 1.8, 50.0)
    assert _all_acked()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    meta = _meta(bag)
    assert len(meta["files"]) >= 3, meta["relative_file_paths"]
    assert all(f["duration"]["nanoseconds"] < 0.5e9 for f in meta["files"])
    steps = _steps_in(bag)
    assert steps and steps == list(range(steps[0], last + 1)) and steps[0] <= 5
    assert "timed_0.mcap" in out and f"/gripper_shift: {len(steps)}" in out
    # killed after some splits: the finished files stay described; repair adds the one being written
    bag = tmp_path / "cut"
    proc = _recorder_process(bag, "--max-bag-duration", "2.0", "--flush-interval", "0.25", "gripper_shift")

    def third_file_flushed():  # two files closed and described, the third one on disk (flushed) in its folder
        from cell_apps.bag.split import unfinished_files
        try:
            return (bag / "metadata.yaml").exists() and len(_meta(bag)["relative_file_paths"]) >= 2 and any(
                f.stat().st_size > 0 for f in unfinished_files(bag))
        except FileNotFoundError:  # a file moved up as we looked: not yet
            return False

    # killed when the third file was first flushed (an event, not a time: a loaded machine splits late), about
    # 0.25 s into a 2 s file: mid-file, far from a split (the kills inside a split: the test after this one)
    last = _publish_numbered(ros, proc, 60.0, 50.0, kill_when=(third_file_flushed, 0.0))
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL, err
    finished = _meta(bag)["relative_file_paths"]
    assert len(finished) >= 2
    reader = open_bag(str(bag))  # readable as it is: the finished files
    reader.close()
    unfinished = [p for p in bag.iterdir() if p.is_dir()]
    assert len(unfinished) == 1
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "bag-repair", str(bag)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"][:len(finished)] == finished
    assert len(meta["relative_file_paths"]) == len(finished) + 1
    assert (bag / f"{unfinished[0].name}.mcap.orig").exists() and not unfinished[0].exists()
    steps = _steps_in(bag)
    assert steps == list(range(steps[0], steps[-1] + 1)), "recovered messages must be gap-free across files"
    assert 0 <= last - steps[-1] <= 50.0 * (0.25 + 0.5)
    again = subprocess.run([str(VENV_BIN / "kuka-cell"), "bag-repair", str(bag)], capture_output=True, text=True,
                           timeout=60)
    assert again.returncode == 2 and "nothing to repair" in again.stderr


def test_loop_plays_the_bag_again_in_order(ros, tmp_path):
    from kuka_cell_msgs.msg import GripperShift
    from rclpy.node import Node

    from cell_apps.bag.split import SplitWriter
    bag = tmp_path / "loop"
    writer = SplitWriter(bag)  # a five-message bag, 10 ms apart
    h = writer.add_connection("/gripper_shift", "kuka_cell_msgs/msg/GripperShift", [to_bag_qos(RELIABLE)])
    for k in range(1, 6):
        writer.write(h, 1_000_000_000 + k * 10_000_000, serialize_message(GripperShift(step=k)))
    writer.close()
    context, executor = ros
    node = Node("loop_watch", context=context)
    executor.add_node(node)
    got = []
    node.create_subscription(GripperShift, contract.GRIPPER_SHIFT, lambda m: got.append(m.step), RELIABLE)
    proc = subprocess.Popen([str(VENV_BIN / "kuka-cell"), "bag-play", str(bag), "--loop", "--wait-for-subscribers", "20"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:  # (our reader may match a moment after the player saw it: the first pass can be cut short)
        assert spin_until(executor, lambda: 1 in got and len(got) - got.index(1) >= 15, 30.0), got
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    start = got.index(1)
    assert got[start:start + 15] == [1, 2, 3, 4, 5] * 3 and set(got[:start]) <= {2, 3, 4, 5}
    assert int(out.split("published ")[1].split()[0]) >= 15


def test_repair_describes_a_file_closed_just_before_the_kill(tmp_path):
    """Killed between moving a finished file up and rewriting metadata.yaml: the file is complete but
    not listed, and its writing folder still holds its own metadata.yaml."""
    from kuka_cell_msgs.msg import GripperShift

    from cell_apps.bag.repair import repair
    from cell_apps.bag.split import SplitWriter, read_metadata, write_metadata
    bag = tmp_path / "late"
    writer = SplitWriter(bag, max_bytes=1)  # one message per file
    h = writer.add_connection("/gripper_shift", "kuka_cell_msgs/msg/GripperShift", [to_bag_qos(RELIABLE)])
    for k in range(1, 4):
        writer.write(h, 1_000_000_000 + k, serialize_message(GripperShift(step=k)))
    writer.close()
    full = read_metadata(bag / "metadata.yaml")
    assert full["relative_file_paths"] == ["late_0.mcap", "late_1.mcap", "late_2.mcap"]
    parts = [dict(full, relative_file_paths=[f["path"]], files=[f], message_count=f["message_count"],
                  topics_with_message_count=[dict(full["topics_with_message_count"][0], message_count=1)])
             for f in full["files"][:2]]
    write_metadata(bag, parts)  # as if killed before the third file was added
    (bag / "late_2").mkdir()
    (bag / "late_2" / "metadata.yaml").write_text("left behind")
    rep = repair(str(bag))
    assert rep["files"] == ["late_0.mcap", "late_1.mcap", "late_2.mcap"] and rep["total"] == 1
    assert not (bag / "late_2").exists() and (bag / "late_2.mcap.orig").exists()
    assert _steps_in(bag) == [1, 2, 3]


def test_repair_completes_a_split_killed_after_its_file_closed(tmp_path):
    """A split is a close in the writing folder, a move up, the folder's removal and the bag's metadata: a kill
    between the close and the move leaves a complete file beside its own metadata.yaml in BAG_k/ (seen in at
    least 4 of 8 runs of test_split_by_duration_and_kill_9_after_a_split at 0.5 s files on a loaded machine).
    Repair moves it up as it is (no rebuild, no .orig); an emptied writing folder is removed."""
    from kuka_cell_msgs.msg import GripperShift

    from cell_apps.bag.repair import repair
    from cell_apps.bag.split import SplitWriter
    bag = tmp_path / "closed"
    writer = SplitWriter(bag, max_bytes=1)  # one message per file: closed_0 and closed_1 finished, closed_2 open
    h = writer.add_connection("/gripper_shift", "kuka_cell_msgs/msg/GripperShift", [to_bag_qos(RELIABLE)])
    for k in range(1, 4):
        writer.write(h, 1_000_000_000 + k, serialize_message(GripperShift(step=k)))
    writer.writer.close()  # closed in closed_2/ with its metadata.yaml; killed before the move
    assert sorted(p.name for p in (bag / "closed_2").iterdir()) == ["closed_2.mcap", "metadata.yaml"]
    assert _meta(bag)["relative_file_paths"] == ["closed_0.mcap", "closed_1.mcap"]
    rep = repair(str(bag))
    assert rep["moved"] == ["closed_2.mcap"] and not rep["original"] and not rep["cleaned"]
    assert rep["files"] == ["closed_0.mcap", "closed_1.mcap", "closed_2.mcap"]
    assert sorted(p.name for p in bag.iterdir()) == ["closed_0.mcap", "closed_1.mcap", "closed_2.mcap", "metadata.yaml"]
    assert _steps_in(bag) == [1, 2, 3]
    (bag / "closed_3").mkdir()  # killed between a move and the folder's removal (its metadata.yaml already gone)
    rep = repair(str(bag))
    assert rep["cleaned"] == ["closed_3"] and not rep["moved"] and not (bag / "closed_3").exists()
    assert _steps_in(bag) == [1, 2, 3]
    with pytest.raises(BagError, match="nothing to repair"):
        repair(str(bag))


def test_repair_drops_a_split_killed_before_its_first_flush(tmp_path):
    """The file just opened by a split holds only its MCAP header: the finished files stay described."""
    from kuka_cell_msgs.msg import GripperShift

    from cell_apps.bag.repair import repair
    from cell_apps.bag.split import SplitWriter
    bag = tmp_path / "early"
    writer = SplitWriter(bag, max_bytes=1)
    h = writer.add_connection("/gripper_shift", "kuka_cell_msgs/msg/GripperShift", [to_bag_qos(RELIABLE)])
    for k in range(1, 3):
        writer.write(h, 1_000_000_000 + k, serialize_message(GripperShift(step=k)))
    writer.writer.storage.bio.flush()  # as a kill would leave it: early_1 has its header and nothing else
    rep = repair(str(bag))
    assert rep["files"] == ["early_0.mcap"] and "nothing flushed yet" in rep["stopped_at"]
    assert sorted(p.name for p in bag.iterdir()) == ["early_0.mcap", "early_1.mcap.orig", "metadata.yaml"]
    assert _steps_in(bag) == [1]


def test_play_with_clock_publishes_one_clock_only(ros, tmp_path):
    """--clock: the bag's time goes out on clock and the recorded clock topic is not played beside it."""
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    bag = tmp_path / "clk"
    record_samples(ros, bag, 4)
    context, executor = ros
    node = Node("bag_play_clock", context=context)
    watch = Node("clock_watch", context=context)
    got = []
    watch.create_subscription(Clock, contract.CLOCK, got.append, RELIABLE)
    executor.add_node(node)
    executor.add_node(watch)
    player = Player(node, str(bag), own_clock=True)
    assert "/clock" not in {c.topic for c in player.connections}
    clock_pub = node.create_publisher(Clock, contract.CLOCK, 10)
    assert spin_until(executor, lambda: clock_pub.get_subscription_count() > 0, 10.0)
    n = player.play(executor, timing="fast", clock_pub=clock_pub)
    assert spin_until(executor, lambda: len(got) == n, 10.0), (len(got), n)
    recorded = {round(0.1 * k, 6) for k in range(1, 5)}  # the Clock values the samples carried
    assert not {round(m.clock.sec + m.clock.nanosec * 1e-9, 6) for m in got} & recorded
    player.close()


def test_the_rosbags_internals_that_flush_uses_are_there(tmp_path):
    """SplitWriter.flush reaches into rosbags' MCAP writer: fail loudly, naming the versions, if they change."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from cell_apps.bag.split import ROSBAGS_FLUSH_TESTED, flush_internals_ok, rosbags_version
    w = Writer(tmp_path / "w", version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()
    try:
        assert flush_internals_ok(w.storage), (
            f"rosbags {rosbags_version()} changed the MCAP writer internals (tested with {ROSBAGS_FLUSH_TESTED})")
    finally:
        w.close()
    assert rosbags_version() == ROSBAGS_FLUSH_TESTED, "rosbags was upgraded: re-check SplitWriter.flush, then the pin"


def test_play_remaps_topics_and_fast_timing_publishes_everything(ros, tmp_path):
    from kuka_cell_msgs.msg import Features
    from rclpy.node import Node

    bag = tmp_path / "rm"
    record_samples(ros, bag, 3)
    context, executor = ros
    node, watch = Node("bag_play_remap", context=context), Node("remap_watch", context=context)
    executor.add_node(node)
    executor.add_node(watch)
    got, old = [], []
    watch.create_subscription(Features, f"/old/{contract.FEATURES}", got.append, RELIABLE)
    watch.create_subscription(Features, f"/{contract.FEATURES}", old.append, RELIABLE)
    player = Player(node, str(bag), topics=["features"], remap={"/features": "/old/features"})  # relative, as recorded
    assert player.wait_for_subscribers(executor, 10.0)
    assert player.play(executor, timing="fast") == 3
    assert spin_until(executor, lambda: len(got) == 3, 10.0)
    assert [m.step for m in got] == [1, 2, 3] and old == []
    player.close()


def test_bag_play_takes_remaps_in_the_documented_form():
    """``bag-play run1 --remap /cell_state:=/old/cell_state`` (docs/running.md's form) failed with "--remap: expected
    at least one argument": rclpy removes a bare ``a:=b`` word as a ROS remap of the player itself."""
    from cell_apps.bag.play import parse
    opts, ros = parse(["run1", "--remap", "/cell_state:=/old/cell_state", "/features:=/f", "--fast",
                       "--ros-args", "-r", "__ns:=/x"], "bag_play")
    assert opts.remap == ["/cell_state:=/old/cell_state", "/features:=/f"] and opts.fast and opts.bag == "run1"
    assert ros == ["--ros-args", "-r", "__ns:=/x"]
    opts, _ = parse(["run1", "--remap=/a:=/b", "--remap", "/c:=/d"], "bag_play")
    assert opts.remap == ["/a:=/b", "/c:=/d"]


def test_a_remap_to_an_invalid_topic_name_is_one_line_and_exit_2(tmp_path):
    """``--remap /cell_state:=1abc`` (or ``/x y``, ``bad//name``) ended in an InvalidTopicNameException traceback."""
    from cell_apps.bag.common import BagError
    from cell_apps.bag.play import parse_remap
    for bad, why in (("1abc", "must not start with a number"), ("/x y", "must not contain characters"),
                     ("bad//name", "repeated '/'")):
        with pytest.raises(BagError, match=f"{re.escape(repr(bad))} is not a valid topic name .*{re.escape(why)}"):
            parse_remap(f"/cell_state:={bad}")
    assert parse_remap("/cell_state:=old/cell_state, /a:=~/b") == {"/cell_state": "old/cell_state", "/a": "~/b"}
    out = subprocess.run([str(VENV_BIN / "kuka-cell"), "bag-play", str(tmp_path / "bag"), "--remap", "/cell_state:=1abc"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert "'1abc' is not a valid topic name" in out.stderr.strip().splitlines()[-1]


def test_every_option_of_the_bag_tools_says_what_it_does():
    from cell_apps.bag import play, record
    for module in (play, record):
        p = module.parser("x")
        silent = [a.option_strings or a.dest for a in p._actions if not a.help]
        assert silent == [], f"{module.__name__}: options without help: {silent}"
