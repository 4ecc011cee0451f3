"""The filled part of an off-policy run's replay buffer (``sac``/``ddpg``), saved beside its checkpoints so
that ``train-agent --resume`` continues with the transitions it had, as an uninterrupted run would.

SB3's own ``save_replay_buffer`` pickles the whole buffer object, all ``buffer_size`` rows (1,000,000 by
default) whether filled or not: about 1.1 GB for a 138-feature run at any point of its training. Here only
the rows written so far go into one npz (``observations``, ``next_observations``, ``actions``, ``rewards``,
``dones``, ``timeouts``, plus ``pos`` and ``full``), written to a temporary name and renamed, so an
interrupted save never leaves half a file. A checkpoint's buffer is
``checkpoints/ckpt_replay_buffer_<steps>_steps.npz`` (only the newest is kept: each holds every row of
the one before); the final one is ``replay_buffer.npz`` beside ``model.zip``.

Not for HER (``HerReplayBuffer`` keeps per-episode bookkeeping beside the rows): such a run still
resumes with an empty buffer, and says so.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rl_agent.checkpoints import saved_beside

FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
FINAL = "replay_buffer.npz"


class ReplayError(ValueError):
    """A saved buffer that does not fit the model's (another size, shape or observation space)."""


def saveable(model) -> bool:
    """True for an off-policy model whose buffer is a plain (array) ReplayBuffer."""
    from stable_baselines3.common.buffers import ReplayBuffer

    return type(getattr(model, "replay_buffer", None)) is ReplayBuffer


def save(model, path: Path) -> Path:
    """Write the filled rows of ``model.replay_buffer`` to ``path`` (npz); returns ``path``."""
    buf = model.replay_buffer
    n = buf.buffer_size if buf.full else buf.pos
    arrays = {name: getattr(buf, name)[:n] for name in FIELDS if getattr(buf, name, None) is not None}
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, pos=np.int64(buf.pos), full=np.bool_(buf.full), buffer_size=np.int64(buf.buffer_size), **arrays)
    os.replace(tmp, path)
    return path


def load(model, path: Path) -> int:
    """Fill ``model.replay_buffer`` from ``path``; returns the number of transitions restored."""
    buf = model.replay_buffer
    with np.load(path) as z:
        size = int(z["buffer_size"])
        if size != buf.buffer_size:
            raise ReplayError(f"{path} holds a buffer of {size} transitions; this run's has {buf.buffer_size}")
        for name in FIELDS:
            mine = getattr(buf, name, None)
            if (mine is None) != (name not in z.files):
                raise ReplayError(f"{path}: {name} is {'missing' if mine is not None else 'not expected'}")
            if mine is None:
                continue
            rows = z[name]
            if rows.shape[1:] != mine.shape[1:]:
                raise ReplayError(f"{path}: {name} rows have shape {rows.shape[1:]}, this run's {mine.shape[1:]}")
            mine[: len(rows)] = rows
        buf.pos, buf.full = int(z["pos"]), bool(z["full"])
    return buf.buffer_size if buf.full else buf.pos


def beside(model_zip: Path) -> Path | None:
    """The buffer saved with ``model_zip`` (a checkpoint or the final model), or None."""

    path = saved_beside(Path(model_zip), "replay_buffer", FINAL)
    return path if path.exists() else None


def checkpoint_callback(save_freq: int, folder: Path):
    """An SB3 callback that saves the buffer every ``save_freq`` calls (as CheckpointCallback saves the model,
    same step count in the name) and removes the older buffer once the new one is written."""
    from stable_baselines3.common.callbacks import BaseCallback

    class SaveReplay(BaseCallback):
        def _on_step(self) -> bool:
            if self.n_calls % save_freq == 0 and saveable(self.model):
                folder.mkdir(parents=True, exist_ok=True)
                new = save(self.model, folder / f"ckpt_replay_buffer_{self.num_timesteps}_steps.npz")
                for old in folder.glob("ckpt_replay_buffer_*_steps.npz"):
                    if old != new:
                        old.unlink(missing_ok=True)
            return True

    return SaveReplay()
