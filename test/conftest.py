"""Shared fixtures: a private rclpy Context per test, an executor, deadline-based waiting."""
from __future__ import annotations

import os
import signal

import pytest

# Each test run gets its own DDS domain, so parallel runs on one machine never cross-talk.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def pytest_configure(config):
    """A shell starts a background job (``nohup scripts/test.sh &``) with SIGINT ignored, and every node process a
    test starts would inherit that: the suite takes Ctrl-C as a run in the foreground does, however it was started."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(autouse=True)
def _no_orphan_processes(monkeypatch):
    """Every child process a test starts is killed when the test ends, passed or failed."""
    import subprocess

    started = []
    real = subprocess.Popen

    class TrackedPopen(real):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            started.append(self)

    monkeypatch.setattr(subprocess, "Popen", TrackedPopen)
    yield
    for proc in started:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


@pytest.fixture(autouse=True)
def _ctrl_c_still_stops_this_process():
    """No test leaves this process ignoring SIGINT: an ignored signal survives exec, so every node process started
    afterwards would ignore its Ctrl-C too (and be killed after a timeout instead of stopping cleanly)."""
    yield
    assert signal.getsignal(signal.SIGINT) is not signal.SIG_IGN, "the test left SIGINT ignored in this process"


@pytest.fixture
def ros():
    """(context, executor): a private Context with a SingleThreadedExecutor, shut down in finally."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        yield context, executor
    finally:
        nodes = list(executor.get_nodes())  # before shutdown(), which forgets them
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        # free the DDS participant now, not at garbage collection: until then its transient-local
        # writers (latched goal images, observations) would still reach the next test's readers
        context.destroy()


@pytest.fixture(scope="session")
def tiny_policy(tmp_path_factory):
    """(run dir, card) of a tiny PPO policy on Pick/sens trained for 64 steps by rl_agent.train (seconds)."""
    from rl_agent.config import TrainConfig
    from rl_agent.train import train
    run = tmp_path_factory.mktemp("policy") / "tiny"
    config = TrainConfig(task="pick", tower_height=1, obs="sens", max_steps=8, n_envs=1, n_steps=32, batch_size=16,
                         n_epochs=1, net=(16,), checkpoint_every=32, eval_episodes=0, total_steps=64)
    card = train(config, run, progress=False, command="test", subprocess_envs=False)
    return run, card


@pytest.fixture(scope="session")
def tiny_models(tmp_path_factory):
    """A tiny Reacher VAE (32x32) and a PPO policy trained on its latents for a few steps, by the project's code."""
    from helpers import save_tiny_reacher_vae

    from rl_agent.config import TrainConfig
    from rl_agent.train import train
    out = tmp_path_factory.mktemp("loop")
    save_tiny_reacher_vae(out / "vae.pt")
    tc = TrainConfig(world="reacher", task="reach", obs="latent", vae=str(out / "vae.pt"), reward="state-similarity",
                     max_steps=5, total_steps=64, n_envs=1, n_steps=32, batch_size=32, n_epochs=1, eval_episodes=0)
    train(tc, out / "policy", progress=False, subprocess_envs=False)
    return out
