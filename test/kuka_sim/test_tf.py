"""sim_node's frames for ROS tools, read by a plain rclpy client: tf at every step with the step's stamp,
tf_static with the cameras, and robot_description, the URDF whose links tf names."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from helpers import reset, send_shift, spin_until, start
from kuka_cell_msgs.msg import JointShift
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from cell_base.ros import contract
from kuka_sim.bullet import direct_client

KUKA_LINKS = [f"lbr_iiwa_link_{i}" for i in range(8)]
FINGERS = ["base_link", "left_finger", "left_finger_base", "left_finger_tip", "right_finger", "right_finger_base",
           "right_finger_tip"]


def _listen(rec):
    got = {"tf": [], "tf_static": [], "robot_description": []}
    rec.node.create_subscription(TFMessage, contract.TF, got["tf"].append, contract.TF_QOS)
    rec.node.create_subscription(TFMessage, contract.TF_STATIC, got["tf_static"].append, contract.LATCHED)
    rec.node.create_subscription(String, contract.ROBOT_DESCRIPTION, got["robot_description"].append, contract.LATCHED)
    return got


def _by_stamp(messages) -> dict:
    out = {}
    for m in messages:
        for t in m.transforms:
            out.setdefault((t.header.stamp.sec, t.header.stamp.nanosec), {})[t.child_frame_id] = t
    return out


@pytest.mark.parametrize("world", ["kuka", "reacher"])
def test_every_frame_at_every_step_with_its_stamp_and_the_urdf_of_those_links(ros, world):
    sim, rec = start(ros, world=world, publish_images="never")
    executor = ros[1]
    got = _listen(rec)
    assert spin_until(executor, lambda: sim.publish.tf.get_subscription_count() > 0, 10.0)
    reset(ros, rec, use_seed=True, seed=3)
    for k in (1, 2, 3):
        assert spin_until(executor, lambda k=k: rec.latest() is not None and rec.latest().step == k, 10.0)
        if world == "kuka":
            send_shift(rec, k, [0.02, 0.0, -0.02, 0.1])
        else:
            rec.joint_shift.publish(JointShift(step=k, shifts=[0.1, -0.1]))
    assert spin_until(executor, lambda: rec.latest().step == 4 and len(got["tf"]) >= 4 and got["robot_description"]
                      and got["tf_static"], 10.0), (len(got["tf"]), len(got["robot_description"]), len(got["tf_static"]))
    urdf = ET.fromstring(got["robot_description"][-1].data)
    links = [link.get("name") for link in urdf.iter("link")]
    world_frames = (["gripper"] + [f"block_{i}" for i in range(len(rec.latest().block_poses))] if world == "kuka"
                    else []) + ["goal"]
    if world == "kuka":
        assert links == KUKA_LINKS + FINGERS
    frames = _by_stamp(got["tf"])
    for state in rec.got["cell_state"]:
        stamp = (state.header.stamp.sec, state.header.stamp.nanosec)
        assert stamp in frames, f"no tf for step {state.step}"
        assert sorted(frames[stamp]) == sorted(links + world_frames), state.step
        assert {t.header.frame_id for t in frames[stamp].values()} == {"world"}
        goal = frames[stamp]["goal"].transform.translation
        np.testing.assert_allclose([goal.x, goal.y, goal.z], [state.goal.x, state.goal.y, state.goal.z], atol=1e-9)
    cams = {t.child_frame_id for m in got["tf_static"] for t in m.transforms}
    assert cams == {f"{c}_optical" for c in contract.CAMERAS[world]}
    _urdf_gives_the_published_link_frames(got["robot_description"][-1].data, sim, frames, links)


def _urdf_gives_the_published_link_frames(urdf: str, sim, frames: dict, links: list[str]) -> None:
    """robot_description loaded into a PyBullet client of its own, posed with the cell's joint positions, has
    its links where tf says they are (so it is the robot that was loaded, not just one with those names)."""
    import tempfile

    client = direct_client()
    with tempfile.NamedTemporaryFile("w", suffix=".urdf") as f:
        f.write(urdf.replace("file://", ""))
        f.flush()
        body = client.loadURDF(f.name, useFixedBase=True)
    cell = sim.cell
    arm = cell.robot_body()
    client.resetBasePositionAndOrientation(body, *cell.client.getBasePositionAndOrientation(arm))
    for j in range(client.getNumJoints(body)):
        client.resetJointState(body, j, cell.client.getJointState(arm, j)[0])
    latest = frames[max(frames)]
    for j in range(client.getNumJoints(body)):
        name = client.getJointInfo(body, j)[12].decode()
        pos = client.getLinkState(body, j, computeForwardKinematics=True)[4]
        t = latest[name].transform.translation
        np.testing.assert_allclose(pos, [t.x, t.y, t.z], atol=1e-4, err_msg=name)
    client.disconnect()
