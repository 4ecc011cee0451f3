"""The visual loop demo: sim_node, perception_node and agent_node as three processes; the agent sees only latents.

The three nodes of ``cell_apps.graph.visual_loop`` (the bundled action-regularised VAE and
the bundled policy trained on its latents, each with a card) are started as separate
processes, exactly as ``kuka-cell sim|perception|agent`` would run them, in the order
``--order`` gives (any order works: the loop starts by itself). This process only resets
episodes (seeded, goal-image reach with a fixed goal; ``--goal random`` or a policy trained on random goals:
a new goal each episode), watches, and records:

- a live line per step: step, latent distance ||z_t - z_goal|| and the reward, from the
  ``reward`` topic that perception_node publishes;
- per episode the initial and final latent distance and whether the final state is at the
  goal (state space: the grasp point / fingertip within 0.025 / 0.02 m, from ``cell_state``);
- a summary (success rate, mean initial and final latent distance), a PNG strip of the first
  episode (both cameras, goal first) and a bag of the whole run (``--bag``; MCAP).

If a process dies the others are stopped and the demo says which one died and the end of
what it printed. Ctrl-C stops all three cleanly and closes the bag (it stays complete).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from kuka_cell_msgs.msg import CellState, Reward
from kuka_cell_msgs.srv import ResetCell
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Image

from cell_apps.bag.record import Recorder
from cell_apps.graph import (
    POLICY,
    REAL_CELL_COMMANDS,
    VAE,
    VIEW_PORT,
    real_cell_loop,
    visual_loop,
)
from cell_apps.view_address import plain_address
from cell_base import convert
from cell_base.processes import log_tail, start_logged, stop_all
from cell_base.ros import contract
from cell_base.ros.node import ros_init
from kuka_sim.config import at_goal, episode_success

DESCRIPTION = __doc__.split("\n\n")[0]
DRAIN_S = 0.5
"""Seconds the demo keeps taking messages for the bag after the last episode, before it stops the processes."""
WARM_UP_S = 20.0
"""Seconds of warm-up episodes the demo runs at most until its bag recorder has agent_node's first command."""


class ProcessDied(RuntimeError):
    pass


def complete(images: dict, cameras: tuple[str, ...]) -> bool:
    """Whether a step's ``images`` hold every camera's."""
    return all(cam in images for cam in cameras)


def strip_frames(frames: list[dict], cameras: tuple[str, ...], max_cols: int = 8) -> list[dict]:
    """The frames a strip shows: at most ``max_cols - 1`` (a goal column besides), evenly spread over those whose
    every camera image arrived (a strip never labels a frame it cannot show)."""
    frames = [f for f in frames if complete(f.get("images", {}), cameras)]
    if len(frames) <= max_cols - 1:
        return frames
    return [frames[int(round(i))] for i in np.linspace(0, len(frames) - 1, max_cols - 1)]


def write_strip(frames: list[dict], goal: dict, cameras: tuple[str, ...], out: Path, max_cols: int = 8) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    picks = strip_frames(frames, cameras, max_cols)
    cols = [("goal", goal)] + [(f"step {f['step']}\nd={f['distance']:.2f}" if f.get("distance") is not None
                                else f"step {f['step']}", f["images"]) for f in picks]
    fig, axes = plt.subplots(len(cameras), len(cols), figsize=(1.7 * len(cols), 1.8 * len(cameras)), squeeze=False)
    for j, (title, imgs) in enumerate(cols):
        for i, cam in enumerate(cameras):
            ax = axes[i][j]
            if cam in imgs:
                ax.imshow(imgs[cam])
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(title, fontsize=7)
            if j == 0:
                ax.set_ylabel(cam, fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def watch(node, states: list, rewards: dict, state_topic: str = contract.CELL_STATE) -> None:
    """Subscribe ``node`` to ``cell_state`` (appended to ``states``; ``state_topic``: where it is, e.g. the real-cell
    profile's ``evaluation/cell_state``) and ``reward`` (into ``rewards`` by stamp).

    Both with transient-local readers and a queue (``contract.LATCHED_QUEUE``): a volatile reader loses what
    perception published before its writer had matched the reader, which was a whole first episode of rewards
    (1 demo in 40, before this)."""
    node.create_subscription(CellState, state_topic, states.append, contract.LATCHED_QUEUE)
    node.create_subscription(Reward, contract.REWARD,
                             lambda m: rewards.__setitem__(stamp_of(m), m), contract.LATCHED_QUEUE)


def stamp_of(msg) -> tuple[int, int]:
    return (msg.header.stamp.sec, msg.header.stamp.nanosec)


def parse(args, prog: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    parser.add_argument("--world", choices=("kuka", "reacher"), default="kuka")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--max-steps", type=int, default=0, help="observations per episode (0: the policy's own)")
    parser.add_argument("--seed", type=int, default=1, help="episode k uses seed + k")
    parser.add_argument("--order", default=None,
                        help="start order of the processes, e.g. agent,perception,sim (default: sim, perception, agent, "
                             "then the arm bridge)")
    parser.add_argument("--real-cell", choices=REAL_CELL_COMMANDS, default=None,
                        help="rehearse a real cell: sim_node in the real-cell profile (realtime, its ground truth "
                             "under evaluation/, read by this demo alone), agent_node on latents, goal latents and "
                             "joint states only, driving the arm through the arm bridge's TwistStamped or "
                             "JointTrajectory, or with gripper_shift straight into the simulator")
    parser.add_argument("--out", type=Path, default=None, help="folder for the bag, strip and logs "
                        "(default runs/demo/<time>)")
    parser.add_argument("--no-bag", action="store_true", help="do not record a bag")
    parser.add_argument("--view", action="store_true", help="also start kuka-cell view (the live view in a browser, "
                        "at http://127.0.0.1:9090) and keep it open after the episodes until Ctrl-C")
    parser.add_argument("--timeout", type=float, default=300.0, help="give up after this many seconds")
    parser.add_argument("--vae", type=Path, default=None, help="VAE checkpoint (default: the bundled one)")
    parser.add_argument("--policy", type=Path, default=None, help="policy run dir (default: the bundled one)")
    parser.add_argument("--namespace", default="", help="run the graph in this namespace")
    parser.add_argument("--goal", choices=("fixed", "random"), default=None,
                        help="one fixed goal, or a random goal per episode (default: what the policy was trained on; "
                             "random suits a goal-conditioned policy)")
    opts = parser.parse_args(args)
    if opts.episodes < 1 or opts.seed < 0 or opts.max_steps < 0 or not opts.timeout > 0:
        parser.error(f"--episodes must be >= 1, --seed and --max-steps >= 0 and --timeout > 0, got {opts.episodes}, "
                     f"{opts.seed}, {opts.max_steps} and {opts.timeout}")
    return opts


@dataclass
class Plan:
    """What the demo runs: the models, the three nodes by short name, their start order, the output folder."""

    world: str
    vae: Path
    policy: Path
    specs: dict
    order: list[str]
    out: Path
    namespace: str = ""
    view: bool = False
    real_cell: str | None = None
    """The rehearsal's command (twist, trajectory, gripper_shift), or None: the simulator's whole contract."""

    @property
    def cameras(self) -> tuple[str, ...]:
        return contract.CAMERAS[self.world]

    @property
    def command_topic(self) -> str:
        """What drives the arm: the agent's command, or the arm bridge's."""
        bridge = {"twist": contract.TWIST_COMMAND, "trajectory": contract.JOINT_TRAJECTORY}
        return bridge.get(self.real_cell) or contract.COMMAND[self.world]

    @property
    def state_topic(self) -> str:
        """Where the demo, the evaluator, reads the ground truth."""
        return contract.evaluation_topic(contract.CELL_STATE) if self.real_cell else contract.CELL_STATE

    @property
    def logs(self) -> Path:
        return self.out / "logs"


def plan(opts) -> Plan:
    """The demo's nodes for ``opts``; raises ValueError (missing model, bad ``--order``) before anything starts."""
    vae, policy = opts.vae or VAE[opts.world], opts.policy or POLICY[opts.world]
    missing = [str(p) for p in (vae, policy / "model.zip" if policy.is_dir() else policy) if not Path(p).exists()]
    if missing:
        raise ValueError(f"missing model(s): {', '.join(missing)}")
    card = json.loads((policy / "card.json").read_text()) if (policy / "card.json").exists() else {}
    max_steps = opts.max_steps or int(card.get("config", {}).get("max_steps", 20))
    goal_mode = opts.goal or card.get("config", {}).get("goal", "fixed")
    nodes = (real_cell_loop(opts.world, max_steps, opts.seed, vae, policy, goal_mode, opts.real_cell)
             if opts.real_cell else visual_loop(opts.world, max_steps, opts.seed, vae, policy, goal_mode))
    specs = {s.name.split("_")[0]: s for s in nodes}
    order = [x.strip() for x in opts.order.split(",")] if opts.order else list(specs)
    if sorted(order) != sorted(specs):
        raise ValueError(f"--order must name {', '.join(specs)} once each")
    out = opts.out or Path("runs") / "demo" / time.strftime("%Y%m%d-%H%M%S")
    return Plan(opts.world, vae, policy, specs, order, out, opts.namespace, opts.view, opts.real_cell)


@dataclass
class Watcher:
    """The demo's own node: it resets episodes and takes cell_state, reward and the camera images."""

    plan: Plan
    deadline: float
    context: object = None
    node: object = None
    executor: object = None
    procs: dict = field(default_factory=dict)
    states: list = field(default_factory=list)
    rewards: dict = field(default_factory=dict)
    images: dict = field(default_factory=dict)
    goal: dict = field(default_factory=dict)
    reset_client: object = None

    def open(self) -> Watcher:
        self.context = rclpy.Context()
        ros_init(context=self.context)
        self.node = Node("visual_demo", context=self.context, namespace=self.plan.namespace or None)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        watch(self.node, self.states, self.rewards, self.plan.state_topic)
        for cam in self.plan.cameras:
            self.node.create_subscription(Image, contract.camera_topic(cam), lambda m, c=cam: self._image(c, m),
                                          contract.SENSOR)
            self.node.create_subscription(Image, contract.goal_image_topic(cam),
                                          lambda m, c=cam: self.goal.__setitem__(c, convert.image_array(m)),
                                          contract.LATCHED)
        self.reset_client = self.node.create_client(ResetCell, contract.RESET_SERVICE)
        return self

    def _image(self, cam: str, msg) -> None:
        self.images.setdefault(stamp_of(msg), {})[cam] = convert.image_array(msg)

    def check_alive(self) -> None:
        for name, p in self.procs.items():
            if p.poll() is not None:
                full = self.plan.specs[name].name if name in self.plan.specs else name
                raise ProcessDied(f"{full} (pid {p.pid}) exited with code {p.returncode}:\n"
                                  + log_tail(self.plan.logs / f"{full}.log"))

    def spin(self, cond, timeout: float, what: str) -> None:
        """Spin until ``cond()``; TimeoutError after ``timeout`` s (or the demo's deadline), ProcessDied at once."""
        end = min(self.deadline, time.monotonic() + timeout)
        while not cond():
            if time.monotonic() > end:
                raise TimeoutError(f"timed out waiting for {what}")
            self.executor.spin_once(timeout_sec=0.02)
            self.check_alive()

    def reset(self, seed: int, timeout: float = 30.0):
        future = self.reset_client.call_async(ResetCell.Request(use_seed=True, seed=seed))
        self.spin(future.done, timeout, "the reset")
        return future.result()

    def drain(self, seconds: float) -> None:
        """Take what is in flight for ``seconds`` (the recorder shares this executor)."""
        end = time.monotonic() + seconds
        try:
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.02)
        except KeyboardInterrupt:
            pass

    def close(self, extra_nodes=()) -> None:
        self.executor.shutdown()
        for n in (self.node, *extra_nodes):
            if n is not None:
                n.destroy_node()
        rclpy.try_shutdown(context=self.context)


def start_processes(w: Watcher) -> None:
    """The three nodes as processes, in the plan's order, each logging to its own file."""
    for name in w.plan.order:
        spec = w.plan.specs[name]
        w.procs[name] = start_logged(spec.command(w.plan.namespace), w.plan.logs / f"{spec.name}.log")
    p = w.plan
    print(f"demo: the visual loop, {p.world}: " + ", ".join(f"{p.specs[n].name} pid {w.procs[n].pid}" for n in p.order)
          + f" (started in this order)\n  VAE {p.vae}\n  policy {p.policy}\n  logs {p.logs}")
    if p.view:
        ros = ["--ros-args", "-r", f"__ns:={p.namespace}"] if p.namespace else []
        w.procs["view"] = start_logged([sys.executable, "-m", "cell_apps.view", "--world", p.world, "--vae",
                                        str(p.vae)] + ros, p.logs / "view.log")
        print(f"demo: the live view (kuka-cell view, pid {w.procs['view'].pid}) is at "
              f"{plain_address(VIEW_PORT)}")


def wait_for_graph(w: Watcher, seed: int) -> None:
    """Until the sim's reset service, perception's latents and the agent's commands are there, and perception's
    writer knows this reader: its latched reward of the sim's first observation arriving proves that. A realtime
    sim (the real-cell rehearsal) may have run its first episode to its end before perception was there: a
    warm-up reset (seed above the demo's) gives perception new images."""
    w.spin(lambda: w.reset_client.service_is_ready(), 120.0, "sim_node's reset service")
    w.spin(lambda: w.node.count_publishers(contract.LATENT) > 0 and w.node.count_publishers(w.plan.command_topic) > 0,
           120.0, "perception_node and agent_node")
    if w.plan.real_cell:
        w.reset(seed + 999)
    try:
        w.spin(lambda: len(w.rewards) > 0, 30.0, "perception_node's first reward")
    except TimeoutError:
        warn("no reward from perception_node after 30 s; the first episode may lack rewards")


def warn(text: str) -> None:
    print(f"demo: warning: {text}", file=sys.stderr)



def _declared(topic: str) -> tuple[str, object]:
    """(type name, QoS profile) of a contract topic, as the recorder declares a topic it subscribes before it is
    offered."""
    msgtype, profile = contract.TOPICS[topic]
    pkg, type_name = msgtype.split("/")
    return f"{pkg}/msg/{type_name}", contract.PROFILES[profile]


class BagRecording:
    """The demo's bag: a Recorder on its own node that shares the watcher's executor. Every topic is subscribed
    and matched before the first episode, so the bag is complete."""

    def __init__(self, w: Watcher):
        p = w.plan
        self.watcher = w
        self.node = Node("demo_bag_record", context=w.context, namespace=p.namespace or None)
        w.executor.add_node(self.node)
        # a rehearsal's bag holds the agent's side only: what a real cell has, none of the ground truth
        truth = [] if p.real_cell else [contract.CELL_STATE, contract.EPISODE_EVENTS]
        commands = list(dict.fromkeys([contract.COMMAND[p.world], p.command_topic]))
        self.topics = truth + [contract.LATENT, contract.GOAL_LATENT, contract.REWARD, *commands, contract.JOINT_STATES,
                               contract.TF, contract.TF_STATIC, contract.ROBOT_DESCRIPTION]
        self.topics += [contract.camera_topic(c) for c in p.cameras] + [contract.goal_image_topic(c) for c in p.cameras]
        # the commands are volatile and not re-sent: their reader is made before agent_node exists, so the
        # agent's writer matches it when it is created (a reader made on discovery missed an episode's first
        # commands under load); the other topics are latched or re-sent on a match (below)
        self.recorder = Recorder(self.node, str(p.out / "bag"), topics=self.topics, discovery_period=0.1,
                                 declared={t: _declared(t) for t in commands})

    def count(self, topic: str) -> int:
        return self.recorder.counts.get(self.node.resolve_topic_name(topic), 0)

    def wait_until_complete(self, seed: int) -> None:
        """Every topic connected; the camera writers matched (one image each); a command in (warm-up episodes)."""
        w, rec = self.watcher, self.recorder
        w.spin(lambda: len([c for c in rec.connections.values() if c is not None]) == len(self.topics)
               and rec.all_matched(), 60.0, "the bag recorder")
        # A subscription that counts its publisher is matched on the reader's side only; the camera streams are
        # best effort, so a writer that has not matched the recorder yet sends it nothing (seen under load: a bag
        # without the first episode's first images). sim_node answers a writer-side match by publishing the
        # current step's images again, so the recorder holding one image per camera proves that the writer knows it.
        try:
            w.spin(lambda: all(self.count(contract.camera_topic(c)) > 0 for c in w.plan.cameras), 10.0,
                   "the recorder's first images")
        except TimeoutError:
            warn("the recorder has no camera image yet after 10 s; the bag may lack the first images")
        self._warm_up(seed)

    def _warm_up(self, seed: int) -> None:
        """The commands are volatile and nothing re-sends them, and a reader counting its publisher proves only its
        own side of the match: agent_node's writer may learn of the recorder seconds later (seen: a bag without the
        first episode's commands). A command in the recorder proves the writer side, so warm-up episodes (seeds
        above the demo's, not counted) run until one is in."""
        w, cmd = self.watcher, self.watcher.plan.command_topic
        end, warm = time.monotonic() + WARM_UP_S, []
        while self.count(cmd) == 0 and time.monotonic() < end:
            warm.append(w.reset(seed + 1000 + len(warm) + 1).episode_id)
            step_end = time.monotonic() + 1.0
            w.spin(lambda t=step_end: self.count(cmd) > 0 or time.monotonic() > t, 2.0, "a warm-up command")
        if self.count(cmd) == 0:
            warn(f"the recorder has no command after {WARM_UP_S:g} s; the bag may lack the first episode's commands")
        elif warm:
            print(f"demo: warm-up: sim_node's episode{'s' if len(warm) > 1 else ''} {', '.join(map(str, warm))} ran "
                  "until the bag recorder had agent_node's commands (in the bag and agent_node's log, not counted "
                  "here; sim_node's episode 1 is the one it starts with)")

    def close(self, interrupted: bool) -> None:
        rep = self.recorder.close()
        print(f"demo: bag {rep['path']}: {rep['total']} messages" + (" (closed after Ctrl-C)" if interrupted else ""))


@dataclass
class Episode:
    """One episode as the demo sees it: the steps shown so far, the first and last rewards, the strip's frames."""

    index: int
    seed: int
    episode_id: int
    shown: int = 0
    first: object = None
    frames: list = field(default_factory=list)
    goal: dict = field(default_factory=dict)

    def line(self, step: int, r, key: tuple[int, int]) -> None:
        """Print a step's latent distance and reward (and keep it for a strip)."""
        self.first = self.first or r
        self.shown = step
        print(f"  step {step:3d}  latent distance {r.distance:8.4f}  reward {r.reward:+10.4f}", flush=True)
        self.frames.append({"step": step, "distance": r.distance, "key": key})

    @property
    def progress(self) -> float:
        """How far the latent distance fell over the episode (what a strip of it can show)."""
        return self.frames[0]["distance"] - self.frames[-1]["distance"] if self.frames else float("-inf")


def run_episode(w: Watcher, index: int, seed: int) -> tuple[dict, Episode]:
    """Reset with ``seed``, print each step's latent distance and reward, judge the final state; (result, episode)."""
    w.states.clear()
    w.rewards.clear()
    w.images.clear()
    answer = w.reset(seed)
    if not answer.success:
        raise RuntimeError(f"reset failed: {answer.message}")
    ep, t0 = Episode(index, seed, answer.episode_id), time.monotonic()
    print(f"episode {index + 1} (seed {seed}; sim_node's episode {answer.episode_id}):")
    last = _follow(w, ep)
    try:  # the rewards still on their way (perception encodes a step after the sim has published it)
        w.spin(lambda: all(stamp_of(s) in w.rewards for s in _ours(w, ep)), 10.0, "the episode's last rewards")
    except TimeoutError:
        pass
    for s in _news(w, ep, every=True):
        ep.line(s.step, w.rewards[stamp_of(s)], stamp_of(s))
    try:  # the camera images of the last steps, still on their way (best effort: one may never come)
        w.spin(lambda: all(complete(w.images.get(f["key"], {}), w.plan.cameras) for f in ep.frames), 2.0,
               "the episode's last images")
    except TimeoutError:
        pass
    ep.goal = dict(w.goal)
    return _judge(w.plan.world, ep, last, w.rewards.get(stamp_of(last)), time.monotonic() - t0), ep


def _ours(w: Watcher, ep: Episode) -> list:
    return [s for s in w.states if s.episode_id == ep.episode_id]


def _news(w: Watcher, ep: Episode, every: bool = False) -> list:
    """The episode's steps after the last one shown that have their rewards, in order: up to the first that has
    none yet (so that no step is skipped while its reward is on its way), or ``every`` one that has."""
    out = []
    for s in _ours(w, ep):
        if s.step <= ep.shown:
            continue
        if stamp_of(s) not in w.rewards:
            if every:
                continue
            break
        out.append(s)
    return out


def _follow(w: Watcher, ep: Episode):
    """Print each new step that has its reward until the episode ends; return its last cell_state."""
    while True:
        w.spin(lambda: any(s.status != CellState.STATUS_RUNNING for s in _ours(w, ep)) or bool(_news(w, ep)), 60.0,
               f"step {ep.shown + 1} of episode {ep.index + 1}")
        for s in _news(w, ep):
            ep.line(s.step, w.rewards[stamp_of(s)], stamp_of(s))
        last = _ours(w, ep)[-1]
        if last.status != CellState.STATUS_RUNNING:
            return last


def _judge(world: str, ep: Episode, last, final, seconds: float) -> dict:
    """The episode's result by the cell's own rule (kuka_sim.config.episode_success, as sim_node's
    episode event and agent_node's log judge it); ``steps`` counts observations, as they do."""
    g, p = last.goal, last.gripper_pose.position
    off = float(np.linalg.norm([p.x - g.x, p.y - g.y, p.z - g.z]))
    ok = episode_success(contract.STATUS_NAMES[last.status], at_goal(world, (p.x, p.y, p.z), (g.x, g.y, g.z)))
    result = {"episode": ep.index + 1, "seed": ep.seed, "sim_episode": ep.episode_id, "success": ok,
              "steps": int(last.step),
              "initial_latent_distance": ep.first.distance if ep.first else None,
              "final_latent_distance": final.distance if final else None,
              "final_state_distance_m": off, "wall_s": round(seconds, 2)}
    print(f"  -> {'at the goal' if ok else 'not at the goal'}: final state {off:.3f} m from it; latent distance "
          f"{result['initial_latent_distance'] or float('nan'):.3f} -> "
          f"{result['final_latent_distance'] or float('nan'):.3f}; {seconds:.1f} s")
    return result


def keep_frames(w: Watcher, ep: Episode, best: Episode | None) -> Episode | None:
    """Of ``ep`` and ``best``, the episode the strip shows: the one whose latent distance fell most (an episode
    that starts at the goal shows nothing moving). Its frames take their images; the others' images go."""
    for f in ep.frames:
        f["images"] = w.images.get(f["key"], {})
    w.images.clear()
    return ep if ep.frames and ep.goal and (best is None or ep.progress > best.progress) else best


def write_best_strip(w: Watcher, ep: Episode | None) -> None:
    if ep is None:
        return
    path = write_strip(moving_part(ep.frames), ep.goal, w.plan.cameras, w.plan.out / "strip.png")
    print(f"demo: strip of episode {ep.index + 1}, the one whose latent distance fell most "
          f"({ep.frames[0]['distance']:.3f} -> {ep.frames[-1]['distance']:.3f}) -> {path}")


def moving_part(frames: list[dict], keep: float = 0.05) -> list[dict]:
    """The frames up to the first one within ``keep`` of the latent distance's whole fall from its end, one more,
    and the last: where the arm moves (a policy that reaches the goal by step 5 of 20 holds still after it)."""
    fall = frames[0]["distance"] - frames[-1]["distance"]
    near = next((i for i, f in enumerate(frames) if f["distance"] - frames[-1]["distance"] <= keep * fall),
                len(frames) - 1)
    return frames[: near + 2] + ([frames[-1]] if near + 2 < len(frames) else [])


def report(p: Plan, results: list[dict]) -> None:
    """The summary line and ``results.json``."""
    ok = sum(r["success"] for r in results)
    init = [r["initial_latent_distance"] for r in results if r["initial_latent_distance"] is not None]
    fin = [r["final_latent_distance"] for r in results if r["final_latent_distance"] is not None]
    print(f"demo: {ok}/{len(results)} episodes ended at the goal (state space); mean latent distance "
          f"{np.mean(init) if init else float('nan'):.3f} -> {np.mean(fin) if fin else float('nan'):.3f} "
          f"({len(p.specs)} processes: {', '.join(s.name for s in p.specs.values())}"
          + (f"; real-cell rehearsal, {p.real_cell}" if p.real_cell else "") + ")")
    (p.out / "results.json").write_text(json.dumps({"world": p.world, "episodes": results, "vae": str(p.vae),
                                                    "policy": str(p.policy), "real_cell": p.real_cell},
                                                   indent=2) + "\n")


def run(w: Watcher, opts, bag: BagRecording | None) -> int:
    start_processes(w)
    wait_for_graph(w, opts.seed)
    if bag is not None:
        bag.wait_until_complete(opts.seed)
    results, best = [], None
    for index in range(opts.episodes):
        result, ep = run_episode(w, index, opts.seed + index)
        results.append(result)
        best = keep_frames(w, ep, best)
    write_best_strip(w, best)
    report(w.plan, results)
    if w.plan.view:
        hold_view(w)
    return 0


def hold_view(w: Watcher) -> None:
    """Keep the live view (and the nodes, idle) until Ctrl-C, so that the episodes can still be looked at."""
    print(f"demo: the view stays at {plain_address(VIEW_PORT)}; Ctrl-C ends it", flush=True)
    try:
        while w.procs["view"].poll() is None:
            w.executor.spin_once(timeout_sec=0.2)
    except KeyboardInterrupt:
        pass


def main(args=None, prog="kuka-cell demo") -> int:
    opts = parse(args, prog)
    try:
        p = plan(opts)
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    p.logs.mkdir(parents=True, exist_ok=True)
    w = Watcher(p, time.monotonic() + opts.timeout).open()
    bag, interrupted = None, False
    try:
        bag = None if opts.no_bag else BagRecording(w)
        return run(w, opts, bag)
    except ProcessDied as exc:
        print(f"demo: {exc}\ndemo: stopping the other processes", file=sys.stderr)
        return 1
    except (TimeoutError, RuntimeError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        interrupted = True
        print("\ndemo: interrupted; stopping the processes", file=sys.stderr)
        return 130
    finally:
        if bag is not None:
            # the recorder shares this executor, which runs one ready callback per spin_once: the waits above stop
            # spinning as soon as their own message is in, so the last command may still sit unread in the
            # recorder's queue (seen: a bag one joint_shift short). Take what is in flight before the cells stop
            w.drain(DRAIN_S)
        stop_all(list(w.procs.values()), timeout=15.0)
        if bag is not None:
            bag.close(interrupted)
        w.close([bag.node] if bag is not None else [])


if __name__ == "__main__":
    raise SystemExit(main())
