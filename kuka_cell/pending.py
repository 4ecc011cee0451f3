"""Entry points whose implementation is not built yet: they say so plainly and exit 3."""
from __future__ import annotations

import sys

from .params import ParamSpec
from .ros_util import parse_cli


def not_built(prog: str, description: str, what: str, specs: list[ParamSpec] | None = None, args=None) -> int:
    parse_cli(args, prog, description + f"\n\nNOT BUILT YET: {what}", specs or [])
    print(f"{prog}: not built yet: {what}", file=sys.stderr)
    return 3
