"""Training through the ROS graph: a graph episode equals the in-process one; PPO over two cells in namespaces."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter

from kuka_sim.envs import CellEnv
from kuka_sim.ros.sim_node import SimNode
from rl_agent.ros.graph_env import GraphCells, GraphEnv

KW = {"world": "kuka", "task": "pick", "layout": "tower", "tower_height": 2, "observation_space": "sens",
      "max_steps": 12}


def _sim(context, ns, grasp_point="link"):
    return SimNode(context=context, namespace=ns, parameter_overrides=[
        Parameter("auto_reset", value=False), Parameter("publish_images", value="never"),
        Parameter("tower_height", value=2), Parameter("max_steps", value=12),
        Parameter("grasp_point", value=grasp_point)])


@pytest.mark.parametrize("grasp_point", ["link", "fingers"])
def test_graph_episode_equals_in_process_episode(ros, grasp_point):
    """Same seed, same actions: identical observations (bytes), rewards, terminations and metrics."""
    context, executor = ros
    executor.add_node(_sim(context, "/cellA", grasp_point))
    kw = {**KW, "grasp_point": grasp_point}
    graph = GraphCells(["/cellA"], timeout=20.0, context=context, executor=executor)
    genv = GraphEnv(env_kwargs=kw, cells=graph)
    lenv = CellEnv(**kw)
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, size=(12, 4)).astype(np.float32)
    actions[:, 3] = 0.0
    for seed in (7, 8):
        go, _ = genv.reset(seed=seed)
        lo, _ = lenv.reset(seed=seed)
        assert go.tobytes() == lo.tobytes()
        for a in actions:
            g = genv.step(a)
            lo_ = lenv.step(a)
            assert g[0].tobytes() == lo_[0].tobytes()
            assert g[1] == lo_[1] and g[2] == lo_[2] and g[3] == lo_[3]
            if g[2] or g[3]:
                assert g[4]["episode_metrics"] == lo_[4]["episode_metrics"]
                break
        else:
            raise AssertionError("episode did not end within max_steps")
    lenv.close()
    graph.close()


@pytest.mark.parametrize("busy_us,grasp_point,affinity", [(0, "fingers", "auto"), (3000, "link", "none")])
def test_a_sim_node_process_gives_the_in_process_episode_through_the_fast_path(busy_us, grasp_point, affinity):
    """GraphEnv with its own executor (cell_base.ros.fast_spin.SubscriptionWaiter, raw CellState/Features read by
    cell_base.cdr) against a sim_node process (rclpy.spin) that launch_cells started: bytes-identical
    observations, same rewards, endings; also with the client polling before it sleeps (busy_wait_us). The
    cell gets every CellConfig field of the env (grasp_point too) and, with ``auto``, the learner's CPU."""
    import os

    from rl_agent.ros.cells import cell_logs, launch_cells, stop_cells
    from rl_agent.workers import pinned
    kw = {**KW, "grasp_point": grasp_point}
    with pinned(1, affinity) as cpus:
        names, procs = launch_cells(1, kw, prefix=f"/fast{np.random.randint(1e9)}_", busy_wait_us=busy_us, cpus=cpus)
        genv = None
        try:
            if cpus is not None:
                assert os.sched_getaffinity(procs[0].pid) == os.sched_getaffinity(0) == {cpus[0]}
            genv = GraphEnv(names[0], kw, busy_wait=busy_us * 1e-6)
            assert genv.graph._waiter is not None and genv.graph._waiter.busy_wait == busy_us * 1e-6  # the lean path
            lenv = CellEnv(**kw)
            actions = np.random.default_rng(4).uniform(-1, 1, size=(12, 4)).astype(np.float32)
            for seed in (11, 12):
                go, _ = genv.reset(seed=seed)
                lo, _ = lenv.reset(seed=seed)
                assert go.tobytes() == lo.tobytes(), cell_logs(procs)
                for a in actions:
                    g, loc = genv.step(a), lenv.step(a)
                    assert g[0].tobytes() == loc[0].tobytes(), cell_logs(procs)
                    assert g[1:4] == loc[1:4]
                    if g[2] or g[3]:
                        assert g[4]["episode_metrics"] == loc[4]["episode_metrics"]
                        break
            assert genv.graph.cells[0].malformed == 0
            lenv.close()
        finally:
            if genv is not None:
                genv.close()
            stop_cells(procs)
    assert all(p.returncode == 0 for p in procs), cell_logs(procs)


def test_pinned_places_the_learner_and_the_cells_and_gives_the_cpus_back():
    """--cpu-affinity auto: one cell and this process on the first CPU while it trains, all CPUs back
    afterwards, also when the block raises; several cells round-robin with this process unpinned; cells with
    perception, or none: nothing pinned; SubprocVecEnv workers round-robin; a bad mode is refused."""
    import os

    from rl_agent.ros.cells import cell_parameters
    from rl_agent.workers import pinned, worker_factories
    before = os.sched_getaffinity(0)
    cpus = sorted(before)
    many = len(cpus) >= 2
    for n, mode, perception in ((1, "none", False), (3, "none", False), (1, "auto", True)):
        with pinned(n, mode, perception) as placed:
            assert placed is None and os.sched_getaffinity(0) == before
    with pinned(3, "auto") as placed:
        assert placed == ([cpus[i % len(cpus)] for i in range(3)] if many else None)
        assert os.sched_getaffinity(0) == before
    with pytest.raises(RuntimeError):
        with pinned(1, "auto") as placed:
            assert placed == ([cpus[0]] if many else None)
            assert os.sched_getaffinity(0) == ({cpus[0]} if many else before)
            raise RuntimeError("a failed training run")
    assert os.sched_getaffinity(0) == before
    with pytest.raises(ValueError, match="auto, none"):
        with pinned(1, "cores"):
            pass
    fns = [lambda: "env"] * 3
    assert worker_factories(fns, "none") == fns
    wrapped = worker_factories(fns, "auto")
    assert [getattr(w, "cpu", None) for w in wrapped] == ([cpus[i % len(cpus)] for i in range(3)] if many else [None] * 3)
    params = cell_parameters({**KW, "grasp_point": "fingers", "n_envs": 3})
    assert params["grasp_point"] == "fingers" and "n_envs" not in params


@pytest.mark.parametrize("cells, attached", [(1, 0), (1, 1)])
def test_ppo_trains_over_sim_node_processes(tmp_path, cells, attached):
    """kuka-cell train-agent --cells N [--attach NS]: sim_node processes in /cell1.. (and a cell started elsewhere
    beforehand), PPO updates, saved policy; with one cell the learner ran pinned (--cpu-affinity auto) and has all
    its CPUs back for what follows."""
    import os

    from rl_agent.config import TrainConfig
    from rl_agent.learner import graph_cell_kwargs
    from rl_agent.policy import Policy
    from rl_agent.ros.cells import launch_cells, stop_cells
    from rl_agent.train import train
    before = os.sched_getaffinity(0)
    n = cells + attached
    c = TrainConfig(task="pick", tower_height=1, obs="sens", max_steps=8, n_steps=16, batch_size=16, n_epochs=1,
                    net=(16,), checkpoint_every=32, eval_episodes=0, total_steps=32 * n, busy_wait_us=1000)
    elsewhere, procs = launch_cells(attached, graph_cell_kwargs(c)[0], prefix=f"/elsewhere{np.random.randint(1e9)}_")
    try:
        card = train(c, tmp_path / "g", progress=False, command="test", cells=cells, attach=elsewhere)
    finally:
        stop_cells(procs)
    assert card["environments"] == {"through": "ros graph", "attached": elsewhere,
                                    "cells": elsewhere + [f"/cell{i}" for i in range(1, cells + 1)]}
    assert card["env_steps"] == 32 * n and card["n_envs"] == n and card["finished"]
    assert card["config"]["cpu_affinity"] == "auto"
    assert Policy(tmp_path / "g").obs_size == 138
    assert os.sched_getaffinity(0) == before


def test_a_card_names_the_engine_that_encoded_each_cells_latents():
    """In-process and --cells: the engine that --encoder-engine resolves to (the learner's encoder, or the
    perception_nodes started here on the CPU); attached cells: their own nodes' parameter, which train-agent does
    not set."""
    from perception_vae.bundled_models import BUNDLED_VAE
    from rl_agent.config import TrainConfig
    from rl_agent.train import ATTACHED_ENGINE, Environments, encoder_engine
    c = TrainConfig(task="reach", obs="latent", vae=str(BUNDLED_VAE["kuka"]), encoder_engine="torch")
    graph = {"through": "ros graph", "cells": ["/a", "/cell1"]}
    assert encoder_engine(c, Environments(None, 4, {"through": "in-process", "cells": []})) == "torch"
    assert encoder_engine(c, Environments(None, 2, {**graph, "attached": []})) == "torch"
    assert encoder_engine(c, Environments(None, 1, {"through": "ros graph", "cells": ["/a"], "attached": ["/a"]})) \
        == ATTACHED_ENGINE
    assert encoder_engine(c, Environments(None, 2, {**graph, "attached": ["/a"]})) == \
        f"torch on the cells started here, {ATTACHED_ENGINE} on /a"


def test_launch_cells_pins_each_cell_to_its_cpu():
    """launch_cells(cpus=...) pins each cell's process itself, not only by inheriting this process's CPUs."""
    import os

    from rl_agent.ros.cells import launch_cells, stop_cells
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("needs two CPUs")
    wanted = [cpus[-1], cpus[0]]
    names, procs = launch_cells(2, KW, prefix=f"/pin{np.random.randint(1e9)}_", cpus=wanted)
    try:
        assert [os.sched_getaffinity(p.pid) for p in procs] == [{c} for c in wanted]
    finally:
        stop_cells(procs)


def test_launched_cells_log_to_files_and_errors_carry_their_tails(tmp_path):
    """launch_cells writes each node's stderr to its own file (no unread pipe); a GraphError gets the tails."""
    from rl_agent.ros.cells import cell_logs, launch_cells, stop_cells, with_cell_logs
    from rl_agent.ros.graph_env import GraphError
    names, procs = launch_cells(1, {**KW, "max_steps": 0}, prefix=f"/badlog{np.random.randint(1e9)}_", log_dir=tmp_path)
    try:
        assert procs[0].wait(timeout=60) == 2  # a bad parameter: start-up error, one line
    finally:
        stop_cells(procs)
    assert procs[0].log_path.parent == tmp_path and procs[0].log_path.name.endswith("_sim_node.log")
    tails = cell_logs(procs)
    assert "(exited 2)" in tails and "error:" in tails and "max_steps" in tails, tails
    exc = with_cell_logs(GraphError("no answer within 20 s: step 2"), procs)
    assert isinstance(exc, GraphError) and str(exc).startswith("no answer within 20 s") and "max_steps" in str(exc)
