"""thesis_harness.evaluate (``kuka-cell evaluate``) and thesis: rows beside the thesis's, the command."""
from __future__ import annotations

import json
import re

import pytest
from helpers import REPO

from rl_agent.evaluate import summarise_row


def test_thesis_rows_sit_beside_ours():
    from thesis_harness.evaluate import markdown_table
    row = summarise_row("pick 3 on 3", [{"success": True, "trace": 4, "displacement": 0.1, "displacement_success": 0.1},
                                        {"success": False, "trace": 49, "displacement": 0.3, "displacement_success": None}])
    table = markdown_table([{"row": row.as_dict(), "label": "sens", "lam": 0.0}])
    assert "| pick 3 on 3 | sens | ours (λ=0) | 2 | 0.5000 ± 100.00% |" in table
    assert "| pick 3 on 3 | sens | thesis | 2000 | 0.9940 ± 0.34% |" in table


def test_the_thesiss_row_is_one_block_on_each_side_and_a_row_of_towers_is_named_so():
    """Section 3.5's row: "pick the middle block from a row of blocks", the goal block with one block on each
    opposite side. ``pick 3 on row`` is that cell (tower_height 1) and carries the thesis's Table 3.4 row; the row
    of two towers is ``pick 3 on row of towers of N``, a test the thesis does not run."""
    import numpy as np

    from kuka_sim.config import CellConfig
    from kuka_sim.kuka import KukaCell
    from rl_agent.evaluate import test_cells
    from thesis_harness.thesis import thesis_row
    card = {"env_kwargs": {"world": "kuka", "task": "pick", "layout": "tower", "tower_height": 3}}
    cells = test_cells(card, [1, 4], ["row"])
    assert [n for n, _ in cells] == ["pick 3 on row", "pick 3 on row of towers of 4"]
    assert thesis_row("pick 3 on row", "sens")[0] == "0.7675 ± 2.41%"
    assert thesis_row("pick 3 on row of towers of 4", "sens") is None
    cell = KukaCell(CellConfig(**{**cells[0][1], "observation_space": "none"}))
    try:
        cell.reset(seed=3)
        poses = cell.block_poses()[0]
        goal = poses[cell.goal_block][:3]
        others = np.array([p[:3] for i, p in enumerate(poses) if i != cell.goal_block])
        assert len(others) == 2 and np.allclose(others.mean(axis=0)[:2], goal[:2], atol=1e-3)  # opposite sides
        assert np.allclose(others[:, 2], goal[2], atol=1e-3)  # on the table, beside it: a row of three blocks
    finally:
        cell.close()


def test_a_pick_test_on_another_tower_gap_says_so_in_its_row():
    """The thesis's rows mean its adjacent tower (4 mm): a test cell with another gap names it, and the thesis's
    row for the same test still sits beside it (for comparison, under its own name)."""
    from rl_agent.evaluate import gap_suffix, test_cells
    from thesis_harness.evaluate import markdown_table
    card = {"env_kwargs": {"world": "kuka", "task": "pick", "layout": "tower", "tower_height": 3, "tower_gap": 0.03}}
    assert [n for n, _ in test_cells(card, [3, 4], None)] == ["pick 3 on 3 (gap 3 cm)", "pick 3 on 4 (gap 3 cm)"]
    name, kw = test_cells(card, None, ["row"], tower_gap=0.004)[0]
    assert name == "pick 3 on row of towers of 3" and kw["tower_gap"] == 0.004 and gap_suffix(kw) == ""
    place = {"env_kwargs": {"world": "kuka", "task": "place", "layout": "relative", "tower_height": 4}}
    assert test_cells(place, None, None, tower_gap=0.03) == [("place 4 on 4", place["env_kwargs"])]
    row = summarise_row("pick 3 on 3 (gap 3 cm)", [{"success": True, "trace": 4, "displacement": 0.1}])
    table = markdown_table([{"row": row.as_dict(), "label": "sens", "lam": 0.0, "env_kwargs": card["env_kwargs"]}])
    assert "| pick 3 on 3 (gap 3 cm) | sens | ours (λ=0) |" in table
    assert "| pick 3 on 3 | sens | thesis | 2000 | 0.9940 ± 0.34% |" in table


def test_evaluate_cli_writes_tables_curves_strips_and_videos(tiny_policy, tmp_path, capsys):
    from PIL import Image

    from thesis_harness.evaluate import main
    run, _ = tiny_policy
    assert main([str(run), "--episodes", "2", "--workers", "1", "--heights", "1", "2", "--csv", str(tmp_path / "t.csv"),
                 "--json", str(tmp_path / "t.json"), "--curves", str(tmp_path / "c.png"),
                 "--strips", str(tmp_path / "strips"), "--video", str(tmp_path / "video"),
                 "--markdown", str(tmp_path / "t.md")]) == 0
    out = capsys.readouterr().out
    gifs = sorted((tmp_path / "video").glob("*.gif"))
    assert len(gifs) == 2 and out.count("video: ") == 2
    with Image.open(gifs[0]) as gif:  # an episode: its observations, both cameras side by side
        trace = int(re.search(r"in (\d+) steps", out.split("video: ")[1]).group(1))
        assert 2 <= gif.n_frames <= trace + 1 and gif.size == (2 * 128, 128)  # (a repeated frame is merged)
    assert "| pick 1 on 1 | sens | ours (λ=0) | 2 |" in out and "| pick 1 on 2 | sens | ours" in out
    assert len(list((tmp_path / "strips").glob("*.png"))) == 2 and (tmp_path / "c.png").exists()
    assert "How the episodes ended:\n\n- pick 1 on 1 (sens, λ=0): " in out and "success by tower side: " in out
    results = json.loads((tmp_path / "t.json").read_text())
    assert all(sum(r["breakdown"]["outcomes"].values()) == 2 and "episodes" not in r for r in results)
    kept = (tmp_path / "t.md").read_text()  # what it printed, headed by its command
    assert kept.startswith(f"Command: `kuka-cell evaluate {run} --episodes 2 ") and "| pick 1 on 2 | sens | ours" in kept


def test_evaluate_cli_writes_every_episode(tmp_path, capsys):
    from thesis_harness.evaluate import main
    out = tmp_path / "episodes.jsonl"
    assert main(["scripted", "--episodes", "3", "--workers", "1", "--heights", "2", "--episodes-out", str(out)]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert [d["seed"] for d in lines] == [0, 1, 2] and {d["test"] for d in lines} == {"pick 3 on 2"}
    assert all(d["outcome"] in ("success", "failure", "truncated") and d["tower_sides"] in ("+x", "-x", "+y", "-y")
               and d["success"] == (d["outcome"] == "success") for d in lines)
    printed = capsys.readouterr().out
    assert "- pick 3 on 2 (scripted baseline, λ=0): " in printed


def test_place_episodes_say_where_they_started_and_failures_every_policy_shares(tmp_path, capsys):
    """Place 4 on 8, the bundled policy beside the scripted baseline on the same seeds: each episode keeps its start
    distance, closest approach and X_goal; the breakdown counts successes by start; the shared failures are
    counted."""
    from thesis_harness.evaluate import main
    out = tmp_path / "episodes.jsonl"
    policy = str(REPO / "rl_agent/models/place4-rel-sens_no_gr")
    assert main([policy, "scripted-place", "--episodes", "3", "--workers", "1", "--heights", "8",
                 "--episodes-out", str(out)]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(lines) == 6 and {d["test"] for d in lines} == {"place 4 on 8"}
    for d in lines:
        assert 0 < d["closest"] <= d["start_distance"] < 0.2 and d["goal"][2] == pytest.approx(0.42, abs=0.01)
    printed = capsys.readouterr().out
    assert "- place 4 on 8 (scripted baseline, λ=0): " in printed and "success by start (" in printed
    failed = sum(not any(d["success"] for d in lines if d["seed"] == seed) for seed in (0, 1, 2))
    assert f"- place 4 on 8 (sens, relative, no gr; scripted baseline): {failed} of 3" in printed


def test_evaluate_refuses_bad_seeds_and_unwritable_outputs_before_any_episode_runs(tmp_path, capsys, monkeypatch):
    import thesis_harness.evaluate as ev
    from rl_agent.train import main as train_main
    def no_episodes(*a, **k):
        raise AssertionError("episodes ran before the options were checked")

    monkeypatch.setattr(ev, "evaluate", no_episodes)
    (tmp_path / "file").write_text("")
    for extra, says in ((["--seeds", "3", "-1"], "--seeds must be >= 0"),
                        (["--json", str(tmp_path / "missing" / "x.json")], "does not exist"),
                        (["--csv", str(tmp_path)], "it is a folder"),
                        (["--strips", str(tmp_path / "file" / "strips")], "cannot create the folder")):
        assert ev.main(["scripted", "--episodes", "2"] + extra) == 2
        err = capsys.readouterr().err
        assert says in err and "Traceback" not in err
    assert not (tmp_path / "missing").exists()
    assert train_main(["--resume", str(tmp_path / "nowhere")]) == 2
    assert f"no run directory or checkpoint at {tmp_path / 'nowhere'}" in capsys.readouterr().err


def test_the_thesis_tables_are_complete():
    from thesis_harness.thesis import THESIS_ROWS, thesis_row
    assert len([k for k in THESIS_ROWS if k.startswith("place 4 on")]) == 23  # Table 3.2
    for test, label in (("pick 3 on row", "sens"), ("pick 3 on row", "sens, no gr"), ("pick 3 on 4", "none in obs"),
                        ("pick 3 on 3", "all in obs"), ("place 4 on 3", "none in obs, absolute"),
                        ("place 4 on 8", "sens, relative, no gr")):
        assert thesis_row(test, label), (test, label)
    assert thesis_row("pick 3 on 2", "sens", 1 / 25)[0] == "0.7165 ± 2.76%"  # Table 3.5


