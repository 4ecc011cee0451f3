"""rl_agent.selection: the best checkpoint of a run."""
from __future__ import annotations

import json

import pytest
from helpers import scalars

from rl_agent.config import TrainConfig


def test_select_policy_scores_each_checkpoint_and_keeps_the_best_as_a_policy_directory(tmp_path, capsys):
    import numpy as np

    from rl_agent import selection
    from rl_agent.policy import Policy
    from rl_agent.train import train
    # the rule: success rate, then the shorter trace, then the earlier checkpoint
    entries = [{"env_steps": 10, "success_rate": 0.5, "trace": 9.0}, {"env_steps": 20, "success_rate": 0.9, "trace": 30.0},
               {"env_steps": 30, "success_rate": 0.9, "trace": 20.0}, {"env_steps": 40, "success_rate": 0.9, "trace": 20.0}]
    assert max(entries, key=selection.rank)["env_steps"] == 30
    c = TrainConfig(task="pick", tower_height=1, obs="none", max_steps=8, total_steps=96, n_envs=1, n_steps=16,
                    batch_size=16, n_epochs=1, eval_episodes=0, checkpoint_every=32, select_episodes=1)
    run = tmp_path / "run"
    assert selection.main([str(run)]) == 2 and "no run directory" in capsys.readouterr().err
    train(c, run, progress=False, subprocess_envs=False)
    sel = json.loads((run / "selection.json").read_text())
    # each checkpoint scored as it was saved (the final model is the 96-step checkpoint's policy: not twice)
    assert [e["env_steps"] for e in sel["entries"]] == [32, 64, 96] and sel["seed"] == selection.SELECT_SEED
    assert [s for s, _ in scalars(run, "select/success_rate")] == [32, 64, 96]
    assert not (run / "best").exists()  # written once the run has its card (train-agent's main, or select-policy)
    assert selection.main([str(run), "--episodes", "1", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "ckpt_" not in out.split("select-policy: best")[0]  # nothing scored again
    best = sel["best"]
    card = json.loads((run / "best" / "card.json").read_text())
    assert card["selected"]["from"] == f"run/{best['checkpoint']}" and card["env_steps"] == best["env_steps"]
    assert "evaluation" not in card and f"best {best['checkpoint']}" in out
    assert (run / "best" / "card.md").read_text().startswith("# Policy card: best\n")
    assert (run / "best" / "config.json").read_text() == (run / "config.json").read_text()
    chosen, kept = Policy(run / best["checkpoint"]), Policy(run / "best")
    obs = np.random.default_rng(0).normal(size=chosen.obs_size).astype(np.float32)
    np.testing.assert_array_equal(kept.act(obs), chosen.act(obs))  # the same policy, statistics and all
    assert selection.main([str(run), "--episodes", "0"]) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "config.json").write_text((run / "config.json").read_text())
    assert selection.main([str(empty)]) == 2 and "nothing to select" in capsys.readouterr().err
    with pytest.raises(ValueError, match="select_episodes scores feature policies"):
        TrainConfig(obs="latent", vae="x.pt", select_episodes=5)
