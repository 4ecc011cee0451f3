"""The VAEs of Chapter 4 (pure torch, no rclpy): a convolutional state VAE and the action VAE g: A -> H.

**State VAE.** Input: a stacked observation, uint8 (H, W, C) (Kuka 128x128x6: both cameras
by colour channel; Reacher 128x128x3), scaled to [0, 1] inside ``encode``. ``n_down``
stride-2 convolutions (kernel 4, channels ``channels[0] .. channels[-1]``) bring it to a
(H / 2^n_down)^2 grid, one dense layer each gives the latent mean and log-variance
(``latent_dim``, 256 as in the thesis); the decoder mirrors it with transposed
convolutions and a sigmoid. The default (5 downsamplings, 16..128 channels, ~2.4M
parameters) replaces the plain 4-conv 32..256 architecture (~14M parameters): see
``bench/vae_speed.py`` for the speed and held-out error of both.

**Losses.**

- ``vanilla`` (eq. 2.16, the ELBO): sum-of-squares reconstruction (a Gaussian likelihood)
  plus ``beta`` times KL(q(z|x) || N(0, I)).
- ``action`` (section 4.3): first the action VAE is trained with eq. 4.5: action
  reconstruction ||a - g(h)||^2 plus the mean over the batch's pairs (i, j) of
  |cos(a_i, a_j) - cos(h_i, h_j)|. Then the state VAE is trained, with the action VAE
  frozen, with eq. 4.6: reconstruction of o_t and o_{t+1} plus
  ``action_weight`` * ||mu_{t+1} - (mu_t + h_t)||^2.

**Where the thesis is ambiguous, the choices here (and why):**

- *KL in the action VAE*: none. Eq. 4.5 replaces it ("instead of KL-divergence") with the
  cosine term; h is the encoder mean plus reparameterised noise during training and the
  mean when it is used (the regulariser wants a fixed direction per action).
- *KL in the action-regularised state VAE*: eq. 4.6 drops it; we keep it with a small
  weight (``beta_action_kl``, default 1e-3) so that the encoder's variance stays bounded
  and the model stays a VAE whose mean is a usable feature; at 1e-3 it does not fight the
  regulariser (measured: the latent-structure metrics of ``eval-vae``).
- *Which z*: the regulariser uses the encoder means mu_t, mu_{t+1} (sampled z would add
  noise of the variance's size to a term meant to fix directions); reconstruction decodes
  sampled z, as a VAE does. The reward and the ``latent`` topic use the mean too.
- *Pair sum* of eq. 4.5: a mean over the B^2 pairs, so its weight does not depend on the
  batch size; the reconstruction is a mean over the batch.
- *The scale of h*: eq. 4.5 fixes h's directions (the cosine term) and that h determines a
  (the reconstruction), but not its length: trained, g gave ||h|| of about 20 for a quarter
  of the action scale, and the state VAE could not stretch its latent that far (measured on
  Reacher: the regulariser stayed at ~600 over 650 steps, barely below its value at step 1).
  So h is rescaled once after eq. 4.5's training (``ActionVAE.calibrate``) so that the
  training actions have mean ||h|| = 1: one typical action is one unit of latent distance,
  the magnitudes of the thesis's Table 4.2 (about 1-2 per block).
- *Term weights*: reconstruction is a sum over pixels (its natural scale for images, tens
  per image here); ``action_weight`` (default 10, chosen not tuned) lifts the regulariser,
  whose mismatch is now of order one step, to the same order.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F

CHECKPOINT_VERSION = 1
KINDS = ("vanilla", "action")


@dataclass(frozen=True)
class VAEConfig:
    kind: str = "action"
    """``vanilla`` (ELBO) or ``action`` (action-regularised, section 4.3)."""
    image_size: int = 128
    """Input width and height, pixels (a power of two, at least 2^n_down * 2)."""
    in_channels: int = 6
    """Colour channels of the stacked observation: 6 for Kuka (two cameras), 3 for Reacher."""
    latent_dim: int = 256
    """Dimension of z (and of h for the action VAE)."""
    channels: tuple[int, ...] = (8, 16, 32, 64, 128)
    """Output channels of each stride-2 convolution (their number is the number of halvings)."""
    action_dim: int = 4
    """Action size: 4 for Kuka (dx, dy, dz, dyaw), 2 for Reacher."""
    action_hidden: int = 128
    """Hidden width of the action VAE's MLPs."""
    beta: float = 1.0
    """Vanilla: weight of the KL term."""
    beta_action_kl: float = 1e-3
    """Action-regularised: weight of the KL term kept in the state VAE (eq. 4.6 has none)."""
    action_weight: float = 10.0
    """Action-regularised: weight of ||mu_{t+1} - (mu_t + h_t)||^2."""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if not self.channels or any(c < 1 for c in self.channels):
            raise ValueError(f"channels must be positive, got {self.channels}")
        grid = self.image_size / 2 ** len(self.channels)
        if grid < 2 or grid != int(grid):
            raise ValueError(f"image_size {self.image_size} must be a multiple of 2^{len(self.channels)} and leave at "
                             f"least a 2x2 grid")
        if self.in_channels < 1 or self.latent_dim < 1 or self.action_dim < 1:
            raise ValueError("in_channels, latent_dim and action_dim must be >= 1")

    @property
    def grid(self) -> int:
        return self.image_size // 2 ** len(self.channels)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["channels"] = list(self.channels)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> VAEConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown VAE settings {sorted(unknown)}")
        d = dict(d)
        if "channels" in d:
            d["channels"] = tuple(int(c) for c in d["channels"])
        return cls(**d)


class StateVAE(nn.Module):
    def __init__(self, config: VAEConfig):
        super().__init__()
        self.config = config
        ch = (config.in_channels,) + tuple(config.channels)
        enc = []
        for a, b in zip(ch[:-1], ch[1:]):
            enc += [nn.Conv2d(a, b, 4, stride=2, padding=1), nn.ReLU(inplace=True)]
        self.encoder = nn.Sequential(*enc)
        flat = ch[-1] * config.grid ** 2
        self.mu = nn.Linear(flat, config.latent_dim)
        self.logvar = nn.Linear(flat, config.latent_dim)
        self.expand = nn.Linear(config.latent_dim, flat)
        dec = []
        rev = ch[::-1]
        for i, (a, b) in enumerate(zip(rev[:-1], rev[1:])):
            dec.append(nn.ConvTranspose2d(a, b, 4, stride=2, padding=1))
            if i < len(rev) - 2:
                dec.append(nn.ReLU(inplace=True))
        self.decoder = nn.Sequential(*dec)

    @staticmethod
    def to_input(obs: torch.Tensor) -> torch.Tensor:
        """uint8 (B, H, W, C) -> float (B, C, H, W) in [0, 1]; float input is taken as already scaled."""
        x = obs.permute(0, 3, 1, 2)
        return x.float().div_(255.0) if x.dtype == torch.uint8 else x.float()

    def encode(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.encoder(self.to_input(obs)).flatten(1)
        return self.mu(h), self.logvar(h).clamp(-20.0, 10.0)

    def encode_mean(self, obs: torch.Tensor) -> torch.Tensor:
        """The encoder mean alone (what perception and the latent policies use): no log-variance head."""
        return self.mu(self.encoder(self.to_input(obs)).flatten(1))

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        c = self.config
        h = F.relu(self.expand(z)).view(-1, c.channels[-1], c.grid, c.grid)
        return torch.sigmoid(self.decoder(h))  # (B, C, H, W) in [0, 1]

    def forward(self, obs):
        mu, logvar = self.encode(obs)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if self.training else mu
        return self.decode(z), mu, logvar


class ActionVAE(nn.Module):
    """g: A -> H (section 4.3): an MLP encoder to (mean, log-variance) of h and an MLP decoder back to a."""

    def __init__(self, config: VAEConfig):
        super().__init__()
        n, hid, d = config.action_dim, config.action_hidden, config.latent_dim
        self.enc = nn.Sequential(nn.Linear(n, hid), nn.ReLU(), nn.Linear(hid, hid), nn.ReLU())
        self.mu = nn.Linear(hid, d)
        self.logvar = nn.Linear(hid, d)
        self.dec = nn.Sequential(nn.Linear(d, hid), nn.ReLU(), nn.Linear(hid, hid), nn.ReLU(), nn.Linear(hid, n))
        # the scale of h that eq. 4.6 uses (see embed); set by calibrate() after eq. 4.5's training, saved with the weights
        self.register_buffer("scale", torch.ones(()))

    def embed(self, a) -> torch.Tensor:
        """h of eq. 4.6: the encoder mean, scaled so that the training actions have mean ||h|| = 1."""
        return self.encode(a)[0] * self.scale

    @torch.no_grad()
    def calibrate(self, actions: torch.Tensor) -> float:
        """Fix ``scale`` = 1 / mean ||mu(a)|| over ``actions`` (the trained g's typical action)."""
        norm = self.encode(actions)[0].norm(dim=1).mean().clamp_min(1e-8)
        self.scale.fill_(1.0 / norm.item())
        return float(self.scale)

    def encode(self, a):
        h = self.enc(a)
        return self.mu(h), self.logvar(h).clamp(-20.0, 10.0)

    def forward(self, a):
        mu, logvar = self.encode(a)
        h = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if self.training else mu
        return self.dec(h), h, mu


# -- losses ------------------------------------------------------------------------------
def reconstruction(x_hat: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
    """Sum of squared errors per image, mean over the batch (x_hat (B,C,H,W) in [0,1], obs uint8 (B,H,W,C))."""
    x = StateVAE.to_input(obs)
    return ((x_hat - x) ** 2).flatten(1).sum(1).mean()


def kl_normal(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, exp(logvar)) || N(0, I)), summed over dimensions, mean over the batch."""
    return (0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar)).sum(1).mean()


def vanilla_loss(model: StateVAE, obs: torch.Tensor) -> dict:
    x_hat, mu, logvar = model(obs)
    rec, kl = reconstruction(x_hat, obs), kl_normal(mu, logvar)
    return {"loss": rec + model.config.beta * kl, "recon": rec, "kl": kl}


def cosine_matrix(v: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    n = v / v.norm(dim=1, keepdim=True).clamp_min(eps)
    return n @ n.T


def action_vae_loss(g: ActionVAE, actions: torch.Tensor) -> dict:
    """Eq. 4.5: ||a - g(h)||^2 + mean over pairs |cos(a_i, a_j) - cos(h_i, h_j)|."""
    a_hat, h, _ = g(actions)
    rec = ((a_hat - actions) ** 2).sum(1).mean()
    angle = (cosine_matrix(actions) - cosine_matrix(h)).abs().mean()
    return {"loss": rec + angle, "recon": rec, "angle": angle}


def action_state_loss(model: StateVAE, g: ActionVAE, obs, actions, next_obs) -> dict:
    """Eq. 4.6 (with the choices of the module docstring): reconstructions + ||mu' - (mu + h)||^2 (+ small KL)."""
    both = torch.cat([obs, next_obs])
    x_hat, mu, logvar = model(both)
    rec = reconstruction(x_hat, both)
    kl = kl_normal(mu, logvar)
    mu_t, mu_next = mu.chunk(2)
    with torch.no_grad():
        h = g.embed(actions)
    latent = ((mu_next - (mu_t + h)) ** 2).sum(1).mean()
    c = model.config
    return {"loss": rec + c.action_weight * latent + c.beta_action_kl * kl, "recon": rec, "latent": latent, "kl": kl}


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


# -- checkpoints ---------------------------------------------------------------------------
class CheckpointError(ValueError):
    """A checkpoint that cannot be used here; the message says why (kind, shape, version, file)."""


def save_checkpoint(path, model: StateVAE, action: ActionVAE | None = None, extra: dict | None = None) -> None:
    """``{model_state, config, version}`` (+ ``action_state`` for the action kind, + ``extra``), atomically."""

    path = Path(path)
    blob = {"model_state": model.state_dict(), "config": model.config.as_dict(), "version": CHECKPOINT_VERSION,
            "kind": model.config.kind, "extra": extra or {}}
    if action is not None:
        blob["action_state"] = action.state_dict()
    tmp = path.with_name(path.name + ".tmp")
    torch.save(blob, tmp)
    tmp.replace(path)


def read_checkpoint(path, device: str = "cpu") -> tuple[dict, VAEConfig]:
    """The checkpoint's contents and config, read safely (``weights_only=True``); CheckpointError says what is
    wrong with a file that is none."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    try:
        blob = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # torch raises several types for a file that is not a checkpoint
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if first.startswith("Weights only load failed"):  # torch's text goes on to advise an unsafe load: not repeated
            first = "not a torch file, or one holding Python objects that a safe load (weights_only=True) refuses"
        raise CheckpointError(f"{path} is not a readable checkpoint: {first[:200]}") from None
    if not isinstance(blob, dict) or "model_state" not in blob or "config" not in blob:
        raise CheckpointError(f"{path} is not a kuka_cell VAE checkpoint (no model_state/config)")
    if blob.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path} has checkpoint version {blob.get('version')!r}; this code reads "
                              f"version {CHECKPOINT_VERSION}")
    try:
        return blob, VAEConfig.from_dict(blob["config"])
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path} has an unusable config: {exc}") from None


def fit_problem(config: VAEConfig, kind: str | None, in_channels: int | None, image_size: int | None) -> str | None:
    """Why a model of ``config`` is not the one asked for (each of ``kind``, ``in_channels``, ``image_size`` that is
    given must match), or None."""
    if kind is not None and config.kind != kind:
        return f"is a {config.kind!r} VAE; a {kind!r} one is needed"
    if in_channels is not None and config.in_channels != in_channels:
        return (f"takes {config.in_channels} channels ({config.in_channels // 3} camera(s)); these observations have "
                f"{in_channels}")
    if image_size is not None and config.image_size != image_size:
        return f"takes {config.image_size}x{config.image_size} images; these are {image_size}x{image_size}"
    return None


def load_checkpoint(path, kind: str | None = None, in_channels: int | None = None, image_size: int | None = None,
                    device: str = "cpu") -> tuple[StateVAE, ActionVAE | None, dict]:
    """Rebuild the model(s) from a checkpoint, with no flags (``weights_only=True``).

    ``kind``/``in_channels``/``image_size``, when given, must match (e.g. a perception node for the
    two Kuka cameras refuses a 3-channel Reacher model)."""
    path = Path(path)
    blob, config = read_checkpoint(path, device)
    if why := fit_problem(config, kind, in_channels, image_size):
        raise CheckpointError(f"{path} {why}")
    model = StateVAE(config).to(device)
    try:
        model.load_state_dict(blob["model_state"])
    except RuntimeError as exc:
        raise CheckpointError(f"{path}: the weights do not fit its config: {str(exc).splitlines()[0][:200]}") from None
    action = None
    if config.kind == "action":
        if "action_state" not in blob:
            raise CheckpointError(f"{path} is an action-regularised VAE without its action VAE (action_state)")
        action = ActionVAE(config).to(device)
        try:
            action.load_state_dict(blob["action_state"])
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: the action VAE does not fit its config: {str(exc)[:200]}") from None
        action.eval()
    model.eval()
    return model, action, dict(blob.get("extra", {}))


def digest(path) -> str:
    """The ``model_id`` of the latent topic: sha256 (first 16 hex) of the model itself, i.e. its config and
    the weights of the state VAE and the action VAE, not of the file: a checkpoint exported without its
    optimiser state (``export_checkpoint``) keeps the id its policies were trained with."""

    blob = torch.load(path, map_location="cpu", weights_only=True)
    h = hashlib.sha256(json.dumps(blob.get("config", {}), sort_keys=True).encode())
    for part in ("model_state", "action_state"):
        for key in sorted(blob.get(part) or {}):
            t = blob[part][key]
            h.update(f"{part}/{key}/{t.dtype}/{tuple(t.shape)}".encode())
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def export_checkpoint(src, dst) -> dict:
    """A copy of ``src`` for deployment: the model(s), config, version and a few facts; no optimiser state
    (a training checkpoint is ~3x larger with Adam's moments). Loads with ``load_checkpoint`` as before."""

    model, action, extra = load_checkpoint(src)
    keep = {k: extra[k] for k in ("step", "action_step", "images", "train_seconds", "seed") if k in extra}
    save_checkpoint(Path(dst), model, action, {**keep, "exported_from": str(src)})
    return {"model_id": digest(dst), "bytes": Path(dst).stat().st_size}
