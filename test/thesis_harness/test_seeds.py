"""Results across training seeds: t-intervals (their coverage measured), the range, the IQM from five seeds, the
verdict against the thesis, grouping by experiment, the evaluate command's table, a page regenerated from a kept
output."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from thesis_harness.seeds import across_seeds, against_thesis, experiment_key, from_named_runs, interval, refreshed, t_interval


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


def test_three_seeds_give_a_t_interval_and_a_range_but_no_iqm():
    """The issue's case: pick 3 sens on a row, 0.813 / 0.950 / 0.800. Its t-interval is mean +- 4.303 s / sqrt(3);
    the seeds' bracket is only their range, and at n = 3 the IQM would trim nothing."""
    got = interval([0.813, 0.950, 0.800], bounds=(0.0, 1.0))
    x = np.array([0.813, 0.950, 0.800])
    half = 4.302652729911275 * x.std(ddof=1) / np.sqrt(3)
    assert got["mean_ci"] == pytest.approx([x.mean() - half, 1.0])  # clipped at 1: a rate
    assert got["range"] == [0.8, 0.95] and got["n"] == 3 and "iqm" not in got
    assert against_thesis(got["mean_ci"], "0.7675 ± 2.41%") == "overlaps"  # not "above": it reaches below 0.80
    assert against_thesis((0.908, 1.0), "0.7660 ± 2.43%") == "above"
    assert against_thesis((0.0, 0.0), "0.9440 ± 1.07%") == "below" and against_thesis((0.5, 0.6), None) == "-"


@pytest.mark.parametrize("n", [3, 5])
def test_the_t_interval_covers_95_percent_and_the_range_of_three_seeds_about_75(n):
    """Coverage by simulation: seeds drawn from a normal around a known mean (each seed a success rate near 0.8,
    its spread from training and from its own episodes). The t-interval covers the mean in 95% of experiments;
    the range of n seeds covers it with probability 1 - 2 / 2^n (75% at n = 3), which is why it is not called an
    interval."""
    rng = np.random.default_rng(0)
    trials = 2000
    draws = rng.normal(0.8, 0.05, size=(trials, n))
    t_cover = np.mean([lo <= 0.8 <= hi for lo, hi in map(t_interval, draws)])
    range_cover = np.mean((draws.min(axis=1) <= 0.8) & (draws.max(axis=1) >= 0.8))
    assert 0.92 <= t_cover <= 0.98, t_cover
    assert abs(range_cover - (1 - 2 / 2**n)) < 0.03, range_cover


def test_a_kept_row_is_computed_again_and_named_runs_group_by_experiment():
    old = {"test": "t", "success_rate": {"per_seed": [0.8, 0.9, 1.0], "iqm": 0.9, "iqm_ci": [0.8, 1.0],
                                         "mean": 0.9, "mean_ci": [0.8, 1.0]}}
    new = refreshed(old)["success_rate"]
    assert "iqm" not in new and new["range"] == [0.8, 1.0] and new["mean_ci"][0] < 0.8
    runs = [_result(f"out/pick3-none-s{k}", "pick 3 on 3", v) for k, v in ((1, 0.8), (2, 0.9), (3, 0.85))]
    rows = from_named_runs(runs + [_result("out/alone", "pick 3 on 3", 0.1)])
    assert [(r["test"], r["seeds"], r["success_rate"]["per_seed"]) for r in rows] == \
        [("pick 3 on 3", [1, 2, 3], [0.8, 0.9, 0.85])]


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
