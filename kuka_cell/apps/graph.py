"""The visual loop's graph: which nodes, with which parameters. One list for the pip orchestrator and the launch file.

``kuka-cell demo`` (``kuka_cell.apps.demo``) starts each entry as its own process
(``python -m <module> --ros-args -p ...``, exactly what ``kuka-cell sim|perception|agent``
run); ``launch/visual_loop.launch.py`` turns the same entries into ``launch_ros`` Nodes
(``ros2 launch`` on a full ROS install). Change a parameter here and both follow.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from kuka_cell.agent.bundled import BUNDLED_LATENT, MODELS
from kuka_cell.perception.bundled import BUNDLED_VAE

VAE = BUNDLED_VAE
POLICY = {world: MODELS / name for world, name in BUNDLED_LATENT.items()}


@dataclass
class NodeSpec:
    name: str
    """What the demo calls it (and the ROS node's name)."""
    module: str
    """The Python module whose ``main`` runs the node (what ``kuka-cell <command>`` runs)."""
    executable: str
    """The ROS executable (``ros2 run kuka_cell <executable>``)."""
    parameters: dict = field(default_factory=dict)
    package: str = "kuka_cell"
    """The ROS package."""

    def ros_args(self) -> list[str]:
        return ["--ros-args"] + param_args(self.parameters)


def param_args(parameters: dict) -> list[str]:
    """``-p name:=value`` arguments for ``--ros-args`` (booleans as ROS writes them: true/false)."""
    out = []
    for k, v in parameters.items():
        out += ["-p", f"{k}:={str(v).lower() if isinstance(v, bool) else v}"]
    return out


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
    from kuka_cell.agent.policy import sim_parameters

    sim.update(sim_parameters(policy))  # the cell the policy was trained on (its card's grasp point)
    return [NodeSpec("sim_node", "kuka_cell.sim.sim_node", "sim_node", sim),
            NodeSpec("perception_node", "kuka_cell.perception.perception_node", "perception_node",
                     {"checkpoint": str(vae)}),
            NodeSpec("agent_node", "kuka_cell.agent.agent_node", "agent_node", {"policy": str(policy)})]
