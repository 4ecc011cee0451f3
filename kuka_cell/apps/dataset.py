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
from pathlib import Path

import numpy as np

from kuka_cell.apps.bag.common import BagError, fail, typestore
from kuka_cell.base import convert
from kuka_cell.base.contract import CELL_STATE, GRIPPER_SHIFT, JOINT_SHIFT
from kuka_cell.base.contract import KUKA_CAMERAS as KUKA_CAMS
from kuka_cell.base.contract import REACHER_CAMERAS as REACHER_CAMS
from kuka_cell.base.images import stack_channels


def _image(msg) -> np.ndarray:
    try:
        return convert.image_array(msg)
    except ValueError as exc:
        raise BagError(f"malformed image in bag: {exc}") from None


def triples_from_bag(bag: str) -> dict:
    from rosbags.highlevel import AnyReader

    path = Path(bag)
    if not (path / "metadata.yaml").exists():
        raise BagError(f"{path} is not a complete bag (no metadata.yaml); 'kuka-cell bag-repair {path}' first")
    from rosbags.highlevel import AnyReaderError

    reader = AnyReader([path], default_typestore=typestore())
    try:
        reader.open()
    except (AnyReaderError, UnicodeDecodeError, ValueError, KeyError) as exc:
        raise BagError(f"{path} is not a readable rosbag2 bag ({type(exc).__name__}: {str(exc)[:200]})") from None
    try:
        names = {c.topic for c in reader.connections}
        cams = KUKA_CAMS if any(t.endswith("camera_xz/image_raw") for t in names) else REACHER_CAMS
        wanted = [c for c in reader.connections if c.topic.endswith((CELL_STATE, GRIPPER_SHIFT, JOINT_SHIFT))
                  or any(c.topic.endswith(f"{cam}/image_raw") and "goal/" not in c.topic for cam in cams)]
        if not any(c.topic.endswith(CELL_STATE) for c in wanted):
            raise BagError(f"{path} has no cell_state topic; record it with the cameras and the commands")
        images: dict[str, dict[tuple, np.ndarray]] = {cam: {} for cam in cams}
        stamp_of: dict[tuple, tuple] = {}  # (episode, step) -> stamp
        commands = []  # (episode, step, action)
        current, unplaced = None, 0
        for conn, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            if conn.topic.endswith(CELL_STATE):
                current = (msg.episode_id, msg.step)
                stamp_of[current] = stamp
            elif conn.topic.endswith((GRIPPER_SHIFT, JOINT_SHIFT)):
                if current is None:  # a command before any observation was recorded
                    unplaced += 1
                    continue
                step = msg.step or current[1]
                action = ([msg.dx, msg.dy, msg.dz, msg.dyaw] if conn.topic.endswith(GRIPPER_SHIFT)
                          else list(msg.shifts))
                commands.append((current[0], step, np.asarray(action, np.float32)))
            else:
                cam = next(c for c in cams if conn.topic.endswith(f"{c}/image_raw"))
                images[cam][stamp] = _image(msg)
    finally:
        reader.close()
    obs, acts, nxt, eps, steps, skipped = [], [], [], [], [], unplaced
    for ep, step, action in commands:
        s0, s1 = stamp_of.get((ep, step)), stamp_of.get((ep, step + 1))
        if s0 is None or s1 is None or any(s not in images[c] for c in cams for s in (s0, s1)):
            skipped += 1
            continue
        obs.append(stack_channels([images[c][s0] for c in cams]))
        nxt.append(stack_channels([images[c][s1] for c in cams]))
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
