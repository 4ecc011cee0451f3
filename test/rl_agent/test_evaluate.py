"""rl_agent.evaluate: episodes, their indicators and how they ended; SB3's own readers of them."""
from __future__ import annotations

import json
import re

import numpy as np
from helpers import REPO, Still

from rl_agent.evaluate import rse, run_episodes, summarise_row


def test_evaluation_of_known_policies():
    """The scripted driver succeeds on Pick; a policy that never moves never does, and is truncated."""
    from rl_agent import evaluate as ev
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
    place = ev._run_episodes(({**kw, "task": "place", "layout": "relative", "observation_space": "sens"}, [0], 19))
    assert place[0]["start_distance"] > 0.1 and place[0]["closest"] > 0 and "tower_sides" not in place[0]
    b = ev.breakdown(still_metrics)
    assert b["outcomes"] == {"truncated": 3} and b["failure_reasons"] == {"max_steps=15 reached": 3}
    assert sum(v["episodes"] for v in b["success_by_tower_side"].values()) == 3
    assert ev.reason_kind("goal block pushed 0.062 m from its start") == "goal block pushed # m from its start"
    assert ev.reason_summary(["goal block pushed 0.112 m from its start", "goal block pushed 0.031 m from its start"]) \
        == "goal block pushed 0.031..0.112 m from its start"
    assert rse(np.array([1.0, 1.0])) == 0.0 and np.isnan(rse(np.array([1.0])))


def test_shared_failures_and_place_starts_count_what_they_say():
    from rl_agent.evaluate import goal_reach, place_starts, shared_failures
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


def test_the_last_step_says_is_success_as_sb3_reads_it():
    """SB3 and the rl-zoo log a success rate from ``info["is_success"]`` at the end of an episode."""
    import gymnasium as gym

    import kuka_sim.envs  # noqa: F401  (registers the ids)
    from rl_agent.scripted import ScriptedPolicy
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

    import kuka_sim.envs  # noqa: F401 (registers the ids)
    from rl_agent.bundled_models import bundled_policy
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
