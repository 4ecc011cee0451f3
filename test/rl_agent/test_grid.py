"""Experiment grids (rl_agent.grid): a seed sweep of train-agent, one after the other or as tasks of a real local Ray
started on the loopback address; a Ray task's run is the local run of its seed, bit for bit."""
from __future__ import annotations

import json

import pytest

from rl_agent.train import main, sweep_argv

TINY = ["--task", "pick", "--tower-height", "1", "--obs", "none", "--max-steps", "8", "--n-envs", "1", "--n-steps",
        "16", "--batch-size", "16", "--total-steps", "32", "--eval-episodes", "0", "--checkpoint-every", "16",
        "--no-progress"]


def test_a_sweep_run_is_the_command_with_its_seed_and_its_own_folder(tmp_path):
    argv = ["--seeds", "1", "2", "--ray", "auto", "--seed=5", "--out", "runs/x", "--lam", "0.1"]
    assert sweep_argv(argv, 2, tmp_path / "x") == ["--lam", "0.1", "--seed", "2", "--out", f"{tmp_path / 'x'}-s2"]
    assert sweep_argv(["--seeds", "3", "4", "--obs", "sens"], 4, None) == ["--obs", "sens", "--seed", "4"]


@pytest.mark.parametrize("argv, why", [(["--ray", "auto"], "give --seeds"),
                                       (["--seeds", "1", "--resume", "runs/a"], "--seeds starts new"),
                                       (["--seeds", "-1"], "seeds >= 0")])
def test_a_sweep_refuses_what_it_cannot_run(argv, why, capsys):
    assert main(argv) == 2
    assert why in capsys.readouterr().err


def _weights(run):
    from stable_baselines3 import PPO

    return {k: v.clone() for k, v in PPO.load(str(run / "model.zip"), device="cpu").policy.state_dict().items()}


def test_ray_auto_runs_a_seed_grid_whose_runs_equal_local_ones(tmp_path, monkeypatch):
    import torch

    monkeypatch.setenv("KUKA_CELL_CACHE", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    assert main([*TINY, "--seeds", "1", "--out", "local"]) == 0
    assert main([*TINY, "--seeds", "1", "2", "--ray", "auto", "--out", "grid"]) == 0
    for seed in (1, 2):
        card = json.loads((tmp_path / f"grid-s{seed}" / "card.json").read_text())
        assert card["seed"] == seed and card["finished"] and card["env_steps"] == 32
        assert card["command"].endswith(f"--seed {seed} --out grid-s{seed}")  # the command that made this run
        assert (tmp_path / f"grid-s{seed}" / "timeline.jsonl").exists()
    local, ray_run = _weights(tmp_path / "local-s1"), _weights(tmp_path / "grid-s1")
    assert all(torch.equal(local[k], ray_run[k]) for k in local)
    assert not torch.equal(local["action_net.weight"], _weights(tmp_path / "grid-s2")["action_net.weight"])
    assert (tmp_path / "cache" / "ray" / "auth_token").stat().st_mode & 0o077 == 0  # its files in the cache only
