"""The visual loop's core: latents as observations, the state-similarity reward, batched encoding, and PPO on it."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from helpers import TINY_REACHER_VAE as TINY_REACHER
from helpers import save_tiny_reacher_vae

from perception_vae.model import ActionVAE, StateVAE, VAEConfig, save_checkpoint
from rl_agent.config import TrainConfig


@pytest.fixture(scope="module")
def reacher_vae(tmp_path_factory):
    return save_tiny_reacher_vae(tmp_path_factory.mktemp("vae") / "model.pt")


def _latent_env(vae, n=2, max_steps=4, **kw):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rl_agent.latent import vae_env_kwargs, visual_factory
    from rl_agent.visual import LatentVecEnv
    c = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(vae), reward="state-similarity",
                    max_steps=max_steps, **kw)
    venv = DummyVecEnv([visual_factory(vae_env_kwargs(c.env_kwargs(), vae), ignore_sigint=False) for _ in range(n)])
    venv.seed(3)
    return LatentVecEnv(venv, vae, c.reward, c.goal_conditioned, goal_input=c.goal_input), venv


def test_latent_observations_and_the_state_similarity_reward_follow_the_encoder(reacher_vae):
    from perception_vae.core import Encoder
    env, inner = _latent_env(reacher_vae, goal_conditioned=True, goal="random")
    enc = Encoder(reacher_vae)
    try:
        obs = env.reset()
        assert obs.shape == (2, 16) and obs.dtype == np.float32
        cell = inner.envs[0].unwrapped
        z0 = enc.encode(cell.cell.stacked_images())
        zg = enc.encode(cell.goal_observation())
        assert np.allclose(obs[0, :8], z0, atol=1e-5) and np.allclose(obs[0, 8:], zg, atol=1e-5)
        for _ in range(3):  # max_steps=4 observations: the third step ends both episodes
            obs, rew, done, infos = env.step(np.array([[0.3, -0.2], [-0.1, 0.4]], np.float32))
            for i in range(2):
                z = infos[i]["terminal_observation"][:8] if done[i] else obs[i, :8]
                g = infos[i]["terminal_observation"][8:] if done[i] else obs[i, 8:]
                d = np.linalg.norm(z.astype(np.float64) - g)
                assert infos[i]["latent_distance"] == pytest.approx(d, rel=1e-5, abs=1e-6)
                assert rew[i] == pytest.approx(-d * d, rel=1e-4, abs=1e-6)  # eq. 4.2 on the produced observation
        assert done.all()  # truncated at max_steps: reach_terminate is off, only images tell the agent
        assert not np.allclose(obs[0, 8:], infos[0]["terminal_observation"][8:])  # a new episode, a new goal
    finally:
        env.close()


def test_the_difference_goal_input_observes_the_way_to_the_goal(reacher_vae):
    from perception_vae.core import Encoder
    env, inner = _latent_env(reacher_vae, n=1, goal_conditioned=True, goal="random", goal_input="difference")
    enc = Encoder(reacher_vae)
    try:
        obs = env.reset()
        cell = inner.envs[0].unwrapped
        z0, zg = enc.encode(cell.cell.stacked_images()), enc.encode(cell.goal_observation())
        assert obs.shape == (1, 16)
        assert np.allclose(obs[0, :8], z0, atol=1e-5) and np.allclose(obs[0, 8:], zg - z0, atol=1e-5)
    finally:
        env.close()
    with pytest.raises(ValueError, match="goal_input: Input should be 'stack' or 'difference'"):
        TrainConfig(world="reacher", task="reach", obs="latent", vae=str(reacher_vae), goal_input="sum")


def test_goal_equal_to_the_observation_gives_reward_zero(reacher_vae):
    env, inner = _latent_env(reacher_vae, n=1)
    try:
        env.reset()
        cell = inner.envs[0].unwrapped.cell
        cell.q = cell.q_goal.copy()  # put the arm on its goal: the images are the goal images
        cell._apply(cell.q)
        cell.touch()
        _, rew, _, infos = env.step(np.zeros((1, 2), np.float32))
        assert infos[0]["latent_distance"] == pytest.approx(0.0, abs=1e-5) and rew[0] == pytest.approx(0.0, abs=1e-8)
    finally:
        env.close()


def test_a_vae_for_the_other_world_is_refused(reacher_vae):
    from rl_agent.latent import vae_env_kwargs
    with pytest.raises(ValueError, match="channels"):
        vae_env_kwargs(TrainConfig(task="reach", obs="latent", vae=str(reacher_vae)).env_kwargs(), reacher_vae)


def test_latent_settings_are_checked():
    assert TrainConfig(world="reacher", task="reach", obs="latent").vae  # the world's bundled VAE (test_train)
    with pytest.raises(ValueError, match="state-similarity"):
        TrainConfig(task="reach", obs="none", reward="state-similarity")
    with pytest.raises(ValueError, match="reacher"):
        TrainConfig(world="reacher", task="pick", obs="none")
    with pytest.raises(ValueError, match="reacher_bounds is Reacher's"):
        TrainConfig(task="reach", obs="none", reacher_bounds="thesis")
    with pytest.raises(ValueError, match="encoder_engine runs the VAE of obs=latent"):
        TrainConfig(task="pick", obs="none", encoder_engine="torch")


def test_training_encodes_on_the_engine_it_is_given(reacher_vae):
    """``encoder_engine`` reaches the learner's encoder; torch and onnxruntime agree to 1e-5, not necessarily bit
    for bit (why a card records the engine)."""
    from rl_agent.learner import in_process_env
    latents = {}
    for engine in ("torch", "onnxruntime"):
        c = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(reacher_vae), max_steps=4,
                        encoder_engine=engine)
        venv = in_process_env(c, 1, seed=5, subprocess_envs=False)
        try:
            assert venv.venv.encoder.engine == engine
            latents[engine] = venv.reset()
        finally:
            venv.close()
    np.testing.assert_allclose(latents["torch"], latents["onnxruntime"], atol=1e-5)
    # through the graph, each cell's perception_node gets it as its engine parameter
    from rl_agent.ros.cells import cell_nodes
    sim, perception = cell_nodes(c.env_kwargs(), str(reacher_vae), engine="torch")
    assert perception.name == "perception_node" and perception.parameters["engine"] == "torch"


def test_ppo_trains_on_latents_and_saves_a_card(reacher_vae, tmp_path):
    from rl_agent.train import train
    c = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(reacher_vae), reward="state-similarity",
                    max_steps=5, total_steps=64, n_envs=2, n_steps=32, batch_size=32, n_epochs=1, eval_episodes=0,
                    checkpoint_every=32, encoder_engine="torch")
    card = train(c, tmp_path / "run", progress=False, subprocess_envs=False)
    assert card["env_steps"] >= 64 and card["finished"] and card["encoder_engine"] == "torch"
    assert "encoded by torch" in (tmp_path / "run" / "card.md").read_text()
    assert (tmp_path / "run" / "model.zip").exists() and (tmp_path / "run" / "normalization.npz").exists()
    import json

    from perception_vae.model import digest
    from thesis_harness.evaluate import main as evaluate
    assert json.loads((tmp_path / "run" / "card.json").read_text())["vae_model_id"] == digest(reacher_vae)
    assert evaluate([str(tmp_path / "run"), "--episodes", "2", "--distances", "30", "160",
                     "--json", str(tmp_path / "rows.json")]) == 0
    rows = json.loads((tmp_path / "rows.json").read_text())
    assert [r["distance"] for r in rows] == [30.0, 160.0] and all(r["episodes"] == 2 for r in rows)
    # the same policy in the thesis's joint limits: its rows say so
    assert evaluate([str(tmp_path / "run"), "--episodes", "1", "--distances", "160", "--reacher-bounds", "thesis",
                     "--json", str(tmp_path / "thesis.json")]) == 0
    [row] = json.loads((tmp_path / "thesis.json").read_text())
    assert row["policy"].endswith("run (thesis bounds; trained open)") and row["episodes"] == 1
    # --write-card keeps a latent policy's rows and command in its card (as the results pages read them)
    assert evaluate([str(tmp_path / "run"), "--episodes", "1", "--distances", "30", "--write-card",
                     "--markdown", str(tmp_path / "rows.md")]) == 0
    ev = json.loads((tmp_path / "run" / "card.json").read_text())["evaluation"]
    assert ev["table"] == "4.2" and ev["command"].startswith("kuka-cell evaluate ") and len(ev["rows"]) == 1
    assert (tmp_path / "rows.md").read_text().startswith("Command: `kuka-cell evaluate ")


def test_a_reacher_policy_is_tested_with_the_stop_between_start_and_goal(reacher_vae, tmp_path):
    """``--reacher-start across_stop``: every start lies past the stop nearer the goal (its legal path 360 - d
    degrees), the rows say so, and a goal no start can pass a stop from is refused before any episode."""
    from rl_agent.train import train
    from thesis_harness.evaluate import main as evaluate
    c = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(reacher_vae), reward="state-similarity",
                    reacher_bounds="thesis", reacher_goal_base=160.0, max_steps=5, total_steps=32, n_envs=1,
                    n_steps=32, batch_size=32, n_epochs=1, eval_episodes=0, checkpoint_every=32)
    train(c, tmp_path / "run", progress=False, subprocess_envs=False)
    card = json.loads((tmp_path / "run" / "card.json").read_text())
    assert card["env_kwargs"]["reacher_goal_base"] == 160.0 and "reacher_start" not in card["env_kwargs"]
    for start, legal in (("across_stop", 360 - 30), ("clear", 30)):
        assert evaluate([str(tmp_path / "run"), "--episodes", "2", "--distances", "30", "--reacher-start", start,
                         "--json", str(tmp_path / f"{start}.json")]) == 0
        [row] = json.loads((tmp_path / f"{start}.json").read_text())
        assert row["state_initial"] == pytest.approx(np.radians(legal))
        assert row["policy"].endswith("run (start across_stop)" if start == "across_stop" else "run")
    open_world = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(reacher_vae), max_steps=5,
                             total_steps=32, n_envs=1, n_steps=32, batch_size=32, n_epochs=1, eval_episodes=0)
    train(open_world, tmp_path / "open", progress=False, subprocess_envs=False)
    assert evaluate([str(tmp_path / "open"), "--episodes", "1", "--distances", "30", "--reacher-start",
                     "across_stop"]) == 2
    with pytest.raises(ValueError, match="must exceed 180"):
        TrainConfig(world="reacher", task="reach", obs="none", reacher_bounds="thesis", reach_distance=30.0,
                    reacher_start="across_stop")


def test_latent_policies_of_several_seeds_get_table_4_2_rows_over_the_seeds(reacher_vae, tmp_path):
    from rl_agent.train import train
    from thesis_harness.evaluate import main as evaluate
    runs = []
    for seed in (1, 2):
        c = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(reacher_vae), reward="state-similarity",
                        max_steps=3, total_steps=32, n_envs=1, n_steps=32, batch_size=32, n_epochs=1, eval_episodes=0,
                        seed=seed)
        train(c, tmp_path / f"s{seed}", progress=False, subprocess_envs=False)
        runs.append(str(tmp_path / f"s{seed}"))
    assert evaluate([*runs, "--episodes", "2", "--distances", "30", "160", "--across-seeds",
                     "--json", str(tmp_path / "seeds.json"), "--markdown", str(tmp_path / "seeds.md")]) == 0
    data = json.loads((tmp_path / "seeds.json").read_text())
    assert len(data["runs"]) == 4 and [r["distance"] for r in data["across_seeds"]] == [30.0, 160.0]
    for r in data["across_seeds"]:
        assert r["seeds"] == [1, 2] and r["world"] == "reacher" and len(r["success_rate"]["per_seed"]) == 2
        assert r["final"]["mean_ci"][0] <= r["final"]["mean"] <= r["final"]["mean_ci"][1] and "iqm" not in r["final"]
        assert r["models"] == ["final", "final"]  # a latent row says which model of each run it tested, too
    assert "| reacher | 160 | 2 | final | " in (tmp_path / "seeds.md").read_text()


def test_her_sees_goal_dicts_relabels_with_the_latent_reward_and_its_policy_takes_z_and_z_goal(reacher_vae, tmp_path):
    import json

    from stable_baselines3.common.vec_env import VecMonitor

    from rl_agent.policy import Policy
    from rl_agent.train import train
    from rl_agent.visual import LatentVecEnv
    from thesis_harness.evaluate import main as evaluate
    env, inner = _latent_env(reacher_vae, goal_conditioned=True, goal="random")
    her_env = VecMonitor(LatentVecEnv(inner, reacher_vae, "state-similarity", True, her=True))
    try:
        obs = her_env.reset()
        assert set(obs) == {"observation", "achieved_goal", "desired_goal"} and obs["desired_goal"].shape == (2, 8)
        assert np.array_equal(obs["observation"], obs["achieved_goal"])
        for _ in range(3):
            obs, rew, done, infos = her_env.step(np.array([[0.3, -0.2], [-0.1, 0.4]], np.float32))
        term = infos[0]["terminal_observation"]  # a dict too, as HER's buffer stores it
        assert done.all() and set(term) == {"observation", "achieved_goal", "desired_goal"}
        assert rew[0] == pytest.approx(-infos[0]["latent_distance"] ** 2, rel=1e-4)
        # relabelling goes through env_method("compute_reward") of the outermost VecEnv, as HerReplayBuffer calls it
        a, g = np.random.default_rng(0).normal(size=(2, 5, 8)).astype(np.float32)
        got = her_env.env_method("compute_reward", a, g, [{}] * 5, indices=[0])
        assert len(got) == 1 and np.allclose(got[0], -np.sum((a.astype(np.float64) - g) ** 2, axis=1), rtol=1e-5)
    finally:
        her_env.close()
        env.close()
    with pytest.raises(ValueError, match="her needs goal_conditioned"):
        TrainConfig(world="reacher", task="reach", obs="latent", vae=str(reacher_vae), algo="ppo", her=True,
                    goal_conditioned=True)
    c = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(reacher_vae), reward="state-similarity",
                    algo="sac", her=True, goal_conditioned=True, goal="random", max_steps=5, total_steps=80,
                    n_envs=2, batch_size=16, learning_starts=20, buffer_size=500, eval_episodes=0, net=(16, 16),
                    checkpoint_every=40)
    card = train(c, tmp_path / "run", progress=False, subprocess_envs=False)
    assert card["finished"] and card["env_steps"] >= 80 and card["algo"] == "sac"
    assert not (tmp_path / "run" / "normalization.npz").exists()  # raw latents
    policy = Policy(tmp_path / "run")
    assert policy.goal_dict and policy.obs_size == 16
    action = policy.act(np.zeros(16, np.float32))
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)
    assert evaluate([str(tmp_path / "run"), "--episodes", "1", "--distances", "30",
                     "--json", str(tmp_path / "rows.json")]) == 0
    assert json.loads((tmp_path / "rows.json").read_text())[0]["episodes"] == 1
    # a checkpoint of a run still training (no card yet, only config.json) is evaluated as a latent policy too
    (tmp_path / "run" / "card.json").unlink()
    assert evaluate([str(tmp_path / "run" / "checkpoints" / "ckpt_80_steps.zip"), "--episodes", "1", "--distances",
                     "30", "--json", str(tmp_path / "rows2.json")]) == 0
    assert json.loads((tmp_path / "rows2.json").read_text())[0]["distance"] == 30.0


def test_reproduce_table_4_2_runs_end_to_end_on_tiny_models(tmp_path):
    from thesis_harness.reproduce import main
    torch.manual_seed(1)
    for kind in ("vanilla", "action"):
        config = VAEConfig(kind=kind, **TINY_REACHER)
        (tmp_path / "vaes" / f"reacher-{kind}").mkdir(parents=True)
        save_checkpoint(tmp_path / "vaes" / f"reacher-{kind}" / "model.pt", StateVAE(config),
                        ActionVAE(config) if kind == "action" else None)
    rc = main(["table-4.2", "--worlds", "reacher", "--vaes", str(tmp_path / "vaes"), "--out", str(tmp_path / "out"),
               "--steps", "64", "--episodes", "2", "--rollout", "32", "--n-envs", "1", "--no-progress",
               "--reacher-bounds", "thesis"])
    assert rc == 0
    table = (tmp_path / "out" / "table.md").read_text()
    assert "(reduced)" in table and "reacher action, state-similarity | 160" in table
    assert "--reacher-bounds thesis`" in table and "Reacher's joint limits thesis" in table
    card = json.loads((tmp_path / "out" / "reacher-action-state-similarity" / "card.json").read_text())
    assert card["env_kwargs"]["reacher_bounds"] == card["config"]["reacher_bounds"] == "thesis"
    assert "2.3935 ± 0.1044" in table  # the thesis's number beside ours

    rows = json.loads((tmp_path / "out" / "results.json").read_text())
    assert len(rows) == 3 * 5 and all(r["episodes"] == 2 and 0 <= r["success_rate"] <= 1 for r in rows)
    # the state-space initial distance is the row's angle
    assert [round(float(np.degrees(r["state_initial"]))) for r in rows[:5]] == [30, 80, 100, 120, 160]


def test_reproduce_table_4_2_without_vaes_says_which_are_missing(tmp_path, capsys):
    from thesis_harness.reproduce import main
    assert main(["table-4.2", "--vaes", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "reacher-action" in capsys.readouterr().err


def test_a_graph_episode_through_perception_node_equals_the_in_process_one(reacher_vae):
    """The same seed and actions: the latents and state-similarity rewards that sim_node + perception_node publish
    are the ones rl_agent.visual computes in-process (within float tolerance of two torch configurations)."""
    from rl_agent.latent import vae_env_kwargs
    from rl_agent.ros.cells import cell_logs, launch_cells, stop_cells
    from rl_agent.ros.graph_env import GraphError
    from rl_agent.ros.graph_vec_env import graph_vec_env
    c = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(reacher_vae), reward="state-similarity",
                    max_steps=4)
    kwargs = vae_env_kwargs(c.env_kwargs(), reacher_vae)
    names, procs = launch_cells(1, kwargs, prefix=f"/gl{np.random.randint(1e9)}_", vae=str(reacher_vae))
    venv = None
    try:
        venv = graph_vec_env(names, kwargs, latent={"dim": 8, "reward": "state-similarity"}, timeout=60.0)
        venv.seed(5)
        local, _ = _latent_env(reacher_vae, n=1, max_steps=4)
        local.seed(5)
        actions = np.random.default_rng(0).uniform(-1, 1, (3, 1, 2)).astype(np.float32)
        g_obs, l_obs = venv.reset(), local.reset()
        np.testing.assert_allclose(g_obs, l_obs, atol=1e-5)
        for a in actions:
            g_obs, g_r, g_d, g_i = venv.step(a)
            l_obs, l_r, l_d, l_i = local.step(a)
            np.testing.assert_allclose(g_r, l_r, rtol=1e-4, atol=1e-6)
            assert g_d.tolist() == l_d.tolist()
            if g_d[0]:
                np.testing.assert_allclose(g_i[0]["terminal_observation"], l_i[0]["terminal_observation"], atol=1e-5)
                assert g_i[0]["episode_metrics"]["success"] == l_i[0]["episode_metrics"]["success"]
            else:
                np.testing.assert_allclose(g_obs, l_obs, atol=1e-5)
        assert g_d[0]  # max_steps=4: the third step ended it
        local.close()
    except GraphError as exc:  # what the cells said (their logs) when they did not answer
        raise AssertionError(f"{exc}\n{cell_logs(procs)}") from None
    finally:
        if venv is not None:
            venv.close()
        stop_cells(procs)


def test_the_latent_training_command_evaluates_its_card_on_latents(reacher_vae, tmp_path):
    """`kuka-cell train-agent --obs latent` trained, saved, then fed raw images to its latent policy in the card's
    evaluation ("observation has 98304 values; this policy takes 256") and exited 1. Its card evaluation is now
    Table 4.2's, on latents, at the world's initial distances."""
    import json

    from rl_agent.budgets import VISUAL
    from rl_agent.train import main
    run = tmp_path / "latent"
    assert main(["--world", "reacher", "--task", "reach", "--obs", "latent", "--reward", "state-similarity", "--vae",
                 str(reacher_vae), "--goal", "fixed", "--max-steps", "3", "--total-steps", "16", "--n-envs", "1",
                 "--n-steps", "8", "--batch-size", "8", "--n-epochs", "1", "--net", "8", "--eval-episodes", "2",
                 "--no-progress", "--out", str(run)]) == 0
    ev = json.loads((run / "card.json").read_text())["evaluation"]
    assert ev["table"] == "4.2" and [r["distance"] for r in ev["rows"]] == VISUAL["worlds"]["reacher"]
    assert all(r["episodes"] == 2 for r in ev["rows"])
    md = (run / "card.md").read_text()
    assert "| initial distance |" in md and "- observation: the latent of `" in md
    assert "(REDUCED budget: the full one is 300,000 env steps)" in md  # 16 steps: labelled wherever it shows
