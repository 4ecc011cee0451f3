"""colcon builds the package as docs/running.md says: colcon-core and colcon-ros (pinned in requirements.lock) build
``msg_defs`` (kuka_cell_msgs) and ``kuka_cell`` from a copy of this tree into a scratch install space, and the
installed ``lib/kuka_cell/sim_node`` runs from it and publishes ``joint_states``."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from helpers import REPO, spin_until

from cell_base.ros import contract

VENV = Path(sys.executable).parent.parent


def _copy_tree(dest: Path) -> None:
    """The repository's files as git knows them (tracked, and new ones not ignored), without build outputs."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                            capture_output=True, check=True).stdout.decode().split("\0")
    for name in filter(None, listed):
        src = REPO / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)


def _env() -> dict:
    """The pip install as the ROS prefix (docs/running.md, "colcon over this pip install")."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(AMENT_PREFIX_PATH=str(VENV), CMAKE_PREFIX_PATH=str(VENV), PATH=f"{VENV / 'bin'}:{env['PATH']}")
    return env


def test_colcon_builds_the_package_and_its_installed_sim_node_runs(ros, tmp_path):
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    src = tmp_path / "src" / "kuka_cell"
    _copy_tree(src)
    t0 = time.monotonic()
    build = subprocess.run(
        [str(VENV / "bin" / "colcon"), "build", "--base-paths", "src/kuka_cell", "src/kuka_cell/msg_defs",
         "--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={sys.executable}",
         f"-DCMAKE_PROJECT_INCLUDE={src / 'scripts' / 'cmake' / 'pip_ros_fixups.cmake'}"],
        cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout[-3000:] + build.stderr[-3000:]
    print(f"colcon build: {time.monotonic() - t0:.1f} s")
    installed = tmp_path / "install" / "kuka_cell" / "lib" / "kuka_cell" / "sim_node"
    assert installed.exists()
    where = subprocess.run(["sh", "-c", f". ./install/setup.sh && {sys.executable} -c "
                                        "'import kuka_sim, kuka_cell_msgs; print(kuka_sim.__file__); "
                                        "print(kuka_cell_msgs.__file__)'"],
                           cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=60)
    assert all(line.startswith(str(tmp_path / "install")) for line in where.stdout.split()), where.stdout + where.stderr
    ns = f"/colcon{os.getpid()}"
    proc = subprocess.Popen(["sh", "-c", f". ./install/setup.sh && exec {installed} --ros-args -p mode:=realtime -r __ns:={ns}"],
                            cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        context, executor = ros
        node = Node("colcon_probe", context=context, namespace=ns)
        executor.add_node(node)
        got = []
        node.create_subscription(JointState, contract.JOINT_STATES, got.append, contract.RELIABLE)
        assert spin_until(executor, lambda: bool(got), 90.0), "no joint_states from the installed sim_node"
        assert "J0" in got[0].name
    finally:
        proc.terminate()
        out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0 and "Traceback" not in out, out
