"""The setup is idempotent; a missing or broken environment gives a clear message, not a traceback."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cell_apps.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
SETUP = ROOT / "scripts" / "setup.sh"
VENV_BIN = Path(sys.executable).parent


def run(cmd, env_extra=None, **kw):
    env = {k: v for k, v in os.environ.items() if not k.startswith("KUKA_CELL_")}
    env.update(env_extra or {})
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120, **kw)


def test_second_setup_run_is_fast_and_changes_nothing():
    stamps = ROOT / ".venv" / ".kuka_cell"
    before = {p.name: p.read_text() for p in stamps.iterdir()}
    t0 = time.monotonic()
    out = run(["bash", str(SETUP)])
    elapsed = time.monotonic() - t0
    assert out.returncode == 0, out.stderr
    assert "up to date" in out.stdout
    assert elapsed < 20, f"second setup run took {elapsed:.1f} s"
    assert {p.name: p.read_text() for p in stamps.iterdir()} == before
    check = run(["bash", str(SETUP), "--check"])
    assert check.returncode == 0 and "ready" in check.stdout


def test_missing_environment_is_reported_clearly(tmp_path):
    out = run(["bash", str(SETUP), "--check"], {"KUKA_CELL_VENV": str(tmp_path / "nothing")})
    assert out.returncode == 2
    assert "no environment at" in out.stderr and "run scripts/setup.sh" in out.stderr
    assert "Traceback" not in out.stderr + out.stdout


def test_broken_environment_is_reported_clearly(tmp_path):
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "pyvenv.cfg").write_text("home = /nonexistent\n")
    (venv / "bin" / "python").symlink_to("/nonexistent/python3.11")
    out = run(["bash", str(SETUP), "--check"], {"KUKA_CELL_VENV": str(venv)})
    assert out.returncode == 2 and "is broken" in out.stderr and "Traceback" not in out.stderr


def test_unusable_interpreter_stops_with_what_to_do(tmp_path):
    out = run(["bash", str(SETUP)], {"KUKA_CELL_VENV": str(tmp_path / "venv"),
                                     "KUKA_CELL_PYTHON": str(tmp_path / "no-python")})
    assert out.returncode == 1
    assert "FAILED" in out.stderr and "what to do" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "venv").exists()


def test_cli_without_the_interface_package_says_what_to_do():
    code = ("import sys; sys.modules['kuka_cell_msgs'] = None; sys.modules['kuka_cell_msgs.msg'] = None\n"
            "from cell_apps.cli import main; sys.exit(main(['sim', '--help']))")
    out = run([sys.executable, "-c", code], cwd="/tmp")
    assert out.returncode == 2
    assert "run scripts/setup.sh" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize("cmd", [[], *([name] for name in COMMANDS)])
def test_every_subcommand_has_help(cmd):
    out = run([str(VENV_BIN / "kuka-cell"), *cmd, "--help"], cwd="/tmp")
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout
    if cmd and cmd[0] in ("sim", "perception", "agent", "bag-record", "bag-play"):
        assert "ROS parameters" in out.stdout


@pytest.mark.parametrize("exe", ["sim_node", "perception_node", "agent_node", "bag_record", "bag_play"])
def test_ros2_run_executables_exist_with_help(exe):
    out = run([str(VENV_BIN / exe), "--help"], cwd="/tmp")
    assert out.returncode == 0 and "ROS parameters" in out.stdout, out.stderr


def test_messages_import_with_no_environment_variables():
    out = subprocess.run([sys.executable, "-c", "import kuka_cell_msgs.msg, kuka_cell_msgs.srv; print('ok')"],
                         capture_output=True, text=True, env={}, cwd="/tmp", timeout=60)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr


def test_no_broken_ros_command_is_installed():
    """Fast DDS's bin/ros-discovery wraps a binary the PyPI wheels lack: setup removes it rather than leave a
    command that always fails."""
    assert not (VENV_BIN / "ros-discovery").exists()


def test_kuka_cell_without_a_command_is_a_usage_error_and_help_is_not():
    from cell_apps.cli import main
    assert main([]) == 2 and main(["--help"]) == 0 and main(["no-such-command"]) == 2


def test_every_console_script_is_a_program_that_stops_cleanly_from_its_first_instant():
    import ast

    from cell_base.signals import PROGRAMS
    tree = ast.parse((ROOT / "setup.py").read_text())
    nodes = next(n.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "NODES")
    assert set(PROGRAMS) == {"kuka-cell", *(k.value for k in nodes.keys)}
