"""Where the cell's files live: the folder that holds the package (bundled models are named relative to it in
model cards), and the cache folder for derived files (low-polygon meshes, exported encoder graphs)."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

PACKAGE_PARENT = Path(__file__).resolve().parents[2]
"""The folder holding the ``kuka_cell`` package: the repository in a source checkout, site-packages in an install.
Model cards name bundled models relative to it (``kuka_cell/perception/models/kuka-action/model.pt``)."""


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


def package_relative(path) -> Path:
    """``path`` as given when it exists or is absolute, else resolved against :data:`PACKAGE_PARENT` when it names
    a file there (a bundled model named by a card), else as given."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    return PACKAGE_PARENT / p if (PACKAGE_PARENT / p).exists() else p
