"""The custom messages and services round-trip through real Fast DDS (in-process executor)."""
from __future__ import annotations

import numpy as np
from helpers import call, spin_until

from cell_base import convert
from cell_base.ros import contract

RELIABLE = contract.RELIABLE


def _samples():
    from kuka_cell_msgs.msg import CellState, EpisodeEvent, Features, GripperShift, JointShift, LatentState, Reward

    shift = GripperShift(step=7, dx=0.01, dy=-0.02, dz=1e300, dyaw=-np.pi)
    shift.header.frame_id = "world"
    state = CellState(step=3, episode_id=2, seed=2**62, world="kuka", task="pick", layout="row", tower_height=9,
                      goal_block=4, grasped=True, status=CellState.STATUS_SUCCESS, status_reason="lifted",
                      reward=49.5, block_displacement=0.25, rejected_commands=5,
                      joint_positions=[0.1, -0.2, 0.3])
    state.block_poses = [convert.pose([0.5, 0.0, 0.025 + 0.05 * i], [0, 0, 0.38268343, 0.92387953]) for i in range(9)]
    state.gripper_pose = convert.pose([0.45, 0.0, 0.35])
    return {
        "gripper_shift": shift,
        "joint_shift": JointShift(step=0, joint_names=["joint0", "joint1"], shifts=[0.5, -0.25]),
        "features": Features(step=4, episode_id=1, space="sens", data=np.arange(138, dtype=np.float32).tolist()),
        "cell_state": state,
        "latent": LatentState(step=9, mean=np.linspace(-1, 1, 256, dtype=np.float32).tolist(), model_id="vae@1"),
        "reward": Reward(step=9, reward=-3.5, distance=1.8708),
        "episode_events": EpisodeEvent(event=EpisodeEvent.EVENT_FAILED, episode_id=3, seed=11, steps=12,
                                       reason="tower toppled"),
    }


def test_custom_messages_round_trip_through_dds(ros):
    context, executor = ros
    from rclpy.node import Node

    samples = _samples()
    pub_node = Node("pub", context=context)
    sub_node = Node("sub", context=context)
    executor.add_node(pub_node)
    executor.add_node(sub_node)
    received = {}
    pubs = {}
    for topic, msg in samples.items():
        pubs[topic] = pub_node.create_publisher(type(msg), topic, RELIABLE)
        sub_node.create_subscription(type(msg), topic, lambda m, t=topic: received.setdefault(t, m), RELIABLE)
    assert spin_until(executor, lambda: all(p.get_subscription_count() for p in pubs.values()), 10.0)
    for topic, msg in samples.items():
        pubs[topic].publish(msg)
    assert spin_until(executor, lambda: len(received) == len(samples), 10.0), f"missing {set(samples) - set(received)}"
    for topic, msg in samples.items():
        assert received[topic] == msg, topic
    assert received["features"].data.tolist() == list(range(138))
    assert received["gripper_shift"].dz == 1e300


def test_reset_service_round_trip(ros):
    """sim_node's own reset handler: a good request starts the episode it names, a bad one changes nothing."""
    context, executor = ros
    from kuka_cell_msgs.srv import ResetCell
    from rclpy.node import Node

    from kuka_sim.ros.sim_node import SimNode
    sim = SimNode(context=context, namespace="/rt_reset")
    client_node = Node("client", context=context, namespace="/rt_reset")
    executor.add_node(sim)
    executor.add_node(client_node)
    client = client_node.create_client(ResetCell, contract.RESET_SERVICE)
    ok = call(executor, client_node, client, ResetCell.Request(task="place", layout="relative", tower_height=4,
                                                              use_seed=True, seed=123))
    assert ok.success and ok.seed == 123 and ok.step == 1 and ok.episode_id == 2
    assert (sim.cell.config.task, sim.cell.config.layout, sim.cell.config.tower_height) == ("place", "relative", 4)
    assert ok.stamp == sim.stamp()
    bad = call(executor, client_node, client, ResetCell.Request(tower_height=12))
    assert not bad.success and "tower_height: Input should be less than or equal to 9" in bad.message
    assert sim.episode_id == 2 and sim.cell.seed == 123 and sim.cell.config.tower_height == 4
