"""Cells for training through the graph, as processes: ``launch_cells`` starts N ``sim_node`` processes (with a
``perception_node`` beside each for latent policies) in namespaces ``/cell1`` .. ``/cellN``; ``kuka-cell
train-agent --cells N`` trains over them (``rl_agent.ros.graph_env``)."""
from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

from cell_base.processes import NodeSpec, logs_of, package_node, start_logged, stop_all
from kuka_sim.config import CONFIG_FIELDS
from rl_agent.ros.graph_env import GraphError

stop_cells = stop_all


def cell_parameters(env_kwargs: dict, vae: str | None = None) -> dict:
    """The sim_node parameters of a cell that serves ``env_kwargs`` (every CellConfig field in it)."""
    params = {k: v for k, v in env_kwargs.items() if k in CONFIG_FIELDS}
    if vae:
        params["observation_space"] = "none"  # the features topic is not used; the cameras are
    return params


def cell_nodes(env_kwargs: dict, vae: str | None = None, busy_wait_us: int = 0,
               engine: str = "auto") -> list[NodeSpec]:
    """The nodes of one training cell: a lockstep sim_node that the env resets itself (``auto_reset`` off), without
    images, or, with ``vae``, with images and a perception_node beside it (its encoder on ``engine``)."""
    sim = {"auto_reset": False, "publish_images": "auto" if vae else "never", **cell_parameters(env_kwargs, vae)}
    nodes = [package_node("sim_node", sim)]
    if vae:
        nodes.append(package_node("perception_node", {"checkpoint": vae, "busy_wait_us": int(busy_wait_us), "engine": engine}))
    return nodes


def launch_cells(n: int, env_kwargs: dict, prefix: str = "/cell", vae: str | None = None,
                 log_dir: str | Path | None = None, busy_wait_us: int = 0,
                 cpus: list[int] | None = None, engine: str = "auto") -> tuple[list[str], list[subprocess.Popen]]:
    """Start the nodes of n cells (:func:`cell_nodes`, ``engine`` their perception_nodes') in namespaces
    prefix1..prefixN.

    Each process logs to its own file in ``log_dir`` (a new temporary folder by default; the path is
    ``proc.log_path``, :func:`cell_logs` gives their tails). ``cpus`` (from
    :func:`rl_agent.workers.pinned`): the CPU each cell's processes are pinned to."""
    log_dir = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="kuka_cells_"))
    log_dir.mkdir(parents=True, exist_ok=True)
    if cpus is not None and len(cpus) != n:
        raise ValueError(f"{n} cells need {n} CPUs, got {cpus}")
    names, procs = [], []
    for i in range(1, n + 1):
        ns = f"{prefix}{i}"
        for node in cell_nodes(env_kwargs, vae, busy_wait_us, engine):
            log = log_dir / f"{ns.strip('/').replace('/', '_')}_{node.name}.log"
            procs.append(start_logged(node.command(ns), log, None if cpus is None else cpus[i - 1],
                                      stdout_to_log=False))
        names.append(ns)
    return names, procs


def cell_logs(procs: list[subprocess.Popen], lines: int = 15) -> str:
    """The last ``lines`` lines of each launched process's log, with its exit status (for error messages)."""
    return logs_of(procs, lines)


def with_cell_logs(exc: GraphError, procs: list[subprocess.Popen]) -> GraphError:
    """``exc`` with the launched processes' log tails appended (read before they are stopped)."""
    return GraphError(f"{exc}\nthe cells' logs:\n{cell_logs(procs)}")
