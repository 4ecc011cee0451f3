"""kuka_cell.agent: PPO training (real SB3, real PyBullet), checkpoints, resume, Ctrl-C, evaluation, the core's safety."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import REPO

from kuka_cell.agent.config import TrainConfig
from kuka_cell.agent.core import AgentCore
from kuka_cell.agent.evaluate import rse, run_episodes, summarise_row
from kuka_cell.agent.policy import Policy, PolicyError

ROOT = REPO


@pytest.fixture
def tiny_run(tiny_policy):
    return tiny_policy


def test_config_refuses_bad_values():
    with pytest.raises(ValueError, match="obs: Input should be 'all'"):
        TrainConfig(obs="pixels")
    with pytest.raises(ValueError, match="layout for pick"):
        TrainConfig(task="pick", layout="relative")
    with pytest.raises(ValueError, match="tower_height"):
        TrainConfig(tower_height=10)
    with pytest.raises(ValueError, match="cpu_affinity: Input should be 'auto' or 'none'"):
        TrainConfig(cpu_affinity="spread")
    c = TrainConfig(task="place")
    assert c.resolved_layout == "relative" and TrainConfig.from_dict(c.as_dict()) == c
    with pytest.raises(ValueError, match="unknown training settings"):
        TrainConfig.from_dict({"bogus": 1})


def test_training_saves_model_normalisation_checkpoints_card_and_tensorboard(tiny_run):
    run, card = tiny_run
    for name in ("model.zip", "vecnormalize.pkl", "normalization.npz", "card.json", "card.md", "config.json"):
        assert (run / name).exists(), name
    assert sorted(p.name for p in (run / "checkpoints").glob("ckpt_*_steps.zip")) == ["ckpt_32_steps.zip",
                                                                                       "ckpt_64_steps.zip"]
    assert list((run / "tb").glob("**/events.out.tfevents.*"))
    assert card["env_steps"] == 64 and card["finished"] and not card["interrupted"]
    assert card["seed"] == 0 and card["revision"] and card["command"] == "test"


def test_a_card_names_its_grasp_point_and_one_without_it_is_a_link_policy(tiny_run, tmp_path):
    """Since fingers became the default, a card that predates the grasp_point setting must still run on the link
    cell it was trained on: in evaluation (Policy.env_kwargs), the demos' sim (trained_cell, visual_loop) and resume
    (TrainConfig.from_dict)."""
    import shutil

    from kuka_cell.agent.policy import trained_cell
    from kuka_cell.apps.graph import visual_loop

    run, card = tiny_run
    assert card["env_kwargs"]["grasp_point"] == "fingers" and card["config"]["grasp_point"] == "fingers"
    assert Policy(run).env_kwargs["grasp_point"] == "fingers"
    old = tmp_path / "old"
    shutil.copytree(run, old)
    for name in ("card.json", "config.json"):
        d = json.loads((old / name).read_text())
        for part in (d, d.get("config", {}), d.get("env_kwargs", {})):
            part.pop("grasp_point", None)
        (old / name).write_text(json.dumps(d))
    assert Policy(old).env_kwargs["grasp_point"] == "link" and trained_cell(old / "model.zip")["grasp_point"] == "link"
    assert TrainConfig.from_dict(json.loads((old / "config.json").read_text())).grasp_point == "link"
    assert TrainConfig.from_dict({"world": "reacher", "task": "reach", "obs": "none"}).grasp_point == "fingers"  # no Kuka
    sim = {s.name: s.parameters for s in visual_loop("kuka", policy=old)}["sim_node"]
    assert sim["grasp_point"] == "link"
    assert {s.name: s.parameters for s in visual_loop("kuka", policy=run)}["sim_node"]["grasp_point"] == "fingers"


def test_policy_matches_sb3_with_vecnormalize(tiny_run):
    """Our numpy normalisation + predict equals SB3's own VecNormalize.normalize_obs + predict."""
    import pickle

    run, _ = tiny_run
    policy = Policy(run)
    with open(run / "vecnormalize.pkl", "rb") as f:
        vn = pickle.load(f)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = rng.normal(size=policy.obs_size).astype(np.float32)
        ours = policy.act(obs)
        ref, _ = policy.model.predict(vn.normalize_obs(obs[None, :]), deterministic=True)
        np.testing.assert_allclose(ours, np.clip(ref[0], -1, 1), rtol=0, atol=1e-6)
    with pytest.raises(PolicyError, match="takes 138"):
        policy.act(np.zeros(10))
    with pytest.raises(PolicyError, match="non-finite"):
        policy.act(np.full(138, np.nan))


def test_resume_continues_from_the_newest_checkpoint(tiny_run, tmp_path):
    import shutil

    from kuka_cell.agent.train import train

    run, card = tiny_run
    copy = tmp_path / "resumed"
    shutil.copytree(run, copy)
    c = TrainConfig.from_dict(json.loads((copy / "config.json").read_text())).replace(total_steps=96)
    card2 = train(c, copy, resume=copy, progress=False, command="test resume", subprocess_envs=False)
    assert card2["env_steps"] == 96 and card2["finished"]
    assert card2["train_seconds"] >= card["train_seconds"]
    assert (copy / "checkpoints" / "ckpt_96_steps.zip").exists()


def test_the_training_commands_help_gives_each_default_once(capsys):
    """train-agent's help said every setting's default twice ("(default 'ppo') (default: ppo)"), and options
    with no default "(default: None)" after their own words for the fallback."""
    import re

    import pytest

    from kuka_cell.agent.train import main
    from kuka_cell.perception.collect import main as collect_main
    from kuka_cell.perception.train import main as train_vae_main

    for command in (main, train_vae_main, collect_main):
        with pytest.raises(SystemExit):
            command(["--help"])
        text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines anywhere
        assert "(default: None)" not in text
        options = re.split(r" (?=--[a-z])", text.split("options", 1)[1])  # argparse: "options:", tyro: "─ options ─"
        twice = [o.split()[0] for o in options if len(re.findall(r"\(default", o)) > 1]
        assert not twice, f"{command.__module__}: defaults given twice for {twice}"
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: ppo)" in text and "(default: 128 128)" in text and "(default: true)" in text


def test_resume_takes_a_total_steps_that_equals_the_default_and_refuses_other_settings(tiny_run, tmp_path, capsys,
                                                                                          monkeypatch):
    """--resume RUN --total-steps 200000 (TrainConfig's default) once resumed a 100k run to 100k: a flag counted as
    given only when its value differed from the default."""
    import shutil

    from kuka_cell.agent.train import given_config_fields, main

    assert TrainConfig().total_steps == 200_000
    assert given_config_fields(["--resume", "r", "--total-steps", "200000", "--no-progress"]) == {"total_steps"}
    assert given_config_fields(["--out", "o", "--seed", "3", "--net", "8", "8", "--cells", "2"]) == {"seed", "net"}
    assert given_config_fields(["--resume", "r"]) == set()
    run, _ = tiny_run
    copy = tmp_path / "resumed"
    shutil.copytree(run, copy)
    assert main(["--resume", str(copy), "--total-steps", "96", "--seed", "5", "--no-progress"]) == 2
    assert "only --total-steps may change, got --seed" in capsys.readouterr().err
    assert json.loads((copy / "card.json").read_text())["env_steps"] == 64  # nothing was trained
    import kuka_cell.agent.train as train_module

    asked = {}

    def fake_train(c, run, **kw):  # what main hands to train (200k steps would take minutes)
        asked["config"], asked["resume"] = c, kw["resume"]
        return {"interrupted": True, "env_steps": 64, "train_seconds": 0.0}

    monkeypatch.setattr(train_module, "train", fake_train)
    assert main(["--resume", str(copy), "--total-steps", "200000", "--no-progress"]) == 0
    assert asked["config"].total_steps == 200_000 and asked["resume"] == copy
    assert asked["config"].replace(total_steps=64) == TrainConfig.from_dict(
        json.loads((copy / "config.json").read_text())).replace(total_steps=64)  # the run's own settings


def _scalars(run: Path, tag: str) -> list[tuple[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = []
    for d in sorted((run / "tb").iterdir()):
        acc = EventAccumulator(str(d))
        acc.Reload()
        if tag in acc.Tags()["scalars"]:
            out += [(e.step, e.value) for e in acc.Scalars(tag)]
    return sorted(out)


def test_linear_learning_rate_falls_to_zero_at_total_steps_also_when_resumed(tmp_path):
    from kuka_cell.agent.train import train

    c = TrainConfig(task="pick", obs="sens", max_steps=8, total_steps=128, n_envs=1, n_steps=32, batch_size=32,
                    n_epochs=1, eval_episodes=0, checkpoint_every=64, lr_schedule="linear", learning_rate=1e-3)
    train(c.replace(total_steps=64), tmp_path / "run", progress=False, subprocess_envs=False)
    lr = _scalars(tmp_path / "run", "train/learning_rate")
    # over a total of 64 steps: after the first rollout of 32, 1e-3 * (1 - 32/64)
    # SB3 logs each update's rate at the next dump: the update after the rollout of steps 1..32 used 1e-3 * (1 - 32/64)
    assert lr == [(64, pytest.approx(5e-4, rel=1e-4))], lr
    train(c, tmp_path / "run", resume=tmp_path / "run", progress=False, subprocess_envs=False)
    lr = _scalars(tmp_path / "run", "train/learning_rate")
    # resumed with total 128: the schedule is over the new total, falling on from the steps done
    # resumed with a total of 128: the schedule runs over the new total, from the steps done (update at 96)
    assert lr[1:] == [(128, pytest.approx(1e-3 * (1 - 96 / 128), rel=1e-4))], lr
    with pytest.raises(ValueError, match="lr_schedule"):
        c.replace(lr_schedule="cosine")
    with pytest.raises(ValueError, match="rollout_loop"):
        c.replace(rollout_loop="async")


def test_a_lambda_schedule_holds_zero_then_rises_to_lam_in_the_environments(tmp_path):
    from kuka_cell.agent.train import train
    from kuka_cell.sim.envs import CellEnv

    c = TrainConfig(task="pick", obs="sens", max_steps=8, total_steps=96, n_envs=1, n_steps=16, batch_size=16,
                    n_epochs=1, eval_episodes=0, checkpoint_every=64, lam=0.5, lam_delay=32, lam_warmup=32)
    assert [c.lam_at(t) for t in (0, 31, 32, 48, 64, 10**6)] == [0.0, 0.0, 0.0, 0.25, 0.5, 0.5]
    assert TrainConfig(lam=0.2, lam_delay=10).lam_at(9) == 0.0 and TrainConfig(lam=0.2, lam_delay=10).lam_at(10) == 0.2
    train(c, tmp_path / "run", progress=False, subprocess_envs=False)
    # each rollout's lambda (set at its start: steps 0, 16, .., 80), logged at the dump after it
    assert _scalars(tmp_path / "run", "train/lam") == [(16, 0.0), (32, 0.0), (48, 0.0), (64, pytest.approx(0.25)),
                                                       (80, 0.5), (96, 0.5)]
    env = CellEnv(task="pick", observation_space="sens")
    try:
        env.reset(seed=3)
        env.set_lam(0.125)
        assert env.config.lam == env.cell.config.lam == 0.125
        env.reset(seed=4)
        assert env.cell.config.lam == 0.125  # kept across episodes
        with pytest.raises(ValueError, match="lam"):
            env.set_lam(float("nan"))
        assert env.cell.config.lam == 0.125
    finally:
        env.close()
    for bad, why in (({"lam_warmup": 10}, "need lam > 0"),
                     ({"lam": 0.1, "lam_delay": -1}, "lam_delay: Input should be greater than or equal to 0")):
        with pytest.raises(ValueError, match=why):
            TrainConfig(**bad)
    with pytest.raises(ValueError, match="in-process environments only"):
        train(c, tmp_path / "graph", progress=False, cells=1)
    assert not (tmp_path / "graph").exists()  # refused before anything is written


def test_missing_policy_and_resume_give_clear_errors(tmp_path):
    with pytest.raises(PolicyError, match="no policy at"):
        Policy(tmp_path / "nothing")
    from kuka_cell.agent.checkpoints import newest_checkpoint

    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        newest_checkpoint(tmp_path)
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyError, match="cannot load"):
        Policy(tmp_path)


def test_ctrl_c_saves_and_exits_zero(tmp_path):
    """SIGINT during learning (after the first checkpoint) saves model.zip and a card marked interrupted."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "kuka_cell.apps.cli", "train-agent", "--task", "pick", "--tower-height", "1", "--max-steps",
           "8", "--n-envs", "2", "--n-steps", "32", "--batch-size", "16", "--net", "16", "--checkpoint-every", "64",
           "--total-steps", "100000", "--eval-episodes", "0", "--no-progress", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list((out / "checkpoints").glob("ckpt_*_steps.zip")):
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no checkpoint within 120 s"
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)  # the whole group, as a terminal's Ctrl-C does
        output, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, output
    assert "Traceback" not in output, output
    card = json.loads((out / "card.json").read_text())
    assert card["interrupted"] and not card["finished"] and 0 < card["env_steps"] < 100000
    assert Policy(out).obs_size == 138


def test_closing_after_a_ctrl_c_between_two_workers_replies_does_not_hang():
    """A KeyboardInterrupt inside SubprocVecEnv.step_wait, after worker 0's reply was read and before worker 1's:
    close_vec_env still closes (SB3's close() alone waits again for worker 0's reply, forever)."""
    import threading

    from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor

    from kuka_cell.agent.envs import env_factory
    from kuka_cell.agent.learner import close_vec_env

    kw = {"world": "kuka", "task": "pick", "tower_height": 1, "observation_space": "sens", "max_steps": 8}
    venv = SubprocVecEnv([env_factory(kw) for _ in range(2)])
    wrapped = VecMonitor(venv)
    wrapped.reset()
    wrapped.step_async(np.zeros((2, 4), np.float32))
    venv.remotes[0].recv()  # step_wait got this far when the interrupt came
    done = threading.Event()
    t = threading.Thread(target=lambda: (close_vec_env(wrapped, interrupted=True), done.set()), daemon=True)
    t.start()
    try:
        assert done.wait(60), "close hung"
    finally:
        for p in venv.processes:
            if p.is_alive():
                p.kill()
    assert all(not p.is_alive() for p in venv.processes)


class Still:
    """A policy that never moves (its success rate and trace are known exactly)."""

    obs_size, action_size = 138, 4
    env_kwargs = {"world": "kuka", "task": "pick", "observation_space": "sens"}
    card = {"config": {"all_max_blocks": 19}}
    action_scale = np.array([0.1, 0.1, 0.1, 0.5])

    def act(self, obs, deterministic=True):
        return np.zeros(4)

    def shift(self, obs, deterministic=True):
        return np.zeros(4)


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
    assert b["outcomes"] == {"truncated": 3} and b["failure_reasons"] == {"max_steps=# reached": 3}
    assert sum(v["episodes"] for v in b["success_by_tower_side"].values()) == 3
    assert ev.reason_kind("goal block pushed 0.062 m from its start") == "goal block pushed # m from its start"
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


class Fixed(Still):
    def __init__(self, shift):
        self._shift = np.asarray(shift, dtype=np.float64)

    def shift(self, obs, deterministic=True):
        obs = np.asarray(obs, dtype=np.float64).reshape(-1)
        if obs.shape != (self.obs_size,) or not np.all(np.isfinite(obs)):
            raise PolicyError("bad observation")
        return self._shift


def test_core_clamps_and_holds_bad_input():
    core = AgentCore(Fixed([5.0, -5.0, 0.01, 3.0]), max_shift_xyz=0.05, max_shift_yaw=0.2, obs_timeout=1.0)
    obs = np.zeros(138)
    d = core.decide(obs, 1, 1, received_at=10.0, now=10.1)
    np.testing.assert_allclose(d.shift, [0.05, -0.05, 0.01, 0.2])
    assert core.decide(obs, 1, 1, 10.0, 10.1).hold  # the same observation is answered once
    assert core.decide(obs, 1, 2, received_at=10.0, now=12.0, lockstep=False).reason.startswith("stale observation")
    assert not core.decide(obs, 1, 5, received_at=10.0, now=12.0).hold  # lockstep: the cell waits for this answer
    assert core.decide(np.zeros(12), 1, 3, 10.0, 10.0).hold
    assert core.decide(np.full(138, np.nan), 1, 4, 10.0, 10.0).hold
    nan_core = AgentCore(Fixed([np.nan, 0, 0, 0]))
    assert nan_core.decide(obs, 1, 1, 0.0, 0.0).reason.startswith("bad action")
    assert core.sent == 2 and sum(core.held.values()) == 4 and nan_core.sent == 0
    assert core.space_mismatch("none", 10).startswith("the policy was trained on 'sens'")
    assert core.space_mismatch("sens", 138) is None


def test_reproduce_writes_the_table_beside_the_thesis_and_says_it_is_reduced(tmp_path, capsys):
    """A tiny reproduce of table-3.4: trains both policies, evaluates 4 tests each, writes table, CSV, PNGs."""
    from kuka_cell.agent.reproduce import main

    out = tmp_path / "t34"
    assert main(["table-3.4", "--out", str(out), "--steps", "32", "--rollout", "32", "--episodes", "2", "--n-envs", "1",
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "REDUCED" in printed
    table = (out / "table.md").read_text()
    assert "(reduced)" in table and "How the episodes ended:\n\n- pick 3 on 3 (sens, λ=0): " in table
    for test in ("pick 3 on 3", "pick 3 on 4", "pick 3 on 2", "pick 3 on row"):
        assert f"| {test} | sens | ours" in table and f"| {test} | none in obs | thesis | 2000 |" in table
    assert len((out / "table.csv").read_text().splitlines()) == 1 + 8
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
                 "--no-progress"]) == 0
    assert "training for" not in capsys.readouterr().out
    assert main(["table-3.4", "--out", str(out), "--steps", "64", "--rollout", "32", "--episodes", "1", "--n-envs", "1",
                 "--no-progress"]) == 2
    del card["config"]["grasp_point"]
    card_path.write_text(json.dumps(card))
    assert main(["table-3.4", "--out", str(out), "--steps", "32", "--rollout", "32", "--episodes", "1", "--n-envs", "1",
                 "--no-progress"]) == 2
    assert "trained with other settings" in capsys.readouterr().err


def test_subprocess_workers_run_on_their_own_cpus_with_cpu_affinity_auto():
    """--cpu-affinity auto: SubprocVecEnv worker i on CPU i mod n (none: the workers keep every CPU)."""
    import os

    from kuka_cell.agent.learner import in_process_env as build_vec_env

    cpus = sorted(os.sched_getaffinity(0))
    for mode in ("auto", "none"):
        venv = build_vec_env(TrainConfig(task="pick", tower_height=1, obs="none", cpu_affinity=mode), 3, 0)
        try:
            got = [os.sched_getaffinity(p.pid) for p in venv.venv.processes]
        finally:
            venv.close()
        if mode == "auto" and len(cpus) >= 2:
            assert got == [{cpus[i % len(cpus)]} for i in range(3)]
        else:
            assert got == [set(cpus)] * 3


def test_table_3_5_small_gives_each_of_its_six_policies_half_the_steps():
    """Its small budget fits about 30 minutes: 30k steps per policy; the other tables and full keep the budget's."""
    from kuka_cell.agent.reproduce import BUDGETS, TABLES, table_steps

    assert len(TABLES["table-3.5"]["policies"]) == 6
    assert table_steps("table-3.5", "small", "pick") == 30_000 == BUDGETS["small"]["total_steps"]["pick"] // 2
    assert table_steps("table-3.4", "small", "pick") == 60_000
    assert table_steps("table-3.2", "small", "place") == 50_000
    assert table_steps("table-3.5", "full", "pick") == 1_000_000


def test_ddpg_is_selectable_and_saves_a_policy(tmp_path):
    from kuka_cell.agent.train import train

    c = TrainConfig(algo="ddpg", task="pick", tower_height=1, obs="none", max_steps=8, n_envs=1, batch_size=16,
                    net=(16,), checkpoint_every=200, eval_episodes=0, total_steps=160)
    card = train(c, tmp_path / "d", progress=False, command="test", subprocess_envs=False)
    assert card["algo"] == "ddpg" and card["env_steps"] == 160
    policy = Policy(tmp_path / "d")
    assert policy.act(np.zeros(10)).shape == (4,)


def test_an_off_policy_run_resumes_with_its_replay_buffer(tmp_path, capsys):
    """sac/ddpg: the filled rows of the replay buffer are saved beside each checkpoint (the newest only) and
    the final model, and a resume restores them, so it goes on learning from what it had collected."""
    from kuka_cell.agent import replay
    from kuka_cell.agent.train import train

    c = TrainConfig(algo="ddpg", task="pick", tower_height=1, obs="none", max_steps=8, n_envs=1, batch_size=16,
                    net=(16,), checkpoint_every=60, eval_episodes=0, total_steps=120, buffer_size=1000,
                    learning_starts=20)
    run = tmp_path / "d"
    train(c, run, progress=False, command="test", subprocess_envs=False)
    with np.load(run / replay.FINAL) as z:
        first = {k: z[k].copy() for k in z.files}
    assert int(first["pos"]) == 120 and len(first["observations"]) == 120 and not first["full"]
    assert [p.name for p in (run / "checkpoints").glob("ckpt_replay_buffer_*")] == ["ckpt_replay_buffer_120_steps.npz"]
    capsys.readouterr()
    train(c.replace(total_steps=160), run, resume=run, progress=False, command="resume", subprocess_envs=False)
    assert "120 replay transitions restored" in capsys.readouterr().out
    with np.load(run / replay.FINAL) as z:
        assert int(z["pos"]) == 160
        for k in replay.FIELDS:
            np.testing.assert_array_equal(z[k][:120], first[k])  # the old rows, then 40 new ones

    from stable_baselines3 import DDPG

    model = DDPG.load(str(run / "model.zip"))
    np.savez(tmp_path / "small.npz", pos=3, full=False, buffer_size=5, **{k: first[k][:3] for k in replay.FIELDS})
    with pytest.raises(replay.ReplayError, match="5 transitions; this run's has 1000"):
        replay.load(model, tmp_path / "small.npz")


def test_evaluate_cli_writes_tables_curves_and_strips(tiny_run, tmp_path, capsys):
    from kuka_cell.agent.evaluate import main

    run, _ = tiny_run
    assert main([str(run), "--episodes", "2", "--workers", "1", "--heights", "1", "2", "--csv", str(tmp_path / "t.csv"),
                 "--json", str(tmp_path / "t.json"), "--curves", str(tmp_path / "c.png"),
                 "--strips", str(tmp_path / "strips")]) == 0
    out = capsys.readouterr().out
    assert "| pick 1 on 1 | sens | ours (λ=0) | 2 |" in out and "| pick 1 on 2 | sens | ours" in out
    assert len(list((tmp_path / "strips").glob("*.png"))) == 2 and (tmp_path / "c.png").exists()
    assert "How the episodes ended:\n- pick 1 on 1 (sens, λ=0): " in out and "success by tower side: " in out
    results = json.loads((tmp_path / "t.json").read_text())
    assert all(sum(r["breakdown"]["outcomes"].values()) == 2 and "episodes" not in r for r in results)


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


def _ppo_after(cls, subprocess_envs: bool, stop_at: int | None = None):
    """Two PPO updates on two real Pick cells (VecNormalize, seed 3); the model and its env after them."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from kuka_cell.agent.config import TrainConfig
    from kuka_cell.agent.learner import in_process_env as build_vec_env

    c = TrainConfig(task="pick", tower_height=3, obs="sens", n_envs=2, cpu_affinity="none")
    venv = VecNormalize(build_vec_env(c, 2, 3, subprocess_envs=subprocess_envs), gamma=c.gamma)
    model = cls("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=2, seed=3, device="cpu",
                policy_kwargs={"net_arch": [16, 16]})

    class Stop(BaseCallback):
        def _on_step(self):
            return stop_at is None or self.num_timesteps < stop_at

    model.learn(total_timesteps=128, callback=Stop())
    return model, venv


def test_the_overlapped_rollout_trains_exactly_as_sb3s_ppo():
    import torch
    from stable_baselines3 import PPO

    from kuka_cell.agent.overlap import OverlappedPPO

    # in-process, and with SubprocVecEnv workers stepping while a step is filed (against SB3 on the same kind of
    # VecEnv: the two kinds differ in the last bits of an observation)
    for subprocess_envs in (False, True):
        ref, ref_env = _ppo_after(PPO, subprocess_envs=subprocess_envs)
        got, env = _ppo_after(OverlappedPPO, subprocess_envs=subprocess_envs)
        assert got.num_timesteps == ref.num_timesteps == 128
        for (name, a), b in zip(ref.policy.state_dict().items(), got.policy.state_dict().values()):
            assert torch.equal(a, b), name
        assert np.array_equal(ref_env.obs_rms.mean, env.obs_rms.mean) and ref_env.ret_rms.var == env.ret_rms.var
        assert np.array_equal(ref._last_obs, got._last_obs)
        env.close()
        ref_env.close()
    # a callback that stops training finds the next step in flight: it is collected, so the model's last
    # observation is where the environments are
    got, env = _ppo_after(OverlappedPPO, subprocess_envs=False, stop_at=40)
    assert got.num_timesteps == 40
    assert np.array_equal(got._last_obs, env.normalize_obs(env.get_original_obs()))
    env.close()


def test_the_overlapped_rollout_sends_the_next_actions_before_it_files_a_step():
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from kuka_cell.agent.config import TrainConfig
    from kuka_cell.agent.learner import in_process_env as build_vec_env
    from kuka_cell.agent.overlap import OverlappedPPO

    events = []

    class Recorder(VecEnvWrapper):
        def step_async(self, actions):
            events.append("send")
            self.venv.step_async(actions)

        def step_wait(self):
            events.append("answer")
            return self.venv.step_wait()

        def reset(self):
            return self.venv.reset()

    class Filed(BaseCallback):
        def _on_step(self):
            events.append("file")
            return True

    c = TrainConfig(task="pick", tower_height=3, obs="sens", n_envs=1, cpu_affinity="none")
    venv = Recorder(build_vec_env(c, 1, 0, subprocess_envs=False))
    OverlappedPPO("MlpPolicy", venv, n_steps=4, batch_size=4, n_epochs=1, seed=0, device="cpu",
                  policy_kwargs={"net_arch": [8]}).learn(total_timesteps=8, callback=Filed())
    # step k is filed after step k+1 was sent; the rollout's last step is filed before anything more is sent
    rollout = ["send"] + ["answer", "send", "file"] * 3 + ["answer", "file"]
    assert events == rollout * 2
    venv.close()


def test_rollout_loop_overlapped_trains_with_the_overlapped_ppo(tmp_path, monkeypatch):
    import kuka_cell.agent.overlap as overlap
    from kuka_cell.agent.config import TrainConfig
    from kuka_cell.agent.train import train

    used = []
    original = overlap.OverlappedPPO.collect_rollouts

    def counted(self, *args, **kwargs):
        used.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(overlap.OverlappedPPO, "collect_rollouts", counted)
    c = TrainConfig(task="pick", tower_height=3, obs="sens", total_steps=64, n_envs=1, n_steps=32, batch_size=32,
                    n_epochs=1, eval_episodes=0, rollout_loop="overlapped")
    card = train(c, tmp_path / "run", progress=False, subprocess_envs=False)
    assert used and card["config"]["rollout_loop"] == "overlapped"
    used.clear()
    train(c.replace(rollout_loop="sb3"), tmp_path / "run2", progress=False, subprocess_envs=False)
    assert not used


def test_select_policy_scores_each_checkpoint_and_keeps_the_best_as_a_policy_directory(tmp_path, capsys):
    import numpy as np

    from kuka_cell.agent import selection
    from kuka_cell.agent.policy import Policy
    from kuka_cell.agent.train import train

    # the rule: success rate, then the shorter trace, then the earlier checkpoint
    entries = [{"env_steps": 10, "success_rate": 0.5, "trace": 9.0}, {"env_steps": 20, "success_rate": 0.9, "trace": 30.0},
               {"env_steps": 30, "success_rate": 0.9, "trace": 20.0}, {"env_steps": 40, "success_rate": 0.9, "trace": 20.0}]
    assert max(entries, key=selection.rank)["env_steps"] == 30
    c = TrainConfig(task="pick", tower_height=1, obs="none", max_steps=8, total_steps=96, n_envs=1, n_steps=16,
                    batch_size=16, n_epochs=1, eval_episodes=0, checkpoint_every=32, select_episodes=3)
    run = tmp_path / "run"
    assert selection.main([str(run)]) == 2 and "no run directory" in capsys.readouterr().err
    train(c, run, progress=False, subprocess_envs=False)
    sel = json.loads((run / "selection.json").read_text())
    # each checkpoint scored as it was saved (the final model is the 96-step checkpoint's policy: not twice)
    assert [e["env_steps"] for e in sel["entries"]] == [32, 64, 96] and sel["seed"] == selection.SELECT_SEED
    assert [s for s, _ in _scalars(run, "select/success_rate")] == [32, 64, 96]
    assert not (run / "best").exists()  # written once the run has its card (train-agent's main, or select-policy)
    assert selection.main([str(run), "--episodes", "3", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "ckpt_" not in out.split("select-policy: best")[0]  # nothing scored again
    best = sel["best"]
    card = json.loads((run / "best" / "card.json").read_text())
    assert card["selected"]["from"] == f"run/{best['checkpoint']}" and card["env_steps"] == best["env_steps"]
    assert "evaluation" not in card and f"best {best['checkpoint']}" in out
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
