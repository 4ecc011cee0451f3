"""Experiment grids as Ray tasks: ``kuka-cell train-agent --seeds ... --ray auto|ADDRESS`` and ``kuka-cell
reproduce ... --ray auto|ADDRESS`` train their runs as tasks of a Ray cluster, each asking for the CPUs its
environments use, each writing its run directory (checkpoints, card, TensorBoard logs) where a local run would.

- ``--ray auto`` starts a Ray of this machine only, on the loopback address, with its files in the cache
  (``cell_base.paths.cache_root()/ray``; its session in the temporary folder where the cache's path is too long
  for Ray's sockets), and stops it at the end.
- ``--ray ADDRESS`` (``HOST:6379``, or ``ray://HOST:10001``) joins a running cluster (``ray start --head`` on one
  machine, ``ray start --address HEAD:6379`` on the others). Its tasks write to the same path on whichever machine
  runs them: give the machines the project at the same path on a shared file system (docs/training.md).

Without ``--ray`` nothing changes: the runs train one after the other in this process. Ctrl-C cancels every task
as Ctrl-C stops a local run: each saves its policy and card, marked interrupted, and ``--resume`` (or the same
``reproduce`` command) continues it.
"""
from __future__ import annotations

import importlib
import os
import secrets
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from cell_base.paths import cache_root

LOCAL = "auto"
"""``--ray auto``: a Ray of this machine only."""


@dataclass
class Task:
    """One run of a grid: ``function`` (``"module:name"``) called with ``kwargs`` in a Ray worker that holds
    ``cpus`` CPUs, named ``name`` in the log."""

    name: str
    function: str
    kwargs: dict = field(default_factory=dict)
    cpus: int = 1


def cpus_for(n_envs: int) -> int:
    """A run's in-process environments, and so the CPUs its task asks for: ``n_envs``, or (0) one per core."""
    return n_envs or os.cpu_count() or 1


def call(function: str, kwargs: dict, cwd: str):
    """What a Ray worker runs: ``function(**kwargs)`` in the driver's working directory (relative run paths land
    where a local run puts them)."""
    os.chdir(cwd)
    module, name = function.split(":")
    return getattr(importlib.import_module(module), name)(**kwargs)


def start(address: str) -> None:
    """Start a local Ray (``auto``) or join the cluster at ``address``."""
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports from a lab's machines
    if address == LOCAL:
        files = cache_root() / "ray"
        files.mkdir(parents=True, exist_ok=True)
        os.environ.setdefault("RAY_AUTH_TOKEN_PATH", str(local_token(files / "auth_token")))  # not ~/.ray
        ray.init(address="local", _node_ip_address="127.0.0.1", include_dashboard=False, _temp_dir=str(session_dir(files)),
                 num_cpus=os.cpu_count(), log_to_driver=True, configure_logging=False)
    else:
        ray.init(address=address, log_to_driver=True, configure_logging=False)


SOCKET_ROOM = 40
"""The longest folder Ray's session files may go under: its sockets (``<folder>/session_<time>_<pid>/sockets/
plasma_store``, some 67 characters more) must stay within the 107 bytes of a Unix socket's path."""


def session_dir(files: Path) -> Path:
    """Where a local Ray keeps its session: ``files`` (in the cache), or where that path is too long for Ray's
    sockets, a folder of this user's in the temporary folder."""
    if len(str(files)) <= SOCKET_ROOM:
        return files
    short = Path(tempfile.gettempdir()) / f"kuka_cell-ray-{os.getuid()}"
    short.mkdir(mode=0o700, exist_ok=True)
    return short


def local_token(path: Path) -> Path:
    """The token of this machine's own Ray (it authenticates its processes to each other), made once, readable by
    its owner only."""
    if not path.exists() or not path.read_text().strip():
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(32))
    return path


def run(tasks: list[Task], address: str, log=print) -> list:
    """Run ``tasks`` on the Ray at ``address`` (see :func:`start`) and return their results, in order. Ctrl-C
    cancels the tasks gently (each sees a KeyboardInterrupt, saves and returns) and waits for them."""
    import ray

    start(address)
    try:
        remote = ray.remote(call)
        refs = [remote.options(num_cpus=t.cpus, name=t.name).remote(t.function, t.kwargs, str(Path.cwd()))
                for t in tasks]
        log(f"grid: {len(tasks)} tasks on Ray ({ray.cluster_resources().get('CPU', 0):g} CPUs): "
            + ", ".join(f"{t.name} ({t.cpus} CPU{'s' if t.cpus != 1 else ''})" for t in tasks))
        try:
            return ray.get(refs)
        except KeyboardInterrupt:
            log("grid: interrupted; every task saves what it has ...")
            for ref in refs:
                ray.cancel(ref, force=False)
            return [_result_or_none(ref) for ref in refs]
    finally:
        ray.shutdown()


def _result_or_none(ref):
    import ray

    try:
        return ray.get(ref)
    except (ray.exceptions.TaskCancelledError, ray.exceptions.RayTaskError):
        return None
