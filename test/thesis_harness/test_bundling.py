"""thesis_harness.bundle_policy: a trained policy copied into the models with its card."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from rl_agent.policy import Policy
from thesis_harness import bundle_policy


def trained_at(run: Path, revision: str, where: Path) -> Path:
    """A copy of ``run`` whose card says it was trained at ``revision`` (whatever state this checkout is in)."""
    copy = where / run.name
    shutil.copytree(run, copy, ignore=shutil.ignore_patterns("checkpoints", "tb"))
    card = json.loads((copy / "card.json").read_text())
    (copy / "card.json").write_text(json.dumps({**card, "revision": revision}, indent=2))
    return copy


def test_a_bundle_acts_as_its_run_and_its_card_says_where_it_came_from(tiny_policy, tmp_path, capsys, monkeypatch):
    (tmp_path / "runs").mkdir()
    run = trained_at(tiny_policy[0], "0123456789ab", tmp_path / "runs")
    models = tmp_path / "models"
    monkeypatch.chdir(run.parent)
    assert bundle_policy.main([run.name, "tiny-s1", "--models", str(models), "--note", "Seed 1 of the test."]) == 0
    dest = models / "tiny-s1"
    assert sorted(p.name for p in dest.iterdir()) == ["card.json", "card.md", "config.json", "model.zip",
                                                      "normalization.npz"]
    kept = json.loads((dest / "card.json").read_text())
    assert kept["bundled_from"] == "tiny" and kept["note"] == "Seed 1 of the test."
    assert {k: v for k, v in kept.items() if k not in ("bundled_from", "note")} == json.loads(
        (run / "card.json").read_text())
    assert (dest / "card.md").read_text().startswith("# Policy card: tiny-s1\n")  # not its temporary folder's
    assert "> Seed 1 of the test." in (dest / "card.md").read_text()
    obs = np.random.default_rng(0).normal(size=Policy(run).obs_size).astype(np.float32)
    np.testing.assert_array_equal(Policy(dest).act(obs), Policy(run).act(obs))
    assert f"-> {dest}" in capsys.readouterr().out
    # a bundle is replaced only on request; the card's own note is kept after the given one
    assert bundle_policy.main([run.name, "tiny-s1", "--models", str(models)]) == 2
    assert "--force replaces it" in capsys.readouterr().err
    source = tmp_path / "noted"
    shutil.copytree(dest, source)
    assert bundle_policy.main([str(source), "tiny-s1", "--models", str(models), "--force", "--note", "Again."]) == 0
    assert json.loads((dest / "card.json").read_text())["note"] == "Again. Seed 1 of the test."
    assert not list(models.glob(".*"))  # no temporary folder left


def test_bad_bundles_are_refused_and_write_nothing(tiny_policy, tmp_path, capsys):
    run, _ = tiny_policy
    models = tmp_path / "models"
    assert bundle_policy.main([str(run), "../escape", "--models", str(models)]) == 2
    assert "one folder name" in capsys.readouterr().err
    training = tmp_path / "training"  # a run still training: no card yet
    training.mkdir()
    shutil.copyfile(run / "config.json", training / "config.json")
    shutil.copyfile(run / "model.zip", training / "model.zip")
    assert bundle_policy.main([str(training), "x", "--models", str(models)]) == 2
    assert "has no card.json" in capsys.readouterr().err
    damaged = tmp_path / "damaged"
    shutil.copytree(run, damaged, ignore=shutil.ignore_patterns("checkpoints", "tb"))
    (damaged / "model.zip").write_bytes(b"not a zip")
    assert bundle_policy.main([str(damaged), "x", "--models", str(models)]) == 2
    assert "cannot load the policy" in capsys.readouterr().err
    for i, revision in enumerate(("0123456789ab+dirty", "0123456789ab, resumed at 0123456789ac+dirty", "unknown")):
        (tmp_path / f"r{i}").mkdir()
        assert bundle_policy.main([str(trained_at(run, revision, tmp_path / f"r{i}")), "x", "--models", str(models)]) == 2
        assert "must come from a committed revision" in capsys.readouterr().err
    assert not models.exists()
