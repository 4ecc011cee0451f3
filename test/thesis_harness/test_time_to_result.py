"""kuka-cell time-to-result: checkpoints scored on the training cell, placed at the env steps and training seconds
they cost; a bundled policy as its card's one point; per learner the seeds' mean with its t-interval."""
from __future__ import annotations

import json

import pytest

from rl_agent.bundled_models import MODELS
from rl_agent.config import TrainConfig
from rl_agent.train import train
from thesis_harness.time_to_result import at_minutes, first_at, main, summary, with_marks


def test_points_at_a_mark_and_at_a_target():
    points = [[100, 60.0, 0.2], [200, 120.0, 0.995], [300, 200.0, 0.99]]
    assert at_minutes(points, 2) == [200, 120.0, 0.995] and at_minutes(points, 0.5) is None
    assert first_at(points, 0.99) == [200, 120.0, 0.995] and first_at(points, 1.0) is None


def test_a_seed_given_twice_counts_once_over_the_seeds():
    runs = [with_marks({"learner": "PPO", "seed": seed, "curve": True, "points": [[1, 60.0, v]]}, 0.99, 30)
            for seed, v in ((1, 0.9), (2, 0.8), (1, 0.1))]
    [ppo] = summary(runs)
    assert ppo["seeds"] == [1, 2] and ppo["last_success"]["mean"] == pytest.approx(0.85)


def test_runs_and_a_bundled_policy_give_curves_a_table_and_a_figure(tmp_path):
    runs = []
    for seed in (1, 2):
        c = TrainConfig(task="pick", tower_height=3, obs="sens", max_steps=8, n_envs=1, n_steps=16, batch_size=16,
                        checkpoint_every=16, eval_episodes=0, total_steps=32, seed=seed)
        train(c, tmp_path / f"s{seed}", progress=False, command="test", subprocess_envs=False)
        runs.append(str(tmp_path / f"s{seed}"))
    out = tmp_path / "ttr"
    assert main([*runs, str(MODELS / "pick3-sens"), "--out", str(out), "--episodes", "2", "--workers", "1",
                 "--minutes", "0.5"]) == 0
    data = json.loads((out / "results.json").read_text())
    mine, bundled = data["runs"][:2], data["runs"][2]
    assert [len(r["points"]) for r in mine] == [2, 2] and all(r["curve"] for r in mine)
    assert [p[0] for p in mine[0]["points"]] == [16, 32] and mine[0]["points"][0][1] <= mine[0]["points"][1][1]
    assert (tmp_path / "s1" / "selection.json").exists()  # scored by select-policy, kept in the run
    assert bundled["points"] == [[539780, 5506.0, 0.9875]] and not bundled["curve"]
    ppo, end_only = data["learners"]  # a curve's seeds and an end point's are summarised apart
    assert ppo["learner"] == "PPO" and ppo["seeds"] == [1, 2] and "last_success" in ppo
    assert end_only["learner"] == "PPO (end only)" and end_only["seeds"] == [1] and "last_success" not in end_only
    table = (out / "table.md").read_text()
    assert "| PPO (end only) | 1 | 539,780 | 91.8 | 0.988 |" in table and "success at 0.5 minutes" in table
    assert (out / "curves.png").stat().st_size > 10_000
    # a run that has trained on since is scored at its new checkpoints only
    scored = json.loads((tmp_path / "s1" / "selection.json").read_text())["entries"]
    train(c.replace(seed=1, total_steps=48), tmp_path / "s1", resume=tmp_path / "s1", progress=False, command="test",
          subprocess_envs=False)
    assert main([runs[0], "--out", str(out), "--episodes", "2", "--workers", "1"]) == 0
    again = json.loads((tmp_path / "s1" / "selection.json").read_text())["entries"]
    assert [e["env_steps"] for e in again][:2] == [16, 32] and again[:2] == scored and len(again) > 2
    assert [p[0] for p in json.loads((out / "results.json").read_text())["runs"][0]["points"]][:3] == [16, 32, 48]
