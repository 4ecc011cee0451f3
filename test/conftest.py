"""Shared fixtures: a private rclpy Context per test, an executor, deadline-based waiting."""
from __future__ import annotations

import os
import time

import pytest

# Each test run gets its own DDS domain, so parallel runs on one machine never cross-talk.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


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


def spin_until(executor, predicate, timeout: float = 10.0) -> bool:
    """Spin ``executor`` until ``predicate()`` is true or the deadline passes; returns predicate()."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return bool(predicate())
        executor.spin_once(timeout_sec=0.02)
    return True


def call(executor, node, client, request, timeout: float = 10.0):
    """Call a service asynchronously and spin until its future is done (asserted)."""
    import rclpy

    assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not available"
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, executor=executor, timeout_sec=timeout)
    assert future.done(), f"service {client.srv_name} did not answer within {timeout} s"
    return future.result()


@pytest.fixture(scope="session")
def tiny_policy(tmp_path_factory):
    """(run dir, card) of a tiny PPO policy on Pick/sens trained for 64 steps by kuka_cell.agent.train (seconds)."""
    from kuka_cell.agent.config import TrainConfig
    from kuka_cell.agent.train import train

    run = tmp_path_factory.mktemp("policy") / "tiny"
    config = TrainConfig(task="pick", tower_height=1, obs="sens", max_steps=8, n_envs=1, n_steps=32, batch_size=16,
                         n_epochs=1, net=(16,), checkpoint_every=32, eval_episodes=0, total_steps=64)
    card = train(config, run, progress=False, command="test", subprocess_envs=False)
    return run, card


TINY_REACHER_VAE = dict(image_size=32, in_channels=3, latent_dim=8, channels=(8, 16, 16), action_dim=2,
                        action_hidden=16)
"""An untrained action-regularised Reacher VAE small enough for tests (32x32 images, 8-d latent)."""


def save_tiny_reacher_vae(path):
    """Write the tiny Reacher VAE checkpoint (seeded: the same weights every time) to ``path``; return it."""
    import torch

    from kuka_cell.perception.model import ActionVAE, StateVAE, VAEConfig, save_checkpoint

    torch.manual_seed(0)
    c = VAEConfig(kind="action", **TINY_REACHER_VAE)
    save_checkpoint(path, StateVAE(c), ActionVAE(c))
    return path
