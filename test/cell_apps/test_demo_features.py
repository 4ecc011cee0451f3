"""kuka-cell demo-features: sim_node and agent_node as two processes with a bundled feature policy."""
from __future__ import annotations

import subprocess
import sys

import pytest

CLI = [sys.executable, "-m", "cell_apps.cli", "demo-features"]


@pytest.mark.timeout(240)
def test_the_place_demo_runs_the_tower_its_bundled_policy_was_trained_on(tmp_path):
    """`demo-features --task place --layout absolute` reached 0/3 without a word: the bundled policy was trained on a
    4-block tower and the demo's height was 3. With no --tower-height it runs the policy's own tower."""
    r = subprocess.run(CLI + ["--task", "place", "--layout", "absolute", "--episodes", "1"], capture_output=True,
                       text=True, timeout=200, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "(place4-abs-none); task place/absolute, tower height 4" in r.stdout, r.stdout
    assert "demo: 1/1 episodes reached their goal" in r.stdout, r.stdout
