"""Every ``kuka-cell`` command that README.md and docs/ show parses: its command exists, and each of its flags and
``-p name:=value`` ROS parameters is one that the command's own ``--help`` lists (so a renamed or removed option
cannot leave a documented command broken). The commands that run whole loops are run by their own tests
(test_visual_loop, test_demo_features, test_train, test_bag)."""
from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from functools import cache

import pytest
from helpers import REPO

from cell_apps.cli import COMMANDS

DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
CLI = [sys.executable, "-m", "cell_apps.cli"]


EXECUTABLES = {exe: sub for sub, (_, exe, _) in COMMANDS.items() if exe}
COMMAND = re.compile(r"(?:\.venv/bin/)?kuka-cell (\S.*)|ros2 run kuka_cell (\w+)(.*)")


def documented_commands(text: str) -> list[str]:
    """The ``kuka-cell ...`` command lines of a Markdown text, and its ``ros2 run kuka_cell <executable> ...``
    lines as the ``kuka-cell`` command they equal: in indented or fenced blocks (continued lines joined, comments
    cut) and in inline code. Placeholders (``kuka-cell <command>``) and the bare ``--help`` are left out."""
    out = []
    for line in re.sub(r"\\\n\s*", " ", text).splitlines():
        for span in re.findall(r"`([^`]*(?:kuka-cell|ros2 run kuka_cell) [^`]*)`", line) if "`" in line else [line]:
            m = COMMAND.search(span.split(" #")[0])
            if m is None:
                continue
            command = m.group(1) or f"{EXECUTABLES.get(m.group(2), m.group(2))}{m.group(3)}"
            if not command.startswith(("<", "-")):
                out.append(command.strip())
    return out


def options_of(command: str) -> tuple[str, list[str], list[str]]:
    """(subcommand words, --flags, ROS parameter names) of a documented command line."""
    try:
        words = shlex.split(command)
    except ValueError:
        words = command.split()
    sub = [w for w in words[:2] if not w.startswith("-") and re.fullmatch(r"[a-z][a-z-]*", w)]
    if len(sub) == 2 and sub[1] not in ("list", "info", "echo", "hz", "from-bag"):
        sub = sub[:1]
    flags, params = [], []
    ros = False
    for i, w in enumerate(words):
        if w == "--ros-args":
            ros = True
        elif ros and w == "-p" and i + 1 < len(words):
            params.append(words[i + 1].split(":=")[0])
        elif not ros and (w.startswith("--") and len(w) > 2 or re.fullmatch(r"-[a-zA-Z]", w)):
            flags.append(w.split("=")[0])
    return " ".join(sub), flags, params


@cache
def help_text(sub: str) -> str:
    r = subprocess.run(CLI + sub.split() + ["--help"], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, f"kuka-cell {sub} --help exited {r.returncode}: {r.stderr[-800:]}"
    return r.stdout


def problems(command: str, help_of=help_text) -> list[str]:
    sub, flags, params = options_of(command)
    if not sub or sub.split()[0] not in COMMANDS:
        return [f"kuka-cell {command}: no such command"]
    text = help_of(sub)
    out = [f"kuka-cell {command}: {f} is not an option of 'kuka-cell {sub}'" for f in flags
           if not re.search(rf"(?<![\w-]){re.escape(f)}(?![\w-])", text)]
    out += [f"kuka-cell {command}: {p} is not a ROS parameter of 'kuka-cell {sub}'" for p in params
            if not re.search(rf"^\s+{re.escape(p)} \(", text, re.M)]
    return out


def test_the_checker_finds_a_wrong_flag_a_wrong_parameter_and_a_wrong_command():
    fake = {"train-agent": "  --task TASK\n  --total-steps N\n", "sim": "ROS parameters:\n  tower_height (int)\n"}
    doc = ("    .venv/bin/kuka-cell train-agent --task pick --totl-steps 10   # a typo\n"
           "Run `ros2 run kuka_cell sim_node --ros-args -p tower_hight:=4` and `kuka-cell simulate`.\n")
    found = [p for c in documented_commands(doc) for p in problems(c, fake.get)]
    assert any("--totl-steps is not an option" in p for p in found), found
    assert any("tower_hight is not a ROS parameter" in p for p in found), found
    assert any("kuka-cell simulate: no such command" in p for p in found), found
    assert not problems("train-agent --task pick --total-steps 10", fake.get)


def test_every_documented_command_parses():
    commands = sorted({c for path in DOCS for c in documented_commands(path.read_text())})
    assert len(commands) >= 20, commands  # the pages show this many at least: the extraction works
    subs = sorted({options_of(c)[0] for c in commands if options_of(c)[0].split()[:1] and
                   options_of(c)[0].split()[0] in COMMANDS})
    with ThreadPoolExecutor(2) as pool:  # every --help once (several load torch), two at a time
        list(pool.map(help_text, subs))
    found = [p for c in commands for p in problems(c)]
    assert not found, "\n".join(found)


def _table_command(doc, node: str) -> str:
    """The pip-install column of ``node``'s row in the node table of ``doc``."""
    for line in doc.read_text().splitlines():
        if line.startswith(f"| {node} |"):
            return re.search(r"`\.venv/bin/(kuka-cell [^`]*)`", line.split("|")[3]).group(1)
    raise AssertionError(f"no {node} row in {doc}")


@pytest.mark.parametrize("doc", ["README.md", "docs/running.md"])
def test_the_node_tables_simulator_and_agent_close_a_loop(doc, tmp_path):
    """The node table's simulator and agent rows, as written, in two processes: the agent's bundled policy drives
    the simulator's episodes to successes."""
    import os
    import time

    ns = f"/table{os.getpid()}{len(doc)}"
    procs, logs = [], []
    for node in ("simulator", "agent"):
        words = shlex.split(_table_command(REPO / doc, node))[1:]
        words += ["-r", f"__ns:={ns}"] if "--ros-args" in words else ["--ros-args", "-r", f"__ns:={ns}"]
        logs.append(tmp_path / f"{node}.log")
        with open(logs[-1], "w") as out:
            procs.append(subprocess.Popen(CLI + words, stdout=out, stderr=subprocess.STDOUT, cwd=REPO))
    try:
        deadline = time.monotonic() + 120
        while "success in" not in logs[1].read_text():
            assert time.monotonic() < deadline and all(p.poll() is None for p in procs), \
                "\n".join(log.read_text()[-2000:] for log in logs)
            time.sleep(0.2)
    finally:
        for p in procs:
            p.terminate()
            p.wait(timeout=30)


TINY = {"--episodes": "4", "--steps": "12", "--action-steps": "2", "--total-steps": "64", "--n-steps": "32",
        "--batch-size": "32", "--max-steps": "4"}
"""The budget flags of a documented command at the size a test runs it; every other word stays as written."""


def tiny(command: str) -> list[str]:
    """``command``'s words with each budget flag of :data:`TINY` at its tiny value."""
    words = shlex.split(command)
    return [TINY[words[i - 1]] if i and words[i - 1] in TINY else w for i, w in enumerate(words)]


def test_the_guides_chapter_4_commands_run_as_written_at_a_tiny_size(tmp_path):
    """docs/training.md's "Learning from pictures" commands, in its order and with its folders (in a scratch
    directory): collect, both VAEs, eval-vae, export-vae, then train-agent on the exported VAE, without ``--vae``
    on the bundled one, and the Reacher with its goal beside the stop. Only the budgets are cut down (:data:`TINY`)."""
    text = (REPO / "docs" / "training.md").read_text()
    section = text.split("## Learning from pictures", 1)[1].split("\n## ", 1)[0]
    chain = [c for c in documented_commands(section)
             if options_of(c)[0].split()[0] in ("collect", "train-vae", "eval-vae", "export-vae", "train-agent")]
    kinds = [options_of(c)[0].split()[0] for c in chain]
    assert kinds == ["collect", "train-vae", "train-vae", "eval-vae", "export-vae", "train-agent", "train-agent",
                     "train-agent"], kinds
    for command in chain:
        extra = ["--no-progress"] if kinds[chain.index(command)] in ("collect", "train-vae", "train-agent") else []
        r = subprocess.run(CLI + tiny(command) + extra, capture_output=True, text=True, timeout=300, cwd=tmp_path)
        assert r.returncode == 0, f"kuka-cell {command}:\n{r.stdout[-1500:]}\n{r.stderr[-1500:]}"
    assert (tmp_path / "runs" / "vae" / "kuka-action-export" / "model.pt").is_file()
    assert len(list((tmp_path / "runs").glob("ppo-kuka-reach-fixed-latent-*"))) == 1  # the two trainings apart
    assert (tmp_path / "runs" / "kuka-reach-bundled-vae" / "card.json").is_file()
    card = json.loads((tmp_path / "runs" / "reacher-stop-s1" / "card.json").read_text())
    assert card["env_kwargs"]["reacher_goal_base"] == 160.0 and card["env_kwargs"]["reacher_bounds"] == "thesis"


def test_the_guides_chapter_3_commands_run_as_written_at_a_tiny_size(tmp_path):
    """docs/training.md's first block ("The agent on features"), in its order and with its folders (in a scratch
    directory): train-agent, its --resume, evaluate, select-policy. Only the budgets are cut down (:data:`TINY`);
    its ``reproduce`` line runs in test_reproduce at a tiny size (``--steps``, which the line does not write)."""
    text = (REPO / "docs" / "training.md").read_text()
    block = text.split("## The agent on features", 1)[1].split("\n- ", 1)[0]
    chain = [c for c in documented_commands(block) if options_of(c)[0].split()[0] != "reproduce"]
    kinds = [options_of(c)[0].split()[0] for c in chain]
    assert kinds == ["train-agent", "train-agent", "evaluate", "select-policy"], kinds
    extras = [["--no-progress", "--eval-episodes", "0"], ["--no-progress"], [], []]  # a resume takes no settings
    for command, extra in zip(chain, extras):
        r = subprocess.run(CLI + tiny(command) + extra, capture_output=True, text=True, timeout=300, cwd=tmp_path)
        assert r.returncode == 0, f"kuka-cell {command}:\n{r.stdout[-1500:]}\n{r.stderr[-1500:]}"
    run = tmp_path / "runs" / "ppo-pick-tower3-sens-lam0-s1"
    assert (run / "card.json").is_file() and (run / "best" / "model.zip").is_file()
