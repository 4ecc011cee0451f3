"""``kuka-cell``: one command line for every node and tool of the cell.

Each subcommand runs the same ``main`` as its ``ros2 run kuka_cell <executable>`` twin;
arguments after the subcommand (including ``--ros-args ...``) are passed through.
"""
from __future__ import annotations

import importlib
import sys

from cell_base import signals

# subcommand -> (module with main(args, prog), ros2 run executable or "", summary)
COMMANDS = {
    "sim": ("kuka_sim.ros.sim_node", "sim_node",
            "the simulator node: Kuka/Reacher world, cameras, features, reset/step services"),
    "perception": ("perception_vae.ros.perception_node", "perception_node", "the perception node: images -> latent and reward"),
    "agent": ("rl_agent.ros.agent_node", "agent_node", "the agent node: observations -> gripper_shift commands"),
    "arm-bridge": ("arm_bridge.ros.arm_bridge_node", "arm_bridge_node", "the arm bridge: gripper_shift -> a real arm's "
                   "TwistStamped (MoveIt Servo) or JointTrajectory (ros2_control), with workspace, speed, timeout and "
                   "emergency-stop limits"),
    "bag-record": ("cell_apps.bag.record", "bag_record", "record topics to a rosbag2 bag (MCAP or sqlite3)"),
    "bag-play": ("cell_apps.bag.play", "bag_play", "play a rosbag2 bag into the graph"),
    "bag-repair": ("cell_apps.bag.repair", "", "rebuild metadata.yaml of a bag whose recorder was killed"),
    "topic": ("cell_apps.topic", "", "the topics of the graph: list, info, echo, hz (the everyday ros2 topic)"),
    "node": ("cell_apps.node", "", "the nodes of the graph: list (ros2 node list)"),
    "view": ("cell_apps.view", "", "the running cell or a recorded bag in a browser: cameras, reconstructions, "
             "latent distance and reward plots, events and a 3D scene (rerun's web viewer)"),
    "dataset": ("cell_apps.dataset", "", "datasets for the VAE: 'dataset from-bag BAG OUT'"),
    "demo": ("cell_apps.demo", "", "the visual loop: sim_node + perception_node + agent_node (bundled VAE and "
             "policy) as three processes"),
    "demo-features": ("cell_apps.demo_features", "", "the Chapter 3 loop: sim_node + agent_node (bundled feature "
                      "policy), two processes"),
    "collect": ("perception_vae.collect", "", "collect (o_t, a_t, o_t+1) image triples from the simulator for the VAEs"),
    "train-vae": ("perception_vae.train", "", "train the vanilla or the action-regularised VAE on triples"),
    "export-vae": ("perception_vae.export", "", "a deployable copy of a VAE checkpoint (no optimiser state)"),
    "eval-vae": ("perception_vae.evaluate", "", "held-out error, latent-structure metrics and Figures 4.4/4.5 of VAEs"),
    "train-agent": ("rl_agent.train", "", "train a PPO, DDPG, SAC or TQC policy on the cell's features or VAE latents "
                    "(in-process, through the graph, or a seed sweep on Ray)"),
    "evaluate": ("thesis_harness.evaluate", "", "evaluate a policy over many episodes; the thesis's table rows beside ours"),
    "select-policy": ("rl_agent.selection", "", "the best checkpoint of a run by a deterministic evaluation on its "
                      "training cell, kept as RUN/best"),
    "time-to-result": ("thesis_harness.time_to_result", "", "learners compared by success against env steps and "
                       "against wall time, over their seeds"),
    "bundle-policy": ("thesis_harness.bundle_policy", "", "copy a trained policy (a run, or RUN/best) into the package's "
                      "models with its card"),
    "results": ("thesis_harness.results", "", "write the results pages docs/results/chapter3.md and chapter4.md from "
                "the bundled models' cards and the kept command outputs"),
    "reproduce": ("thesis_harness.reproduce", "", "train and evaluate what a thesis table needs (Tables 3.2, 3.4, 3.5 "
                  "and 4.2; --budget small|full)"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: kuka-cell <command> [args...]   (kuka-cell <command> --help for its options)", "",
             "commands:"]
    for name, (_, exe, summary) in COMMANDS.items():
        twin = f"  [ros2 run kuka_cell {exe}]" if exe else ""
        lines.append(f"  {name:<{width}}  {summary}{twin}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:  # a command is missing: the usage, as an error
        print(f"kuka-cell: no command given\n\n{usage()}", file=sys.stderr)
        return 2
    if argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"kuka-cell: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(COMMANDS[name][0])
    except ImportError as exc:
        missing = getattr(exc, "name", None) or str(exc)
        print(f"kuka-cell: cannot load {name!r}: module {missing!r} is missing from this environment.\n"
              f"kuka-cell: what to do: run scripts/setup.sh (it builds kuka_cell_msgs and installs the dependencies)",
              file=sys.stderr)
        return 2
    signals.take_over()  # from here the command's own clean stop takes Ctrl-C and SIGTERM
    try:
        return int(module.main(rest, prog=f"kuka-cell {name}") or 0)
    except KeyboardInterrupt:  # a signal before the command's own handling began: a clean stop all the same
        return 0


if __name__ == "__main__":
    sys.exit(main())
