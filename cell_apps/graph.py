"""The visual loop's graph: which nodes, with which parameters. One list for the pip orchestrator and the launch file.

``kuka-cell demo`` (``cell_apps.demo``) starts each entry as its own process
(``python -m <module> --ros-args -p ...``, exactly what ``kuka-cell sim|perception|agent``
run); ``launch/visual_loop.launch.py`` turns the same entries into ``launch_ros`` Nodes
(``ros2 launch`` on a full ROS install). Change a parameter here and both follow.
"""
from __future__ import annotations

import urllib.parse
from pathlib import Path

from cell_base.processes import NodeSpec, package_node
from cell_base.ros import contract
from kuka_sim.config import TASK_RULES
from perception_vae.bundled_models import BUNDLED_VAE
from rl_agent.bundled_models import BUNDLED, BUNDLED_LATENT, MODELS, bundled_policy
from rl_agent.policy import sim_parameters

VAE = BUNDLED_VAE
VIEW_PORT, DATA_PORT = 9090, 9876
"""``kuka-cell view``'s ports (rerun's own defaults): its web viewer, and the data server the viewer reads."""
POLICY = {world: MODELS / name for world, name in BUNDLED_LATENT.items()}


def vae_image_size(path: Path, default: int = 128) -> int:
    """The image size a VAE checkpoint takes (the cameras must render it); ``default`` if it cannot be read."""
    try:
        import torch

        return int(torch.load(path, map_location="cpu", weights_only=True)["config"]["image_size"])
    except Exception:  # a missing or damaged checkpoint: perception_node will say what is wrong with it
        return default


def visual_loop(world: str = "kuka", max_steps: int = 20, seed: int = 1, vae: Path | None = None,
                policy: Path | None = None, goal: str = "fixed") -> list[NodeSpec]:
    """sim_node (lockstep, goal-image reach, episodes run to max_steps; one ``fixed`` goal, or a ``random`` goal
    per episode for a goal-conditioned policy), perception_node, agent_node."""
    if goal not in ("fixed", "random"):
        raise ValueError(f"goal must be fixed or random, got {goal!r}")
    vae = Path(vae or VAE[world])
    policy = Path(policy or POLICY[world])
    sim = {"world": world, "task": "reach", "layout": "free", "goal": goal, "reach_terminate": False,
           "observation_space": "none", "max_steps": max_steps, "auto_reset": False, "seed": seed,
           "image_size": vae_image_size(vae)}

    sim.update(sim_parameters(policy))  # the cell the policy was trained on (its card's grasp point)
    return [package_node("sim_node", sim),
            package_node("perception_node", {"checkpoint": str(vae)}),
            package_node("agent_node", {"policy": str(policy)})]


REAL_CELL_COMMANDS = ("twist", "trajectory", "gripper_shift")
"""How the rehearsal's agent drives the arm: through the arm bridge's TwistStamped or JointTrajectory, or
gripper_shift straight into the simulator (the same episodes without the bridge, for comparison)."""
REAL_CELL_RATE_HZ = 10.0
"""The rehearsal's realtime step rate (a real arm does not wait for the agent)."""


def real_cell_loop(world: str = "kuka", max_steps: int = 20, seed: int = 1, vae: Path | None = None,
                   policy: Path | None = None, goal: str = "fixed", command: str = "twist") -> list[NodeSpec]:
    """The rehearsal of a real cell: :func:`visual_loop`'s nodes with sim_node in the real-cell profile (realtime,
    its ground truth under ``evaluation/``), agent_node in its real-cell mode (its own episodes) and, for
    ``twist`` or ``trajectory``, the arm bridge between them."""
    if command not in REAL_CELL_COMMANDS:
        raise ValueError(f"command must be one of {REAL_CELL_COMMANDS}, got {command!r}")
    sim, perception, agent = visual_loop(world, max_steps, seed, vae, policy, goal)
    sim.parameters.update(profile="real", mode="realtime", rate_hz=REAL_CELL_RATE_HZ)
    agent.parameters.update(cell="real", max_steps=max_steps)
    nodes = [sim, perception, agent]
    if command != "gripper_shift":
        # use_sim_time: the bridge judges joint_states' stamps against the simulator's clock
        bridge = {"output": command, "period": 1.0 / REAL_CELL_RATE_HZ, "use_sim_time": True}
        grasp_point = sim_parameters(agent.parameters["policy"]).get("grasp_point")
        if grasp_point is not None:
            bridge["grasp_point"] = grasp_point
        spec = package_node("arm_bridge_node", bridge)
        spec.remaps["/clock"] = contract.CLOCK  # the simulator's clock in the loop's namespace, not the global one
        nodes.append(spec)
    return nodes


def feature_policy(task: str, layout: str) -> tuple[str, Path] | None:
    """(feature space, run dir) of the first bundled feature policy for ``task`` on ``layout`` (Place policies are
    bundled per layout: absolute or relative), or None."""
    for (t, space), name in BUNDLED.items():
        path = bundled_policy(t, space)
        per_layout = TASK_RULES[task].policy_per_layout
        if t == task and path is not None and (not per_layout or name.split("-")[1][:3] == layout[:3]):
            return space, path
    return None


def feature_loop(task: str, layout: str, tower_height: int, policy: Path | None, space: str = "sens") -> list[NodeSpec]:
    """The Chapter 3 loop's nodes: a lockstep sim_node that the demo resets (``auto_reset`` off) and, with a
    ``policy``, the agent_node that drives it; the sim runs the cell the policy was trained on."""
    sim = {"task": task, "layout": layout, "tower_height": tower_height, "observation_space": space,
           "auto_reset": False}
    if policy is None:
        return [package_node("sim_node", sim)]
    sim.update(sim_parameters(policy))
    return [package_node("sim_node", sim),
            package_node("agent_node", {"policy": str(policy)})]


def viewer_url(web_port: int, data_uri: str) -> str:
    """The address of the web viewer on ``web_port``, reading the data server at ``data_uri``."""
    return f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(data_uri, safe='')}"


def data_uri(grpc_port: int) -> str:
    """The address of the data server (rerun's relay) on ``grpc_port`` of this machine."""
    return f"rerun+http://127.0.0.1:{grpc_port}/relay"
