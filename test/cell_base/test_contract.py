"""docs/interfaces.md and cell_base/ros/contract.py say the same thing: every topic, its type and its QoS."""
from __future__ import annotations

import re

from helpers import REPO

from cell_base.ros import contract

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
        assert name in contract.TOPICS, f"{name} is documented but not in cell_base/ros/contract.py"
        assert contract.TOPICS[name] == (typ, qos), name
    missing = set(contract.TOPICS) - set(doc)
    assert not missing, f"in contract.py but not documented: {sorted(missing)}"


def _doc_profiles() -> dict[str, dict]:
    """docs/interfaces.md's list of QoS names: name -> {reliability, durability, depth} as the text says them."""
    text = DOC.read_text()
    out = {}
    for name, words in re.findall(r"^- \*\*(\w+)\*\*: (.*)$", text[:text.index("## Topics")], re.MULTILINE):
        out[name] = {"reliability": "best effort" if "best effort" in words else "reliable",
                     "durability": "transient-local" if "transient-local" in words else "volatile",
                     "depth": int(re.search(r"depth (\d+)", words).group(1))}
    return out


def test_every_profile_is_what_docs_interfaces_md_says_it_is():
    """The profiles of contract.PROFILES, read from rclpy's QoSProfile objects, against the documentation's words:
    a profile changed in code or in the docs alone fails here."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    doc = _doc_profiles()
    assert set(doc) == set(contract.PROFILES), (sorted(doc), sorted(contract.PROFILES))
    for name, profile in contract.PROFILES.items():
        actual = {"reliability": "best effort" if profile.reliability == ReliabilityPolicy.BEST_EFFORT else "reliable",
                  "durability": "transient-local" if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                  else "volatile", "depth": profile.depth}
        assert actual == doc[name], name


def test_sim_node_publishes_the_contract(ros):
    """Every topic sim_node offers has the type and durability of the contract."""
    from helpers import spin_until
    from rclpy.parameter import Parameter

    from kuka_sim.ros.sim_node import SimNode
    context, executor = ros
    sim = SimNode(context=context, namespace="/contract", parameter_overrides=[Parameter("publish_images", value="always")])
    executor.add_node(sim)
    others = (contract.GRIPPER_SHIFT, contract.JOINT_SHIFT, contract.LATENT, contract.GOAL_LATENT, contract.REWARD,
              contract.TWIST_COMMAND, contract.JOINT_TRAJECTORY, contract.EMERGENCY_STOP,
              *contract.EVALUATION_TOPICS)  # others', or the real-cell profile's
    published = [n for n in contract.TOPICS if n not in others
                 and n not in (contract.camera_topic("camera"), contract.camera_info_topic("camera"),
                               contract.goal_image_topic("camera"))]
    assert spin_until(executor, lambda: all(sim.get_publishers_info_by_topic(f"/contract/{n}") for n in published))
    offered = {}
    for name, types in sim.get_topic_names_and_types():
        if name.startswith("/contract/"):
            rel = name[len("/contract/"):]
            infos = sim.get_publishers_info_by_topic(name)
            if infos:
                offered[rel] = (types[0].replace("/msg/", "/"), infos[0].qos_profile.durability)
    for name, (typ, qos) in contract.TOPICS.items():
        if name in others or \
                name in (contract.camera_topic("camera"), contract.camera_info_topic("camera"),
                         contract.goal_image_topic("camera")):
            continue  # published by agents, perception or the bridge, in the real profile, or by the Reacher world
        assert name in offered, f"sim_node does not publish {name}"
        assert offered[name][0] == typ, name
        assert offered[name][1] == contract.PROFILES[qos].durability, name
