"""The visual loop demo: sim_node, perception_node and agent_node as three processes; the agent sees only latents.

The three nodes of ``kuka_cell.apps.graph.visual_loop`` (the bundled action-regularised VAE and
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
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

DESCRIPTION = __doc__.split("\n\n")[0]


class ProcessDied(RuntimeError):
    pass


def _start(spec, logs: Path, ns: str) -> subprocess.Popen:
    log = open(logs / f"{spec.name}.log", "w")
    args = [sys.executable, "-m", spec.module] + spec.ros_args() + (["-r", f"__ns:={ns}"] if ns else [])
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, text=True)


def _tail(path: Path, n: int = 8) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip() and ln.strip() != "argv[0]="]
    except OSError:
        return ""
    return "\n".join("    " + ln for ln in lines[-n:])


def write_strip(frames: list[dict], goal: dict, cameras: tuple[str, ...], out: Path, max_cols: int = 8) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    picks = frames if len(frames) <= max_cols - 1 else [frames[int(round(i))] for i in
                                                        np.linspace(0, len(frames) - 1, max_cols - 1)]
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


def watch(node, states: list, rewards: dict) -> None:
    """Subscribe ``node`` to ``cell_state`` (appended to ``states``) and ``reward`` (into ``rewards`` by stamp).

    Both with transient-local readers and a queue (``contract.LATCHED_QUEUE``): a volatile reader loses what
    perception published before its writer had matched the reader, which was a whole first episode of rewards
    (1 demo in 40, before this)."""
    from kuka_cell_msgs.msg import CellState, Reward

    from kuka_cell.base import contract

    node.create_subscription(CellState, contract.CELL_STATE, states.append, contract.LATCHED_QUEUE)
    node.create_subscription(Reward, contract.REWARD,
                             lambda m: rewards.__setitem__((m.header.stamp.sec, m.header.stamp.nanosec), m),
                             contract.LATCHED_QUEUE)


DRAIN_S = 0.5
"""Seconds the demo keeps taking messages for the bag after the last episode, before it stops the processes."""
WARM_UP_S = 20.0
"""Seconds of warm-up episodes the demo runs at most until its bag recorder has agent_node's first command."""


def main(args=None, prog="kuka-cell demo") -> int:
    parser = argparse.ArgumentParser(prog=prog, description=DESCRIPTION)
    parser.add_argument("--world", choices=("kuka", "reacher"), default="kuka")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--max-steps", type=int, default=0, help="observations per episode (0: the policy's own)")
    parser.add_argument("--seed", type=int, default=1, help="episode k uses seed + k")
    parser.add_argument("--order", default="sim,perception,agent",
                        help="start order of the three processes, e.g. agent,perception,sim")
    parser.add_argument("--out", type=Path, default=None, help="folder for the bag, strip and logs "
                        "(default runs/demo/<time>)")
    parser.add_argument("--no-bag", action="store_true", help="do not record a bag")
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

    from kuka_cell.apps.graph import POLICY, VAE, visual_loop
    from kuka_cell.base import contract
    from kuka_cell.sim.config import reach_success_tolerance

    vae, policy = opts.vae or VAE[opts.world], opts.policy or POLICY[opts.world]
    missing = [str(p) for p in (vae, policy / "model.zip" if policy.is_dir() else policy) if not Path(p).exists()]
    if missing:
        print(f"{prog}: missing model(s): {', '.join(missing)}", file=sys.stderr)
        return 2
    card = json.loads((policy / "card.json").read_text()) if (policy / "card.json").exists() else {}
    max_steps = opts.max_steps or int(card.get("config", {}).get("max_steps", 20))
    goal_mode = opts.goal or card.get("config", {}).get("goal", "fixed")
    specs = {s.name.split("_")[0]: s for s in visual_loop(opts.world, max_steps, opts.seed, vae, policy, goal_mode)}
    order = [x.strip() for x in opts.order.split(",")]
    if sorted(order) != sorted(specs):
        print(f"{prog}: --order must name sim, perception and agent once each", file=sys.stderr)
        return 2
    out = opts.out or Path("runs") / "demo" / time.strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    logs = out / "logs"
    logs.mkdir(exist_ok=True)

    import rclpy
    from kuka_cell_msgs.msg import CellState
    from kuka_cell_msgs.srv import ResetCell
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from kuka_cell.base import convert

    cameras = contract.KUKA_CAMERAS if opts.world == "kuka" else contract.REACHER_CAMERAS
    procs: dict[str, subprocess.Popen] = {}
    context = rclpy.Context()
    rclpy.init(context=context)
    ns = opts.namespace
    node = Node("visual_demo", context=context, namespace=ns or None)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    recorder = rec_node = None
    states: list = []
    rewards: dict[tuple, object] = {}  # Reward messages by stamp
    images: dict[tuple, dict] = {}
    goal: dict = {}
    watch(node, states, rewards)
    record_images = {"on": True}

    def on_image(cam, msg, is_goal):
        if is_goal:
            goal[cam] = convert.image_array(msg)
        elif record_images["on"]:
            images.setdefault((msg.header.stamp.sec, msg.header.stamp.nanosec), {})[cam] = convert.image_array(msg)

    for cam in cameras:
        node.create_subscription(Image, f"{cam}/image_raw", lambda m, c=cam: on_image(c, m, False), contract.SENSOR)
        node.create_subscription(Image, f"goal/{cam}/image_raw", lambda m, c=cam: on_image(c, m, True),
                                 contract.LATCHED)
    reset = node.create_client(ResetCell, contract.RESET_SERVICE)
    deadline = time.monotonic() + opts.timeout
    results, frames = [], []
    interrupted = False

    def check_alive():
        for name, p in procs.items():
            if p.poll() is not None:
                raise ProcessDied(f"{specs[name].name} (pid {p.pid}) exited with code {p.returncode}:\n"
                                  + _tail(logs / f"{specs[name].name}.log"))

    def spin(cond, timeout: float, what: str):
        end = min(deadline, time.monotonic() + timeout)
        while not cond():
            if time.monotonic() > end:
                raise TimeoutError(f"timed out waiting for {what}")
            executor.spin_once(timeout_sec=0.02)
            check_alive()

    command_topic = contract.GRIPPER_SHIFT if opts.world == "kuka" else contract.JOINT_SHIFT
    try:
        if not opts.no_bag:
            from kuka_cell.apps.bag.record import Recorder

            rec_node = Node("demo_bag_record", context=context, namespace=ns or None)
            executor.add_node(rec_node)
            topics = [contract.CELL_STATE, contract.LATENT, contract.GOAL_LATENT, contract.REWARD, contract.EPISODE_EVENTS,
                      command_topic, contract.JOINT_STATES]
            topics += [f"{c}/image_raw" for c in cameras] + [f"goal/{c}/image_raw" for c in cameras]
            # the commands are volatile and not re-sent: their reader is made before agent_node exists, so the
            # agent's writer matches it when it is created (a reader made on discovery missed an episode's first
            # commands under load); the other topics are latched or re-sent on a match (below)
            msgtype, profile = contract.TOPICS[command_topic]
            pkg, type_name = msgtype.split("/")
            recorder = Recorder(rec_node, str(out / "bag"), topics=topics, discovery_period=0.1,
                                declared={command_topic: (f"{pkg}/msg/{type_name}", contract.PROFILES[profile])})
        for name in order:
            procs[name] = _start(specs[name], logs, ns)
        print(f"demo: the visual loop, {opts.world}: " + ", ".join(f"{specs[n].name} pid {procs[n].pid}" for n in order)
              + f" (started in this order)\n  VAE {vae}\n  policy {policy}\n  logs {logs}")
        spin(lambda: reset.service_is_ready(), 120.0, "sim_node's reset service")
        spin(lambda: node.count_publishers(contract.LATENT) > 0 and node.count_publishers(command_topic) > 0,
             120.0, "perception_node and agent_node")
        # A publisher counted here is matched on this reader's side; perception's writer may not know this reader
        # yet. Its latched reward of the sim's first observation (encoded once the goal came) arriving proves it does.
        try:
            spin(lambda: len(rewards) > 0, 30.0, "perception_node's first reward")
        except TimeoutError:
            print("demo: warning: no reward from perception_node after 30 s; the first episode may lack rewards",
                  file=sys.stderr)
        if recorder is not None:  # every topic subscribed (and matched) before the first episode: a complete bag
            spin(lambda: len([c for c in recorder.connections.values() if c is not None]) == len(topics)
                 and all(sub.get_publisher_count() > 0 for sub in recorder._subs), 60.0, "the bag recorder")
            # A subscription that counts its publisher is matched on the reader's side only; the camera
            # streams are best effort, so a writer that has not matched the recorder yet sends it nothing
            # (seen under load: a bag without the first episode's first images). sim_node answers a writer-side
            # match by publishing the current step's images again, so the recorder holding one image per
            # camera proves that the writer knows it.
            live = [rec_node.resolve_topic_name(f"{c}/image_raw") for c in cameras]
            try:
                spin(lambda: all(recorder.counts.get(t, 0) > 0 for t in live), 10.0, "the recorder's first images")
            except TimeoutError:
                print("demo: warning: the recorder has no camera image yet after 10 s; the bag may lack the "
                      "first images", file=sys.stderr)
            # The commands are volatile and nothing re-sends them, and a reader counting its publisher proves only
            # its own side of the match: agent_node's writer may learn of the recorder seconds later (seen: a bag
            # without the first episode's commands, though the recorder's reader existed before the agent did).
            # A command in the recorder proves the writer side, so warm-up episodes (seeds above the demo's, not
            # counted) run until one is in.
            cmd = rec_node.resolve_topic_name(command_topic)
            end, warm = time.monotonic() + WARM_UP_S, 0
            while recorder.counts.get(cmd, 0) == 0 and time.monotonic() < end:
                warm += 1
                future = reset.call_async(ResetCell.Request(use_seed=True, seed=opts.seed + 1000 + warm))
                spin(future.done, 30.0, "a warm-up reset")
                step_end = time.monotonic() + 1.0
                spin(lambda t=step_end: recorder.counts.get(cmd, 0) > 0 or time.monotonic() > t, 2.0, "a warm-up command")
            if recorder.counts.get(cmd, 0) == 0:
                print(f"demo: warning: the recorder has no command after {WARM_UP_S:g} s; the bag may lack the first "
                      "episode's commands", file=sys.stderr)
            elif warm:
                print(f"demo: {warm} warm-up episode(s) until the bag recorder had agent_node's commands (not counted)")
        for ep in range(opts.episodes):
            states.clear()
            rewards.clear()
            future = reset.call_async(ResetCell.Request(use_seed=True, seed=opts.seed + ep))
            spin(future.done, 30.0, "the reset")
            if not future.result().success:
                print(f"demo: reset failed: {future.result().message}")
                return 1
            episode_id = future.result().episode_id
            t0, shown, first = time.monotonic(), 0, None
            print(f"episode {ep + 1} (seed {opts.seed + ep}):")

            def ours(episode_id=episode_id):
                return [s for s in states if s.episode_id == episode_id]

            while True:
                spin(lambda shown=shown: any(s.status != CellState.STATUS_RUNNING for s in ours())
                     or any(s.step > shown and (s.header.stamp.sec, s.header.stamp.nanosec) in rewards for s in ours()),
                     60.0, f"step {shown + 1} of episode {ep + 1}")
                for s in ours():
                    key = (s.header.stamp.sec, s.header.stamp.nanosec)
                    if s.step > shown and key in rewards:
                        r = rewards[key]
                        first = first or r
                        shown = s.step
                        print(f"  step {s.step:3d}  latent distance {r.distance:8.4f}  reward {r.reward:+10.4f}",
                              flush=True)
                        if ep == 0:
                            frames.append({"step": s.step, "distance": r.distance, "key": key})
                last = ours()[-1]
                if last.status != CellState.STATUS_RUNNING:
                    break
            key = (last.header.stamp.sec, last.header.stamp.nanosec)
            try:  # the last observation's reward (perception encodes it after the sim has published it)
                spin(lambda key=key: key in rewards, 10.0, "the last reward")
            except TimeoutError:
                pass
            final = rewards.get(key)
            if final is not None and last.step > shown:
                print(f"  step {last.step:3d}  latent distance {final.distance:8.4f}  reward {final.reward:+10.4f}")
                if ep == 0:
                    frames.append({"step": last.step, "distance": final.distance, "key": key})
            g, p = last.goal, last.gripper_pose.position
            off = float(np.linalg.norm([p.x - g.x, p.y - g.y, p.z - g.z]))
            ok = off <= reach_success_tolerance(opts.world)
            results.append({"episode": ep + 1, "seed": opts.seed + ep, "success": ok, "steps": int(last.step - 1),
                            "initial_latent_distance": first.distance if first else None,
                            "final_latent_distance": final.distance if final else None,
                            "final_state_distance_m": off, "wall_s": round(time.monotonic() - t0, 2)})
            print(f"  -> {'at the goal' if ok else 'not at the goal'}: final state {off:.3f} m from it; latent distance "
                  f"{results[-1]['initial_latent_distance'] or float('nan'):.3f} -> "
                  f"{results[-1]['final_latent_distance'] or float('nan'):.3f}; {time.monotonic() - t0:.1f} s")
            if ep == 0:
                record_images["on"] = False
                for f in frames:
                    f["images"] = images.get(f.pop("key"), {})
                if goal and frames:
                    print(f"demo: strip of episode 1 -> {write_strip(frames, dict(goal), cameras, out / 'strip.png')}")
        n = len(results)
        ok = sum(r["success"] for r in results)
        init = [r["initial_latent_distance"] for r in results if r["initial_latent_distance"] is not None]
        fin = [r["final_latent_distance"] for r in results if r["final_latent_distance"] is not None]
        print(f"demo: {ok}/{n} episodes ended at the goal (state space); mean latent distance "
              f"{np.mean(init) if init else float('nan'):.3f} -> {np.mean(fin) if fin else float('nan'):.3f} "
              f"(three processes: sim_node, perception_node, agent_node)")
        (out / "results.json").write_text(json.dumps({"world": opts.world, "episodes": results, "vae": str(vae),
                                                      "policy": str(policy)}, indent=2) + "\n")
        return 0
    except ProcessDied as exc:
        print(f"demo: {exc}\ndemo: stopping the other processes", file=sys.stderr)
        return 1
    except TimeoutError as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        interrupted = True
        print("\ndemo: interrupted; stopping the three processes", file=sys.stderr)
        return 130
    finally:
        from kuka_cell.agent.graph_env import stop_cells

        if recorder is not None:
            # the recorder shares this executor, which runs one ready callback per spin_once: the waits above stop
            # spinning as soon as their own message is in, so the last command may still sit unread in the
            # recorder's queue (seen: a bag one joint_shift short). Take what is in flight before the cells stop
            end = time.monotonic() + DRAIN_S
            try:
                while time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.02)
            except KeyboardInterrupt:
                pass
        stop_cells(list(procs.values()), timeout=15.0)
        if recorder is not None:
            rep = recorder.close()
            print(f"demo: bag {rep['path']}: {rep['total']} messages" + (" (closed after Ctrl-C)" if interrupted else ""))
        executor.shutdown()
        for n_ in (node, rec_node):
            if n_ is not None:
                n_.destroy_node()
        rclpy.try_shutdown(context=context)


if __name__ == "__main__":
    raise SystemExit(main())
