"""What every model card records about where it came from: the code's revision and the library versions."""
from __future__ import annotations

import subprocess

from cell_base.paths import PACKAGE_PARENT


def git_revision() -> str:
    root = PACKAGE_PARENT
    try:
        rev = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (rev + ("+dirty" if dirty else "")) if rev else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


RESUMED = " ; resumed by: "
"""How a card's ``command`` chains a training and its resumptions (``rl_agent.train``)."""


def commands_text(command) -> str:
    """A card's command(s) for a page, each as inline code a person can paste: a list of commands (an evaluation
    made by two) joined with "and", a training and its resumptions as "A, resumed by B"."""
    if isinstance(command, (list, tuple)):
        return " and ".join(f"`{c}`" for c in command)
    first, *resumed = str(command).split(RESUMED)
    return ", ".join([f"`{first}`"] + [f"resumed by `{c}`" for c in resumed])
