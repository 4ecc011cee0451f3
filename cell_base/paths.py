"""Where the cell's files live: the folder that holds the package (bundled models are named relative to it in
model cards), and the cache folder for derived files (low-polygon meshes, exported encoder graphs)."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

PACKAGE_PARENT = Path(__file__).resolve().parents[1]
"""The folder holding the project's Python packages (``cell_base``, ``kuka_sim``, ...): the repository in a source
checkout, site-packages in an install. Model cards name bundled models relative to it
(``perception_vae/models/kuka-action/model.pt``)."""

MOVED = {"kuka_cell/perception/models/": "perception_vae/models/", "kuka_cell/agent/models/": "rl_agent/models/"}
"""Where the bundled models lived before 0.3.0: a card or config written then names them so."""


def cache_root() -> Path:
    """``KUKA_CELL_CACHE``, else ~/.cache/kuka_cell, else (no writable home) the temporary folder."""
    if os.environ.get("KUKA_CELL_CACHE"):
        return Path(os.environ["KUKA_CELL_CACHE"])
    root = Path.home() / ".cache" / "kuka_cell"
    try:
        root.mkdir(parents=True, exist_ok=True)
        return root if os.access(root, os.W_OK) else Path(tempfile.gettempdir()) / "kuka_cell"
    except OSError:
        return Path(tempfile.gettempdir()) / "kuka_cell"


def contain_files() -> None:
    """Keep what the libraries write inside the project's cache: ROS 2's log files (``python_<pid>_<t>.log``, one
    per process) go to the cache's ``ros_log/`` (``ROS_LOG_DIR``), matplotlib's font list to its ``matplotlib/``
    (``MPLCONFIGDIR``), and onnxruntime's telemetry (a queue under ``~/.cache/Microsoft``) is off
    (``ORT_DISABLE_TELEMETRY``); each unless it is set already. Run when ``cell_base`` is imported, so before any
    rclpy.init, matplotlib or onnxruntime import of the package's processes."""
    os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
    for var, folder in (("ROS_LOG_DIR", "ros_log"), ("MPLCONFIGDIR", "matplotlib")):
        if var not in os.environ:
            os.environ[var] = str(cache_root() / folder)


def package_relative(path) -> Path:
    """``path`` as given when it exists or is absolute, else resolved against :data:`PACKAGE_PARENT` when it names
    a file there (a bundled model named by a card, also by its path before 0.3.0: :data:`MOVED`), else as given."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    moved = next((Path(new + str(p)[len(old):]) for old, new in MOVED.items() if str(p).startswith(old)), p)
    return PACKAGE_PARENT / moved if (PACKAGE_PARENT / moved).exists() else p
