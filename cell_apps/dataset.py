"""dataset from-bag: turn a recorded run into (o_t, a_t, o_{t+1}) triples for VAE training.

Pairs the camera images of each step by their shared header stamp (x-z and y-z stacked by
colour channel: 128x128x6 for Kuka, 128x128x3 for Reacher), finds the command that
answered each observation (``gripper_shift``/``joint_shift``, matched by its step index
to the ``cell_state`` of the same episode; step 0 means the latest), and the observation
that followed it. Writes a compressed .npz with ``obs``, ``actions``, ``next_obs`` (uint8
and float32), ``episode`` and ``step``. Steps whose images were not recorded are skipped
and counted.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError

from cell_apps.bag.common import BagError, fail, typestore
from cell_base import convert
from cell_base.images import stack_channels
from cell_base.ros import contract


def _image(msg) -> np.ndarray:
    try:
        return convert.image_array(msg)
    except ValueError as exc:
        raise BagError(f"malformed image in bag: {exc}") from None


def open_bag(path: Path) -> AnyReader:
    """A complete, readable bag; BagError saying what to do otherwise."""
    if not (path / "metadata.yaml").exists():
        raise BagError(f"{path} is not a complete bag (no metadata.yaml); 'kuka-cell bag-repair {path}' first")
    reader = AnyReader([path], default_typestore=typestore())
    try:
        reader.open()
    except (AnyReaderError, UnicodeDecodeError, ValueError, KeyError) as exc:
        raise BagError(f"{path} is not a readable rosbag2 bag ({type(exc).__name__}: {str(exc)[:200]})") from None
    return reader


def _is_camera(topic: str, cam: str) -> bool:
    """A topic of this camera's live images (a namespaced name ends with the contract's; goal images are not)."""
    return topic.endswith(contract.camera_topic(cam)) and not topic.endswith(contract.goal_image_topic(cam))


@dataclass
class BagSteps:
    """What a bag holds per step: each camera's images by stamp, each (episode, step)'s stamp, the commands."""

    cams: tuple[str, ...]
    images: dict = field(default_factory=dict)
    stamp_of: dict = field(default_factory=dict)
    commands: list = field(default_factory=list)
    unplaced: int = 0
    current: tuple | None = None

    def take(self, topic: str, msg) -> None:
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if topic.endswith(contract.CELL_STATE):
            self.current = (msg.episode_id, msg.step)
            self.stamp_of[self.current] = stamp
        elif topic.endswith((contract.GRIPPER_SHIFT, contract.JOINT_SHIFT)):
            if self.current is None:  # a command before any observation was recorded
                self.unplaced += 1
                return
            action = [msg.dx, msg.dy, msg.dz, msg.dyaw] if topic.endswith(contract.GRIPPER_SHIFT) else list(msg.shifts)
            self.commands.append((self.current[0], msg.step or self.current[1], np.asarray(action, np.float32)))
        else:
            cam = next(c for c in self.cams if _is_camera(topic, c))
            self.images.setdefault(cam, {})[stamp] = _image(msg)


def read_steps(path: Path) -> BagSteps:
    reader = open_bag(path)
    try:
        names = {c.topic for c in reader.connections}
        cams = contract.KUKA_CAMERAS if any(_is_camera(t, "camera_xz") for t in names) else contract.REACHER_CAMERAS
        wanted = [c for c in reader.connections
                  if c.topic.endswith((contract.CELL_STATE, contract.GRIPPER_SHIFT, contract.JOINT_SHIFT))
                  or any(_is_camera(c.topic, cam) for cam in cams)]
        if not any(c.topic.endswith(contract.CELL_STATE) for c in wanted):
            raise BagError(f"{path} has no cell_state topic; record it with the cameras and the commands")
        steps = BagSteps(cams, images={cam: {} for cam in cams})
        for conn, _, raw in reader.messages(connections=wanted):
            steps.take(conn.topic, reader.deserialize(raw, conn.msgtype))
    finally:
        reader.close()
    return steps


def triples_from_bag(bag: str) -> dict:
    """(o_t, a_t, o_t+1) triples of a recorded bag: each command with the images of its step and the next."""
    path = Path(bag)
    b = read_steps(path)
    obs, acts, nxt, eps, steps, skipped = [], [], [], [], [], b.unplaced
    for ep, step, action in b.commands:
        s0, s1 = b.stamp_of.get((ep, step)), b.stamp_of.get((ep, step + 1))
        if s0 is None or s1 is None or any(s not in b.images[c] for c in b.cams for s in (s0, s1)):
            skipped += 1
            continue
        obs.append(stack_channels([b.images[c][s0] for c in b.cams]))
        nxt.append(stack_channels([b.images[c][s1] for c in b.cams]))
        acts.append(action)
        eps.append(ep)
        steps.append(step)
    if not obs:
        raise BagError(f"{path}: no (o_t, a_t, o_t+1) triple could be formed ({skipped} commands without images)")
    return {"obs": np.stack(obs), "actions": np.stack(acts), "next_obs": np.stack(nxt),
            "episode": np.asarray(eps, np.int64), "step": np.asarray(steps, np.int64), "skipped": skipped}


def main(args=None, prog="kuka-cell dataset") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    fb = sub.add_parser("from-bag", help="(o_t, a_t, o_t+1) triples from a recorded bag")
    fb.add_argument("bag")
    fb.add_argument("output", help="the .npz file to write (must not exist)")
    opts = p.parse_args(args)
    out = Path(opts.output)
    try:
        if out.exists():
            raise BagError(f"{out} exists already; not overwriting")
        if not out.parent.is_dir():
            raise BagError(f"cannot write {out}: folder {out.parent} does not exist")
        data = triples_from_bag(opts.bag)
        skipped = data.pop("skipped")
        tmp = out.with_name(out.name + ".partial.npz")
        try:
            np.savez_compressed(tmp, **data)
            tmp.rename(out)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise BagError(f"cannot write {out}: {exc.strerror or exc}") from None
    except BagError as exc:
        return fail(prog, exc)
    print(f"dataset: {len(data['obs'])} triples {data['obs'].shape[1:]} with actions {data['actions'].shape[1:]} "
          f"-> {out} ({skipped} commands skipped: their images were not in the bag)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
