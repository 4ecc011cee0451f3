"""Bad input to the tools gives one line and exit 2, never a traceback."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from helpers import REPO

from perception_vae.bundled_models import BUNDLED_VAE as _BUNDLED

KUKA_CELL = str(Path(sys.executable).parent / "kuka-cell")
BUNDLED_VAE = _BUNDLED["kuka"]
NEEDS_NO_GPU = pytest.mark.skipif(torch.cuda.is_available(), reason="asks for CUDA on a machine that has none")


@pytest.fixture
def garbage_bag(tmp_path):
    bag = tmp_path / "bb"
    bag.mkdir()
    (bag / "metadata.yaml").write_bytes(bytes(range(256)) * 2)
    (bag / "bb_0.mcap").write_bytes(b"")
    return bag


@pytest.mark.parametrize("args, reason", [
    (["bag-record", "-o", "{tmp}/rec", "bad topic!!"], "is not a valid topic name"),
    (["bag-repair", "{bag}"], "is not rosbag2 metadata"),
    (["dataset", "from-bag", "{bag}", "{tmp}/x.npz"], "is not a readable rosbag2 bag"),
    (["dataset", "from-bag", "{bag}", "{tmp}/no/such/folder/x.npz"], "does not exist"),
    (["bag-play", "{bag}", "--remap", ":=/x"], "has an empty side"),
    (["evaluate", "{tmp}/no_policy"], "no policy at"),
    (["train-agent", "--obs", "pixels"], "invalid choice 'pixels' for argument '--obs'"),
    (["train-agent", "--tower-height", "12"], "tower_height: Input should be less than or equal to 9 (got 12)"),
    (["train-vae", "{tmp}/none", "--out", "{tmp}/v", "--lr", "nan"], "lr: Input should be a finite number"),
    (["train-agent", "--resume", "{tmp}/nothing"], "cannot resume"),
    (["train-agent", "--cells", "-1"], "--cells must be >= 0"),
    (["train-agent", "--attach", "bad ns!!"], "is not a valid ROS namespace"),
    (["train-agent", "--lam-warmup", "100"], "need lam > 0"),
    (["train-agent", "--lam", "0.04", "--lam-delay", "100", "--cells", "1"], "in-process environments only"),
    (["train-agent", "--obs", "latent", "--vae", str(BUNDLED_VAE), "--encoder-engine", "torch", "--attach", "/a"],
     "-p engine:=torch"),
    (["reproduce", "table-3.4", "--steps", "0"], "--steps must be >= 1"),
    (["eval-vae", "{tmp}/none.pt", "--out", "{tmp}/e", "--episodes", "0"], "--episodes and --steps must be >= 1"),
    (["export-vae", str(BUNDLED_VAE), "/proc/x.pt"], "cannot write /proc/x.pt"),
    (["demo", "--episodes", "0"], "--episodes must be >= 1"),
    pytest.param(["perception", "--ros-args", "-p", "device:=cuda"], "torch sees no CUDA device", marks=NEEDS_NO_GPU),
    pytest.param(["agent", "--ros-args", "-p", "device:=cuda"], "torch sees no CUDA device", marks=NEEDS_NO_GPU),
])
def test_one_line_and_exit_2(args, reason, garbage_bag, tmp_path):
    args = [a.format(tmp=tmp_path, bag=garbage_bag) for a in args]
    res = subprocess.run([KUKA_CELL, *args], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert reason in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert not (tmp_path / "rec").exists()


def test_ros_args_are_split_as_rclpy_splits_them():
    from cell_apps.bag.common import msg_dirs
    from cell_base.ros.node import split_ros_args
    assert split_ros_args(["-o", "x", "--ros-args", "-p", "a:=1", "--", "topic"]) == \
        (["-o", "x", "topic"], ["--ros-args", "-p", "a:=1", "--"])
    assert split_ros_args(["a", "--ros-args", "-r", "__ns:=/c"]) == (["a"], ["--ros-args", "-r", "__ns:=/c"])
    assert split_ros_args(["a", "b"]) == (["a", "b"], [])
    assert any((d / "CellState.msg").exists() for d in msg_dirs())
    assert msg_dirs()[-1] == REPO / "msg_defs" / "msg"  # the repository's own, the last resort
