"""Results across training seeds: intervals from rliable, grouping by experiment, the evaluate command's table."""
from __future__ import annotations

import json
import shutil

import pytest

from thesis_harness.seeds import across_seeds, experiment_key, interval


def _result(policy, test, success, trace=5.0, disp=0.1):
    return {"policy": policy, "label": "sens", "lam": 0.0,
            "row": {"name": test, "episodes": 100, "success_rate": success, "trace": trace, "displacement": disp}}


def _card(seed, obs="sens"):
    return {"algo": "ppo", "seed": seed, "config": {"obs": obs, "seed": seed, "out": f"runs/s{seed}", "total_steps": 1},
            "env_kwargs": {"task": "pick", "tower_height": 3}}


def test_the_interval_holds_its_point_is_reproducible_and_narrows_with_agreeing_seeds():
    spread = interval([0.55, 0.80, 0.95, 1.00, 0.60])
    assert spread["mean"] == pytest.approx(0.78) and spread["iqm"] == pytest.approx((0.6 + 0.8 + 0.95) / 3)
    for which in ("iqm", "mean"):
        lo, hi = spread[f"{which}_ci"]
        assert lo <= spread[which] <= hi and hi - lo > 0.1
    assert interval([0.55, 0.80, 0.95, 1.00, 0.60]) == spread  # a fixed random state
    tight = interval([0.97, 0.98, 0.99, 0.98, 0.97])
    assert tight["mean_ci"][1] - tight["mean_ci"][0] < 0.03


def test_runs_that_differ_only_in_seed_are_one_experiment_and_a_lone_seed_is_no_row():
    cards = {"a1": _card(1), "a2": _card(2), "a3": _card(3), "b1": _card(1, obs="none")}
    assert experiment_key(cards["a1"]) == experiment_key(cards["a3"]) != experiment_key(cards["b1"])
    results = [_result(p, t, s) for p, s in (("a1", 0.9), ("a2", 1.0), ("a3", 0.8), ("b1", 0.5))
               for t in ("pick 3 on 3", "pick 3 on 4")]
    rows = across_seeds(results, cards)
    assert [(r["test"], r["seeds"]) for r in rows] == [("pick 3 on 3", [1, 2, 3]), ("pick 3 on 4", [1, 2, 3])]
    assert rows[0]["success_rate"]["per_seed"] == [0.9, 1.0, 0.8] and rows[0]["success_rate"]["mean"] == pytest.approx(0.9)


def test_evaluate_across_seeds_reports_the_experiment_of_two_seeded_runs(tiny_policy, tmp_path, capsys):
    from thesis_harness.evaluate import main
    run, _ = tiny_policy
    other = tmp_path / "seed2"
    shutil.copytree(run, other)
    card = json.loads((other / "card.json").read_text())
    card["seed"] = card["config"]["seed"] = 2
    (other / "card.json").write_text(json.dumps(card))
    assert main([str(run), str(other), "--episodes", "2", "--workers", "1", "--across-seeds",
                 "--json", str(tmp_path / "t.json")]) == 0
    out = capsys.readouterr().out
    assert "Across training seeds" in out and "| 2 |" in out and "(s2)" in out, out
    data = json.loads((tmp_path / "t.json").read_text())
    assert len(data["runs"]) == 2 and data["across_seeds"][0]["seeds"][1] == 2


def test_a_card_written_before_a_setting_existed_is_the_same_experiment_as_one_with_its_default():
    old, new = _card(1), _card(2)
    new["config"] |= {"tower_gap": 0.004, "lam_delay": 0}
    new["env_kwargs"] |= {"tower_gap": 0.004}
    assert experiment_key(old) == experiment_key(new)
    new["env_kwargs"]["tower_gap"] = 0.03
    assert experiment_key(old) != experiment_key(new)


def test_a_card_without_chi_was_a_pose_run_and_at_lambda_zero_chi_tells_nothing_apart():
    """chi's default changed from pose to position: a lambda > 0 card that predates the setting is a pose run, not
    one of today's default; at lambda = 0 the term weighs nothing, so runs that differ only in chi are one."""
    old, pose, position = _card(1), _card(2), _card(3)
    for card, chi in ((pose, "pose"), (position, "position")):
        card["config"]["chi"] = card["env_kwargs"]["chi"] = chi
    for card in (old, pose, position):
        card["config"]["lam"] = card["env_kwargs"]["lam"] = 1 / 36
    assert experiment_key(old) == experiment_key(pose) != experiment_key(position)
    for card in (old, pose, position):
        card["config"]["lam"] = card["env_kwargs"]["lam"] = 0.0
    assert experiment_key(old) == experiment_key(pose) == experiment_key(position)


def test_a_row_says_its_lambda_as_the_thesis_writes_it_and_its_chi_where_lambda_weighs():
    from thesis_harness.thesis import reward_setting
    assert reward_setting(0.0, "pose") == "λ=0" and reward_setting(1 / 36, "pose") == "λ=1/36, chi=pose"
    assert reward_setting(1 / 25) == "λ=1/25"


def test_a_row_says_whether_each_seed_is_its_runs_final_model_or_a_selected_checkpoint():
    from thesis_harness.seeds import markdown
    cards = {"a1": _card(1), "a2": _card(2), "a3": _card(3)}
    results = [_result(p, "pick 3 on 3", s) for p, s in (("a1", 0.9), ("a2", 1.0), ("a3", 0.8))]
    assert across_seeds(results, cards)[0]["models"] == ["final"] * 3
    assert "| 3 | final |" in markdown(across_seeds(results, cards))
    cards["a2"]["selected"] = {"env_steps": 260000, "candidates": 16}
    row = across_seeds(results, cards)[0]
    assert row["models"] == ["final", "selected at 260,000", "final"]
    assert "| s1 final, s2 selected at 260,000, s3 final |" in markdown([row])
