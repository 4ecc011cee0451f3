"""Serialized ROS 2 messages built straight from numpy, for the per-step topics of sim_node and perception_node.

ROS 2 puts messages on the wire as little-endian CDR (XCDR1): a 4-byte encapsulation
header, then the fields in .msg order, each primitive aligned to its own size counted from
the end of that header; a string is a uint32 length (with the NUL) + bytes + NUL; a
sequence is a uint32 count + its elements; a fixed array has no count; a nested message is
its fields inline. Publishing these bytes (rclpy ``publish(bytes)``) skips building
Python message objects and rclpy's conversion of them, which is most of sim_node's
per-step message cost (``bench/sim_speed.py``). Padding bytes are zero, so the same state
gives the same bytes. ``test/test_cdr.py`` checks every encoder against rclpy's own
deserializer and the message objects the node builds for its services.

Why it stays (``bench/cdr_speed.py --rounds 5 --n 1000``, both ways in one run on a quiet
2-core machine, 2026-12-14): cell_state + features + joint_states of one step, state
measurement included, take 143 us against 266 us as message objects serialized by rclpy
(1.85x) for Pick/sens with a 4-block tower, and 178 against 457 us (2.57x) for a row of
two 9-block towers under ``all``. The 120-280 us saved per step is 1-3% of a ~10 ms
camera step and 10-20% of the lockstep graph's whole overhead (~1.4 ms, ``bench/sim_speed.py``).
"""
from __future__ import annotations

import functools
import struct

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
_TIME = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_I32 = struct.Struct("<i")
_U64 = struct.Struct("<Q")
_F64 = struct.Struct("<d")


class Writer:
    """Appends CDR fields to a bytearray, keeping XCDR1 alignment."""

    __slots__ = ("buf",)

    def __init__(self):
        self.buf = bytearray(ENCAPSULATION)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += bytes(pad)

    def u8(self, v: int) -> None:  # uint8, bool
        self.buf.append(int(v))

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += _U32.pack(v)

    def i32(self, v: int) -> None:
        self.align(4)
        self.buf += _I32.pack(v)

    def u64(self, v: int) -> None:
        self.align(8)
        self.buf += _U64.pack(v)

    def f64(self, v: float) -> None:
        self.align(8)
        self.buf += _F64.pack(v)

    def time(self, sec: int, nanosec: int) -> None:
        self.align(4)
        self.buf += _TIME.pack(sec, nanosec)

    def string(self, s: str) -> None:
        b = s.encode()
        self.u32(len(b) + 1)
        self.buf += b
        self.buf.append(0)

    def header(self, sec: int, nanosec: int, frame_id: str) -> None:
        self.time(sec, nanosec)
        self.string(frame_id)

    def f64_fixed(self, values) -> None:
        """float64[N] (fixed size: no count), or the doubles of nested messages laid out flat."""
        a = np.ascontiguousarray(values, dtype="<f8")
        if a.size:
            self.align(8)
            self.buf += a.tobytes()

    def f64_seq(self, values, count: int | None = None) -> None:
        """float64[] (or a sequence of all-float64 messages: ``count`` elements, ``values`` flat)."""
        a = np.ascontiguousarray(values, dtype="<f8")
        self.u32(a.size if count is None else count)
        self.f64_fixed(a)

    def f32_seq(self, values) -> None:
        a = np.ascontiguousarray(values, dtype="<f4")
        self.u32(a.size)
        if a.size:
            self.align(4)
            self.buf += a.tobytes()

    def string_seq(self, items) -> None:
        self.u32(len(items))
        for s in items:
            self.string(s)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def clock(sec: int, nanosec: int) -> bytes:
    """rosgraph_msgs/Clock."""
    return ENCAPSULATION + _TIME.pack(sec, nanosec)


def joint_state(sec: int, nanosec: int, frame_id: str, names, position, velocity, effort=()) -> bytes:
    """sensor_msgs/JointState."""
    w = Writer()
    w.header(sec, nanosec, frame_id)
    w.string_seq(names)
    w.f64_seq(position)
    w.f64_seq(velocity)
    w.f64_seq(effort)
    return w.bytes()


def image_prefix(frame_id: str, height: int, width: int, encoding: str, step: int) -> tuple[bytes, bytes]:
    """The bytes of a sensor_msgs/Image around its stamp: (encapsulation, everything from
    frame_id to the data count's position); ``image`` joins them with a stamp and the data."""
    w = Writer()
    w.string(frame_id)  # written at offset 4 + 8: strings align to 4, as the stamp left it
    w.u32(height)
    w.u32(width)
    w.string(encoding)
    w.u8(0)  # is_bigendian
    w.u32(step)
    w.align(4)
    return ENCAPSULATION, bytes(w.buf[4:])


def image(sec: int, nanosec: int, prefix: tuple[bytes, bytes], data: bytes | memoryview) -> bytes:
    """sensor_msgs/Image from ``image_prefix`` and the pixel bytes (one copy of the pixels)."""
    return b"".join((prefix[0], _TIME.pack(sec, nanosec), prefix[1], _U32.pack(len(data)), data))


def with_stamp(serialized: bytes, sec: int, nanosec: int) -> bytes:
    """A message that starts with a std_msgs/Header, with its stamp replaced."""
    return serialized[:4] + _TIME.pack(sec, nanosec) + serialized[12:]


def camera_info(sec: int, nanosec: int, frame_id: str, height: int, width: int, K: np.ndarray) -> bytes:
    """sensor_msgs/CameraInfo of an undistorted pinhole camera (plumb_bob, zero distortion)."""
    P = np.zeros((3, 4))
    P[:, :3] = K
    w = Writer()
    w.header(sec, nanosec, frame_id)
    w.u32(height)
    w.u32(width)
    w.string("plumb_bob")
    w.f64_seq(np.zeros(5))  # d
    w.f64_fixed(np.asarray(K, dtype=float).reshape(9))  # k
    w.f64_fixed(np.eye(3).reshape(9))  # r
    w.f64_fixed(P.reshape(12))  # p
    w.u32(0)  # binning_x
    w.u32(0)  # binning_y
    for _ in range(4):  # roi: x_offset, y_offset, height, width
        w.u32(0)
    w.u8(0)  # roi.do_rectify
    return w.bytes()


def features(sec: int, nanosec: int, frame_id: str, step: int, episode_id: int, space: str, data) -> bytes:
    """kuka_cell_msgs/Features."""
    w = Writer()
    w.header(sec, nanosec, frame_id)
    w.u64(step)
    w.u64(episode_id)
    w.string(space)
    w.f32_seq(data)
    return w.bytes()


def cell_state(sec: int, nanosec: int, v) -> bytes:
    """kuka_cell_msgs/CellState from the node's per-step values ``v`` (a StateValues)."""
    w = Writer()
    w.header(sec, nanosec, v.frame_id)
    w.u64(v.step)
    w.u64(v.episode_id)
    w.u64(v.seed)
    w.string(v.world)
    w.string(v.task)
    w.string(v.layout)
    w.u32(v.tower_height)
    w.f64_fixed(v.gripper_pose)  # Pose: position xyz, orientation xyzw
    w.f64(v.gripper_yaw)
    w.f64_fixed(v.goal)  # Point
    w.f64_seq(v.block_poses, count=len(v.block_poses))  # Pose[]: n x 7 doubles
    w.i32(v.goal_block)
    w.u8(v.grasped)
    w.f64_seq(v.joint_positions)
    w.u8(v.status)
    w.string(v.status_reason)
    w.f64(v.reward)
    w.f64(v.block_displacement)
    w.u32(v.rejected_commands)
    return w.bytes()


def latent_state(sec: int, nanosec: int, frame_id: str, step: int, mean, model_id: str) -> bytes:
    """kuka_cell_msgs/LatentState (perception_node's per-step latent)."""
    w = Writer()
    w.header(sec, nanosec, frame_id)
    w.u64(step)
    w.f32_seq(mean)
    w.string(model_id)
    return w.bytes()


def reward(sec: int, nanosec: int, frame_id: str, step: int, value: float, distance: float) -> bytes:
    """kuka_cell_msgs/Reward (perception_node's per-step state-similarity reward)."""
    w = Writer()
    w.header(sec, nanosec, frame_id)
    w.u64(step)
    w.f64(value)
    w.f64(distance)
    return w.bytes()


# -- reading -------------------------------------------------------------------------------
# The lockstep clients (rl_agent.ros.graph_env) take the per-step messages raw and read only these
# bytes: rclpy's conversion to message objects costs ~0.25 ms for a CellState (nested Poses),
# about a quarter of the graph's whole per-step overhead (bench/agent_speed.py).

class NotCdr(ValueError):
    """The bytes do not start with the little-endian CDR encapsulation header."""


class Reader:
    """Reads CDR fields in order from serialized bytes (the inverse of :class:`Writer`)."""

    __slots__ = ("buf", "pos")

    def __init__(self, data: bytes):
        if len(data) < 4 or data[:2] != b"\x00\x01":
            raise NotCdr("not little-endian CDR (encapsulation header "
                             f"{bytes(data[:4]).hex() or 'missing'})")
        self.buf, self.pos = memoryview(data), 4

    def align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def _unpack(self, fmt: struct.Struct, size: int):
        self.align(size)
        v = fmt.unpack_from(self.buf, self.pos)
        self.pos += fmt.size
        return v

    def u8(self) -> int:
        v = self.buf[self.pos]
        self.pos += 1
        return v

    def u32(self) -> int:
        return self._unpack(_U32, 4)[0]

    def i32(self) -> int:
        return self._unpack(_I32, 4)[0]

    def u64(self) -> int:
        return self._unpack(_U64, 8)[0]

    def f64(self) -> float:
        return self._unpack(_F64, 8)[0]

    def string(self) -> str:
        n = self.u32()
        if n == 0:  # some writers send an empty string as length 0
            return ""
        s = bytes(self.buf[self.pos:self.pos + n - 1]).decode()
        self.pos += n
        return s

    def header(self) -> tuple[int, int, str]:
        sec, nanosec = self._unpack(_TIME, 4)
        return sec, nanosec, self.string()

    def f64s(self, n: int) -> np.ndarray:
        if n == 0:
            return np.zeros(0)
        self.align(8)
        a = np.frombuffer(self.buf, dtype="<f8", count=n, offset=self.pos).astype(np.float64)
        self.pos += 8 * n
        return a

    def f32_seq(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.zeros(0, dtype=np.float32)
        self.align(4)
        a = np.frombuffer(self.buf, dtype="<f4", count=n, offset=self.pos).astype(np.float32)
        self.pos += 4 * n
        return a



class _Fields:
    """Attributes of a decoded message (same names as the ROS message's fields)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)

    def __repr__(self):
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in self.__dict__.items())})"


def _checked(read):
    """A reader that raises ValueError (naming the message) for bytes that end too early."""

    @functools.wraps(read)
    def checked(data):
        try:
            return read(data)
        except NotCdr:
            raise
        except (struct.error, IndexError, ValueError) as exc:  # (UnicodeDecodeError is a ValueError)
            raise ValueError(f"{read.__name__}: malformed or truncated message ({len(data)} bytes): {exc}") from None

    return checked


def _header(r: Reader) -> _Fields:
    sec, nanosec, frame_id = r.header()
    return _Fields(stamp=_Fields(sec=sec, nanosec=nanosec), frame_id=frame_id)


def _xyz(a) -> _Fields:
    return _Fields(x=float(a[0]), y=float(a[1]), z=float(a[2]))


@_checked
def read_cell_state(data: bytes) -> _Fields:
    """kuka_cell_msgs/CellState from its serialized bytes; ``block_poses`` is an (n, 7) array of
    position xyz + orientation xyzw, ``joint_positions`` an array; other fields as on the message."""
    r = Reader(data)
    m = _Fields(header=_header(r), step=r.u64(), episode_id=r.u64(), seed=r.u64(), world=r.string(),
                task=r.string(), layout=r.string(), tower_height=r.u32())
    pose = r.f64s(7)
    m.gripper_pose = _Fields(position=_xyz(pose[:3]), orientation=_Fields(x=float(pose[3]), y=float(pose[4]),
                                                                           z=float(pose[5]), w=float(pose[6])))
    m.gripper_yaw = r.f64()
    m.goal = _xyz(r.f64s(3))
    n = r.u32()
    m.block_poses = r.f64s(7 * n).reshape(n, 7)
    m.goal_block, m.grasped = r.i32(), bool(r.u8())
    m.joint_positions = r.f64s(r.u32())
    m.status, m.status_reason = r.u8(), r.string()
    m.reward, m.block_displacement, m.rejected_commands = r.f64(), r.f64(), r.u32()
    return m


@_checked
def read_features(data: bytes) -> _Fields:
    """kuka_cell_msgs/Features (``data`` as a float32 array)."""
    r = Reader(data)
    return _Fields(header=_header(r), step=r.u64(), episode_id=r.u64(), space=r.string(), data=r.f32_seq())


@_checked
def read_latent_state(data: bytes) -> _Fields:
    """kuka_cell_msgs/LatentState (``mean`` as a float32 array)."""
    r = Reader(data)
    return _Fields(header=_header(r), step=r.u64(), mean=r.f32_seq(), model_id=r.string())


@_checked
def read_reward(data: bytes) -> _Fields:
    """kuka_cell_msgs/Reward."""
    r = Reader(data)
    return _Fields(header=_header(r), step=r.u64(), reward=r.f64(), distance=r.f64())


@_checked
def read_image(data: bytes) -> _Fields:
    """sensor_msgs/Image (``data`` a memoryview of the pixel bytes, no copy)."""
    r = Reader(data)
    m = _Fields(header=_header(r), height=r.u32(), width=r.u32(), encoding=r.string(), is_bigendian=r.u8(),
                step=r.u32())
    n = r.u32()
    if r.pos + n > len(r.buf):
        raise ValueError(f"image data says {n} bytes, {len(r.buf) - r.pos} follow")
    m.data = r.buf[r.pos:r.pos + n]
    return m


@_checked
def read_stamp(data: bytes) -> tuple[int, int]:
    """(stamp sec, stamp nanosec) of any message that starts with a Header (an Image too): the 8 bytes
    after the encapsulation, the inverse of :func:`with_stamp`."""
    return _TIME.unpack_from(Reader(data).buf, 4)


@_checked
def read_stamp_step(data: bytes) -> tuple[int, int, int]:
    """(stamp sec, stamp nanosec, step) of a message that starts with a Header and a uint64 step
    (CellState, Features, LatentState, Reward): all a pairing by stamp needs."""
    r = Reader(data)
    sec, nanosec, _ = r.header()
    return sec, nanosec, r.u64()
