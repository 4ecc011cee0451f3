"""Promises of docs/interfaces.md, each tested through sim_node over real DDS."""
from __future__ import annotations

import math

import numpy as np
from helpers import reset, send_shift, spin_until, start
from rclpy.parameter import Parameter

from cell_base.ros import contract
from kuka_sim.ros.sim_node import SimNode


def test_names_are_relative_namespaces_and_remaps_work(ros):
    context, executor = ros
    sim = SimNode(context=context, namespace="/cellX", parameter_overrides=[Parameter("publish_images", value="never")],
                  cli_args=["--ros-args", "-r", "gripper_shift:=/arm/cmd"])
    executor.add_node(sim)
    wanted = {f"/cellX/{contract.FEATURES}", f"/cellX/{contract.CELL_STATE}", f"/cellX/{contract.JOINT_STATES}",
              "/arm/cmd"}
    assert spin_until(executor, lambda: wanted <= {name for name, _ in sim.get_topic_names_and_types()}, 10.0)
    topics = {name for name, _ in sim.get_topic_names_and_types()}
    assert "/cellX/gripper_shift" not in topics
    services = {name for name, _ in sim.get_service_names_and_types()}
    assert {"/cellX/reset", "/cellX/step"} <= services


def test_episode_k_uses_seed_plus_k_minus_1(ros):
    sim, rec = start(ros, seed=10, auto_reset=True, max_steps=2, publish_images="never")
    executor = ros[1]
    seeds = []
    for _ in range(3):
        seeds.append(sim.cell.seed)
        first = sim.episode_id
        send_shift(rec, 0, [0.01, 0, 0, 0])
        assert spin_until(executor, lambda f=first: sim.episode_id == f + 1, 10.0)
    assert seeds == [10, 11, 12]


def test_publish_images_auto_renders_only_for_subscribers(ros):
    context, executor = ros
    sim = SimNode(context=context, namespace="/auto", parameter_overrides=[Parameter("auto_reset", value=False)])
    executor.add_node(sim)
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from cell_base.ros.contract import SENSOR
    client = Node("c", context=context, namespace="/auto")
    executor.add_node(client)
    from kuka_cell_msgs.msg import GripperShift

    from cell_base.ros.contract import RELIABLE
    cmd = client.create_publisher(GripperShift, contract.GRIPPER_SHIFT, RELIABLE)
    assert spin_until(executor, lambda: cmd.get_subscription_count() > 0, 10.0)
    cmd.publish(GripperShift(step=0, dx=0.01))
    assert spin_until(executor, lambda: sim.cell.step_index == 2, 10.0)
    assert sim.cell._images == {}  # nobody subscribed: nothing was rendered
    got = []
    client.create_subscription(Image, contract.camera_topic("camera_xz"), got.append, SENSOR)
    assert spin_until(executor, lambda: sim.publish.images["camera_xz"].get_subscription_count() > 0, 10.0)
    cmd.publish(GripperShift(step=0, dx=0.01))
    assert spin_until(executor, lambda: len(got) >= 1, 10.0)
    assert "camera_xz" in sim.cell._images


def test_a_late_subscriber_gets_the_latched_goal_images_and_observation(ros):
    context, executor = ros
    sim = SimNode(context=context, namespace="/late", parameter_overrides=[Parameter("seed", value=3)])
    executor.add_node(sim)
    # the sim has published step 1 and the goal images before any reader exists
    assert spin_until(executor, lambda: sim.cell.step_index == 1 and sim.episode_id == 1, 10.0)
    from kuka_cell_msgs.msg import CellState, Features
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from cell_base.ros.contract import LATCHED
    late = Node("late", context=context, namespace="/late")
    executor.add_node(late)
    got = {"goal": [], "features": [], "state": []}
    late.create_subscription(Image, contract.goal_image_topic("camera_xz"), got["goal"].append, LATCHED)
    late.create_subscription(Features, contract.FEATURES, got[contract.FEATURES].append, LATCHED)
    late.create_subscription(CellState, contract.CELL_STATE, got["state"].append, LATCHED)
    assert spin_until(executor, lambda: all(got.values()), 10.0), {k: len(v) for k, v in got.items()}
    assert got["features"][0].step == 1 and got["state"][0].step == 1
    from cell_base import convert
    assert bytes(got["goal"][0].data) == sim.cell.goal_images()["camera_xz"].tobytes()
    assert convert.image_array(got["goal"][0]).shape == (128, 128, 3)


def test_no_end_event_for_an_episode_cut_short_by_a_reset(ros):
    sim, rec = start(ros, publish_images="never")
    executor = ros[1]
    reset(ros, rec, use_seed=True, seed=1)
    cut = sim.episode_id
    send_shift(rec, 0, [0.01, 0, 0, 0])
    assert spin_until(executor, lambda: sim.cell.step_index == 2, 10.0)
    reset(ros, rec, use_seed=True, seed=2)  # cuts episode `cut` short
    assert spin_until(executor, lambda: any(e.episode_id == cut + 1 for e in rec.got["episode_events"]), 10.0)
    # one publisher, in order: the next episode's STARTED came after anything the cut episode could have sent;
    # events of earlier episodes may arrive late (transient-local): look at the cut episode's only
    assert [e.event for e in rec.got["episode_events"] if e.episode_id == cut and e.event != 0] == []
    assert [e.event for e in rec.got["episode_events"] if e.episode_id == cut + 1] == [0]  # STARTED


def test_realtime_mode_rejects_future_steps_and_non_finite_commands(ros):
    sim, rec = start(ros, mode="realtime", rate_hz=20.0, publish_images="never", max_steps=1000)
    executor = ros[1]
    reset(ros, rec, use_seed=True, seed=1)
    send_shift(rec, 10_000, [0.01, 0, 0, 0])
    send_shift(rec, 0, [math.nan, 0, 0, 0])
    send_shift(rec, 0, [0, 0, math.inf, 0])
    assert spin_until(executor, lambda: sim.rejected == 3, 10.0), sim.rejected
    z = sim.cell.grasp_point()[2]
    send_shift(rec, 0, [0.0, 0.0, 0.02, 0.0])  # the current ("latest") step is accepted
    assert spin_until(executor, lambda: sim.cell.grasp_point()[2] > z + 0.01, 10.0)
    assert sim.rejected == 3


def test_features_carry_sens_under_the_images_space(ros):
    sim, rec = start(ros, observation_space="images", publish_images="never")
    reset(ros, rec, use_seed=True, seed=1)
    assert spin_until(ros[1], lambda: rec.latest("features") is not None, 10.0)
    f = rec.latest("features")
    assert f.space == "sens" and len(f.data) == 138
    np.testing.assert_array_equal(np.asarray(f.data, np.float32), sim.cell.features("sens"))


def test_episode_metrics_of_a_real_episode():
    """info['episode_metrics'] on the last step of a scripted Pick: success, its steps, and displacement."""
    from kuka_sim.envs import CellEnv
    from rl_agent.scripted import ScriptedPolicy
    env, policy = CellEnv(task="pick", tower_height=2, observation_space="none"), ScriptedPolicy()
    obs, _ = env.reset(seed=3)
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        steps += 1
        if terminated or truncated:
            break
        assert "episode_metrics" not in info
    m = info["episode_metrics"]
    assert m["success"] and m["trace"] == steps and m["displacement"] == info["block_displacement"]
    assert m["displacement_success"] == m["displacement"]
    env.close()
