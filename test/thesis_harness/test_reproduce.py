"""thesis_harness.reproduce: a thesis table trained and evaluated at a reduced budget."""
from __future__ import annotations

import json


def test_reproduce_writes_the_table_beside_the_thesis_and_says_it_is_reduced(tmp_path, capsys):
    """A tiny reproduce of table-3.4: trains its four policies, evaluates 4 tests each, writes table, CSV, PNGs."""
    from thesis_harness.reproduce import main
    out = tmp_path / "t34"
    assert main(["table-3.4", "--out", str(out), "--steps", "32", "--rollout", "32", "--episodes", "1", "--n-envs", "1",
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "REDUCED" in printed
    table = (out / "table.md").read_text()
    assert "(reduced)" in table and "How the episodes ended:\n\n- pick 3 on 3 (sens, λ=0): " in table
    # the command line it states is the one that ran, flags included
    assert ("Command: `kuka-cell reproduce table-3.4 --budget small --seed 1 --grasp-point fingers --n-envs 1 "
            "--episodes 1 --steps 32 --rollout 32`") in table
    for test in ("pick 3 on 3", "pick 3 on 4", "pick 3 on 2", "pick 3 on row"):  # the thesis's row: tower_height 1
        assert f"| {test} | sens | ours" in table and f"| {test} | none in obs | thesis | 2000 |" in table
        assert f"| {test} | sens, no gr | thesis | 2000 |" in table and f"| {test} | all in obs | ours" in table
    assert "| pick 3 on 3 | all in obs | thesis | 2000 | 0.9475" in table  # the thesis's only all-in-obs test
    assert "| pick 3 on 4 | all in obs | thesis | - | not reported |" in table
    assert len((out / "table.csv").read_text().splitlines()) == 1 + 16
    for png in ("curves.png", "strip-pick3-sens.png", "strip-pick3-none.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a second call reuses the finished runs (no training), also one whose card predates a setting (cpu_affinity:
    # its default), and refuses runs made with other settings, such as a card with no grasp_point (a link run)
    card_path = out / "pick3-sens" / "card.json"
    card = json.loads(card_path.read_text())
    assert card["config"]["grasp_point"] == "fingers" and card["env_kwargs"]["grasp_point"] == "fingers"
    del card["config"]["cpu_affinity"]
    card_path.write_text(json.dumps(card))
    assert main(["table-3.4", "--out", str(out), "--steps", "32", "--rollout", "32", "--episodes", "1", "--n-envs", "1",
                 "--only", "pick3-sens", "--no-progress"]) == 0
    assert "training for" not in capsys.readouterr().out
    assert main(["table-3.4", "--out", str(out), "--steps", "64", "--rollout", "32", "--episodes", "1", "--n-envs", "1",
                 "--no-progress"]) == 2
    del card["config"]["grasp_point"]
    card_path.write_text(json.dumps(card))
    assert main(["table-3.4", "--out", str(out), "--steps", "32", "--rollout", "32", "--episodes", "1", "--n-envs", "1",
                 "--no-progress"]) == 2
    assert "trained with other settings" in capsys.readouterr().err


def test_table_3_5_small_gives_each_of_its_six_policies_half_the_steps():
    """Its small budget fits about 30 minutes: 30k steps per policy; the other tables and full keep the budget's."""
    from thesis_harness.reproduce import BUDGETS, TABLES, table_steps
    assert len(TABLES["table-3.5"]["policies"]) == 6
    assert table_steps("table-3.5", "small", "pick") == 30_000 == BUDGETS["small"]["total_steps"]["pick"] // 2
    assert table_steps("table-3.4", "small", "pick") == 60_000
    assert table_steps("table-3.2", "small", "place") == 50_000
    assert table_steps("table-3.5", "full", "pick") == 1_000_000


def test_reproduce_with_several_seeds_reports_each_row_over_them(tmp_path, capsys, monkeypatch):
    """table-3.4's pick3-sens (--only) for seeds 1 and 2 at a tiny budget, chi set to pose, trained as tasks of a
    local Ray (--ray auto): a run per seed, the across-seeds rows in table.md and seeds.json, the command with its
    seeds, policy and chi."""
    from thesis_harness.reproduce import main
    monkeypatch.setenv("KUKA_CELL_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "t34s"
    assert main(["table-3.4", "--out", str(out), "--seeds", "1", "2", "--only", "pick3-sens", "--chi", "pose",
                 "--steps", "32", "--rollout", "32", "--episodes", "1", "--n-envs", "1", "--no-progress",
                 "--ray", "auto"]) == 0
    assert "grid: 2 tasks on Ray" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["pick3-sens-s1", "pick3-sens-s2"]
    card = json.loads((out / "pick3-sens-s2" / "card.json").read_text())
    assert card["config"]["chi"] == card["env_kwargs"]["chi"] == "pose" and card["seed"] == 2
    table = (out / "table.md").read_text()
    assert "--seeds 1 2 --grasp-point fingers" in table and "Across training seeds (seeds 1, 2;" in table
    assert "--chi pose --only pick3-sens" in table
    data = json.loads((out / "seeds.json").read_text())
    rows = {(r["test"], r["label"]): r for r in data["across_seeds"]}
    assert len(rows) == 4 and all(r["seeds"] == [1, 2] for r in rows.values())
    assert all(r["policies"][0].endswith("-s1") for r in rows.values()) and data["command"].startswith("kuka-cell")
    assert main(["table-4.2", "--seeds", "1", "2"]) == 2 and "--seeds" in capsys.readouterr().err
    assert main(["table-4.2", "--ray", "auto"]) == 2 and "--ray trains" in capsys.readouterr().err
    assert main(["table-3.4", "--only", "pick3-every"]) == 2 and \
        "its policies: pick3-sens, pick3-none, pick3-sens_no_gr, pick3-all" in capsys.readouterr().err


def test_the_eq_3_8_comparison_trains_the_same_policy_with_each_chi():
    from thesis_harness.reproduce import TABLES, table_steps
    specs = dict(TABLES["eq-3.8"]["policies"])
    assert sorted(spec.pop("chi") for spec in specs.values()) == ["pose", "position"]
    first, second = specs.values()
    assert first == second and first["lam"] == 1 / 36 and table_steps("eq-3.8", "small", "pick") == 40_960


def test_figure_3_5_trains_the_same_pick_policy_with_ppo_and_with_ddpg():
    """The two policies differ in their algorithm only, and DDPG's rows say so (the thesis's rows are PPO's)."""
    from rl_agent.evaluate import policy_label
    from thesis_harness.reproduce import TABLES, table_steps
    specs = dict(TABLES["fig-3.5"]["policies"])
    assert sorted(spec.pop("algo") for spec in specs.values()) == ["ddpg", "ppo"]
    first, second = specs.values()
    assert first == second and table_steps("fig-3.5", "small", "pick") == 40_960
    kwargs = {"observation_space": "none", "task": "pick"}
    assert policy_label({"algo": "ddpg", "env_kwargs": kwargs}) == "none in obs, DDPG"
    assert policy_label({"algo": "ppo", "env_kwargs": kwargs}) == "none in obs"
