"""What the two commands of a fresh clone cost on this machine: ``scripts/setup.sh`` (a new environment, then a
second run that finds it up to date) and ``scripts/test.sh`` (lint, layers, pytest), timed and written as a page.

Run it from a fresh clone with the machine's own Python (the standard library is all it needs), so that the
setup really starts from nothing; the README's durations come from the page it writes (``docs/test-times.md``),
not from hand edits. ``--runs N`` runs the test command N times in a row (each must pass).

    python3 bench/suite_time.py [--runs 1] [--out docs/test-times.md]
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTEST_SUMMARY = re.compile(r"^=*\s*(\d+ passed[^\n]*?|[^\n]*\d+ failed[^\n]*?) in ([\d.]+)s", re.MULTILINE)
"""pytest's last line, with or without its ``=`` banner (``-q``): ``414 passed, 3 warnings in 440.27s (0:07:20)``."""


def timed(args: list[str], log: Path) -> tuple[int, float, str]:
    """Run ``args`` in the checkout with its output in ``log``; (exit status, seconds, output)."""
    t0 = time.monotonic()
    with open(log, "w") as out:
        rc = subprocess.run(args, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT).returncode
    return rc, time.monotonic() - t0, log.read_text(errors="replace")


def revision() -> str:
    run = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True,
                           text=True).stdout.strip()
    return run.stdout.strip() + ("+dirty" if dirty else "")


def page(rows: list[tuple[str, str]], rev: str) -> str:
    lines = ["# The test command's cost", "",
             "<!-- written by `python3 bench/suite_time.py`, run in a fresh clone; run it again to refresh -->", "",
             f"A fresh clone of revision `{rev}` on this machine ({os.cpu_count()} CPUs), measured by "
             "`bench/suite_time.py`: the setup from nothing, its second run, then the README's test command.", "",
             "| step | result |", "|---|---|"]
    return "\n".join(lines + [f"| {a} | {b} |" for a, b in rows]) + "\n"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=1, help="runs of the test command, in a row")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "test-times.md")
    p.add_argument("--logs", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "kuka_cell-suite-time")
    o = p.parse_args()
    o.logs.mkdir(parents=True, exist_ok=True)
    if (ROOT / ".venv").exists():
        print("suite_time: this checkout has a .venv already: run it in a fresh clone", file=sys.stderr)
        return 2
    rows = []
    for label, log in (("`scripts/setup.sh`, a fresh environment", "setup-1.log"),
                       ("`scripts/setup.sh` again (up to date)", "setup-2.log")):
        rc, s, _ = timed([str(ROOT / "scripts" / "setup.sh")], o.logs / log)
        if rc:
            print(f"suite_time: {label} failed (exit {rc}); see {o.logs / log}", file=sys.stderr)
            return 1
        rows.append((label, f"{s:.0f} s"))
        print(f"{label}: {s:.0f} s", flush=True)
    for k in range(1, o.runs + 1):
        rc, s, text = timed([str(ROOT / "scripts" / "test.sh"), "-q"], o.logs / f"test-{k}.log")
        found = PYTEST_SUMMARY.findall(text)
        counts, pytest_s = (found[-1] if found else ("?", "nan"))
        status = "passed" if rc == 0 else f"FAILED (exit {rc})"
        result = f"{status}: {counts}; {s / 60:.1f} min in all, pytest {float(pytest_s):.0f} s"
        rows.append((f"`scripts/test.sh`, run {k} of {o.runs}", result))
        print(f"test run {k}: {result}", flush=True)
        if rc:
            print(f"suite_time: see {o.logs / f'test-{k}.log'}", file=sys.stderr)
            break
    o.out.write_text(page(rows, revision()))
    print(f"wrote {o.out}")
    return 0 if all("FAILED" not in r for _, r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
