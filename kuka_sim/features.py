"""Observation spaces of Chapter 3 (section 3.3): ``all``, ``none``, ``sens``, ``sens_no_gr``.

Pure numpy, no simulator: every function takes plain arrays so it can be unit-tested on
hand-placed blocks and reused by a real-arm driver that measures the same quantities.

Layouts (float32):

- ``none``:       X_goal (3, world) + chi_gr (7: gripper position + quaternion xyzw)
- ``all``:        X_goal (3) + chi_gr (7) + chi_o (7 per block: position + quaternion)
- ``sens``:       X_goal in the gripper frame (3) + chi_gr (7) + S_{a,o} (a*o, row-major [meridian, parallel])
- ``sens_no_gr``: X_goal in the gripper frame (3) + S_{a,o} (a*o)
"""
from __future__ import annotations

import numpy as np

SPACES = ("all", "none", "sens", "sens_no_gr")


def yaw_rotation(yaw: float) -> np.ndarray:
    """3x3 rotation about world z by ``yaw`` radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_gripper_frame(points: np.ndarray, grip_pos: np.ndarray, grip_yaw: float) -> np.ndarray:
    """Express world points (N,3) or (3,) in the gripper's yaw frame (origin at the gripper).

    The gripper is always vertical, so its frame differs from the world by a translation
    and a rotation about z only.
    """
    pts = np.asarray(points, dtype=np.float64)
    return (pts - np.asarray(grip_pos, dtype=np.float64)) @ yaw_rotation(grip_yaw)


def sensing_sphere(
    grip_pos: np.ndarray,
    grip_yaw: float,
    block_pos: np.ndarray,
    meridians: int = 16,
    parallels: int = 8,
    r_max: float = 2.0,
) -> np.ndarray:
    """The sensing sphere S_{a,o} of eq. 3.7, as an (a, o) float64 matrix.

    Two deliberate deviations from the thesis's text (section 3.3.2.2), both kept:

    - Polar sectors span ``pi / o``, not the text's ``phi = 2 pi / o``: the polar angle of a
      sphere only runs over [0, pi], so with ``2 pi / o`` half of the o parallels would
      never hold a block (and S_{16,8} would have 64 dead sectors). ``pi / o`` uses all of them.
    - The origin is the grasp point X_grip (the cell's ``grasp_point``), not the gripper's centre of
      mass: the grasp point is what the task and reward measure (X_grip of eq. 3.8), and it
      is where contact happens, so the distances the agent sees are the ones that matter to
      it; the centre of mass sits ~0.1 m above it and inside the gripper.

    The sphere is centred at the gripper and turns with its yaw. Sector (i, j) holds
    azimuth ``[2*pi*i/a, 2*pi*(i+1)/a)`` measured from the gripper's x axis, and polar
    angle ``[pi*j/o, pi*(j+1)/o)`` measured from the world +z axis (j = 0 looks up).
    Each sector holds the distance from the gripper to the nearest block centre in it,
    or ``r_max`` when no block centre lies in it within ``r_max``. A block exactly at the
    gripper's centre counts in sector (0, 0) with distance 0.
    """
    if meridians < 1 or parallels < 1:
        raise ValueError(f"sensing sphere needs meridians, parallels >= 1, got {meridians}x{parallels}")
    if not r_max > 0:
        raise ValueError(f"r_max must be > 0, got {r_max}")
    out = np.full(meridians * parallels, float(r_max))
    blocks = np.asarray(block_pos, dtype=np.float64).reshape(-1, 3)
    if blocks.shape[0] == 0:
        return out.reshape(meridians, parallels)
    rel = to_gripper_frame(blocks, grip_pos, grip_yaw)
    dist = np.linalg.norm(rel, axis=1)
    azimuth = np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2.0 * np.pi)
    cos_polar = np.divide(rel[:, 2], dist, out=np.ones_like(dist), where=dist > 0)
    polar = np.arccos(np.clip(cos_polar, -1.0, 1.0))
    i = np.minimum((azimuth / (2.0 * np.pi) * meridians).astype(np.int64), meridians - 1)
    j = np.minimum((polar / np.pi * parallels).astype(np.int64), parallels - 1)
    np.minimum.at(out, i * parallels + j, np.minimum(dist, r_max))
    return out.reshape(meridians, parallels)


def observation_size(space: str, n_blocks: int, meridians: int = 16, parallels: int = 8) -> int:
    """Length of the feature vector of ``space`` for ``n_blocks`` blocks."""
    if space == "none":
        return 10
    if space == "all":
        return 10 + 7 * n_blocks
    if space == "sens":
        return 10 + meridians * parallels
    if space == "sens_no_gr":
        return 3 + meridians * parallels
    raise ValueError(f"unknown observation space {space!r}; expected one of {SPACES}")


def build_observation(
    space: str,
    goal: np.ndarray,
    grip_pos: np.ndarray,
    grip_quat: np.ndarray,
    grip_yaw: float,
    block_pos: np.ndarray,
    block_quat: np.ndarray,
    sensed: np.ndarray | None = None,
    meridians: int = 16,
    parallels: int = 8,
    r_max: float = 2.0,
) -> np.ndarray:
    """The feature vector of ``space`` (float32), see the module docstring for layouts.

    ``block_pos``/``block_quat`` are every block (for ``all``); ``sensed`` are the block
    centres the sensing sphere sees (default: all blocks), e.g. without the held block.
    """
    goal = np.asarray(goal, dtype=np.float64).reshape(3)
    chi_gr = np.concatenate([np.asarray(grip_pos, np.float64).reshape(3), np.asarray(grip_quat, np.float64).reshape(4)])
    if space == "none":
        parts = [goal, chi_gr]
    elif space == "all":
        blocks = np.concatenate(
            [np.asarray(block_pos, np.float64).reshape(-1, 3), np.asarray(block_quat, np.float64).reshape(-1, 4)], axis=1
        )
        parts = [goal, chi_gr, blocks.reshape(-1)]
    elif space in ("sens", "sens_no_gr"):
        seen = block_pos if sensed is None else sensed
        sphere = sensing_sphere(grip_pos, grip_yaw, seen, meridians, parallels, r_max).reshape(-1)
        goal_local = to_gripper_frame(goal, grip_pos, grip_yaw)
        parts = [goal_local, chi_gr, sphere] if space == "sens" else [goal_local, sphere]
    else:
        raise ValueError(f"unknown observation space {space!r}; expected one of {SPACES}")
    return np.concatenate(parts).astype(np.float32)
