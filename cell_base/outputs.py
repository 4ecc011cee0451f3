"""Output paths checked before a long run, so that a typo in one is reported at once, in one line, instead
of as a traceback after the results were computed (and lost)."""
from __future__ import annotations

from pathlib import Path


def output_file_problem(path) -> str | None:
    """Why ``path`` cannot be written as an output file, or None. A file that did not exist is created
    and removed again to find out."""
    path = Path(path)
    if path.is_dir():
        return f"cannot write {path}: it is a folder"
    if not path.parent.is_dir():
        return f"cannot write {path}: folder {path.parent} does not exist"
    existed = path.exists()
    try:
        with open(path, "a"):
            pass
    except OSError as exc:
        return f"cannot write {path}: {exc.strerror or exc}"
    if not existed:
        path.unlink(missing_ok=True)
    return None


def output_dir_problem(path) -> str | None:
    """Why the folder ``path`` cannot be created (with its parents) and written into, or None. It exists
    afterwards when it could be made."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        return f"cannot create the folder {path}: a file of that name exists"
    except OSError as exc:
        return f"cannot create the folder {path}: {exc.strerror or exc}"
    return output_file_problem(path / ".kuka_cell_write_probe")
