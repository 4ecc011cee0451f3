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
(``KUKA_CELL_CACHE``, default ~/.cache/kuka_cell), written atomically, the newest 16
checkpoints' graphs only.

Split first layer (onnxruntime, more than one camera): the first convolution is linear in
the input channels, so it is the sum of one convolution per camera (that camera's three
input channels of the weights, with the 1/255 scaling folded in) plus the bias. The export
is then one graph per camera (:meth:`Encoder.part`: uint8 image -> its share of the first
convolution) and one for the rest (:meth:`Encoder.combine`: the shares -> the encoder
mean). ``perception_node`` runs a camera's part as soon as its image arrives, while
``sim_node`` still renders the other camera, so only the last camera's part is on the
lockstep path, and no stacked observation is built. ``encode`` and ``encode_batch`` take the
same parts in camera order, so a latent is bitwise the same from the node and in-process.
"""
from __future__ import annotations

import io
import os
import warnings
from collections import Counter, OrderedDict

import numpy as np

from cell_base.devices import device_problem
from cell_base.images import stack_channels
from cell_base.paths import cache_root
from cell_base.timeline import NEW_TIMELINE_S, jumped_back

ENGINES = ("auto", "torch", "onnxruntime")
ONNX_CACHE_KEEP = 16  # checkpoints whose exported encoder graphs are kept in the cache folder (the newest)
CAMERA_CHANNELS = 3  # RGB: the channels of one camera in a stacked observation


class Pairing:
    """``join`` makes the complete stamp's result from its items in camera order: by default the stacked
    observation of images; ``list`` for items that are not images (perception_node pairs :meth:`Encoder.part`
    results)."""

    def __init__(self, cameras: tuple[str, ...], capacity: int = 8, join=stack_channels,
                 new_timeline_s: float = NEW_TIMELINE_S):
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.cameras, self.capacity, self.join = tuple(cameras), capacity, join
        self.new_timeline_s = new_timeline_s
        self.pending: OrderedDict[tuple[int, int], dict] = OrderedDict()
        self.last: tuple[int, int] | None = None
        self.dropped = Counter()
        self.timelines = 1
        """How many timelines the stamps have had: a stamp more than ``new_timeline_s`` older than the last one
        completed starts a new one (a restarted simulator's clock starts at 0; a bag played from the start; the
        pair after one stamped far in the future), and the pairing starts afresh instead of refusing it as stale."""

    def restart(self) -> None:
        """A new timeline (the stamps jumped back, or the caller knows it from elsewhere): forget what is pending
        and the last completed stamp."""
        self.pending.clear()
        self.last = None
        self.timelines += 1

    def add(self, camera: str, stamp: tuple[int, int], image):
        """The stacked observation (H, W, 3 * cameras) (or ``join`` of the items) when ``stamp`` is complete, else
        None."""
        if camera not in self.cameras:
            raise KeyError(camera)
        if self.last is not None and stamp <= self.last:
            if jumped_back(self.last, stamp, self.new_timeline_s):
                self.restart()
            else:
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
        return self.join([entry[c] for c in self.cameras])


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


def onnx_graph_names(config) -> tuple[str, ...]:
    """The ONNX graphs of a checkpoint's encoder where the first layer is split (more than one RGB camera):
    ``part0`` .. (one camera's image -> its share), ``parts`` (a stacked observation -> every camera's share, the
    same convolutions) and ``rest`` (the shares -> the mean); else the one graph ``full``."""
    cams = config.in_channels // CAMERA_CHANNELS
    if cams > 1 and config.in_channels % CAMERA_CHANNELS == 0:
        return tuple(f"part{i}" for i in range(cams)) + ("parts", "rest")
    return ("full",)


def _graph_modules(model) -> dict:
    """The torch modules that are exported, by graph name (see :func:`onnx_graph_names`): (module, its example
    inputs, its number of outputs)."""
    import torch
    from torch.nn import functional as F

    c = model.config
    if onnx_graph_names(c) == ("full",):
        class Full(torch.nn.Module):
            def __init__(self, m):
                super().__init__()
                self.m = m

            def forward(self, obs):
                return self.m.encode_mean(obs)

        return {"full": (Full(model), (torch.zeros((1, c.image_size, c.image_size, c.in_channels), dtype=torch.uint8),),
                         1)}
    first = model.encoder[0]

    class Part(torch.nn.Module):
        """One camera's share of the first convolution: its input channels of the weights, the 1/255 of
        ``StateVAE.to_input`` folded in, no bias."""

        def __init__(self, i):
            super().__init__()
            k = slice(CAMERA_CHANNELS * i, CAMERA_CHANNELS * (i + 1))
            self.register_buffer("w", first.weight.detach()[:, k] / 255.0)
            self.stride, self.padding = first.stride, first.padding

        def forward(self, img):
            return self.share(img.permute(0, 3, 1, 2).float())

        def share(self, x):
            return F.conv2d(x, self.w, None, self.stride, self.padding)

    class Parts(torch.nn.Module):
        """Every camera's share from a stacked observation: the channels of the whole observation in the first
        layer's order, then each camera's convolution on its channels, as ``Part`` computes it from the image."""

        def __init__(self, parts):
            super().__init__()
            self.parts = torch.nn.ModuleList(parts)

        def forward(self, obs):
            x = obs.permute(0, 3, 1, 2).float()
            k = CAMERA_CHANNELS
            return tuple(p.share(x[:, k * i:k * (i + 1)]) for i, p in enumerate(self.parts))

    class Rest(torch.nn.Module):
        """The shares summed, the bias, then the encoder after its first convolution and the mean head."""

        def __init__(self, m):
            super().__init__()
            self.register_buffer("b", first.bias.detach().view(1, -1, 1, 1))
            self.tail, self.mu = m.encoder[1:], m.mu

        def forward(self, *parts):
            x = parts[0]
            for p in parts[1:]:
                x = x + p
            return self.mu(self.tail(x + self.b).flatten(1))

    img = torch.zeros((1, c.image_size, c.image_size, CAMERA_CHANNELS), dtype=torch.uint8)
    share = torch.zeros((1, first.out_channels, c.image_size // 2, c.image_size // 2))
    parts = [Part(i) for i in range(c.in_channels // CAMERA_CHANNELS)]
    graphs = {f"part{i}": (part, (img,), 1) for i, part in enumerate(parts)}
    graphs["parts"] = (Parts(parts), (torch.zeros((1, c.image_size, c.image_size, c.in_channels), dtype=torch.uint8),),
                       len(parts))
    graphs["rest"] = (Rest(model), (share,) * len(parts), 1)
    return graphs


def _onnx_graphs(model, model_id: str, use_cache: bool = True) -> dict[str, bytes]:
    """The encoder mean of ``model`` as ONNX graphs by name (:func:`onnx_graph_names`), from the cache when this
    checkpoint was exported before by this torch version (``use_cache=False``: export again and replace it)."""

    import torch


    c = model.config
    folder = cache_root() / "onnx"
    paths = {n: folder / f"encoder-{model_id}-{c.image_size}x{c.in_channels}-{n}-torch{torch.__version__}.onnx"
             for n in onnx_graph_names(c)}
    if use_cache and all(p.exists() for p in paths.values()):
        try:
            return {n: p.read_bytes() for n, p in paths.items()}
        except OSError:
            pass  # pruned by another process meanwhile: export again
    graphs = {}
    for name, (module, example, n_out) in _graph_modules(model).items():
        inputs, outputs = [f"x{i}" for i in range(len(example))], [f"y{i}" for i in range(n_out)]
        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the TorchScript exporter's notice that a newer one exists
            torch.onnx.export(module.eval(), example, buf, dynamo=False, input_names=inputs, output_names=outputs,
                              opset_version=17, dynamic_axes={x: {0: "n"} for x in inputs + outputs})
        graphs[name] = buf.getvalue()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for name, path in paths.items():
            tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            tmp.write_bytes(graphs[name])
            os.replace(tmp, path)  # atomic: parallel workers never read half a file
        kept = sorted(folder.glob("encoder-*.onnx"), key=lambda f: f.stat().st_mtime, reverse=True)
        for old in kept[ONNX_CACHE_KEEP * len(paths):]:  # bounded: the newest exports only
            old.unlink(missing_ok=True)
    except OSError:
        pass  # no writable cache (or another process pruned first): export again next time
    return graphs


def resolve_engine(engine: str, device: str = "cpu") -> str:
    """The engine an :class:`Encoder` of ``engine`` runs on ``device``: ``auto`` is onnxruntime on the CPU when
    it imports, else torch."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine == "auto":
        return "onnxruntime" if device == "cpu" and _have_onnxruntime() else "torch"
    return engine


class Encoder:
    def __init__(self, checkpoint, in_channels: int | None = None, device: str = "cpu", engine: str = "auto",
                 threads: int = 1):
        import torch

        from perception_vae.model import digest, load_checkpoint
        engine = resolve_engine(engine, device)
        if engine == "onnxruntime" and device != "cpu":
            raise ValueError(f"the onnxruntime engine runs on the cpu here, not on {device!r}; use engine torch")

        if problem := device_problem(device):
            raise ValueError(problem)
        self.model, _, _ = load_checkpoint(checkpoint, in_channels=in_channels, device=device)
        self.model.eval()
        self.config = self.model.config
        self.model_id = digest(checkpoint)
        self.device = device
        self._torch = torch
        self.engine = engine
        self._sessions: dict = {}
        if engine == "onnxruntime":
            import onnxruntime as ort

            options = ort.SessionOptions()
            options.intra_op_num_threads = options.inter_op_num_threads = max(1, int(threads))
            options.log_severity_level = 3
            # more than one thread: the pool's workers sleep between encodes instead of spinning (onnxruntime's
            # default), since in lockstep the sim_node needs the core right after each encode
            options.add_session_config_entry("session.intra_op.allow_spinning", "0")
            options.add_session_config_entry("session.inter_op.allow_spinning", "0")
            def sessions(graphs: dict) -> dict:
                return {n: ort.InferenceSession(g, options, providers=["CPUExecutionProvider"])
                        for n, g in graphs.items()}

            try:
                self._sessions = sessions(_onnx_graphs(self.model, self.model_id))
            except Exception as exc:  # noqa: BLE001 (onnxruntime raises its own kinds for a damaged graph)
                # a damaged cached export (a truncated or foreign file) must not stop the encoder: export it
                # again from the checkpoint and replace the cache; a second failure is reported as it is
                warnings.warn(f"the cached ONNX export of {self.model_id} did not load ({type(exc).__name__}: "
                              f"{str(exc)[:200]}); exporting it again", RuntimeWarning, stacklevel=2)
                self._sessions = sessions(_onnx_graphs(self.model, self.model_id, use_cache=False))
        self.split = "rest" in self._sessions  # the first layer runs per camera (see the module docstring)

    def check(self, obs: np.ndarray) -> str | None:
        c = self.config
        want = (c.image_size, c.image_size, c.in_channels)
        if obs.dtype != np.uint8 or obs.shape != want:
            return f"observation {obs.dtype} {obs.shape} does not fit the model ({want} uint8)"
        return None

    @property
    def cameras(self) -> int:
        """RGB cameras of the stacked observation (the encoder's parts)."""
        return max(1, self.config.in_channels // CAMERA_CHANNELS)

    def check_image(self, image: np.ndarray) -> str | None:
        """Why one camera's image cannot be a part of an observation of this model, or None."""
        c = self.config
        want = (c.image_size, c.image_size, c.in_channels // self.cameras)
        if image.dtype != np.uint8 or image.shape != want:
            return f"image {image.dtype} {image.shape} does not fit the model ({want} uint8 per camera)"
        return None

    def part(self, index: int, image: np.ndarray):
        """Camera ``index``'s part of an observation, from its uint8 image (H, W, 3): its share of the first
        convolution where the first layer is split, else the image itself. :meth:`combine` takes the parts of one
        observation in camera order."""
        why = self.check_image(image)
        if why:
            raise ValueError(why)
        if not 0 <= index < self.cameras:
            raise IndexError(f"camera index {index} of a model of {self.cameras} cameras")
        if not self.split:
            return image
        return self._sessions[f"part{index}"].run(None, {"x0": np.ascontiguousarray(image)[None]})[0]

    def combine(self, parts) -> np.ndarray:
        """The encoder mean (latent_dim,) float32 of one observation from its cameras' :meth:`part` results."""
        if len(parts) != self.cameras:
            raise ValueError(f"{len(parts)} parts for a model of {self.cameras} cameras")
        if not self.split:
            return self.encode(stack_channels(parts))
        return self._rest(parts)[0]

    def _rest(self, parts) -> np.ndarray:
        feeds = {f"x{i}": p for i, p in enumerate(parts)}
        return self._sessions["rest"].run(None, feeds)[0].astype(np.float32, copy=False)

    def encode(self, obs: np.ndarray) -> np.ndarray:
        """The encoder mean (latent_dim,) float32 of one uint8 observation (H, W, C)."""
        why = self.check(obs)
        if why:
            raise ValueError(why)
        return self.encode_batch(obs[None])[0]

    def encode_batch(self, obs: np.ndarray) -> np.ndarray:
        """Encoder means (N, latent_dim) float32 of N observations (N, H, W, C) uint8, in one forward pass (per
        camera, then the rest, where the first layer is split)."""
        obs = np.asarray(obs)
        if obs.ndim != 4 or (len(obs) and self.check(obs[0])):
            raise ValueError(f"expected (N, {self.config.image_size}, {self.config.image_size}, "
                             f"{self.config.in_channels}) uint8, got {obs.dtype} {obs.shape}")
        if self._sessions:
            if not len(obs):
                return np.zeros((0, self.config.latent_dim), dtype=np.float32)
            feed = {"x0": np.ascontiguousarray(obs, dtype=np.uint8)}
            if self.split:
                return self._rest(self._sessions["parts"].run(None, feed))
            return self._sessions["full"].run(None, feed)[0].astype(np.float32, copy=False)
        torch = self._torch
        with torch.inference_mode():
            mu = self.model.encode_mean(torch.from_numpy(np.ascontiguousarray(obs)).to(self.device))
        return mu.cpu().numpy().astype(np.float32)
