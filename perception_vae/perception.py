"""The perception core without ROS: pair camera images by stamp, encode, and compute the reward.

- :class:`Pairing` keeps images by exact stamp until every camera of that stamp is there
  (``message_filters`` is not on this platform): bounded to ``capacity`` stamps, the oldest
  incomplete stamp is evicted (and counted) first; a stamp not newer than the last one
  completed is refused as stale, so a latent is never published from an old pairing.
- :class:`Encoder` holds a checkpoint (``perception_vae.model``), checks that images fit it,
  and returns the encoder mean; ``reward(z, z_goal)`` is -||z - z_goal||^2 and the distance.

Encoder engines: ``onnxruntime`` runs the encoder mean exported from the checkpoint with
``torch.onnx`` (the TorchScript exporter of the pinned torch) in an onnxruntime session with
one thread; ``torch`` runs the module itself. On this 2-vCPU machine onnxruntime encodes a
Kuka observation 2-2.5x faster than torch eager (0.49 against 1.11 ms hot, bench/
perception_speed.py has both), with latents within 3e-7 of torch's. ``auto`` (the default)
takes onnxruntime on CPU when it imports, else torch (and torch on a GPU). The export takes
about a second; it is kept per checkpoint digest and torch version in the cache folder
(``KUKA_CELL_CACHE``, default ~/.cache/kuka_cell), written atomically, the newest 16 only.
"""
from __future__ import annotations

import os
import warnings
from collections import Counter, OrderedDict

import numpy as np

from kuka_cell.images import stack_channels

ENGINES = ("auto", "torch", "onnxruntime")
ONNX_CACHE_KEEP = 16  # exported encoders kept in the cache folder (the newest)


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
        return stack_channels([entry[c] for c in self.cameras])


def reward(z: np.ndarray, z_goal: np.ndarray) -> tuple[float, float]:
    """(-||z - z_goal||^2, ||z - z_goal||) of eq. 4.2."""
    d = float(np.linalg.norm(np.asarray(z, np.float64) - np.asarray(z_goal, np.float64)))
    return -d * d, d


def _have_onnxruntime() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def _onnx_bytes(model, model_id: str) -> bytes:
    """The encoder mean of ``model`` as an ONNX graph (uint8 (N, H, W, C) -> float32 (N, latent)), from the cache
    when this checkpoint was exported before by this torch version."""
    import torch

    from kuka_sim.lowpoly import cache_root

    c = model.config
    path = cache_root() / "onnx" / f"encoder-{model_id}-{c.image_size}x{c.in_channels}-torch{torch.__version__}.onnx"
    if path.exists():
        return path.read_bytes()

    class EncoderMean(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, obs):
            return self.m.encode_mean(obs)

    import io

    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's notice that a newer one exists
        torch.onnx.export(EncoderMean(model).eval(), (torch.zeros((1, c.image_size, c.image_size, c.in_channels),
                                                                  dtype=torch.uint8),),
                          buf, dynamo=False, input_names=["obs"], output_names=["z"], opset_version=17,
                          dynamic_axes={"obs": {0: "n"}, "z": {0: "n"}})
    data = buf.getvalue()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)  # atomic: parallel workers never read half a file
        kept = sorted(path.parent.glob("encoder-*.onnx"), key=lambda f: f.stat().st_mtime, reverse=True)
        for old in kept[ONNX_CACHE_KEEP:]:  # bounded: the newest exports only
            old.unlink(missing_ok=True)
    except OSError:
        pass  # no writable cache (or another process pruned first): export again next time
    return data


class Encoder:
    def __init__(self, checkpoint, in_channels: int | None = None, device: str = "cpu", engine: str = "auto",
                 threads: int = 1):
        import torch

        from .model import digest, load_checkpoint

        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        if engine == "onnxruntime" and device != "cpu":
            raise ValueError(f"the onnxruntime engine runs on the cpu here, not on {device!r}; use engine torch")
        from kuka_cell.devices import device_problem

        if problem := device_problem(device):
            raise ValueError(problem)
        self.model, _, _ = load_checkpoint(checkpoint, in_channels=in_channels, device=device)
        self.model.eval()
        self.config = self.model.config
        self.model_id = digest(checkpoint)
        self.device = device
        self._torch = torch
        if engine == "auto":
            engine = "onnxruntime" if device == "cpu" and _have_onnxruntime() else "torch"
        self.engine = engine
        self._session = None
        if engine == "onnxruntime":
            import onnxruntime as ort

            options = ort.SessionOptions()
            options.intra_op_num_threads = options.inter_op_num_threads = max(1, int(threads))
            options.log_severity_level = 3
            # more than one thread: the pool's workers sleep between encodes instead of spinning (onnxruntime's
            # default), since in lockstep the sim_node needs the core right after each encode
            options.add_session_config_entry("session.intra_op.allow_spinning", "0")
            options.add_session_config_entry("session.inter_op.allow_spinning", "0")
            self._session = ort.InferenceSession(_onnx_bytes(self.model, self.model_id), options,
                                                 providers=["CPUExecutionProvider"])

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
        if self._session is not None:
            if not len(obs):
                return np.zeros((0, self.config.latent_dim), dtype=np.float32)
            return self._session.run(None, {"obs": np.ascontiguousarray(obs, dtype=np.uint8)})[0].astype(np.float32)
        torch = self._torch
        with torch.inference_mode():
            mu = self.model.encode_mean(torch.from_numpy(np.ascontiguousarray(obs)).to(self.device))
        return mu.cpu().numpy().astype(np.float32)
