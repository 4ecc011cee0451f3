"""numpy <-> ROS message conversion for the cell's topics (messages only; no rclpy node code)."""
from __future__ import annotations

from array import array

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, Quaternion, Transform, TransformStamped, Vector3
from sensor_msgs.msg import CameraInfo, Image, JointState
from tf2_msgs.msg import TFMessage

ENCODINGS = {"rgb8": 3, "bgr8": 3, "mono8": 1}


def to_time(seconds: float) -> Time:
    ns = int(round(seconds * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def from_time(t: Time) -> float:
    return t.sec + t.nanosec * 1e-9


def image_msg(arr: np.ndarray, stamp: Time, frame_id: str) -> Image:
    h, w, c = arr.shape
    if arr.dtype != np.uint8 or c != 3:
        raise ValueError(f"image must be uint8 (H, W, 3), got {arr.dtype} {arr.shape}")
    msg = Image(height=h, width=w, encoding="rgb8", is_bigendian=0, step=w * 3)
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.data = arr.tobytes()
    return msg


def image_array(msg: Image) -> np.ndarray:
    """The image as uint8 (H, W, 3) RGB; ValueError naming the defect for a malformed message."""
    channels = ENCODINGS.get(msg.encoding)
    if channels != 3:
        raise ValueError(f"image encoding must be rgb8 or bgr8, got {msg.encoding!r}")
    if msg.height == 0 or msg.width == 0:
        raise ValueError(f"image is empty ({msg.width}x{msg.height})")
    if msg.step < msg.width * 3:
        raise ValueError(f"image step {msg.step} is shorter than a row ({msg.width * 3} bytes)")
    if len(msg.data) != msg.step * msg.height:
        raise ValueError(f"image data has {len(msg.data)} bytes, expected step*height = {msg.step * msg.height}")
    arr = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)[:, : msg.width * 3]
    arr = arr.reshape(msg.height, msg.width, 3)
    return np.ascontiguousarray(arr[:, :, ::-1] if msg.encoding == "bgr8" else arr)


def camera_info_msg(K: np.ndarray, size: int, stamp: Time, frame_id: str) -> CameraInfo:
    msg = CameraInfo(height=size, width=size, distortion_model="plumb_bob")
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.d = [0.0] * 5
    msg.k = [float(v) for v in K.reshape(-1)]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    P = np.zeros((3, 4))
    P[:, :3] = K
    msg.p = [float(v) for v in P.reshape(-1)]
    return msg


def float64s(values) -> array:
    """A float64[] field value: array('d') is copied by rosidl in one block, a list element by element."""
    return array("d", np.ascontiguousarray(values, dtype=np.float64).tobytes())


def float32s(values) -> array:
    """A float32[] field value (see float64s)."""
    return array("f", np.ascontiguousarray(values, dtype=np.float32).tobytes())


def joint_state_msg(names, pos, vel, stamp: Time) -> JointState:
    msg = JointState(name=list(names), position=float64s(pos), velocity=float64s(vel))
    msg.header.stamp = stamp
    return msg


def pose(position, quat=(0.0, 0.0, 0.0, 1.0)) -> Pose:
    p = Pose()
    p.position.x, p.position.y, p.position.z = (float(v) for v in position)
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(v) for v in quat)
    return p


def point(xyz) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def tf_message(frames, stamp: Time, parent: str) -> TFMessage:
    """A ``tf2_msgs/TFMessage`` of ``frames`` (each with ``name``, ``position`` and ``orientation`` x, y, z, w, as
    :class:`kuka_sim.frames.Frame`), every one a child of ``parent`` at ``stamp``."""
    out = TFMessage()
    for f in frames:
        t = TransformStamped(child_frame_id=f.name)
        t.header.stamp, t.header.frame_id = stamp, parent
        (x, y, z), (qx, qy, qz, qw) = f.position, f.orientation
        t.transform = Transform(translation=Vector3(x=x, y=y, z=z), rotation=Quaternion(x=qx, y=qy, z=qz, w=qw))
        out.transforms.append(t)
    return out
