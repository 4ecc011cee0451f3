"""rl_agent.train and learner: settings, checkpoints, resume, Ctrl-C, schedules, off-policy runs and the
overlapped rollout (real SB3, real PyBullet)."""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from helpers import scalars

from rl_agent.config import TrainConfig
from rl_agent.policy import Policy, PolicyError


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


def test_training_saves_model_normalisation_checkpoints_card_and_tensorboard(tiny_policy):
    run, card = tiny_policy
    for name in ("model.zip", "vecnormalize.pkl", "normalization.npz", "card.json", "card.md", "config.json"):
        assert (run / name).exists(), name
    assert sorted(p.name for p in (run / "checkpoints").glob("ckpt_*_steps.zip")) == ["ckpt_32_steps.zip",
                                                                                       "ckpt_64_steps.zip"]
    assert list((run / "tb").glob("**/events.out.tfevents.*"))
    assert card["env_steps"] == 64 and card["finished"] and not card["interrupted"]
    assert card["seed"] == 0 and card["revision"] and card["command"] == "test"
    assert f", {card['torch_threads']} torch thread" in (run / "card.md").read_text()


def test_a_card_says_its_torch_threads_in_the_singular_or_plural():
    from rl_agent.cards import threads_text
    assert threads_text({"torch_threads": 1}) == ", 1 torch thread"
    assert threads_text({"torch_threads": 2}) == ", 2 torch threads" and threads_text({}) == ""


def test_the_docs_start_each_bundled_policys_simulator_on_its_own_grasp_point():
    """A command block in the README or docs that runs a bundled policy with a ``grasp_point:=`` for sim_node
    must give the point that policy's card records (agent_node refuses any other and exits 2)."""
    import re
    from pathlib import Path

    from rl_agent.bundled_models import MODELS
    points = {d.name: Policy(d / "model.zip").env_kwargs.get("grasp_point") for d in MODELS.iterdir()
              if (d / "card.json").is_file() and json.loads((d / "card.json").read_text())["env_kwargs"].get("world",
                                                                                                          "kuka") == "kuka"}
    assert points["kuka-reach-latent"] == "fingers" and points["place4-abs-none"] == "link"  # as docs/running.md says
    root = Path(__file__).resolve().parents[2]
    wrong = []
    for page in [root / "README.md", *sorted((root / "docs").glob("**/*.md"))]:
        for block in re.findall(r"```.*?```", page.read_text(), re.S):
            named = [n for n in points if n in block]
            for point in re.findall(r"grasp_point:=(\w+)", block):
                wrong += [f"{page.name}: {n} with grasp_point:={point}" for n in named if point != points[n]]
    assert not wrong, wrong


def test_a_card_names_its_grasp_point_and_one_without_it_is_a_link_policy(tiny_policy, tmp_path):
    """Since fingers became the default, a card that predates the grasp_point setting must still run on the link
    cell it was trained on: in evaluation (Policy.env_kwargs), the demos' sim (trained_cell, visual_loop) and resume
    (TrainConfig.from_dict)."""
    import shutil

    from cell_apps.graph import visual_loop
    from rl_agent.policy import trained_cell
    run, card = tiny_policy
    assert card["env_kwargs"]["grasp_point"] == "fingers" and card["config"]["grasp_point"] == "fingers"
    assert Policy(run).env_kwargs["grasp_point"] == "fingers"
    old = tmp_path / "old"
    shutil.copytree(run, old)
    for name in ("card.json", "config.json"):
        d = json.loads((old / name).read_text())
        for part in (d, d.get("config", {}), d.get("env_kwargs", {})):
            for key in ("grasp_point", "chi"):
                part.pop(key, None)
        (old / name).write_text(json.dumps(d))
    assert Policy(old).env_kwargs["grasp_point"] == "link" and trained_cell(old / "model.zip")["grasp_point"] == "link"
    assert TrainConfig.from_dict(json.loads((old / "config.json").read_text())).grasp_point == "link"
    assert TrainConfig.from_dict({"world": "reacher", "task": "reach", "obs": "none"}).grasp_point == "fingers"  # no Kuka
    # chi likewise: a pick or place card without it was a pose run (today's default is position)
    assert Policy(old).env_kwargs["chi"] == "pose" and TrainConfig.from_dict({"task": "pick"}).chi == "pose"
    assert Policy(run).env_kwargs["chi"] == TrainConfig().chi == "position"
    sim = {s.name: s.parameters for s in visual_loop("kuka", policy=old)}["sim_node"]
    assert sim["grasp_point"] == "link"
    assert {s.name: s.parameters for s in visual_loop("kuka", policy=run)}["sim_node"]["grasp_point"] == "fingers"


def test_resume_continues_from_the_newest_checkpoint(tiny_policy, tmp_path):
    import shutil

    from rl_agent.train import train
    run, card = tiny_policy
    copy = tmp_path / "resumed"
    shutil.copytree(run, copy)
    c = TrainConfig.from_dict(json.loads((copy / "config.json").read_text())).replace(total_steps=96)
    card2 = train(c, copy, resume=copy, progress=False, command="test resume", subprocess_envs=False)
    assert card2["env_steps"] == 96 and card2["finished"]
    assert card2["train_seconds"] >= card["train_seconds"]
    assert (copy / "checkpoints" / "ckpt_96_steps.zip").exists()


def test_resume_skips_a_checkpoint_torn_by_a_kill(tiny_policy, tmp_path):
    """A process killed while writing ckpt_<n>_steps.zip leaves a torn zip; resume takes the newest whole one."""
    import shutil

    from rl_agent.checkpoints import newest_checkpoint
    run, _ = tiny_policy
    copy = tmp_path / "killed"
    shutil.copytree(run, copy)
    (copy / "model.zip").unlink()
    whole = copy / "checkpoints" / "ckpt_64_steps.zip"
    torn = copy / "checkpoints" / "ckpt_96_steps.zip"
    torn.write_bytes(whole.read_bytes()[:1000])
    os.utime(torn, (time.time() + 5, time.time() + 5))
    assert newest_checkpoint(copy)[0] == whole
    for z in (copy / "checkpoints").glob("ckpt_*_steps.zip"):
        z.write_bytes(b"PK torn")
    with pytest.raises(FileNotFoundError, match="every saved model is torn"):
        newest_checkpoint(copy)


def test_an_interrupt_during_a_checkpoint_waits_for_its_files():
    """SIGINT arriving while a callback writes (a checkpoint zip) is raised after the step's callbacks are done."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from rl_agent.learner import HeldCallbackList, Interrupts
    written = []

    class Writer(BaseCallback):
        def _on_step(self):
            written.append("first half")
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # a Python handler runs between bytecodes: it would have run by now
            written.append("second half")
            return True

    before = signal.getsignal(signal.SIGINT)
    with Interrupts().installed() as interrupts:
        held = HeldCallbackList([Writer()], interrupts)
        held.init_callback(PPO("MlpPolicy", "Pendulum-v1", n_steps=16, batch_size=16))
        with pytest.raises(KeyboardInterrupt):
            held.on_step()
        assert written == ["first half", "second half"]
        with pytest.raises(KeyboardInterrupt):  # outside a callback an interrupt is raised at once
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
    assert signal.getsignal(signal.SIGINT) == before


def test_the_training_commands_help_gives_each_default_once(capsys):
    """train-agent's help said every setting's default twice ("(default 'ppo') (default: ppo)"), and options
    with no default "(default: None)" after their own words for the fallback."""
    import re

    import pytest

    from perception_vae.collect import main as collect_main
    from perception_vae.train import main as train_vae_main
    from rl_agent.train import main
    for command in (main, train_vae_main, collect_main):
        if command is main:
            assert main(["--help"]) == 0
        else:
            with pytest.raises(SystemExit):
                command(["--help"])
        text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines anywhere
        assert "(default: None)" not in text
        options = re.split(r" (?=--[a-z])", re.split("options|the run:", text, maxsplit=1)[1])
        twice = [o.split()[0] for o in options if len(re.findall(r"\(default", o)) > 1]
        assert not twice, f"{command.__module__}: defaults given twice for {twice}"
    assert main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: ppo)" in text and "(default: 128 128)" in text and "(default: true)" in text


def test_the_training_help_is_grouped_common_first_and_narrows_to_the_algorithm(capsys):
    """train-agent --help: the run's options, the common settings, then a group per concern (every TrainConfig
    field in one, rl_agent.config.HELP_GROUPS); --algo ppo leaves out the off-policy groups, --algo tqc PPO's."""
    from rl_agent.train import main
    assert main(["--help"]) == 0
    full = capsys.readouterr().out
    headings = [ln for ln in full.splitlines() if ln.endswith(":") and not ln.startswith(" ")]
    assert headings[:3] == ["the run:", "common:", "the cell:"] and "off-policy (ddpg, sac, tqc):" in headings
    for f in dataclasses.fields(TrainConfig):
        assert f"--{f.name.replace('_', '-')} " in full or full.count(f"--{f.name.replace('_', '-')}\n"), f.name
    assert len(full.splitlines()) < 160 and max(map(len, full.splitlines())) <= 120
    assert main(["--algo", "ppo", "--help"]) == 0
    ppo = capsys.readouterr().out
    assert "--n-steps" in ppo and "--train-freq" not in ppo and "others left out" in ppo
    assert main(["--help", "--algo=tqc", "--obs", "sens"]) == 0
    tqc = capsys.readouterr().out
    assert "--top-quantiles-to-drop" in tqc and "--n-steps" not in tqc and "--vae" not in tqc


def test_resume_takes_a_total_steps_that_equals_the_default_and_refuses_other_settings(tiny_policy, tmp_path, capsys,
                                                                                          monkeypatch):
    """--resume RUN --total-steps 200000 (TrainConfig's default) once resumed a 100k run to 100k: a flag counted as
    given only when its value differed from the default."""
    import shutil

    from rl_agent.train import given_config_fields, main
    assert TrainConfig().total_steps == 200_000
    assert given_config_fields(["--resume", "r", "--total-steps", "200000", "--no-progress"]) == {"total_steps"}
    assert given_config_fields(["--out", "o", "--seed", "3", "--net", "8", "8", "--cells", "2"]) == {"seed", "net"}
    assert given_config_fields(["--resume", "r"]) == set()
    run, _ = tiny_policy
    copy = tmp_path / "resumed"
    shutil.copytree(run, copy)
    assert main(["--resume", str(copy), "--total-steps", "96", "--seed", "5", "--no-progress"]) == 2
    assert "only --total-steps may change, got --seed" in capsys.readouterr().err
    assert json.loads((copy / "card.json").read_text())["env_steps"] == 64  # nothing was trained
    import rl_agent.train as train_module

    asked = {}

    def fake_train(c, run, **kw):  # what main hands to train (200k steps would take minutes)
        asked["config"], asked["resume"] = c, kw["resume"]
        return {"interrupted": True, "env_steps": 64, "train_seconds": 0.0}

    monkeypatch.setattr(train_module, "train", fake_train)
    assert main(["--resume", str(copy), "--total-steps", "200000", "--no-progress"]) == 0
    assert asked["config"].total_steps == 200_000 and asked["resume"] == copy
    assert asked["config"].replace(total_steps=64) == TrainConfig.from_dict(
        json.loads((copy / "config.json").read_text())).replace(total_steps=64)  # the run's own settings


def test_linear_learning_rate_falls_to_zero_at_total_steps_also_when_resumed(tmp_path):
    from rl_agent.train import train
    c = TrainConfig(task="pick", obs="sens", max_steps=8, total_steps=128, n_envs=1, n_steps=32, batch_size=32,
                    n_epochs=1, eval_episodes=0, checkpoint_every=64, lr_schedule="linear", learning_rate=1e-3)
    threads = torch.get_num_threads()
    card = train(c.replace(total_steps=64), tmp_path / "run", progress=False, subprocess_envs=False)
    assert card["torch_threads"] == threads
    lr = scalars(tmp_path / "run", "train/learning_rate")
    # over a total of 64 steps: after the first rollout of 32, 1e-3 * (1 - 32/64)
    # SB3 logs each update's rate at the next dump: the update after the rollout of steps 1..32 used 1e-3 * (1 - 32/64)
    assert lr == [(64, pytest.approx(5e-4, rel=1e-4))], lr
    torch.set_num_threads(threads + 1)  # a resume on another thread count: the card keeps both
    try:
        card = train(c, tmp_path / "run", resume=tmp_path / "run", progress=False, subprocess_envs=False)
    finally:
        torch.set_num_threads(threads)
    assert card["torch_threads"] == f"{threads}, resumed with {threads + 1}"
    lr = scalars(tmp_path / "run", "train/learning_rate")
    # resumed with a total of 128: the schedule runs over the new total, from the steps done (update at 96)
    assert lr[1:] == [(128, pytest.approx(1e-3 * (1 - 96 / 128), rel=1e-4))], lr
    with pytest.raises(ValueError, match="lr_schedule"):
        c.replace(lr_schedule="cosine")
    with pytest.raises(ValueError, match="rollout_loop"):
        c.replace(rollout_loop="async")


def test_a_lambda_schedule_holds_zero_then_rises_to_lam_in_the_environments(tmp_path):
    from kuka_sim.envs import CellEnv
    from rl_agent.train import train
    c = TrainConfig(task="pick", obs="sens", max_steps=8, total_steps=96, n_envs=1, n_steps=16, batch_size=16,
                    n_epochs=1, eval_episodes=0, checkpoint_every=64, lam=0.5, lam_delay=32, lam_warmup=32)
    assert [c.lam_at(t) for t in (0, 31, 32, 48, 64, 10**6)] == [0.0, 0.0, 0.0, 0.25, 0.5, 0.5]
    assert TrainConfig(lam=0.2, lam_delay=10).lam_at(9) == 0.0 and TrainConfig(lam=0.2, lam_delay=10).lam_at(10) == 0.2
    train(c, tmp_path / "run", progress=False, subprocess_envs=False)
    # each rollout's lambda (set at its start: steps 0, 16, .., 80), logged at the dump after it
    assert scalars(tmp_path / "run", "train/lam") == [(16, 0.0), (32, 0.0), (48, 0.0), (64, pytest.approx(0.25)),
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
    from rl_agent.checkpoints import newest_checkpoint
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        newest_checkpoint(tmp_path)
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyError, match="cannot load"):
        Policy(tmp_path)


def test_ctrl_c_saves_and_exits_zero(tmp_path):
    """SIGINT during learning (after the first checkpoint) saves model.zip and a card marked interrupted."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "cell_apps.cli", "train-agent", "--task", "pick", "--tower-height", "1", "--max-steps",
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


def test_environment_workers_ignore_ctrl_c_and_a_learner_with_its_environments_in_process_keeps_it():
    """SubprocVecEnv workers leave Ctrl-C to the learner; a DummyVecEnv's cells run in the learner's own process,
    which keeps its Ctrl-C (an ignored SIGINT would reach every process it starts later)."""
    import signal

    from rl_agent.learner import in_process_env
    c = TrainConfig(task="pick", tower_height=1, obs="sens", max_steps=8)
    before = signal.getsignal(signal.SIGINT)
    for subprocess_envs, n in ((False, 2), (True, 1), (True, 2)):
        venv = in_process_env(c, n, c.seed, subprocess_envs)
        try:
            assert signal.getsignal(signal.SIGINT) is before
            if hasattr(venv.venv, "processes"):  # the workers: their disposition, from /proc
                for p in venv.venv.processes:
                    ignored = int(next(ln for ln in open(f"/proc/{p.pid}/status") if ln.startswith("SigIgn"))
                                  .split()[1], 16)
                    assert ignored >> (signal.SIGINT - 1) & 1, "a worker would die of the learner's Ctrl-C"
        finally:
            venv.close()


def test_closing_after_a_ctrl_c_between_two_workers_replies_does_not_hang():
    """A KeyboardInterrupt inside SubprocVecEnv.step_wait, after worker 0's reply was read and before worker 1's:
    close_vec_env still closes (SB3's close() alone waits again for worker 0's reply, forever)."""
    import threading

    from stable_baselines3.common.vec_env import SubprocVecEnv, VecMonitor

    from rl_agent.envs import env_factory
    from rl_agent.learner import close_vec_env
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


def test_subprocess_workers_run_on_their_own_cpus_with_cpu_affinity_auto():
    """--cpu-affinity auto: SubprocVecEnv worker i on CPU i mod n (none: the workers keep every CPU)."""
    import os

    from rl_agent.learner import in_process_env as build_vec_env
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


def test_ddpg_is_selectable_and_saves_a_policy(tmp_path):
    from rl_agent.train import train
    c = TrainConfig(algo="ddpg", task="pick", tower_height=1, obs="none", max_steps=8, n_envs=1, batch_size=16,
                    net=(16,), checkpoint_every=200, eval_episodes=0, total_steps=160)
    card = train(c, tmp_path / "d", progress=False, command="test", subprocess_envs=False)
    assert card["algo"] == "ddpg" and card["env_steps"] == 160
    policy = Policy(tmp_path / "d")
    assert policy.act(np.zeros(10)).shape == (4,)


def test_an_off_policy_run_resumes_with_its_replay_buffer(tmp_path, capsys):
    """sac/ddpg: the filled rows of the replay buffer are saved beside each checkpoint (the newest only) and
    the final model, and a resume restores them, so it goes on learning from what it had collected."""
    from rl_agent import replay
    from rl_agent.train import train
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


def test_the_overlapped_rollout_trains_exactly_as_sb3s_ppo():
    import torch
    from stable_baselines3 import PPO

    from rl_agent.overlapped_ppo import OverlappedPPO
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

    from rl_agent.config import TrainConfig
    from rl_agent.learner import in_process_env as build_vec_env
    from rl_agent.overlapped_ppo import OverlappedPPO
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
    import rl_agent.overlapped_ppo as overlap
    from rl_agent.config import TrainConfig
    from rl_agent.train import train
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


def _ppo_after(cls, subprocess_envs: bool, stop_at: int | None = None):
    """Two PPO updates on two real Pick cells (VecNormalize, seed 3); the model and its env after them."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from rl_agent.config import TrainConfig
    from rl_agent.learner import in_process_env as build_vec_env
    c = TrainConfig(task="pick", tower_height=3, obs="sens", n_envs=2, cpu_affinity="none")
    venv = VecNormalize(build_vec_env(c, 2, 3, subprocess_envs=subprocess_envs), gamma=c.gamma)
    model = cls("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=2, seed=3, device="cpu",
                policy_kwargs={"net_arch": [16, 16]})

    class Stop(BaseCallback):
        def _on_step(self):
            return stop_at is None or self.num_timesteps < stop_at

    model.learn(total_timesteps=128, callback=Stop())
    return model, venv


def test_a_latent_run_without_vae_takes_its_worlds_bundled_vae():
    from pathlib import Path

    from perception_vae.bundled_models import BUNDLED_VAE
    from rl_agent.config import TrainConfig
    from rl_agent.latent import resolve_vae

    for world in ("kuka", "reacher"):
        c = TrainConfig(world=world, task="reach", obs="latent")
        assert c.vae == f"perception_vae/models/{world}-action/model.pt"  # as cards name bundled models
        assert Path(resolve_vae(c.vae)).resolve() == BUNDLED_VAE[world]
    assert TrainConfig(obs="sens").vae == ""


def read_timeline(run):
    return [json.loads(line) for line in (run / "timeline.jsonl").read_text().splitlines()]


def test_tqc_takes_its_tasks_settings_from_its_file_and_a_flag_wins(tmp_path):
    """rl_agent/hyperparams/tqc.yml: every setting of the task's entry that the command line does not give; the
    card names the entry and the settings a flag overrode; the policy loads and acts like any other."""
    from rl_agent.hyperparams import table
    from rl_agent.train import main
    entry = table("tqc")["pick"]
    run = tmp_path / "tqc"
    assert main(["--algo", "tqc", "--task", "pick", "--tower-height", "1", "--obs", "none", "--max-steps", "8",
                 "--total-steps", "48", "--learning-starts", "16", "--batch-size", "8", "--net", "16", "16",
                 "--checkpoint-every", "24", "--eval-episodes", "2", "--out", str(run), "--no-progress"]) == 0
    card = json.loads((run / "card.json").read_text())
    assert card["algo"] == "tqc" and card["env_steps"] == 48 and "sb3_contrib" in card["versions"]
    config = card["config"]
    assert config["tau"] == entry["tau"] and config["n_envs"] == entry["n_envs"] == 1  # from the file
    assert config["learning_starts"] == 16 and config["net"] == [16, 16]  # the flags, not the file
    assert card["hyperparams"]["file"] == "rl_agent/hyperparams/tqc.yml" and card["hyperparams"]["entry"] == "pick"
    assert {"learning_starts", "batch_size", "net", "checkpoint_every"} <= set(card["hyperparams"]["overridden"])
    assert "settings from `rl_agent/hyperparams/tqc.yml` entry `pick`" in (run / "card.md").read_text()
    assert [e["env_steps"] for e in read_timeline(run)] == [24, 48]
    assert Policy(run).act(np.zeros(10)).shape == (4,) and card["evaluation"]["rows"]


def test_a_resumed_run_goes_on_with_its_time_line(tmp_path):
    """timeline.jsonl: a checkpoint's env steps and the training seconds it had cost; a resume from an earlier
    checkpoint drops the lines after it and counts on from its time."""
    from rl_agent.train import train
    c = TrainConfig(task="pick", tower_height=1, obs="none", max_steps=8, n_envs=1, n_steps=16, batch_size=16,
                    checkpoint_every=16, eval_episodes=0, total_steps=48)
    run = tmp_path / "r"
    train(c, run, progress=False, command="test", subprocess_envs=False)
    first = read_timeline(run)
    assert [e["env_steps"] for e in first] == [16, 32, 48]
    assert all(a["train_seconds"] <= b["train_seconds"] for a, b in zip(first, first[1:]))
    (run / "model.zip").unlink()  # back to the 32-step checkpoint
    (run / "checkpoints" / "ckpt_48_steps.zip").unlink()
    train(c.replace(total_steps=64), run, resume=run, progress=False, command="resume", subprocess_envs=False)
    again = read_timeline(run)
    assert [e["env_steps"] for e in again] == [16, 32, 48, 64] and again[:2] == first[:2]
    assert again[2]["train_seconds"] >= first[1]["train_seconds"]
