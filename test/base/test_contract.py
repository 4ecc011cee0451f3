"""docs/interfaces.md and kuka_cell/base/contract.py say the same thing: every topic, its type and its QoS."""
from __future__ import annotations

import re

from helpers import REPO

from kuka_cell.base import contract

DOC = REPO / "docs" / "interfaces.md"


def _doc_topics() -> dict[str, tuple[str, str]]:
    text = DOC.read_text()
    table = text[text.index("## Topics"):text.index("## Services")]
    rows = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 4 or not cells[0].startswith("`"):
            continue
        names = re.findall(r"`([^`]+)`", cells[0]) + re.findall(r"`([a-z_/]+/image_raw|[a-z_/]+/camera_info)`", cells[4])
        for name in names:
            rows[name] = (cells[1].split()[0], cells[3])
    return rows


def test_every_documented_topic_is_in_the_contract_module_with_its_type_and_qos():
    doc = _doc_topics()
    assert len(doc) >= 14
    for name, (typ, qos) in doc.items():
        assert name in contract.TOPICS, f"{name} is documented but not in kuka_cell/base/contract.py"
        assert contract.TOPICS[name] == (typ, qos), name
    missing = set(contract.TOPICS) - set(doc)
    assert not missing, f"in contract.py but not documented: {sorted(missing)}"


def test_profiles_are_what_their_names_say():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    assert contract.LATCHED.durability == DurabilityPolicy.TRANSIENT_LOCAL and contract.LATCHED.depth == 1
    assert contract.RELIABLE.reliability == ReliabilityPolicy.RELIABLE and contract.RELIABLE.depth == 10
    assert contract.COMMANDS.history == HistoryPolicy.KEEP_ALL
    assert contract.SENSOR.reliability == ReliabilityPolicy.BEST_EFFORT


def test_sim_node_publishes_the_contract(ros):
    """Every topic sim_node offers has the type and durability of the contract."""
    from helpers import spin_until
    from rclpy.parameter import Parameter

    from kuka_cell.sim.sim_node import SimNode

    context, executor = ros
    sim = SimNode(context=context, namespace="/contract", parameter_overrides=[Parameter("publish_images", value="always")])
    executor.add_node(sim)
    spin_until(executor, lambda: False, 0.2)
    offered = {}
    for name, types in sim.get_topic_names_and_types():
        if name.startswith("/contract/"):
            rel = name[len("/contract/"):]
            infos = sim.get_publishers_info_by_topic(name)
            if infos:
                offered[rel] = (types[0].replace("/msg/", "/"), infos[0].qos_profile.durability)
    for name, (typ, qos) in contract.TOPICS.items():
        if name in (contract.GRIPPER_SHIFT, contract.JOINT_SHIFT, contract.LATENT, contract.GOAL_LATENT, contract.REWARD) or \
                name in (contract.camera_topic("camera"), contract.camera_info_topic("camera"),
                         contract.goal_image_topic("camera")):
            continue  # published by agents / perception, or by the Reacher world
        assert name in offered, f"sim_node does not publish {name}"
        assert offered[name][0] == typ, name
        assert offered[name][1] == contract.PROFILES[qos].durability, name
