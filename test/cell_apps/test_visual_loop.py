"""The visual loop end to end: sim_node, perception_node and agent_node as three processes (kuka-cell demo)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from helpers import REPO

from cell_base.ros import contract

ROOT = REPO
CLI = [sys.executable, "-m", "cell_apps.cli"]


def _demo(args, timeout=240, env=None):
    return subprocess.run(CLI + ["demo", *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env)


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    """A fresh HOME and temporary folder for the demo: what it writes outside the project is all there."""
    root = tmp_path_factory.mktemp("fresh")
    (root / "home").mkdir()
    (root / "tmp").mkdir()
    return root


@pytest.fixture(scope="module")
def demo_run(tiny_models, home):
    out = tiny_models / "demo"
    env = {k: v for k, v in os.environ.items() if k not in ("KUKA_CELL_CACHE", "ROS_LOG_DIR", "ORT_DISABLE_TELEMETRY",
                                                              "MPLCONFIGDIR")}
    env.update(HOME=str(home / "home"), TMPDIR=str(home / "tmp"))
    r = _demo(["--world", "reacher", "--vae", str(tiny_models / "vae.pt"), "--policy", str(tiny_models / "policy"),
               "--episodes", "2", "--out", str(out), "--order", "agent,perception,sim",
               "--namespace", f"/vl{os.getpid()}"], env=env)
    return r, out


def test_the_demo_writes_nothing_outside_the_project_its_cache_and_its_output(demo_run, home):
    """Under a fresh HOME: ROS's log files go to the cache, onnxruntime keeps no telemetry queue, and nothing
    else lands in HOME or the temporary folder."""
    r, _ = demo_run
    assert r.returncode == 0, r.stdout + r.stderr
    cache = home / "home" / ".cache" / "kuka_cell"
    outside = [str(p.relative_to(home)) for p in sorted(home.rglob("*")) if p.is_file() and cache not in p.parents]
    assert outside == [], outside
    assert list((cache / "ros_log").glob("python_*.log")), "the ROS logs went elsewhere"


def test_three_processes_close_the_visual_loop_in_any_order(demo_run):
    r, out = demo_run
    assert r.returncode == 0, r.stdout + r.stderr
    said = r.stdout + r.stderr
    assert "episodes ended at the goal (state space)" in r.stdout, said
    assert "latent distance" in r.stdout and "reward" in r.stdout, said  # the live lines
    results = json.loads((out / "results.json").read_text())
    # on failure, the episodes and the demo's own lines (pytest cuts a long message from its start)
    logs = {p.name: p.read_text(errors="replace")[-1500:] for p in sorted((out / "logs").glob("*.log"))}
    shown = (json.dumps(results["episodes"]), "\n".join(line for line in said.splitlines() if "[INFO]" not in line),
             logs)
    assert len(results["episodes"]) == 2 and all(e["steps"] == 5 for e in results["episodes"]), shown
    assert all(e["final_latent_distance"] is not None for e in results["episodes"]), shown
    assert (out / "strip.png").stat().st_size > 1000
    from rosbags.rosbag2 import Reader

    with Reader(out / "bag") as reader:  # a complete bag other tools read
        topics = {c.topic.rsplit("/", 1)[-1] for c in reader.connections}
        counts = {}
        for conn, _, _ in reader.messages():
            counts[conn.topic.rsplit("/", 1)[-1]] = counts.get(conn.topic.rsplit("/", 1)[-1], 0) + 1
    assert {contract.LATENT, contract.REWARD, contract.CELL_STATE, contract.JOINT_SHIFT,
            contract.camera_topic("camera").rsplit("/", 1)[-1]} <= topics, topics
    assert counts["joint_shift"] >= 8 and counts["reward"] >= 8, (counts, said)  # 2 episodes x 4 commands


def _bag_story(bag) -> dict:
    """sim episode -> {"steps": its cell_state steps, "rewards": rewards of those stamps, "commands": commands
    stamped with them}, from the bag."""
    from rosbags.rosbag2 import Reader

    from cell_apps.bag.common import typestore
    store, msgs = typestore(), []
    with Reader(bag) as reader:
        for conn, _, raw in reader.messages():
            name = conn.topic.rsplit("/", 1)[-1]
            if name in ("cell_state", "reward", "joint_shift", "gripper_shift"):
                msgs.append((name, store.deserialize_cdr(bytes(raw), conn.msgtype)))
    episode_of, story = {}, {}
    for name, m in msgs:
        if name == "cell_state":
            episode_of[(m.header.stamp.sec, m.header.stamp.nanosec)] = m.episode_id
            story.setdefault(m.episode_id, {"steps": [], "rewards": 0, "commands": 0})["steps"].append(m.step)
    for name, m in msgs:
        ep = episode_of.get((m.header.stamp.sec, m.header.stamp.nanosec))
        if name != "cell_state" and ep is not None:
            story[ep]["rewards" if name == "reward" else "commands"] += 1
    return story


def test_the_demo_its_logs_results_and_bag_tell_one_story(demo_run):
    """The demo's lines, results.json, agent_node's log and the bag count the same episodes (by sim_node's
    episode id), the same steps, the same commands and the same success; sim_node and agent_node log no warning."""
    import re

    r, out = demo_run
    assert r.returncode == 0, r.stdout + r.stderr
    results = json.loads((out / "results.json").read_text())["episodes"]
    printed = re.findall(r"^episode (\d+) \(seed (\d+); sim_node's episode (\d+)\):\n((?:  step .*\n)+)", r.stdout, re.M)
    assert [(int(a), int(b), int(c)) for a, b, c, _ in printed] == \
        [(e["episode"], e["seed"], e["sim_episode"]) for e in results], r.stdout
    for (_, _, _, lines), e in zip(printed, results):
        assert [int(x) for x in re.findall(r"step +(\d+)", lines)] == list(range(1, e["steps"] + 1)), lines
    logs = {p.stem: p.read_text() for p in (out / "logs").glob("*.log")}
    for e in results:
        line = re.search(rf"episode {e['sim_episode']}: (\w+)( \(at the goal\))? in (\d+) steps", logs["agent_node"])
        assert line and int(line.group(3)) == e["steps"], logs["agent_node"]
        assert (line.group(1) == "success" or bool(line.group(2))) == e["success"], (line.group(0), e)
    story = _bag_story(out / "bag")
    for e in results:
        ep = story[e["sim_episode"]]
        assert ep["steps"] == list(range(1, e["steps"] + 1)) and ep["rewards"] == e["steps"], (e, ep)
        assert ep["commands"] == e["steps"] - 1, (e, ep)  # every observation but the last is answered
    for name in ("sim_node", "agent_node"):
        assert not re.search(r"^\[(WARN|ERROR)\]", logs[name], re.M), logs[name]
    assert re.search(r"^demo: strip of episode [12], ", r.stdout, re.M), r.stdout


def test_the_demo_gets_rewards_published_before_it_was_matched(ros):
    """The demo's watcher (cell_apps.demo.watch) takes a latched reward and cell_state published before
    it subscribed: a volatile reader loses them, and lost a whole first episode of rewards in 1 demo of 40."""
    from helpers import spin_until
    from kuka_cell_msgs.msg import CellState, Reward
    from rclpy.node import Node

    from cell_apps.demo import watch
    from cell_base.ros import contract
    context, executor = ros
    ns = f"/vw{os.getpid()}"
    perception = Node("perception_like", context=context, namespace=ns)
    pub_reward = perception.create_publisher(Reward, contract.REWARD, contract.LATCHED)
    pub_state = perception.create_publisher(CellState, contract.CELL_STATE, contract.LATCHED)
    reward, state = Reward(distance=0.5), CellState(step=5)
    reward.header.stamp.sec = state.header.stamp.sec = 7
    pub_reward.publish(reward)
    pub_state.publish(state)
    demo = Node("demo_like", context=context, namespace=ns)
    for n in (perception, demo):
        executor.add_node(n)
    states, rewards = [], {}
    watch(demo, states, rewards)
    assert spin_until(executor, lambda: (7, 0) in rewards and states, timeout=10.0), (rewards, states)
    assert rewards[(7, 0)].distance == 0.5 and states[0].step == 5


def test_a_process_that_dies_stops_the_others_and_is_named(tiny_models, tmp_path):
    bad = tmp_path / "bad_policy"
    bad.mkdir()
    (bad / "model.zip").write_bytes(b"not a zip")
    r = _demo(["--world", "reacher", "--vae", str(tiny_models / "vae.pt"), "--policy", str(bad), "--episodes", "1",
               "--out", str(tmp_path / "demo"), "--namespace", f"/vd{os.getpid()}", "--no-bag"], timeout=120)
    assert r.returncode == 1
    assert "agent_node" in r.stderr and "exited with code 2" in r.stderr and "stopping the other processes" in r.stderr
    assert "cannot load the policy" in r.stderr  # the dead process's own last words


def _load_launch_file(world: str, real_cell: str = "") -> list:
    """Run launch/visual_loop.launch.py's generate_launch_description() and its OpaqueFunction for ``world``, with
    stand-ins for the ``launch`` and ``launch_ros`` classes it uses (those libraries are not on PyPI): the
    ``launch_ros.actions.Node`` objects it would start, as the keyword arguments it gave them."""
    import importlib.util
    import types

    class Recorded:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    class LaunchConfiguration(Recorded):
        def perform(self, context):
            return context.launch_configurations[self.args[0]]

    fake = {"launch": types.ModuleType("launch"), "launch.actions": types.ModuleType("launch.actions"),
            "launch.substitutions": types.ModuleType("launch.substitutions"),
            "launch_ros": types.ModuleType("launch_ros"), "launch_ros.actions": types.ModuleType("launch_ros.actions")}
    fake["launch"].LaunchDescription = lambda entities: list(entities)
    fake["launch.actions"].DeclareLaunchArgument = Recorded
    fake["launch.actions"].OpaqueFunction = Recorded
    fake["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    fake["launch_ros.actions"].Node = Recorded
    saved = {k: sys.modules.get(k) for k in fake}
    sys.modules.update(fake)
    try:
        spec = importlib.util.spec_from_file_location("visual_loop_launch", ROOT / "launch" / "visual_loop.launch.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        entities = module.generate_launch_description()
        opaque = next(e for e in entities if "function" in e.kwargs)
        context = types.SimpleNamespace(launch_configurations={"world": world, "real_cell": real_cell})
        return [n.kwargs for n in opaque.kwargs["function"](context)]
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v


@pytest.mark.parametrize("world", ["kuka", "reacher"])
def test_the_launch_file_starts_the_nodes_of_the_orchestrators_graph(world):
    """The launch file's nodes are the demo's (cell_apps.graph.visual_loop): same executables, names and
    parameters, each a `ros2 run kuka_cell` executable that setup.py installs."""
    from cell_apps.cli import COMMANDS
    from cell_apps.graph import visual_loop
    launched = _load_launch_file(world)
    nodes = visual_loop(world)
    assert [(n["package"], n["executable"], n["name"]) for n in launched] == \
        [(s.package, s.executable, s.name) for s in nodes]
    assert [n["parameters"] for n in launched] == [[s.parameters] for s in nodes]
    executables = {exe for _, exe, _ in COMMANDS.values() if exe}
    assert all(s.executable in executables for s in nodes)
    assert {k: v for k, v in nodes[0].parameters.items() if k in ("task", "goal", "reach_terminate")} == \
        {"task": "reach", "goal": "fixed", "reach_terminate": False}


def test_the_launch_file_starts_the_real_cell_rehearsal_of_the_orchestrator():
    """real_cell:=trajectory: the nodes of cell_apps.graph.real_cell_loop, the arm bridge among them."""
    from cell_apps.graph import real_cell_loop
    launched = _load_launch_file("kuka", "trajectory")
    nodes = real_cell_loop("kuka", command="trajectory")
    assert [(n["executable"], n["parameters"]) for n in launched] == [(s.executable, [s.parameters]) for s in nodes]
    assert launched[-1]["executable"] == "arm_bridge_node" and launched[0]["parameters"][0]["profile"] == "real"


def test_replaying_the_demo_bag_into_perception_gives_the_live_latents_and_rewards(demo_run, tiny_models, ros):
    """kuka-cell bag-play of a recorded run into perception_node: the same latents and rewards (1e-5) as live."""
    import numpy as np
    from helpers import spin_until
    from kuka_cell_msgs.msg import LatentState, Reward
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosbags.rosbag2 import Reader

    from cell_apps.bag.common import typestore
    from cell_apps.bag.play import Player
    from cell_base.ros import contract
    from perception_vae.ros.perception_node import PerceptionNode
    r, out = demo_run
    assert r.returncode == 0, r.stderr
    store = typestore()
    live, image_stamps, episode_of = {}, {}, {}
    with Reader(out / "bag") as reader:
        ns = next(c.topic for c in reader.connections if c.topic.endswith("/latent")).rsplit("/", 1)[0]
        for conn, _, raw in reader.messages():
            if conn.topic.endswith(("/latent", "/reward", "/cell_state")) or (
                    conn.topic.endswith(contract.camera_topic("camera")) and "/goal/" not in conn.topic):
                m = store.deserialize_cdr(bytes(raw), conn.msgtype)
                key = (m.header.stamp.sec, m.header.stamp.nanosec)
                if conn.topic.endswith(contract.camera_topic("camera")):
                    image_stamps.setdefault(conn.topic, set()).add(key)
                elif conn.topic.endswith("/cell_state"):
                    episode_of[key] = m.episode_id
                else:
                    live.setdefault(conn.topic.rsplit("/", 1)[-1], {})[key] = m
    # the demo's own two episodes: sim_node's start-up episode (stepped by an agent that came up first, while the
    # recorder was still joining the camera streams) is not one of them
    ours = set(sorted(set(episode_of.values()))[-2:])
    live = {k: {s: m for s, m in v.items() if episode_of.get(s) in ours} for k, v in live.items()}
    # what the replay can reproduce: the live observations whose images (every camera) are in the bag. Camera
    # images are best effort, so under load the recorder may miss one that the live perception_node got
    recorded = set.intersection(*image_stamps.values())
    assert len(recorded & set(live["latent"])) >= 0.75 * len(live["latent"]), (len(recorded), len(live["latent"]))
    live = {k: {s: m for s, m in v.items() if s in recorded} for k, v in live.items()}
    context, executor = ros
    # one executor spins the player and perception here: a deep image queue so that images the player
    # publishes while perception still encodes are not dropped (best effort, oldest first)
    node = PerceptionNode(context=context, namespace="/replay",
                          parameter_overrides=[Parameter("checkpoint", value=str(tiny_models / "vae.pt")),
                                               Parameter("image_depth", value=100)])
    got = {"latent": {}, "reward": {}}
    watch = Node("watch", context=context, namespace="/replay")
    watch.create_subscription(LatentState, contract.LATENT, lambda m: got[contract.LATENT].__setitem__(
        (m.header.stamp.sec, m.header.stamp.nanosec), m), contract.RELIABLE)
    watch.create_subscription(Reward, contract.REWARD, lambda m: got[contract.REWARD].__setitem__(
        (m.header.stamp.sec, m.header.stamp.nanosec), m), contract.RELIABLE)
    topics = [f"{ns}/{contract.camera_topic('camera')}", f"{ns}/{contract.goal_image_topic('camera')}",
              f"{ns}/{contract.CELL_STATE}"]
    player = Player(Node("bag_play", context=context), str(out / "bag"), topics=topics,
                    remap={t: t.replace(ns, "/replay") for t in topics})
    for n in (node, watch, player.node):
        executor.add_node(n)
    assert player.wait_for_subscribers(executor, 10.0)
    assert spin_until(executor, lambda: node.pub_latent.get_subscription_count() > 0
                      and node.pub_reward.get_subscription_count() > 0)
    player.play(executor, timing="lockstep")
    player.close()
    assert spin_until(executor, lambda: set(live["latent"]) <= set(got["latent"]), 15.0), \
        (len(live["latent"]), len(got["latent"]), sorted(set(live["latent"]) - set(got["latent"])), dict(node.counts))
    for key, m in live["latent"].items():
        assert np.max(np.abs(np.asarray(got["latent"][key].mean) - np.asarray(m.mean))) <= 1e-5
        assert got["latent"][key].model_id == m.model_id
    common = set(live["reward"]) & set(got["reward"])
    assert len(common) >= len(live["reward"]) - 1  # (a goal that arrives after the first images: no reward yet)
    for key in common:
        assert abs(got["reward"][key].reward - live["reward"][key].reward) <= 1e-5
        assert abs(got["reward"][key].distance - live["reward"][key].distance) <= 1e-5


@pytest.mark.parametrize("world", ["kuka", "reacher"])
def test_the_readme_demo_runs_with_the_bundled_models(world, tmp_path):
    """README command 1 with the bundled VAE and policy: three processes, a short episode, a bag and a strip."""
    from cell_apps.graph import POLICY, VAE
    assert VAE[world].exists() and (POLICY[world] / "model.zip").exists()  # committed with their cards
    assert (VAE[world].parent / "card.md").exists() and (POLICY[world] / "card.md").exists()
    r = _demo(["--world", world, "--episodes", "1", "--max-steps", "4", "--out", str(tmp_path / "d"),
               "--namespace", f"/vb{world}{os.getpid()}"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "episodes ended at the goal (state space)" in r.stdout
    assert (tmp_path / "d" / "strip.png").exists() and (tmp_path / "d" / "bag" / "metadata.yaml").exists()


def test_the_view_shows_a_recorded_demo_bag(demo_run, tiny_models, tmp_path):
    """kuka-cell view --bag: every reward of the bag on the plots, the 3D scene and the camera images at most
    --image-rate per second of sim time (each tf message the rate lets through), the events."""
    import time

    from helpers import free_port, rrd_rows

    from cell_apps.view import entity
    from cell_base.processes import log_tail, start_logged, stop_all
    r, out = demo_run
    assert r.returncode == 0, r.stderr
    story = _bag_story(out / "bag")
    rrd, log = tmp_path / "bag.rrd", tmp_path / "view.log"
    proc = start_logged(CLI + ["view", "--bag", str(out / "bag"), "--world", "reacher", "--vae",
                               str(tiny_models / "vae.pt"), "--no-browser", "--save", str(rrd), "--web-port",
                               str(free_port()), "--grpc-port", str(free_port())], log)
    try:
        end = time.monotonic() + 120.0
        while "messages of" not in log.read_text():
            assert proc.poll() is None and time.monotonic() < end, log_tail(log, 20)
            time.sleep(0.5)
    finally:
        stop_all([proc])
    got = rrd_rows(rrd)
    rewards = sum(ep["rewards"] for ep in story.values())
    assert got["plots/latent_distance"] == got["plots/reward"] == rewards, (dict(got), rewards)
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader
    from tf2_msgs.msg import TFMessage

    from cell_apps.view import Scene
    from cell_base import convert
    with Reader(out / "bag") as reader:  # tf is volatile: the bag has it from the recorder's start on
        stamps = [convert.from_time(deserialize_message(bytes(raw), TFMessage).transforms[0].header.stamp)
                  for c, _, raw in reader.messages() if c.topic.endswith(f"/{contract.TF}")]
    assert len(stamps) >= sum(len(ep["steps"]) for ep in list(story.values())[-2:]), len(stamps)
    rate = Scene("reacher", None, [], image_rate=10.0)  # the view's default --image-rate, without a recording
    shown = sum(rate.due("scene", t) for t in stamps)
    assert got["scene/arm"] == shown and 1 <= shown < len(stamps), (dict(got), shown, len(stamps))
    assert 1 <= got["cameras/camera"] <= got["plots/reward"] and got["reconstruction/camera"] >= 1, dict(got)
    assert got["events"] >= 4 and got[entity("goal", "camera")] >= 1, dict(got)


def test_a_strip_shows_every_frame_it_labels(tmp_path):
    """Pixel-wise: each labelled panel of the strip is drawn (every step a solid colour of its own); a step whose
    camera_yz image never came is not labelled, rather than shown as a blank panel."""
    import numpy as np
    from PIL import Image

    from cell_apps.demo import strip_frames, write_strip

    cams = ("camera_xz", "camera_yz")
    colour = {(k, c): (20 * k + 5, 200 if c == "camera_xz" else 100, 60 + 30 * k) for k in range(1, 7) for c in cams}
    solid = {key: np.full((32, 32, 3), rgb, np.uint8) for key, rgb in colour.items()}
    frames = [{"step": k, "distance": 1.0 / k, "images": {c: solid[(k, c)] for c in cams if (k, c) != (6, cams[1])}}
              for k in range(1, 7)]
    goal = {c: np.full((32, 32, 3), (250, 250, 0), np.uint8) for c in cams}
    shown = [f["step"] for f in strip_frames(frames, cams)]
    assert shown == [1, 2, 3, 4, 5]
    png = np.asarray(Image.open(write_strip(frames, goal, cams, tmp_path / "strip.png")).convert("RGB"))
    present = {rgb for rgb in map(tuple, png.reshape(-1, 3).tolist())}
    assert all(colour[(k, c)] in present for k in shown for c in cams)  # every labelled panel is drawn
    assert colour[(6, cams[0])] not in present  # the incomplete step is not labelled at all
