"""kuka_cell.agent.evaluate and thesis: episodes, rows beside the thesis's, the command."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
from helpers import REPO, Still

from kuka_cell.agent.evaluate import rse, run_episodes, summarise_row


def test_evaluation_of_known_policies():
    """The scripted driver succeeds on Pick; a policy that never moves never does, and is truncated."""
    from kuka_cell.agent import evaluate as ev

    kw = {"world": "kuka", "task": "pick", "layout": "tower", "tower_height": 2, "observation_space": "none",
          "max_steps": 15}
    scripted = summarise_row("s", run_episodes("scripted", kw, 6, seeds=(0,), workers=1))
    assert scripted.success_rate >= 5 / 6 and 3 <= scripted.trace <= 10
    ev._WORKER["policy"] = Still()
    still_metrics = ev._run_episodes(({**kw, "observation_space": "sens"}, [0, 1, 2], 19))
    still = summarise_row("x", still_metrics)
    assert still.success_rate == 0.0 and still.trace == 14 and still.displacement < 0.01
    # every episode says what ended it, and the breakdown counts it
    assert [m["seed"] for m in still_metrics] == [0, 1, 2]
    assert {m["outcome"] for m in still_metrics} == {"truncated"} and all(m["tower_sides"] for m in still_metrics)
    b = ev.breakdown(still_metrics)
    assert b["outcomes"] == {"truncated": 3} and b["failure_reasons"] == {"max_steps=15 reached": 3}
    assert sum(v["episodes"] for v in b["success_by_tower_side"].values()) == 3
    assert ev.reason_kind("goal block pushed 0.062 m from its start") == "goal block pushed # m from its start"
    assert ev.reason_summary(["goal block pushed 0.112 m from its start", "goal block pushed 0.031 m from its start"]) \
        == "goal block pushed 0.031..0.112 m from its start"
    assert rse(np.array([1.0, 1.0])) == 0.0 and np.isnan(rse(np.array([1.0])))


def test_thesis_rows_sit_beside_ours():
    from kuka_cell.agent.evaluate import markdown_table

    row = summarise_row("pick 3 on 3", [{"success": True, "trace": 4, "displacement": 0.1, "displacement_success": 0.1},
                                        {"success": False, "trace": 49, "displacement": 0.3, "displacement_success": None}])
    table = markdown_table([{"row": row.as_dict(), "label": "sens", "lam": 0.0}])
    assert "| pick 3 on 3 | sens | ours (λ=0) | 2 | 0.5000 ± 100.00% |" in table
    assert "| pick 3 on 3 | sens | thesis | 2000 | 0.9940 ± 0.34% |" in table


def test_a_pick_test_on_another_tower_gap_says_so_in_its_row():
    """The thesis's rows mean its adjacent tower (4 mm): a test cell with another gap names it, and the thesis's
    row for the same test still sits beside it (for comparison, under its own name)."""
    from kuka_cell.agent.evaluate import gap_suffix, markdown_table, test_cells

    card = {"env_kwargs": {"world": "kuka", "task": "pick", "layout": "tower", "tower_height": 3, "tower_gap": 0.03}}
    assert [n for n, _ in test_cells(card, [3, 4], None)] == ["pick 3 on 3 (gap 3 cm)", "pick 3 on 4 (gap 3 cm)"]
    name, kw = test_cells(card, None, ["row"], tower_gap=0.004)[0]
    assert name == "pick 3 on row" and kw["tower_gap"] == 0.004 and gap_suffix(kw) == ""
    place = {"env_kwargs": {"world": "kuka", "task": "place", "layout": "relative", "tower_height": 4}}
    assert test_cells(place, None, None, tower_gap=0.03) == [("place 4 on 4", place["env_kwargs"])]
    row = summarise_row("pick 3 on 3 (gap 3 cm)", [{"success": True, "trace": 4, "displacement": 0.1}])
    table = markdown_table([{"row": row.as_dict(), "label": "sens", "lam": 0.0, "env_kwargs": card["env_kwargs"]}])
    assert "| pick 3 on 3 (gap 3 cm) | sens | ours (λ=0) |" in table
    assert "| pick 3 on 3 | sens | thesis | 2000 | 0.9940 ± 0.34% |" in table


def test_evaluate_cli_writes_tables_curves_strips_and_videos(tiny_run, tmp_path, capsys):
    from PIL import Image

    from kuka_cell.agent.evaluate import main

    run, _ = tiny_run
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
    from kuka_cell.agent.evaluate import main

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
    from kuka_cell.agent.evaluate import main

    out = tmp_path / "episodes.jsonl"
    policy = str(REPO / "kuka_cell/agent/models/place4-rel-sens_no_gr")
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


def test_shared_failures_and_place_starts_count_what_they_say():
    from kuka_cell.agent.evaluate import goal_reach, place_starts, shared_failures

    def result(label, successes):
        episodes = [{"seed": k, "success": ok, "outcome": "success" if ok else "truncated"}
                    for k, ok in enumerate(successes)]
        return {"row": {"name": "place 4 on 9"}, "label": label, "episodes": episodes}

    text = shared_failures([result("a", [True, False, False, True]), result("b", [False, True, False, False])])
    assert text == "- place 4 on 9 (a; b): 1 of 4 (1 truncated)"
    assert shared_failures([result("a", [False])]) == ""  # one policy: nothing to share
    metrics = [{"success": True, "start_distance": 0.155, "outcome": "success", "closest": 0.01},
               {"success": False, "start_distance": 0.10, "outcome": "truncated", "closest": 0.08},
               {"success": False, "start_distance": 0.17, "outcome": "truncated", "closest": 0.12}]
    got = place_starts(metrics, 0.15)
    assert got["by_start"] == {"farther": {"successes": 0, "episodes": 1}, "nearer": {"successes": 0, "episodes": 1},
                               "on the sphere": {"successes": 1, "episodes": 1}}
    assert got["timeouts_closest_m"] == [0.08, 0.1, 0.12]
    reach = goal_reach([{"success": True, "goal": [0.5, 0.0, 0.4]}, {"success": False, "goal": [0.55, 0.1, 0.4]},
                        {"success": True, "goal": [0.62, 0.0, 0.4]}])  # the base stands at (-0.1, 0)
    assert reach == {"0.6-0.7": {"successes": 1, "episodes": 2}, "0.7-0.8": {"successes": 1, "episodes": 1}}


def test_evaluate_refuses_bad_seeds_and_unwritable_outputs_before_any_episode_runs(tmp_path, capsys, monkeypatch):
    import kuka_cell.agent.evaluate as ev
    from kuka_cell.agent.train import main as train_main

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
    from kuka_cell.agent.thesis import THESIS_ROWS, thesis_row

    assert len([k for k in THESIS_ROWS if k.startswith("place 4 on")]) == 23  # Table 3.2
    for test, label in (("pick 3 on row", "sens"), ("pick 3 on row", "sens, no gr"), ("pick 3 on 4", "none in obs"),
                        ("pick 3 on 3", "all in obs"), ("place 4 on 3", "none in obs, absolute"),
                        ("place 4 on 8", "sens, relative, no gr")):
        assert thesis_row(test, label), (test, label)
    assert thesis_row("pick 3 on 2", "sens", 1 / 25)[0] == "0.7165 ± 2.76%"  # Table 3.5


def test_the_last_step_says_is_success_as_sb3_reads_it():
    """SB3 and the rl-zoo log a success rate from ``info["is_success"]`` at the end of an episode."""
    import gymnasium as gym

    import kuka_cell.sim.envs  # noqa: F401  (registers the ids)
    from kuka_cell.agent.scripted import ScriptedPolicy

    scripted = ScriptedPolicy()
    for act, expected in ((scripted.act, True), (lambda obs: np.zeros(4), False)):
        env = gym.make("kuka_cell/Pick-none-v0", tower_height=1, max_steps=20)  # the scripted policy reads none
        obs, _ = env.reset(seed=3)
        while True:
            obs, _, terminated, truncated, info = env.step(act(obs))
            assert "is_success" not in info or terminated or truncated
            if terminated or truncated:
                break
        env.close()
        assert info["is_success"] is expected and info["is_success"] == info["episode_metrics"]["success"]


def test_the_sb3_example_of_docs_running_md_runs_and_reports_a_success_rate():
    """The Python block of docs/running.md, run as written (a documented example cannot break silently)."""
    import contextlib
    import io
    import re

    text = (REPO / "docs" / "running.md").read_text()
    block = re.search(r"```python\n(.*?)```", text, re.DOTALL).group(1)
    assert "evaluate_policy" in block and "is_success" in block
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "docs/running.md", "exec"), {})
    assert re.search(r"mean reward -?[\d.]+, success rate [01]\.\d\d", out.getvalue()), out.getvalue()


def test_sb3_monitor_and_evaluate_policy_report_the_bundled_policys_success_rate():
    """The bundled pick policy, loaded by SB3 itself (PPO.load) on the registered Gymnasium id inside SB3's Monitor:
    evaluate_policy's episodes carry ``is_success`` (what SB3's EvalCallback and the rl-zoo count), and the rate
    is the policy's (its card: 0.99 over 500 episodes on this cell)."""
    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import PPO
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    import kuka_cell.sim.envs  # noqa: F401 (registers the ids)
    from kuka_cell.agent.bundled import bundled_policy

    run = bundled_policy("pick", "sens")
    card = json.loads((run / "card.json").read_text())
    norm = np.load(run / "normalization.npz")
    kwargs = {k: v for k, v in card["env_kwargs"].items() if k not in ("world", "observation_space")}
    env = gym.make("kuka_cell/Pick-sens-v0", **kwargs)
    env = Monitor(gym.wrappers.TransformObservation(env, lambda o: np.clip(
        (o - norm["mean"]) / np.sqrt(norm["var"] + norm["epsilon"]), -norm["clip_obs"], norm["clip_obs"]).astype(
        np.float32), env.observation_space))
    env.reset(seed=1000)
    successes = []
    evaluate_policy(PPO.load(run / "model.zip", device="cpu"), env, n_eval_episodes=10, callback=lambda local, _: (
        successes.append(local["info"]["is_success"]) if local["done"] else None))
    env.close()
    assert len(successes) == 10 and np.mean(successes) >= 0.7, successes
