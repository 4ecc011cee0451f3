"""cell_base.cdr: the serialized per-step messages equal, field for field, the message objects
(decoded by rclpy's own C deserializer), for every world and several states."""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from kuka_cell_msgs.msg import CellState, Features
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Header

from cell_base import cdr, convert
from kuka_sim.ros.sim_node import SimNode, StateValues

_TWINS: dict = {}


def _twin_bytes(params: dict, k: int) -> bytes:
    """The CellState bytes of step k of an independent cell driven the same way (a fresh BulletClient)."""
    import rclpy

    key = tuple(sorted(params.items()))
    if key not in _TWINS:
        context = rclpy.Context()
        rclpy.init(context=context)
        node = SimNode(context=context, parameter_overrides=[Parameter(n, value=v) for n, v in {**params, "seed": 5}.items()])
        rng, out = np.random.default_rng(3), []
        try:
            for i in range(6):
                if i:
                    node.apply(rng.uniform(-0.05, 0.05, node.cell.action_size))
                stamp = node.stamp()
                out.append(cdr.cell_state(stamp.sec, stamp.nanosec, node.state_values()))
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            context.destroy()
        _TWINS[key] = out
    return _TWINS[key][k]


def _same(raw: bytes, msg):
    """raw decodes, with rclpy's C deserializer, to exactly msg. (Lengths are not compared:
    rclpy's serialize_message returns its size estimate, with uninitialised bytes at the end.)"""
    assert isinstance(raw, bytes)
    assert deserialize_message(raw, type(msg)) == msg


@pytest.mark.parametrize("params", [
    {"task": "pick", "tower_height": 4},
    {"task": "pick", "layout": "row", "tower_height": 9, "observation_space": "all"},
    {"task": "place", "layout": "relative", "tower_height": 2, "observation_space": "images"},
    {"world": "reacher", "task": "reach", "layout": "free", "observation_space": "images"},
])
def test_every_per_step_message_matches_its_message_object(ros, params):
    context, _ = ros
    node = SimNode(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in {**params, "seed": 5}.items()])
    try:
        rng = np.random.default_rng(3)
        for k in range(6):
            if k:
                node.apply(rng.uniform(-0.05, 0.05, node.cell.action_size))
            stamp = node.stamp()
            sec, nsec = stamp.sec, stamp.nanosec
            state = node.cell_state()
            raw = cdr.cell_state(sec, nsec, node.state_values())
            _same(raw, state)
            # deterministic bytes: a second node in the same state (same seed, same shifts) encodes identically
            assert raw == _twin_bytes(params, k)
            space, data = node.feature_values()
            _same(cdr.features(sec, nsec, "world", node.cell.step_index, node.episode_id, space, data),
                  node.features_msg())
            names, pos, vel = node.cell.joint_state()
            _same(cdr.joint_state(sec, nsec, "", names, pos, vel), convert.joint_state_msg(names, pos, vel, stamp))
            _same(cdr.clock(sec, nsec), Clock(clock=stamp))
            for cam in node.cell.cameras:
                size = node.cell.config.image_size
                frame = f"{cam.name}_optical"
                _same(cdr.with_stamp(node.publish.camera_info(cam), sec, nsec),
                      convert.camera_info_msg(cam.intrinsics(size), size, stamp, frame))
                img = node.cell.image(cam.name)
                raw = cdr.image(sec, nsec, node.publish.image_prefix(cam, img), memoryview(img).cast("B"))
                _same(raw, convert.image_msg(img, stamp, frame))
                np.testing.assert_array_equal(convert.image_array(deserialize_message(raw, Image)), img)
        if params.get("world") != "reacher":
            towers = 2 if params.get("layout") == "row" else 1
            assert len(state.block_poses) == params["tower_height"] * towers + 1  # row/9: 19 poses
    finally:
        node.destroy_node()


def test_writer_alignment_and_edge_cases():
    # empty sequences, odd-length strings before doubles, non-ASCII frame ids
    _same(cdr.joint_state(-3, 999_999_999, "base_ü", [], [], []),
          JointState(header=Header(stamp=Time(sec=-3, nanosec=999_999_999), frame_id="base_ü")))
    msg = JointState(name=["a", "bc", "def"], position=[1.5, -2.0, 3.25], velocity=[0.0, 1e-300, 7.0], effort=[2.0])
    msg.header.frame_id = "x"
    _same(cdr.joint_state(0, 0, "x", ["a", "bc", "def"], msg.position, msg.velocity, msg.effort), msg)
    feats = Features(step=2**63, episode_id=1, space="sens_no_gr", data=[0.5, -1.0, 3.0])
    feats.header.frame_id = "world"
    _same(cdr.features(0, 0, "world", 2**63, 1, "sens_no_gr", [0.5, -1.0, 3.0]), feats)
    img = np.arange(5 * 7 * 3, dtype=np.uint8).reshape(5, 7, 3)  # rows of 21 bytes: odd sizes everywhere
    _same(cdr.image(1, 2, cdr.image_prefix("cam_optical_x", 5, 7, "rgb8", 21), img.tobytes()),
          convert.image_msg(img, Time(sec=1, nanosec=2), "cam_optical_x"))
    info = convert.camera_info_msg(np.array([[1.0, 0, 2], [0, 3.0, 4], [0, 0, 1]]), 9, Time(sec=5), "c")
    _same(cdr.camera_info(5, 0, "c", 9, 9, np.array([[1.0, 0, 2], [0, 3.0, 4], [0, 0, 1]])), info)
    eye = deserialize_message(cdr.camera_info(5, 0, "c", 9, 9, np.eye(3)), CameraInfo)
    assert list(eye.k) == np.eye(3).reshape(-1).tolist() and (eye.width, eye.height) == (9, 9)
    assert eye.header.stamp.sec == 5 and eye.header.frame_id == "c"
    # a CellState with no blocks and an empty reason (Reacher-like) and one with a long reason
    for n, reason in ((0, ""), (3, "toppled the tower (block 2 moved 0.031 m)")):
        msg = CellState(step=7, episode_id=2, seed=11, world="kuka", task="pick", layout="tower", tower_height=n,
                        status=CellState.STATUS_FAILURE, status_reason=reason, reward=-1.5, rejected_commands=4,
                        gripper_yaw=0.25, goal_block=n - 1, grasped=bool(n), block_displacement=0.125)
        msg.header.frame_id = "world"
        poses = np.arange(7 * n, dtype=float).reshape(n, 7)
        msg.block_poses = [convert.pose(p[:3], p[3:]) for p in poses]
        msg.gripper_pose = convert.pose([0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 1.0])
        msg.goal = convert.point([0.4, 0.5, 0.6])
        msg.joint_positions = [0.1] * 7
        v = StateValues(frame_id="world", step=7, episode_id=2, seed=11, world="kuka", task="pick", layout="tower",
                        tower_height=n, goal=np.array([0.4, 0.5, 0.6]), joint_positions=np.full(7, 0.1),
                        status=CellState.STATUS_FAILURE, status_reason=reason, reward=-1.5, rejected_commands=4,
                        gripper_pose=np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]), gripper_yaw=0.25,
                        block_poses=poses, goal_block=n - 1, grasped=bool(n), block_displacement=0.125)
        _same(cdr.cell_state(0, 0, v), msg)


def _msg_fields(msg) -> dict:
    """Every field of a ROS message object as plain Python values (nested messages as dicts)."""
    out = {}
    for name in msg.get_fields_and_field_types():
        v = getattr(msg, name)
        if hasattr(v, "get_fields_and_field_types"):
            v = _msg_fields(v)
        elif isinstance(v, (list, tuple)) and v and hasattr(v[0], "get_fields_and_field_types"):
            v = [_msg_fields(x) for x in v]
        elif hasattr(v, "tolist"):
            v = v.tolist()
        out[name] = v
    return out


def _read_fields(m) -> dict:
    out = {}
    for k, v in vars(m).items():
        out[k] = _read_fields(v) if isinstance(v, cdr._Fields) else (v.tolist() if hasattr(v, "tolist") else v)
    return out


@pytest.mark.parametrize("n_blocks,joints,reason", [(0, 0, ""), (1, 2, "x"), (19, 7, "grasped the goal block é")])
def test_readers_give_every_field_that_rclpy_gives(n_blocks, joints, reason):
    """cdr.read_* (rl_agent.ros.graph_env takes the step messages raw) against rclpy's serializer, every field."""
    from geometry_msgs.msg import Point, Pose
    from kuka_cell_msgs.msg import LatentState, Reward
    from rclpy.serialization import serialize_message

    rng = np.random.default_rng(n_blocks)
    poses = []
    for _ in range(n_blocks):
        p = Pose()
        p.position.x, p.position.y, p.position.z = rng.normal(size=3).tolist()
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = rng.normal(size=4).tolist()
        poses.append(p)
    s = CellState(step=7, episode_id=2**40 + 3, seed=2**63 + 5, world="kuka", task="pick", layout="row",
                  tower_height=9, gripper_yaw=-1.25, goal=Point(x=0.1, y=-0.2, z=0.3), block_poses=poses,
                  goal_block=-1 if not n_blocks else n_blocks - 1, grasped=bool(n_blocks), status=3,
                  status_reason=reason, reward=-2.5, block_displacement=0.125, rejected_commands=4,
                  joint_positions=rng.normal(size=joints).tolist())
    s.header.stamp.sec, s.header.stamp.nanosec, s.header.frame_id = 12, 345, "world"
    s.gripper_pose.position.x, s.gripper_pose.orientation.w = 0.5, 1.0
    got = _read_fields(cdr.read_cell_state(serialize_message(s)))
    want = _msg_fields(s)
    want["block_poses"] = [[p["position"][a] for a in "xyz"] + [p["orientation"][a] for a in "xyzw"]
                           for p in want["block_poses"]]
    assert got == want
    f = Features(step=3, episode_id=9, space="sens", data=rng.normal(size=n_blocks).astype(np.float32).tolist())
    assert _read_fields(cdr.read_features(serialize_message(f))) == _msg_fields(f)
    lat = LatentState(step=4, mean=rng.normal(size=joints).astype(np.float32).tolist(), model_id=reason)
    assert _read_fields(cdr.read_latent_state(serialize_message(lat))) == _msg_fields(lat)
    r = Reward(step=5, reward=-0.5, distance=0.70710678)
    assert _read_fields(cdr.read_reward(serialize_message(r))) == _msg_fields(r)


def test_image_and_stamp_readers():
    from rclpy.serialization import serialize_message

    img = Image(height=2, width=3, encoding="rgb8", step=9, data=bytes(range(18)))
    img.header.stamp.sec, img.header.stamp.nanosec, img.header.frame_id = 4, 5, "camera_xz"
    m = cdr.read_image(serialize_message(img))
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (4, 5, "camera_xz")
    assert (m.height, m.width, m.encoding, m.step, bytes(m.data)) == (2, 3, "rgb8", 9, bytes(range(18)))
    assert convert.image_array(m).tobytes() == convert.image_array(img).tobytes()
    with pytest.raises(ValueError, match="read_image: malformed"):
        cdr.read_image(serialize_message(img)[:-10])
    s = CellState(step=11)
    s.header.stamp.sec, s.header.stamp.nanosec = 1, 2
    assert cdr.read_stamp_step(serialize_message(s)) == (1, 2, 11)
    assert cdr.read_stamp(serialize_message(img)) == (4, 5) and cdr.read_stamp(serialize_message(s)) == (1, 2)
    assert cdr.read_stamp(cdr.with_stamp(serialize_message(img), -3, 7)) == (-3, 7)
    with pytest.raises(ValueError, match="read_stamp: malformed"):
        cdr.read_stamp(serialize_message(img)[:9])


def test_reader_refuses_what_is_not_little_endian_cdr():
    with pytest.raises(ValueError, match="not little-endian CDR"):
        cdr.read_reward(b"\x00\x00\x00\x00" + bytes(40))
    with pytest.raises(ValueError, match="missing"):
        cdr.read_features(b"")
    from rclpy.serialization import serialize_message

    whole = serialize_message(CellState(status_reason="why", joint_positions=[1.0, 2.0]))
    for cut in (10, 60, len(whole) - 30):
        with pytest.raises(ValueError, match="read_cell_state: malformed or truncated"):
            cdr.read_cell_state(whole[:cut])


@pytest.mark.parametrize("size", [0, 1, 3, 256])
def test_perception_messages_match_their_message_objects(size):
    """perception_node publishes latent, goal_latent and reward serialized by cell_base.cdr."""
    from kuka_cell_msgs.msg import LatentState, Reward

    mean = np.random.default_rng(size).standard_normal(size).astype(np.float32)
    want = LatentState(step=7, model_id="abc123" * size, mean=convert.float32s(mean))
    want.header = Header(stamp=Time(sec=3, nanosec=999_999_999), frame_id="camera_xz_optical")
    _same(cdr.latent_state(3, 999_999_999, "camera_xz_optical", 7, mean, "abc123" * size), want)
    r = Reward(step=2**40 + size, reward=-float(size) ** 2 / 3.0, distance=float(size) / 3.0 ** 0.5)
    r.header = Header(stamp=Time(sec=-1, nanosec=5), frame_id="f" * size)
    _same(cdr.reward(-1, 5, "f" * size, 2**40 + size, r.reward, r.distance), r)
    assert cdr.read_reward(cdr.reward(-1, 5, "", 9, -4.0, 2.0)).reward == -4.0
