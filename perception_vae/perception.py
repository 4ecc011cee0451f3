"""The perception core without ROS: pair camera images by stamp, encode, and compute the reward.

- :class:`Pairing` keeps images by exact stamp until every camera of that stamp is there
  (``message_filters`` is not on this platform): bounded to ``capacity`` stamps, the oldest
  incomplete stamp is evicted (and counted) first; a stamp not newer than the last one
  completed is refused as stale, so a latent is never published from an old pairing.
- :class:`Encoder` holds a checkpoint (``perception_vae.model``), checks that images fit it,
  and returns the encoder mean; ``reward(z, z_goal)`` is -||z - z_goal||^2 and the distance.
"""
from __future__ import annotations

from collections import Counter, OrderedDict

import numpy as np


class Pairing:
    def __init__(self, cameras: tuple[str, ...], capacity: int = 8):
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.cameras, self.capacity = tuple(cameras), capacity
        self.pending: OrderedDict[tuple[int, int], dict] = OrderedDict()
        self.last: tuple[int, int] | None = None
        self.dropped = Counter()

    def add(self, camera: str, stamp: tuple[int, int], image: np.ndarray):
        """The stacked observation (H, W, 3 * cameras) when ``stamp`` is complete, else None."""
        if camera not in self.cameras:
            raise KeyError(camera)
        if self.last is not None and stamp <= self.last:
            # the last completed stamp again is a re-send (sim_node repeats the current step's images for a
            # subscriber that joins late): not a problem, nothing to do; anything older is stale
            self.dropped["duplicate" if stamp == self.last else "stale"] += 1
            return None
        entry = self.pending.setdefault(stamp, {})
        entry[camera] = image
        if len(entry) < len(self.cameras):
            while len(self.pending) > self.capacity:
                self.pending.popitem(last=False)
                self.dropped["unpaired"] += 1
            return None
        del self.pending[stamp]
        for old in [s for s in self.pending if s < stamp]:  # their partners will never come now
            del self.pending[old]
            self.dropped["unpaired"] += 1
        self.last = stamp
        return np.concatenate([entry[c] for c in self.cameras], axis=2)


def reward(z: np.ndarray, z_goal: np.ndarray) -> tuple[float, float]:
    """(-||z - z_goal||^2, ||z - z_goal||) of eq. 4.2."""
    d = float(np.linalg.norm(np.asarray(z, np.float64) - np.asarray(z_goal, np.float64)))
    return -d * d, d


class Encoder:
    def __init__(self, checkpoint, in_channels: int | None = None, device: str = "cpu"):
        import torch

        from .model import digest, load_checkpoint

        self.model, _, _ = load_checkpoint(checkpoint, in_channels=in_channels, device=device)
        self.config = self.model.config
        self.model_id = digest(checkpoint)
        self.device = device
        self._torch = torch

    def check(self, obs: np.ndarray) -> str | None:
        c = self.config
        want = (c.image_size, c.image_size, c.in_channels)
        if obs.dtype != np.uint8 or obs.shape != want:
            return f"observation {obs.dtype} {obs.shape} does not fit the model ({want} uint8)"
        return None

    def encode(self, obs: np.ndarray) -> np.ndarray:
        """The encoder mean (latent_dim,) float32 of one uint8 observation (H, W, C)."""
        why = self.check(obs)
        if why:
            raise ValueError(why)
        return self.encode_batch(obs[None])[0]

    def encode_batch(self, obs: np.ndarray) -> np.ndarray:
        """Encoder means (N, latent_dim) float32 of N observations (N, H, W, C) uint8, in one forward pass."""
        obs = np.asarray(obs)
        if obs.ndim != 4 or (len(obs) and self.check(obs[0])):
            raise ValueError(f"expected (N, {self.config.image_size}, {self.config.image_size}, "
                             f"{self.config.in_channels}) uint8, got {obs.dtype} {obs.shape}")
        torch = self._torch
        with torch.inference_mode():
            mu = self.model.encode_mean(torch.from_numpy(np.ascontiguousarray(obs)).to(self.device))
        return mu.cpu().numpy().astype(np.float32)
